//! Daemon configurations for the tests: a serial gateway on a pty, poses from a file, Zenoh in
//! peer mode connecting only to the test's own loopback listener.

use std::path::{Path, PathBuf};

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
        let q = |p: &Path| toml_string(&p.display().to_string());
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

[zenoh]
mode = "peer"
connect = ["tcp/127.0.0.1:{port}"]
multicast_scouting = false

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
            port = self.zenoh_port,
            extra = self.extra,
        )
    }

    /// The parsed configuration (panics with the parser's message: the TOML is the test's own).
    pub fn config(&self) -> lighthoused::Config {
        lighthoused::Config::from_toml_str(&self.toml())
            .unwrap_or_else(|e| panic!("test config does not parse: {e}\n{}", self.toml()))
    }
}

/// A TOML basic string.
fn toml_string(s: &str) -> String {
    serde_json::to_string(s).expect("json string")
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
