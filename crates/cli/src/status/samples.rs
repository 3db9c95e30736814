//! What `lighthouse status` reads: the events its listeners deliver, and the typed samples of
//! `lighthouse-api` they carry, reduced to what the status keeps (a sample that is not JSON,
//! not of its type, or whose `mote` differs from its key's is malformed: counted and quoted).
use std::collections::BTreeMap;

use lighthouse_api::{GatewayStats, MoteId, MoteStatusSample, PoseSample, StatsSnapshot};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

/// How many malformed samples are quoted (the rest are only counted).
pub const MALFORMED_EXAMPLES: usize = 4;

/// Daemon counters (top level or in `pipeline`) that signal trouble when non-zero, besides
/// every counter whose name contains one of [`TROUBLE_WORDS`].
pub const TROUBLE_COUNTERS: &[&str] = &[
    "crc_errors",
    "framing_errors",
    "radio_errors",
    "invalid_angles",
    "bad_ticks",
    "bad_lighthouse",
    "clock_resets",
    "refused_stale",
    "evictions",
    "expired",
    "publish_errors",
    // forged, replayed or unkeyed secured frames (docs/config.md: [security])
    "security_unknown_key",
    "security_bad_mic",
    "security_replayed",
    // signs of spoofed or corrupt input (docs/config.md: Admission, [validation], [calibration])
    "candidates_discarded",
    "candidates_no_slot",
    "admissions_throttled",
    "station_info_invalid",
    "timeline_rejected",
    "timeline_rewinds",
];

/// Parts of counter names that mark trouble (so counters added later show up too).
pub const TROUBLE_WORDS: &[&str] = &[
    "error",
    "drop",
    "refused",
    "evict",
    "malformed",
    "overflow",
    "lost",
    "stale",
    "conflict",
];

/// How a sample reached us.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// A subscriber (status, pose, base info).
    Live,
    /// A reply of the latest-pose queryable.
    Query,
    /// The liveliness subscriber (put = token present, delete = token gone).
    Liveliness,
}

/// One received sample, as the aggregation sees it.
#[derive(Debug, Clone)]
pub struct Event {
    /// The sample's key.
    pub key: String,
    /// How it arrived.
    pub origin: Origin,
    /// A delete (a liveliness token going away) rather than a put.
    pub delete: bool,
    /// The payload bytes.
    pub payload: Vec<u8>,
    /// When it was received, UNIX nanoseconds (this host's clock).
    pub received_unix_ns: u64,
}

/// The JSON object of a payload (what every sample is).
pub fn parse_object(payload: &[u8]) -> Result<serde_json::Map<String, Value>, String> {
    match serde_json::from_slice::<Value>(payload) {
        Ok(Value::Object(map)) => Ok(map),
        Ok(other) => Err(format!("not a JSON object: {}", short(&other.to_string()))),
        Err(e) => Err(format!("not JSON: {e}")),
    }
}

/// A payload as the sample type `T` (`what` names it in the message).
fn parse_typed<T: DeserializeOwned>(payload: &[u8], what: &str) -> Result<T, String> {
    let map = parse_object(payload)?;
    serde_json::from_value(Value::Object(map)).map_err(|e| format!("not a {what}: {e}"))
}

/// Checks that a sample's `mote` is its key's.
fn same_mote(key_mote: MoteId, sample_mote: MoteId) -> Result<(), String> {
    if key_mote == sample_mote {
        Ok(())
    } else {
        Err(format!(
            "`mote` {sample_mote} differs from the key's {key_mote}"
        ))
    }
}

/// Text cut to 60 characters.
pub fn short(text: &str) -> String {
    const MAX: usize = 60;
    if text.chars().count() <= MAX {
        text.to_owned()
    } else {
        let head: String = text.chars().take(MAX).collect();
        format!("{head}...")
    }
}

/// A clock as published: a pose's `clock` (`rate_hz`, `std_ppm`), or a mote status's
/// `clock` (also `mode`, `locked`, `lock_std_ppm`).
#[derive(Debug, Clone, PartialEq)]
pub struct PublishedClock {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Its standard deviation, ppm (null / absent: a fixed rate, or not published).
    pub std_ppm: Option<f64>,
    /// `estimate` or `fixed` (mote status only).
    pub mode: Option<String>,
    /// Whether the estimate has converged (mote status only).
    pub locked: Option<bool>,
    /// The std threshold of `locked`, ppm (mote status only).
    pub lock_std_ppm: Option<f64>,
}

/// The fields of one mote status sample (`<prefix>/mote/<id>/status`) the status uses.
#[derive(Debug, Clone, PartialEq)]
pub struct MoteStatusObs {
    /// `state`: tracking, coasting, lost, expired, evicted.
    pub state: String,
    /// `host_unix_ns` of the status.
    pub host_unix_ns: u64,
    /// `tracker`.
    pub tracker: Option<String>,
    /// `counters.restarts`.
    pub restarts: Option<u64>,
    /// `counters.rejected`.
    pub rejected: Option<u64>,
    /// The clock (`clock.rate_hz` required).
    pub clock: PublishedClock,
    /// `adaptation`: what the tracker has adapted to (the `ekf` trackers).
    pub adaptation: Option<lighthouse_api::sample::AdaptationSample>,
}

/// Parses a mote status of mote `mote` (the key's id): a [`MoteStatusSample`] whose `mote` is
/// the key's and whose clock rate is positive.
pub fn parse_mote_status(mote: MoteId, payload: &[u8]) -> Result<MoteStatusObs, String> {
    let s: MoteStatusSample = parse_typed(payload, "mote status sample")?;
    same_mote(mote, s.mote)?;
    if !(s.clock.rate_hz.is_finite() && s.clock.rate_hz > 0.0) {
        return Err(format!("clock.rate_hz {} is not positive", s.clock.rate_hz));
    }
    Ok(MoteStatusObs {
        state: s.state.as_str().to_owned(),
        host_unix_ns: s.host_unix_ns,
        tracker: Some(s.tracker),
        restarts: Some(s.counters.restarts),
        rejected: Some(s.counters.rejected),
        adaptation: s.adaptation,
        clock: PublishedClock {
            rate_hz: s.clock.rate_hz,
            std_ppm: s.clock.std_ppm.filter(|x| x.is_finite()),
            mode: Some(s.clock.mode.as_str().to_owned()),
            locked: Some(s.clock.locked),
            lock_std_ppm: Some(s.clock.lock_std_ppm).filter(|x| x.is_finite()),
        },
    })
}

/// The fields of one pose sample the status uses.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseObs {
    /// Sequence number of the mote's fixes.
    pub seq: u64,
    /// Host time of the measurement, UNIX ns.
    pub host_unix_ns: u64,
    /// The mote's unwrapped ticks of the measurement.
    pub mote_ticks: Option<u64>,
    /// The same time in mote seconds.
    pub mote_s: Option<f64>,
    /// Position, metres.
    pub position_m: [f64; 3],
    /// Per-axis std, metres, only when the pose has a covariance.
    pub std_m: Option<[f64; 3]>,
    /// `tracker`.
    pub tracker: Option<String>,
    /// `method`.
    pub method: Option<String>,
    /// `lighthouses`.
    pub lighthouses: Vec<u64>,
    /// `quality.max_angle_age_s`.
    pub max_angle_age_s: Option<f64>,
    /// `quality.class` (`good`, `coarse`, `unobservable-range`), if published.
    pub class: Option<String>,
    /// `gateway`.
    pub gateway: Option<String>,
    /// The clock that converted the pose (`clock.rate_hz`, `clock.std_ppm`), if published.
    pub clock: Option<PublishedClock>,
}

/// Parses a pose sample of mote `mote` (the key's id): a [`PoseSample`] whose `mote` is the
/// key's and whose position is finite.
pub fn parse_pose(mote: MoteId, payload: &[u8]) -> Result<PoseObs, String> {
    let p: PoseSample = parse_typed(payload, "pose sample")?;
    same_mote(mote, p.mote)?;
    if !p.position_m.iter().all(|x| x.is_finite()) {
        return Err("`position_m` is not finite".into());
    }
    let finite = |x: f64| x.is_finite().then_some(x);
    Ok(PoseObs {
        seq: p.seq,
        host_unix_ns: p.time.host_unix_ns,
        mote_ticks: Some(p.time.mote_ticks),
        mote_s: finite(p.time.mote_s),
        position_m: p.position_m,
        std_m: p.uncertainty.covariance_m2.map(|_| p.uncertainty.std_m),
        tracker: Some(p.tracker),
        method: Some(p.method.as_str().to_owned()),
        lighthouses: p.lighthouses.iter().map(|&i| u64::from(i)).collect(),
        max_angle_age_s: finite(p.quality.max_angle_age_s),
        class: p.quality.class.map(|c| c.as_str().to_owned()),
        gateway: Some(p.gateway),
        clock: p
            .clock
            .filter(|c| c.rate_hz.is_finite() && c.rate_hz > 0.0)
            .map(|c| PublishedClock {
                rate_hz: c.rate_hz,
                std_ppm: c.std_ppm.filter(|x| x.is_finite()),
                mode: None,
                locked: None,
                lock_std_ppm: None,
            }),
    })
}

/// One gateway's link status (a gateway status sample, or an entry of a daemon's `gateways`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GatewayObs {
    /// `path`: the serial device, `simulator` or the replayed file.
    pub path: Option<String>,
    /// `connected`.
    pub connected: bool,
    /// `bytes_read`.
    pub bytes_read: u64,
    /// `opens`.
    pub opens: u64,
    /// `failures`.
    pub failures: u64,
    /// `frames`, if the sample has it.
    pub frames: Option<u64>,
    /// The sum of the counters whose name contains `error`, if any.
    pub errors: Option<u64>,
}

impl From<&GatewayStats> for GatewayObs {
    fn from(g: &GatewayStats) -> GatewayObs {
        GatewayObs {
            path: Some(g.path.clone()),
            connected: g.connected,
            bytes_read: g.bytes_read,
            opens: g.opens,
            failures: g.failures,
            frames: Some(g.frames),
            errors: Some(g.crc_errors + g.framing_errors + g.radio_errors),
        }
    }
}

/// Parses a gateway status sample (a [`GatewayStats`]).
pub fn parse_gateway(payload: &[u8]) -> Result<GatewayObs, String> {
    let g: GatewayStats = parse_typed(payload, "gateway status sample")?;
    Ok(GatewayObs::from(&g))
}

/// The fields of one daemon status sample the status uses.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonObs {
    /// `uptime_s`.
    pub uptime_s: f64,
    /// `motes` (in the table now).
    pub motes: Option<u64>,
    /// `tracker`, if published.
    pub tracker: Option<String>,
    /// Every integer counter: `pipeline.*` and the top-level ones, by name.
    pub counters: BTreeMap<String, u64>,
    /// `sources_done`.
    pub sources_done: bool,
    /// `gateways[]` by name.
    pub gateways: BTreeMap<String, GatewayObs>,
}

/// Parses a daemon status sample (a [`StatsSnapshot`]); its counters are every integer field
/// of the sample and of its `pipeline`, by name (so counters added to the type show up here).
pub fn parse_daemon(payload: &[u8]) -> Result<DaemonObs, String> {
    let s: StatsSnapshot = parse_typed(payload, "daemon status sample")?;
    if !s.uptime_s.is_finite() {
        return Err("`uptime_s` is not finite".into());
    }
    let mut counters = BTreeMap::new();
    let integers = |v: Value| -> Vec<(String, u64)> {
        match v {
            Value::Object(map) => map
                .into_iter()
                .filter_map(|(k, x)| Some((k, x.as_u64()?)))
                .collect(),
            _ => Vec::new(),
        }
    };
    let top = serde_json::to_value(&s).map_err(|e| e.to_string())?;
    for (k, n) in integers(top) {
        if k != "motes" && k != "mote_table_bytes" {
            counters.insert(k, n);
        }
    }
    let pipeline = serde_json::to_value(s.pipeline).map_err(|e| e.to_string())?;
    counters.extend(integers(pipeline));
    Ok(DaemonObs {
        uptime_s: s.uptime_s,
        motes: Some(s.motes as u64),
        tracker: (!s.tracker.is_empty()).then_some(s.tracker),
        counters,
        sources_done: s.sources_done,
        gateways: s
            .gateways
            .iter()
            .map(|g| (g.name.clone(), GatewayObs::from(g)))
            .collect(),
    })
}

/// Whether a counter's name marks trouble (see [`TROUBLE_COUNTERS`], [`TROUBLE_WORDS`]).
pub fn is_trouble(name: &str) -> bool {
    TROUBLE_COUNTERS.contains(&name) || TROUBLE_WORDS.iter().any(|w| name.contains(w))
}
