//! Daemon configurations for the tests: a serial gateway on a pty or a `[replay]` source, poses
//! from a file, Zenoh in peer mode connecting only to the test's own loopback listener; and
//! starting and stopping the daemon with bounded waits.

use std::path::{Path, PathBuf};
use std::time::Duration;

/// What a test varies in the daemon's configuration (everything else is the default).
#[derive(Debug, Clone)]
pub struct Setup {
    /// The gateway's serial path (the pty symlink).
    pub gateway: PathBuf,
    /// The lighthouse poses file.
    pub poses: PathBuf,
    /// The test session's listening port (the daemon connects to it).
    pub zenoh_port: u16,
    /// `tracking.tracker`.
    pub tracker: String,
    /// `tracking.max_angle_age_ms` (0 = off).
    pub max_angle_age_ms: f64,
    /// `tracking.tick_hz`.
    pub tick_hz: f64,
    /// `motes.max_motes`.
    pub max_motes: usize,
    /// `[[gateway]] legacy_mote_id`.
    pub legacy_mote_id: String,
    /// `[[gateway]] record`: append every byte read to this file.
    pub record: Option<PathBuf>,
    /// Extra top-level TOML appended verbatim (new tables only).
    pub extra: String,
}

impl Setup {
    /// A serial setup with the defaults the tests share.
    pub fn serial(gateway: &Path, poses: &Path, zenoh_port: u16) -> Self {
        Setup {
            gateway: gateway.to_path_buf(),
            poses: poses.to_path_buf(),
            zenoh_port,
            tracker: "fresh-dlt".into(),
            max_angle_age_ms: 100.0,
            tick_hz: 10.82e6,
            max_motes: 4096,
            legacy_mote_id: "0000000000000001".into(),
            record: None,
            extra: String::new(),
        }
    }

    /// The configuration as TOML text.
    pub fn toml(&self) -> String {
        let q = toml_path;
        format!(
            r#"source = "serial"
poses = {poses}

[[gateway]]
name = "gw0"
path = {gateway}
legacy_mote_id = "{legacy}"
{record}retry_initial_ms = 50
retry_max_ms = 200

[tracking]
tracker = "{tracker}"
clock = "fixed"
tick_hz = {tick_hz:?}
max_angle_age_ms = {age:?}

[motes]
max_motes = {max_motes}
idle_expiry_s = 30.0

{zenoh}
[log]
summary_interval_s = 0.0
status_interval_s = 0.2
{extra}
"#,
            poses = q(&self.poses),
            gateway = q(&self.gateway),
            legacy = self.legacy_mote_id,
            record = self
                .record
                .as_ref()
                .map(|p| format!("record = {}\n", q(p)))
                .unwrap_or_default(),
            tracker = self.tracker,
            tick_hz = self.tick_hz,
            age = self.max_angle_age_ms,
            max_motes = self.max_motes,
            zenoh = zenoh_table(self.zenoh_port),
            extra = self.extra,
        )
    }

    /// The parsed configuration (panics with the parser's message: the TOML is the test's own).
    pub fn config(&self) -> lighthoused::Config {
        lighthoused::Config::from_toml_str(&self.toml())
            .unwrap_or_else(|e| panic!("test config does not parse: {e}\n{}", self.toml()))
    }
}

/// What a `[replay]` source replays.
#[derive(Debug, Clone, Copy)]
pub enum ReplayInput<'a> {
    /// `capture`: a recorded gateway byte stream.
    Capture(&'a Path),
    /// `angle_log`: an angle log (like `shared/data/take5/angles.csv`) as legacy frames of
    /// `legacy_mote_id` at `tick_hz`.
    AngleLog {
        /// The log file.
        path: &'a Path,
        /// `legacy_mote_id`.
        legacy_mote_id: &'a str,
        /// `tick_hz`.
        tick_hz: f64,
    },
}

/// A `source = "replay"` configuration: `input` as fast as possible (`speed = 0.0`), the daemon
/// staying up at the end, `tracker` without an angle age limit, publishing to the test's
/// listener on `zenoh_port`, no summary log. Panics with the parser's message (the TOML is the
/// test's own).
pub fn replay_config(
    poses: &Path,
    input: ReplayInput<'_>,
    tracker: &str,
    zenoh_port: u16,
) -> lighthoused::Config {
    let input = match input {
        ReplayInput::Capture(path) => format!("capture = {}\n", toml_path(path)),
        ReplayInput::AngleLog {
            path,
            legacy_mote_id,
            tick_hz,
        } => format!(
            "angle_log = {}\nlegacy_mote_id = \"{legacy_mote_id}\"\ntick_hz = {tick_hz:?}\n",
            toml_path(path)
        ),
    };
    let toml = format!(
        r#"source = "replay"
poses = {poses}
[replay]
{input}speed = 0.0
exit_at_end = false
[tracking]
tracker = "{tracker}"
max_angle_age_ms = 0.0
{zenoh}[log]
summary_interval_s = 0.0
"#,
        poses = toml_path(poses),
        zenoh = zenoh_table(zenoh_port),
    );
    lighthoused::Config::from_toml_str(&toml)
        .unwrap_or_else(|e| panic!("replay config does not parse: {e}\n{toml}"))
}

/// The `[zenoh]` table of every test daemon: peer mode, multicast scouting off, connecting
/// only to `tcp/127.0.0.1:<port>` (the test's listening session).
pub fn zenoh_table(port: u16) -> String {
    format!(
        r#"[zenoh]
mode = "peer"
connect = ["tcp/127.0.0.1:{port}"]
multicast_scouting = false
"#
    )
}

/// `path` as a TOML basic string.
pub fn toml_path(path: &Path) -> String {
    serde_json::to_string(&path.display().to_string()).expect("json string")
}

/// Starts the daemon in this process (bounded: 10 s).
pub async fn start(config: lighthoused::Config) -> lighthoused::Daemon {
    tokio::time::timeout(Duration::from_secs(10), lighthoused::Daemon::start(config))
        .await
        .expect("daemon start timed out")
        .expect("daemon start")
}

/// Shuts the daemon down cleanly (bounded: 10 s) and returns its final counters.
pub async fn shutdown(daemon: lighthoused::Daemon) -> lighthoused::StatsSnapshot {
    tokio::time::timeout(Duration::from_secs(10), daemon.shutdown())
        .await
        .expect("shutdown timed out")
        .expect("clean shutdown")
}

/// Writes lighthouse poses in the format of `shared/data/take5/lighthouses.json`.
pub fn write_poses(path: &Path, poses: &[lighthouse_geometry::LighthousePose]) {
    let lighthouses: Vec<serde_json::Value> = poses
        .iter()
        .enumerate()
        .map(|(i, pose)| {
            let r = pose.rotation_world_to_lighthouse();
            let c = pose.center_world_m();
            let rows: Vec<[f64; 3]> = (0..3).map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]).collect();
            serde_json::json!({
                "name": char::from(b'A' + i as u8).to_string(),
                "rotation_world_to_lighthouse": rows,
                "center_world_m": [c[0], c[1], c[2]],
            })
        })
        .collect();
    let json = serde_json::json!({
        "frame": "simulated world frame, metres",
        "projection": "P = R [I | -C]; image point (tan(az - pi/2), tan(el - pi/2))",
        "lighthouses": lighthouses,
    });
    std::fs::write(path, serde_json::to_string_pretty(&json).expect("json"))
        .unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}
