//! The Zenoh key expressions of the daemon (the contracts of `DESIGN.md`), built from the
//! configured prefix (`zenoh.key_prefix`, default `lighthouse`), and [`Key::parse`], which
//! tells a subscriber what a received key is about.
use std::fmt;

use crate::MoteId;

/// The default first chunk of every key.
pub const DEFAULT_PREFIX: &str = "lighthouse";

/// `<prefix>/mote/<mote-id>/pose`: one [`crate::PoseSample`] per fix.
pub fn pose(prefix: &str, mote: MoteId) -> String {
    Key::Pose(mote).under(prefix)
}

/// `<prefix>/mote/<mote-id>/angles`: one [`crate::AnglesSample`] per decoded measurement.
pub fn angles(prefix: &str, mote: MoteId) -> String {
    Key::Angles(mote).under(prefix)
}

/// `<prefix>/mote/<mote-id>/status`: a [`crate::MoteStatusSample`] per status period (and a
/// last one when the mote leaves the table).
pub fn mote_status(prefix: &str, mote: MoteId) -> String {
    Key::MoteStatus(mote).under(prefix)
}

/// `<prefix>/mote`: the key expression the daemon declares once and puts every per-mote
/// sample under (`<mote-id>/pose|angles|status`, see [`MoteLeaf`]).
pub fn motes(prefix: &str) -> String {
    format!("{prefix}/mote")
}

/// `<prefix>/base`: the key expression base-station infos are put under (`<index>/info`).
pub fn bases(prefix: &str) -> String {
    format!("{prefix}/base")
}

/// `<prefix>/mote/*/status`: what a subscriber of every mote's status uses.
pub fn all_mote_statuses(prefix: &str) -> String {
    format!("{prefix}/mote/*/status")
}

/// `<prefix>/alive/<mote-id>`: the liveliness token of an active mote. Not under
/// `<prefix>/mote/`: in Zenoh 1.10, with a remote peer connected, every put costs time in
/// proportion to the token resources beside its key (measured: a pose put takes 6 us with 10
/// tokens under `mote/`, 217 us with 1,000 and 1.1 ms with 4,000; 12 us with 1,000 tokens in
/// their own subtree), so the tokens live in their own.
pub fn alive(prefix: &str, mote: MoteId) -> String {
    Key::Alive(mote).under(prefix)
}

/// `<prefix>/alive/*`: every mote's liveliness token.
pub fn all_alive(prefix: &str) -> String {
    format!("{prefix}/alive/*")
}

/// `<prefix>/mote/*/pose`: what the latest-pose queryable is declared on (and what a
/// subscriber of every mote's poses uses).
pub fn all_poses(prefix: &str) -> String {
    format!("{prefix}/mote/*/pose")
}

/// `<prefix>/base/<index>/info`: a [`crate::StationInfoSample`] when a base station's info
/// block is first received or changes.
pub fn base_info(prefix: &str, lighthouse: u8) -> String {
    Key::BaseInfo(lighthouse).under(prefix)
}

/// `<prefix>/base/*/info`: what the latest-info queryable is declared on.
pub fn all_base_infos(prefix: &str) -> String {
    format!("{prefix}/base/*/info")
}

/// `<prefix>/base/<index>/pose`: a [`crate::StationPoseSample`], the base station's pose in
/// the world frame of the poses file, put at start.
pub fn base_pose(prefix: &str, lighthouse: u8) -> String {
    Key::BasePose(lighthouse).under(prefix)
}

/// `<prefix>/base/*/pose`: what the station-pose queryable is declared on.
pub fn all_base_poses(prefix: &str) -> String {
    format!("{prefix}/base/*/pose")
}

/// `<prefix>/gateway/<name>/status`: a [`crate::GatewayStats`] per status period.
pub fn gateway_status(prefix: &str, gateway: &str) -> String {
    Key::GatewayStatus(gateway.to_string()).under(prefix)
}

/// `<prefix>/gateway/<name>/frames`: a forwarder's batches of radio frames
/// (`lighthouse_proto::forward`, layout in `docs/protocol.md`).
pub fn gateway_frames(prefix: &str, gateway: &str) -> String {
    Key::GatewayFrames(gateway.to_string()).under(prefix)
}

/// `<prefix>/gateway/*/frames`: every forwarder's batches.
pub fn all_gateway_frames(prefix: &str) -> String {
    format!("{prefix}/gateway/*/frames")
}

/// `<prefix>/daemon/<id>/status`: a [`crate::StatsSnapshot`] per status period.
pub fn daemon_status(prefix: &str, daemon: &str) -> String {
    Key::DaemonStatus(daemon.to_string()).under(prefix)
}

/// The leaf of a per-mote key: `<prefix>/mote/<mote-id>/<leaf>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MoteLeaf {
    /// `pose`.
    Pose,
    /// `angles`.
    Angles,
    /// `status`.
    Status,
}

impl MoteLeaf {
    /// The leaf chunk.
    pub fn as_str(self) -> &'static str {
        match self {
            MoteLeaf::Pose => "pose",
            MoteLeaf::Angles => "angles",
            MoteLeaf::Status => "status",
        }
    }
}

/// One key of ours, without its prefix.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Key {
    /// `mote/<id>/pose`.
    Pose(MoteId),
    /// `mote/<id>/angles`.
    Angles(MoteId),
    /// `mote/<id>/status`.
    MoteStatus(MoteId),
    /// `alive/<id>` (a mote's liveliness token).
    Alive(MoteId),
    /// `base/<index>/info`.
    BaseInfo(u8),
    /// `base/<index>/pose`.
    BasePose(u8),
    /// `gateway/<name>/status`.
    GatewayStatus(String),
    /// `gateway/<name>/frames` (a forwarder's batches, binary).
    GatewayFrames(String),
    /// `daemon/<id>/status`.
    DaemonStatus(String),
}

impl Key {
    /// The key under `prefix`.
    pub fn under(&self, prefix: &str) -> String {
        format!("{prefix}/{self}")
    }

    /// What `key` is about, when it is one of ours under `prefix`; `None` for any other key
    /// (another prefix, another leaf, extra chunks, a mote id that is not 16 or 4 hex digits,
    /// a base index that is not a number 0-255).
    pub fn parse(prefix: &str, key: &str) -> Option<Key> {
        let rest = key.strip_prefix(prefix)?.strip_prefix('/')?;
        let mut parts = rest.split('/');
        let (kind, id) = (parts.next()?, parts.next()?);
        if id.is_empty() {
            return None;
        }
        let leaf = parts.next();
        if parts.next().is_some() {
            return None;
        }
        let mote = || id.parse::<MoteId>().ok();
        match (kind, leaf) {
            ("alive", None) => mote().map(Key::Alive),
            ("mote", Some("pose")) => mote().map(Key::Pose),
            ("mote", Some("angles")) => mote().map(Key::Angles),
            ("mote", Some("status")) => mote().map(Key::MoteStatus),
            ("base", Some("info")) => id.parse().ok().map(Key::BaseInfo),
            ("base", Some("pose")) => id.parse().ok().map(Key::BasePose),
            ("gateway", Some("status")) => Some(Key::GatewayStatus(id.to_string())),
            ("gateway", Some("frames")) => Some(Key::GatewayFrames(id.to_string())),
            ("daemon", Some("status")) => Some(Key::DaemonStatus(id.to_string())),
            _ => None,
        }
    }
}

/// The key without its prefix, e.g. `mote/00124b0000000001/pose`.
impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Key::Pose(m) => write!(f, "mote/{m}/pose"),
            Key::Angles(m) => write!(f, "mote/{m}/angles"),
            Key::MoteStatus(m) => write!(f, "mote/{m}/status"),
            Key::Alive(m) => write!(f, "alive/{m}"),
            Key::BaseInfo(i) => write!(f, "base/{i}/info"),
            Key::BasePose(i) => write!(f, "base/{i}/pose"),
            Key::GatewayStatus(g) => write!(f, "gateway/{g}/status"),
            Key::GatewayFrames(g) => write!(f, "gateway/{g}/frames"),
            Key::DaemonStatus(d) => write!(f, "daemon/{d}/status"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_design() {
        let id = MoteId::Extended(0x0012_4b00_0000_0001);
        assert_eq!(
            pose("lighthouse", id),
            "lighthouse/mote/00124b0000000001/pose"
        );
        assert_eq!(
            angles("lighthouse", MoteId::Short(7)),
            "lighthouse/mote/0007/angles"
        );
        assert_eq!(
            gateway_status("lighthouse", "gw0"),
            "lighthouse/gateway/gw0/status"
        );
        assert_eq!(all_poses("x"), "x/mote/*/pose");
        assert_eq!(
            mote_status("lighthouse", MoteId::Short(0x1a)),
            "lighthouse/mote/001a/status"
        );
        assert_eq!(all_mote_statuses("lh"), "lh/mote/*/status");
        assert_eq!(base_info("lighthouse", 1), "lighthouse/base/1/info");
        assert_eq!(all_base_infos("lighthouse"), "lighthouse/base/*/info");
        assert_eq!(base_pose("lighthouse", 2), "lighthouse/base/2/pose");
        assert_eq!(all_base_poses("lh"), "lh/base/*/pose");
        assert_eq!(
            alive("lighthouse", MoteId::Short(2)),
            "lighthouse/alive/0002"
        );
        assert_eq!(all_alive("lighthouse"), "lighthouse/alive/*");
        assert_eq!(
            daemon_status("lighthouse", "host"),
            "lighthouse/daemon/host/status"
        );
        assert_eq!(
            gateway_frames("lighthouse", "gw1"),
            "lighthouse/gateway/gw1/frames"
        );
        assert_eq!(all_gateway_frames("lh"), "lh/gateway/*/frames");
        assert_eq!(motes("lh"), "lh/mote");
        assert_eq!(bases("lh"), "lh/base");
        assert_eq!(
            format!("{}/{id}/{}", motes("lh"), MoteLeaf::Pose.as_str()),
            pose("lh", id)
        );
    }

    #[test]
    fn every_built_key_parses_back() {
        let id = MoteId::Short(0xbeef);
        for key in [
            Key::Pose(id),
            Key::Angles(id),
            Key::MoteStatus(id),
            Key::Alive(id),
            Key::BaseInfo(1),
            Key::BasePose(3),
            Key::GatewayStatus("gw0".into()),
            Key::GatewayFrames("gw0".into()),
            Key::DaemonStatus("host".into()),
        ] {
            assert_eq!(Key::parse("lh", &key.under("lh")), Some(key));
        }
    }

    #[test]
    fn keys_are_ours_under_the_prefix_only() {
        for key in [
            "lighthousex/mote/0001/pose",
            "other/mote/0001/pose",
            "lighthouse/mote/0001/pose/x",
            "lighthouse/mote/0001/velocity",
            "lighthouse/mote//pose",
            "lighthouse/mote/x/pose",
            "lighthouse/alive/0001/x",
            "lighthouse/base/256/info",
            "lighthouse/base/x/pose",
            "lighthouse/daemon/host",
            "lighthouse",
        ] {
            assert_eq!(Key::parse("lighthouse", key), None, "{key}");
        }
    }
}
