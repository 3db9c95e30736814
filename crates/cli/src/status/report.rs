//! What `lighthouse status` shows: the rows of the report (the `--json` object), built by the
//! aggregation and printed by the renderer.
use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;
use serde_json::Value;

use super::samples::{GatewayObs, PublishedClock};

/// What the report needs besides the samples.
#[derive(Debug, Clone, Copy)]
pub struct ReportOptions {
    /// The window, seconds (the rates' denominator is at least this).
    pub window_s: f64,
    /// A pose older than this is stale, seconds.
    pub stale_after_s: f64,
    /// The motes' nominal tick rate, Hz.
    pub nominal_hz: f64,
}

/// A daemon's line.
#[derive(Debug, Clone, Serialize)]
pub struct DaemonRow {
    /// `<id>` of its status key.
    pub id: String,
    /// Seconds since its latest status sample arrived.
    pub age_s: f64,
    /// Its uptime, seconds.
    pub uptime_s: f64,
    /// Motes in its table.
    pub motes: Option<u64>,
    /// Its tracker, if the status says.
    pub tracker: Option<String>,
    /// Fixes since start.
    pub fixes: Option<u64>,
    /// Fixes per second over the window (from two status samples).
    pub fixes_per_s: Option<f64>,
    /// Samples published.
    pub published: Option<u64>,
    /// Queries answered.
    pub queries: Option<u64>,
    /// Every source finished.
    pub sources_done: bool,
    /// The non-zero counters that signal trouble.
    pub trouble: BTreeMap<String, u64>,
    /// Every counter.
    pub counters: BTreeMap<String, u64>,
}

/// A gateway's line.
#[derive(Debug, Clone, Serialize)]
pub struct GatewayRow {
    /// Its name.
    pub name: String,
    /// Its port (`simulator`, a replayed file).
    pub path: Option<String>,
    /// `open`, `reconnecting` or `opening`.
    pub state: String,
    /// Seconds since its latest status arrived.
    pub age_s: f64,
    /// Bytes read per second over the window (two gateway status samples).
    pub bytes_per_s: Option<f64>,
    /// Where the figures come from (`gateway status` or `daemon status`).
    pub from: String,
    /// The link counters.
    pub link: GatewayObs,
}

/// A clock estimate in the report.
#[derive(Debug, Clone, Serialize)]
pub struct ClockRow {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Deviation from the nominal rate (`--nominal-hz`), parts per million.
    pub ppm: f64,
    /// Standard deviation of the rate, ppm, if published (none for a fixed rate).
    pub std_ppm: Option<f64>,
    /// `estimate` or `fixed`, if published (mote status).
    pub mode: Option<String>,
    /// Whether the estimate has converged, if published (mote status).
    pub locked: Option<bool>,
    /// Where it comes from (`mote status`, `pose`, `pose ticks per mote second`).
    pub source: String,
}

impl ClockRow {
    pub(super) fn new(clock: &PublishedClock, nominal_hz: f64, source: &str) -> Self {
        ClockRow {
            rate_hz: clock.rate_hz,
            ppm: (clock.rate_hz / nominal_hz - 1.0) * 1e6,
            std_ppm: clock.std_ppm,
            mode: clock.mode.clone(),
            locked: clock.locked,
            source: source.to_owned(),
        }
    }

    /// `10.8131 MHz -640 ppm +-1.7 ppm locked` (as much as is known).
    pub(super) fn text(&self) -> String {
        let mut t = format!("{:.4} MHz {:+.0} ppm", self.rate_hz / 1e6, self.ppm);
        if let Some(s) = self.std_ppm {
            let _ = write!(t, " +-{s:.1}");
        }
        match (self.mode.as_deref(), self.locked) {
            (Some("fixed"), _) => t.push_str(" fixed"),
            (_, Some(true)) => t.push_str(" locked"),
            (_, Some(false)) => t.push_str(" unlocked"),
            _ => {}
        }
        t
    }
}

/// A mote's line.
#[derive(Debug, Clone, Serialize)]
pub struct MoteRow {
    /// The mote id.
    pub id: String,
    /// Its liveliness token is present.
    pub alive: bool,
    /// No pose, or the latest is older than the stale limit.
    pub stale: bool,
    /// `state` of its latest status sample (tracking, coasting, lost, expired, evicted).
    pub state: Option<String>,
    /// Age of that status (its `host_unix_ns`), seconds.
    pub status_age_s: Option<f64>,
    /// Restarts of the mote its status counts.
    pub restarts: Option<u64>,
    /// Age of the latest pose (host time of its measurement), seconds.
    pub pose_age_s: Option<f64>,
    /// Latest position, metres.
    pub position_m: Option<[f64; 3]>,
    /// Its std per axis, metres (poses with a covariance only).
    pub std_m: Option<[f64; 3]>,
    /// Live poses received in the window.
    pub fixes_in_window: u64,
    /// ... per second.
    pub fix_rate_hz: f64,
    /// Fixes numbered by the daemon in the window that did not arrive (seq gaps).
    pub lost_in_window: u64,
    /// Latest `seq` (fixes since the mote appeared).
    pub seq: Option<u64>,
    /// Latest `tracker`.
    pub tracker: Option<String>,
    /// Latest `method`.
    pub method: Option<String>,
    /// Lighthouses of the latest fix.
    pub lighthouses: Vec<u64>,
    /// Oldest angle of the latest fix, seconds.
    pub max_angle_age_s: Option<f64>,
    /// Gateway of the latest fix.
    pub gateway: Option<String>,
    /// The clock estimate.
    pub clock: Option<ClockRow>,
    /// Quality class of the latest fix (`good`, `coarse`, `unobservable-range`).
    pub class: Option<String>,
    /// What its tracker has adapted to, from its status: angle noise per lighthouse, motion
    /// model probabilities.
    pub adaptation: Option<lighthouse_api::sample::AdaptationSample>,
}

/// A base station's line (`<prefix>/base/<index>/info`, shown as published).
#[derive(Debug, Clone, Serialize)]
pub struct BaseRow {
    /// `<index>` of the key.
    pub index: String,
    /// Seconds since the record was read (its `host_unix_ns`), else since it arrived here.
    pub age_s: f64,
    /// The info object as published.
    pub info: Value,
}

/// Malformed samples of the window.
#[derive(Debug, Clone, Serialize)]
pub struct Malformed {
    /// How many.
    pub count: u64,
    /// The first few, `key: reason`.
    pub examples: Vec<String>,
}

/// Everything `lighthouse status` shows (the `--json` object).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The key prefix.
    pub prefix: String,
    /// The window, seconds.
    pub window_s: f64,
    /// Anything answered in the window.
    pub reachable: bool,
    /// Samples received in the window (ours, well-formed or not).
    pub samples: u64,
    /// One per daemon status key.
    pub daemons: Vec<DaemonRow>,
    /// One per gateway.
    pub gateways: Vec<GatewayRow>,
    /// One per mote (seen by a pose or a token).
    pub motes: Vec<MoteRow>,
    /// One per base station info key.
    pub bases: Vec<BaseRow>,
    /// Malformed samples.
    pub malformed: Malformed,
}
