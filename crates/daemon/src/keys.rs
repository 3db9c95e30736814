//! The Zenoh key expressions of the daemon (DESIGN.md contracts), built from the configured
//! prefix (`zenoh.key_prefix`, default `lighthouse`).
use crate::MoteId;

/// `<prefix>/mote/<mote-id>/pose`: one [`crate::PoseSample`] per fix.
pub fn pose(prefix: &str, mote: MoteId) -> String {
    format!("{prefix}/mote/{mote}/pose")
}

/// `<prefix>/mote/<mote-id>/angles`: one [`crate::AnglesSample`] per decoded measurement.
pub fn angles(prefix: &str, mote: MoteId) -> String {
    format!("{prefix}/mote/{mote}/angles")
}

/// `<prefix>/mote/<mote-id>/status`: a [`crate::sample::MoteStatusSample`] per status period
/// (and a last one when the mote leaves the table).
pub fn mote_status(prefix: &str, mote: MoteId) -> String {
    format!("{prefix}/mote/{mote}/status")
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
    format!("{prefix}/alive/{mote}")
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

/// `<prefix>/base/<index>/info`: a [`crate::sample::StationInfoSample`] when a base station's
/// info block is first received or changes.
pub fn base_info(prefix: &str, lighthouse: u8) -> String {
    format!("{prefix}/base/{lighthouse}/info")
}

/// `<prefix>/base/*/info`: what the latest-info queryable is declared on.
pub fn all_base_infos(prefix: &str) -> String {
    format!("{prefix}/base/*/info")
}

/// `<prefix>/gateway/<name>/status`: a [`crate::GatewayStats`] per status period.
pub fn gateway_status(prefix: &str, gateway: &str) -> String {
    format!("{prefix}/gateway/{gateway}/status")
}

/// `<prefix>/daemon/<id>/status`: a [`crate::StatsSnapshot`] per status period.
pub fn daemon_status(prefix: &str, daemon: &str) -> String {
    format!("{prefix}/daemon/{daemon}/status")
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
        assert_eq!(
            alive("lighthouse", MoteId::Short(2)),
            "lighthouse/alive/0002"
        );
        assert_eq!(all_alive("lighthouse"), "lighthouse/alive/*");
    }
}
