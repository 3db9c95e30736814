//! `lighthouse status`: the operator's one-look view of running `lighthoused` daemons over
//! Zenoh (daemon and gateway status, every mote's liveliness, state, latest pose, fix rate and
//! clock estimate from its status sample, base stations), as a table or one JSON object.
//!
//! The parsing and aggregation are pure ([`Aggregator::ingest`], [`Aggregator::report`],
//! [`render_table`]); [`Listeners`] feeds them from a real session. The file is
//! self-contained (no `crate::` paths) so the end-to-end tests include it by `#[path]`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, anyhow};
use serde::Serialize;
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

/// Arguments of `lighthouse status`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Zenoh endpoint to connect to (repeatable), e.g. `tcp/127.0.0.1:7447` for a daemon or a
    /// `zenohd` router. When given, multicast scouting is turned off.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. `tcp/127.0.0.1:7448`.
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh configuration file (JSON5); `--connect`/`--listen` are applied on top of it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Zenoh mode: `peer` or `client` (client needs a router in `--connect`).
    #[arg(long, default_value = "peer")]
    pub mode: String,
    /// Seconds to listen before printing (rates are over this window).
    #[arg(long, value_name = "SECONDS", default_value_t = 2.0)]
    pub window: f64,
    /// Refresh every window until Ctrl-C.
    #[arg(long)]
    pub watch: bool,
    /// Print one JSON object (the same content as the table) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// First chunk of the daemon's keys (`zenoh.key_prefix`).
    #[arg(long, default_value = "lighthouse")]
    pub prefix: String,
    /// A mote whose latest pose is older than this (seconds) is flagged stale.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
    pub stale_after: f64,
    /// Nominal tick rate of the motes, Hz (the reference of the clock's ppm).
    #[arg(long, value_name = "HZ", default_value_t = lighthoused::config::SEED_TICK_HZ)]
    pub nominal_hz: f64,
}

/// Builds a Zenoh configuration from the connection flags shared by `lighthouse sub` and
/// `lighthouse status`: a JSON5 file (or the default), the mode, the endpoints; connecting to
/// explicit endpoints turns multicast scouting off.
pub fn zenoh_config(
    connect: &[String],
    listen: &[String],
    config: Option<&Path>,
    mode: &str,
) -> anyhow::Result<zenoh::Config> {
    let mut config = match config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow!("zenoh config {}: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    let set = |config: &mut zenoh::Config, key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh config key {key} = {value}: {e}"))
    };
    set(&mut config, "mode", serde_json::to_string(mode)?)?;
    if !connect.is_empty() {
        set(
            &mut config,
            "connect/endpoints",
            serde_json::to_string(connect)?,
        )?;
        set(&mut config, "scouting/multicast/enabled", "false".into())?;
    }
    if !listen.is_empty() {
        set(
            &mut config,
            "listen/endpoints",
            serde_json::to_string(listen)?,
        )?;
    }
    Ok(config)
}

// ---------------------------------------------------------------------------------------------
// Events and keys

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

/// What a key is about.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Topic {
    /// `<prefix>/daemon/<id>/status`.
    Daemon(String),
    /// `<prefix>/gateway/<name>/status`.
    Gateway(String),
    /// `<prefix>/mote/<id>/pose`.
    Pose(String),
    /// `<prefix>/alive/<id>` (a mote's liveliness token).
    Alive(String),
    /// `<prefix>/mote/<id>/status`.
    MoteStatus(String),
    /// `<prefix>/base/<index>/info`.
    Base(String),
}

/// Classifies a key under `prefix`; `None` for keys that are none of ours.
pub fn classify(prefix: &str, key: &str) -> Option<Topic> {
    let rest = key.strip_prefix(prefix)?.strip_prefix('/')?;
    if let Some(id) = rest.strip_prefix("alive/") {
        return (!id.is_empty() && !id.contains('/')).then(|| Topic::Alive(id.to_owned()));
    }
    let mut parts = rest.split('/');
    let (kind, id, leaf) = (parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || id.is_empty() {
        return None;
    }
    let id = id.to_owned();
    match (kind, leaf) {
        ("daemon", "status") => Some(Topic::Daemon(id)),
        ("gateway", "status") => Some(Topic::Gateway(id)),
        ("mote", "pose") => Some(Topic::Pose(id)),
        ("mote", "status") => Some(Topic::MoteStatus(id)),
        ("base", "info") => Some(Topic::Base(id)),
        _ => None,
    }
}

// ---------------------------------------------------------------------------------------------
// Parsing (tolerant: optional fields may be absent, required ones make a sample malformed)

fn parse_object(payload: &[u8]) -> Result<serde_json::Map<String, Value>, String> {
    match serde_json::from_slice::<Value>(payload) {
        Ok(Value::Object(map)) => Ok(map),
        Ok(other) => Err(format!("not a JSON object: {}", short(&other.to_string()))),
        Err(e) => Err(format!("not JSON: {e}")),
    }
}

fn short(text: &str) -> String {
    const MAX: usize = 60;
    if text.chars().count() <= MAX {
        text.to_owned()
    } else {
        let head: String = text.chars().take(MAX).collect();
        format!("{head}...")
    }
}

fn u64_at(v: &Value, path: &[&str]) -> Option<u64> {
    path.iter().try_fold(v, |v, k| v.get(k))?.as_u64()
}

fn f64_at(v: &Value, path: &[&str]) -> Option<f64> {
    path.iter()
        .try_fold(v, |v, k| v.get(k))?
        .as_f64()
        .filter(|x| x.is_finite())
}

fn str_at<'a>(v: &'a Value, path: &[&str]) -> Option<&'a str> {
    path.iter().try_fold(v, |v, k| v.get(k))?.as_str()
}

fn vec3(v: Option<&Value>) -> Option<[f64; 3]> {
    let a = v?.as_array()?;
    if a.len() != 3 {
        return None;
    }
    let mut out = [0.0; 3];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64().filter(|x| x.is_finite())?;
    }
    Some(out)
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

impl PublishedClock {
    /// The `clock` object of `v`, if it has a finite positive `rate_hz`.
    fn of(v: &Value) -> Option<PublishedClock> {
        let rate_hz = f64_at(v, &["clock", "rate_hz"]).filter(|r| *r > 0.0)?;
        Some(PublishedClock {
            rate_hz,
            std_ppm: f64_at(v, &["clock", "std_ppm"]),
            mode: str_at(v, &["clock", "mode"]).map(str::to_owned),
            locked: v
                .get("clock")
                .and_then(|c| c.get("locked"))
                .and_then(Value::as_bool),
            lock_std_ppm: f64_at(v, &["clock", "lock_std_ppm"]),
        })
    }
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
}

/// Parses a mote status of mote `mote` (the key's id). Required: a JSON object with a string
/// `state`, `host_unix_ns` and a positive `clock.rate_hz`; a `mote` field must equal the key's
/// id.
pub fn parse_mote_status(mote: &str, payload: &[u8]) -> Result<MoteStatusObs, String> {
    let v = Value::Object(parse_object(payload)?);
    if let Some(m) = v.get("mote")
        && m.as_str() != Some(mote)
    {
        return Err(format!("`mote` {m} differs from the key's {mote}"));
    }
    let state = str_at(&v, &["state"]).ok_or("no string `state`")?;
    let host_unix_ns = u64_at(&v, &["host_unix_ns"]).ok_or("no integer `host_unix_ns`")?;
    let clock = PublishedClock::of(&v).ok_or("no positive `clock.rate_hz`")?;
    Ok(MoteStatusObs {
        state: state.to_owned(),
        host_unix_ns,
        tracker: str_at(&v, &["tracker"]).map(str::to_owned),
        restarts: u64_at(&v, &["counters", "restarts"]),
        rejected: u64_at(&v, &["counters", "rejected"]),
        clock,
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
    /// `gateway`.
    pub gateway: Option<String>,
    /// The clock that converted the pose (`clock.rate_hz`, `clock.std_ppm`), if published.
    pub clock: Option<PublishedClock>,
}

/// Parses a pose sample of mote `mote` (the key's id). Required: a JSON object with `seq`,
/// `time.host_unix_ns` and a finite `position_m`; a `mote` field must equal the key's id.
pub fn parse_pose(mote: &str, payload: &[u8]) -> Result<PoseObs, String> {
    let map = parse_object(payload)?;
    let v = Value::Object(map);
    if let Some(m) = v.get("mote")
        && m.as_str() != Some(mote)
    {
        return Err(format!("`mote` {m} differs from the key's {mote}"));
    }
    let seq = u64_at(&v, &["seq"]).ok_or("no integer `seq`")?;
    let host_unix_ns = u64_at(&v, &["time", "host_unix_ns"]).ok_or("no `time.host_unix_ns`")?;
    let position_m = vec3(v.get("position_m")).ok_or("no finite `position_m` [x, y, z]")?;
    let has_covariance = v
        .get("uncertainty")
        .and_then(|u| u.get("covariance_m2"))
        .is_some_and(|c| !c.is_null());
    let std_m = if has_covariance {
        vec3(v.get("uncertainty").and_then(|u| u.get("std_m")))
    } else {
        None
    };
    let clock = PublishedClock::of(&v);
    Ok(PoseObs {
        seq,
        host_unix_ns,
        mote_ticks: u64_at(&v, &["time", "mote_ticks"]),
        mote_s: f64_at(&v, &["time", "mote_s"]),
        position_m,
        std_m,
        tracker: str_at(&v, &["tracker"]).map(str::to_owned),
        method: str_at(&v, &["method"]).map(str::to_owned),
        lighthouses: v
            .get("lighthouses")
            .and_then(Value::as_array)
            .map(|a| a.iter().filter_map(Value::as_u64).collect())
            .unwrap_or_default(),
        max_angle_age_s: f64_at(&v, &["quality", "max_angle_age_s"]),
        gateway: str_at(&v, &["gateway"]).map(str::to_owned),
        clock,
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

/// Parses a gateway status object. Required: `connected` (bool) and `bytes_read`.
pub fn parse_gateway(v: &Value) -> Result<GatewayObs, String> {
    let connected = v
        .get("connected")
        .and_then(Value::as_bool)
        .ok_or("no boolean `connected`")?;
    let bytes_read = u64_at(v, &["bytes_read"]).ok_or("no integer `bytes_read`")?;
    let errors: Vec<u64> = v
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(k, _)| k.contains("error"))
        .filter_map(|(_, x)| x.as_u64())
        .collect();
    Ok(GatewayObs {
        path: str_at(v, &["path"]).map(str::to_owned),
        connected,
        bytes_read,
        opens: u64_at(v, &["opens"]).unwrap_or(0),
        failures: u64_at(v, &["failures"]).unwrap_or(0),
        frames: u64_at(v, &["frames"]),
        errors: (!errors.is_empty()).then(|| errors.iter().sum()),
    })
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

/// Parses a daemon status sample. Required: a JSON object with a finite `uptime_s`.
pub fn parse_daemon(payload: &[u8]) -> Result<DaemonObs, String> {
    let map = parse_object(payload)?;
    let uptime_s = map
        .get("uptime_s")
        .and_then(Value::as_f64)
        .filter(|x| x.is_finite())
        .ok_or("no number `uptime_s`")?;
    let mut counters = BTreeMap::new();
    for (k, x) in &map {
        if let Some(n) = x.as_u64()
            && k != "motes"
            && k != "mote_table_bytes"
        {
            counters.insert(k.clone(), n);
        }
    }
    if let Some(Value::Object(p)) = map.get("pipeline") {
        for (k, x) in p {
            if let Some(n) = x.as_u64() {
                counters.insert(k.clone(), n);
            }
        }
    }
    let mut gateways = BTreeMap::new();
    for g in map
        .get("gateways")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
    {
        if let (Some(name), Ok(obs)) = (str_at(g, &["name"]), parse_gateway(g)) {
            gateways.insert(name.to_owned(), obs);
        }
    }
    let v = Value::Object(map);
    Ok(DaemonObs {
        uptime_s,
        motes: u64_at(&v, &["motes"]),
        tracker: str_at(&v, &["tracker"])
            .or_else(|| str_at(&v, &["tracking", "tracker"]))
            .map(str::to_owned),
        counters,
        sources_done: v
            .get("sources_done")
            .and_then(Value::as_bool)
            .unwrap_or(false),
        gateways,
    })
}

/// Whether a counter's name marks trouble (see [`TROUBLE_COUNTERS`], [`TROUBLE_WORDS`]).
pub fn is_trouble(name: &str) -> bool {
    TROUBLE_COUNTERS.contains(&name) || TROUBLE_WORDS.iter().any(|w| name.contains(w))
}

// ---------------------------------------------------------------------------------------------
// Aggregation

/// The first and the latest observation of something within the current window.
#[derive(Debug, Clone)]
struct Seen<T> {
    first: Option<(u64, T)>,
    last: (u64, T),
}

impl<T: Clone> Seen<T> {
    fn new(at: u64, obs: T) -> Self {
        Seen {
            first: Some((at, obs.clone())),
            last: (at, obs),
        }
    }
    fn update(&mut self, at: u64, obs: T) {
        if self.first.is_none() {
            self.first = Some((at, obs.clone()));
        }
        self.last = (at, obs);
    }
}

/// One live pose of the window: what the rates and the clock need.
#[derive(Debug, Clone, Copy)]
struct WindowPose {
    seq: u64,
    mote_ticks: Option<u64>,
    mote_s: Option<f64>,
}

#[derive(Debug, Clone, Default)]
struct MoteAcc {
    alive: bool,
    latest: Option<PoseObs>,
    /// The newest status sample (any window).
    status: Option<MoteStatusObs>,
    window: Vec<WindowPose>,
}

/// Accumulates the samples of a window (and the latest of everything across windows).
#[derive(Debug, Clone)]
pub struct Aggregator {
    prefix: String,
    window_start_ns: u64,
    samples: u64,
    daemons: BTreeMap<String, Seen<DaemonObs>>,
    gateways: BTreeMap<String, Seen<GatewayObs>>,
    motes: BTreeMap<String, MoteAcc>,
    bases: BTreeMap<String, (u64, Value)>,
    malformed: u64,
    malformed_examples: Vec<String>,
}

impl Aggregator {
    /// An empty aggregator for keys under `prefix`, its first window starting at `now_ns`.
    pub fn new(prefix: &str, now_ns: u64) -> Self {
        Aggregator {
            prefix: prefix.to_owned(),
            window_start_ns: now_ns,
            samples: 0,
            daemons: BTreeMap::new(),
            gateways: BTreeMap::new(),
            motes: BTreeMap::new(),
            bases: BTreeMap::new(),
            malformed: 0,
            malformed_examples: Vec::new(),
        }
    }

    /// Starts a new window at `now_ns`: the per-window counts restart; the latest status,
    /// poses and tokens are kept.
    pub fn begin_window(&mut self, now_ns: u64) {
        self.window_start_ns = now_ns;
        self.samples = 0;
        self.malformed = 0;
        self.malformed_examples.clear();
        for d in self.daemons.values_mut() {
            d.first = None;
        }
        for g in self.gateways.values_mut() {
            g.first = None;
        }
        for m in self.motes.values_mut() {
            m.window.clear();
        }
    }

    fn malformed(&mut self, key: &str, why: impl std::fmt::Display) {
        self.malformed += 1;
        if self.malformed_examples.len() < MALFORMED_EXAMPLES {
            self.malformed_examples.push(format!("{key}: {why}"));
        }
    }

    /// Counts a reply that carried an error instead of a sample.
    pub fn error_reply(&mut self, what: &str) {
        self.samples += 1;
        self.malformed("error reply", short(what));
    }

    /// Takes one sample; never fails (a malformed sample is counted and quoted).
    pub fn ingest(&mut self, event: Event) {
        let Some(topic) = classify(&self.prefix, &event.key) else {
            return;
        };
        self.samples += 1;
        let at = event.received_unix_ns;
        match topic {
            Topic::Alive(id) => {
                self.motes.entry(id).or_default().alive = !event.delete;
            }
            _ if event.delete => {}
            Topic::Daemon(id) => match parse_daemon(&event.payload) {
                Ok(obs) => match self.daemons.get_mut(&id) {
                    Some(seen) => seen.update(at, obs),
                    None => {
                        self.daemons.insert(id, Seen::new(at, obs));
                    }
                },
                Err(why) => self.malformed(&event.key, why),
            },
            Topic::Gateway(name) => {
                match parse_object(&event.payload).and_then(|m| parse_gateway(&Value::Object(m))) {
                    Ok(obs) => match self.gateways.get_mut(&name) {
                        Some(seen) => seen.update(at, obs),
                        None => {
                            self.gateways.insert(name, Seen::new(at, obs));
                        }
                    },
                    Err(why) => self.malformed(&event.key, why),
                }
            }
            Topic::Pose(id) => match parse_pose(&id, &event.payload) {
                Ok(pose) => {
                    let acc = self.motes.entry(id).or_default();
                    if event.origin == Origin::Live {
                        acc.window.push(WindowPose {
                            seq: pose.seq,
                            mote_ticks: pose.mote_ticks,
                            mote_s: pose.mote_s,
                        });
                    }
                    let newer = acc
                        .latest
                        .as_ref()
                        .is_none_or(|l| pose.host_unix_ns >= l.host_unix_ns);
                    if newer {
                        acc.latest = Some(pose);
                    }
                }
                Err(why) => self.malformed(&event.key, why),
            },
            Topic::MoteStatus(id) => match parse_mote_status(&id, &event.payload) {
                Ok(status) => {
                    let acc = self.motes.entry(id).or_default();
                    if acc
                        .status
                        .as_ref()
                        .is_none_or(|s| status.host_unix_ns >= s.host_unix_ns)
                    {
                        acc.status = Some(status);
                    }
                }
                Err(why) => self.malformed(&event.key, why),
            },
            Topic::Base(index) => match parse_object(&event.payload) {
                Ok(map) => {
                    self.bases.insert(index, (at, Value::Object(map)));
                }
                Err(why) => self.malformed(&event.key, why),
            },
        }
    }

    /// The report at `now_ns` of the window begun last.
    pub fn report(&self, now_ns: u64, options: &ReportOptions) -> Report {
        let window_s =
            (now_ns.saturating_sub(self.window_start_ns) as f64 / 1e9).max(options.window_s);
        let age = |at: u64| now_ns.saturating_sub(at) as f64 / 1e9;
        let daemons = self
            .daemons
            .iter()
            .map(|(id, seen)| daemon_row(id, seen, age(seen.last.0)))
            .collect();
        // Gateways: their own status keys, else the daemons' `gateways` entries.
        let mut gateways: BTreeMap<String, GatewayRow> = BTreeMap::new();
        for seen in self.daemons.values() {
            for (name, obs) in &seen.last.1.gateways {
                gateways.insert(
                    name.clone(),
                    gateway_row(name, obs, None, age(seen.last.0), "daemon status"),
                );
            }
        }
        for (name, seen) in &self.gateways {
            let (at, obs) = &seen.last;
            let bytes_per_s = seen.first.as_ref().and_then(|(t0, first)| {
                let dt = at.saturating_sub(*t0) as f64 / 1e9;
                (dt > 0.0).then(|| obs.bytes_read.saturating_sub(first.bytes_read) as f64 / dt)
            });
            gateways.insert(
                name.clone(),
                gateway_row(name, obs, bytes_per_s, age(*at), "gateway status"),
            );
        }
        let motes = self
            .motes
            .iter()
            .map(|(id, acc)| mote_row(id, acc, now_ns, window_s, options))
            .collect();
        let bases = self
            .bases
            .iter()
            .map(|(index, (at, info))| BaseRow {
                index: index.clone(),
                age_s: age(u64_at(info, &["host_unix_ns"]).unwrap_or(*at)),
                info: info.clone(),
            })
            .collect();
        Report {
            prefix: self.prefix.clone(),
            window_s,
            reachable: self.samples > 0,
            samples: self.samples,
            daemons,
            gateways: gateways.into_values().collect(),
            motes,
            bases,
            malformed: Malformed {
                count: self.malformed,
                examples: self.malformed_examples.clone(),
            },
        }
    }
}

fn daemon_row(id: &str, seen: &Seen<DaemonObs>, age_s: f64) -> DaemonRow {
    let (_, last) = &seen.last;
    let fixes = last.counters.get("fixes").copied();
    let fixes_per_s = seen.first.as_ref().and_then(|(_, first)| {
        let dt = last.uptime_s - first.uptime_s;
        let df = fixes?.checked_sub(*first.counters.get("fixes")?)?;
        (dt > 0.0).then(|| df as f64 / dt)
    });
    let trouble = last
        .counters
        .iter()
        .filter(|(k, n)| **n > 0 && is_trouble(k))
        .map(|(k, n)| (k.clone(), *n))
        .collect();
    DaemonRow {
        id: id.to_owned(),
        age_s,
        uptime_s: last.uptime_s,
        motes: last.motes,
        tracker: last.tracker.clone(),
        fixes,
        fixes_per_s,
        published: last.counters.get("published").copied(),
        queries: last.counters.get("queries").copied(),
        sources_done: last.sources_done,
        trouble,
        counters: last.counters.clone(),
    }
}

fn gateway_row(
    name: &str,
    obs: &GatewayObs,
    bytes_per_s: Option<f64>,
    age_s: f64,
    from: &str,
) -> GatewayRow {
    let state = if obs.connected {
        "open"
    } else if obs.opens > 0 || obs.failures > 0 {
        "reconnecting"
    } else {
        "opening"
    };
    GatewayRow {
        name: name.to_owned(),
        path: obs.path.clone(),
        state: state.to_owned(),
        age_s,
        bytes_per_s,
        from: from.to_owned(),
        link: obs.clone(),
    }
}

/// The window's seq gaps: fixes the daemon numbered that did not arrive here (a restart of the
/// numbering, or a reordering, counts nothing).
pub fn lost_in_sequence(seqs: impl IntoIterator<Item = u64>) -> u64 {
    let mut lost = 0u64;
    let mut prev: Option<u64> = None;
    for s in seqs {
        if let Some(p) = prev
            && s > p
        {
            lost = lost.saturating_add(s - p - 1);
        }
        prev = Some(s);
    }
    lost
}

fn mote_row(
    id: &str,
    acc: &MoteAcc,
    now_ns: u64,
    window_s: f64,
    options: &ReportOptions,
) -> MoteRow {
    let latest = acc.latest.as_ref();
    let pose_age_s = latest.map(|p| now_ns.saturating_sub(p.host_unix_ns) as f64 / 1e9);
    let fixes = acc.window.len() as u64;
    // The mote status's estimate, else the latest pose's clock, else ticks per mote second.
    let status = acc.status.as_ref();
    let clock = status
        .map(|s| ClockRow::new(&s.clock, options.nominal_hz, "mote status"))
        .or_else(|| {
            latest
                .and_then(|p| p.clock.as_ref())
                .map(|c| ClockRow::new(c, options.nominal_hz, "pose"))
        })
        .or_else(|| {
            rate_in_use(&acc.window).map(|r| {
                let c = PublishedClock {
                    rate_hz: r,
                    std_ppm: None,
                    mode: None,
                    locked: None,
                    lock_std_ppm: None,
                };
                ClockRow::new(&c, options.nominal_hz, "pose ticks per mote second")
            })
        });
    MoteRow {
        id: id.to_owned(),
        alive: acc.alive,
        stale: pose_age_s.is_none_or(|a| a > options.stale_after_s),
        state: status.map(|s| s.state.clone()),
        status_age_s: status.map(|s| now_ns.saturating_sub(s.host_unix_ns) as f64 / 1e9),
        restarts: status.and_then(|s| s.restarts),
        pose_age_s,
        position_m: latest.map(|p| p.position_m),
        std_m: latest.and_then(|p| p.std_m),
        fixes_in_window: fixes,
        fix_rate_hz: fixes as f64 / window_s,
        lost_in_window: lost_in_sequence(acc.window.iter().map(|w| w.seq)),
        seq: latest.map(|p| p.seq),
        tracker: latest
            .and_then(|p| p.tracker.clone())
            .or_else(|| status.and_then(|s| s.tracker.clone())),
        method: latest.and_then(|p| p.method.clone()),
        lighthouses: latest.map(|p| p.lighthouses.clone()).unwrap_or_default(),
        max_angle_age_s: latest.and_then(|p| p.max_angle_age_s),
        gateway: latest.and_then(|p| p.gateway.clone()),
        clock,
    }
}

/// The tick rate the daemon used over the window: mote ticks elapsed per mote second elapsed
/// between the first and the last pose (`None` under 0.2 mote seconds apart).
fn rate_in_use(window: &[WindowPose]) -> Option<f64> {
    let first = window
        .iter()
        .find(|w| w.mote_ticks.is_some() && w.mote_s.is_some())?;
    let last = window
        .iter()
        .rev()
        .find(|w| w.mote_ticks.is_some() && w.mote_s.is_some())?;
    let dticks = last.mote_ticks?.checked_sub(first.mote_ticks?)? as f64;
    let ds = last.mote_s? - first.mote_s?;
    (ds >= 0.2).then(|| dticks / ds)
}

// ---------------------------------------------------------------------------------------------
// The report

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
    fn new(clock: &PublishedClock, nominal_hz: f64, source: &str) -> Self {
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
    fn text(&self) -> String {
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

// ---------------------------------------------------------------------------------------------
// Rendering

/// `1h02m03s`, `2m05s`, `4.2s`.
pub fn duration_text(seconds: f64) -> String {
    if !seconds.is_finite() || seconds < 0.0 {
        return "?".into();
    }
    if seconds < 60.0 {
        return format!("{seconds:.1}s");
    }
    let s = seconds as u64;
    let (h, m, s) = (s / 3600, s / 60 % 60, s % 60);
    if h > 0 {
        format!("{h}h{m:02}m{s:02}s")
    } else {
        format!("{m}m{s:02}s")
    }
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "-".into(), |v| v.to_string())
}

fn scalar(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        Value::Bool(b) => Some(b.to_string()),
        _ => None,
    }
}

/// The fields of a base station's info shown in the table, in this order (see the daemon's
/// `station-info.schema.json`); an info without any of them is shown field by field.
const BASE_FIELDS: &[&str] = &[
    "id",
    "fw_version",
    "protocol_version",
    "mode",
    "hw_version",
    "sys_faults",
    "sys_unlock_count",
    "mote",
    "gateway",
];

fn base_text(info: &Value, age_s: f64) -> String {
    let known: Vec<String> = BASE_FIELDS
        .iter()
        .filter_map(|k| {
            let v = info.get(*k)?;
            let text = match (*k, v.as_u64()) {
                // 0 = A, 1 = B, 2 = C.
                ("mode", Some(m @ 0..=25)) => char::from(b'A' + m as u8).to_string(),
                _ => scalar(v)?,
            };
            Some(format!("{} {text}", k.replace('_', " ")))
        })
        .collect();
    let mut fields = if known.is_empty() {
        info.as_object()
            .into_iter()
            .flatten()
            .filter_map(|(k, v)| Some(format!("{k} {}", scalar(v)?)))
            .take(8)
            .collect()
    } else {
        known
    };
    fields.push(format!("{} ago", duration_text(age_s)));
    fields.join(", ")
}

/// The report as the table `lighthouse status` prints.
pub fn render_table(report: &Report) -> String {
    let mut out = String::new();
    if !report.reachable {
        let _ = writeln!(
            out,
            "no lighthoused reachable: nothing under {}/** answered within {:.1} s",
            report.prefix, report.window_s
        );
        return out;
    }
    if report.daemons.is_empty() {
        let _ = writeln!(out, "daemon: no status sample in the window");
    }
    for d in &report.daemons {
        let mut line = format!("daemon {}: up {}", d.id, duration_text(d.uptime_s));
        if let Some(m) = d.motes {
            let _ = write!(line, ", {m} motes");
        }
        if let Some(t) = &d.tracker {
            let _ = write!(line, ", tracker {t}");
        }
        if let Some(r) = d.fixes_per_s {
            let _ = write!(line, ", {r:.1} fixes/s");
        }
        let _ = write!(
            line,
            ", fixes {}, published {}, queries {}",
            opt(d.fixes),
            opt(d.published),
            opt(d.queries)
        );
        if d.sources_done {
            line.push_str(", sources done");
        }
        if d.trouble.is_empty() {
            line.push_str(", trouble: none");
        } else {
            let t: Vec<String> = d.trouble.iter().map(|(k, n)| format!("{k} {n}")).collect();
            let _ = write!(line, ", trouble: {}", t.join(", "));
        }
        if d.age_s > 2.0 * report.window_s.max(1.0) {
            let _ = write!(line, " (silent for {})", duration_text(d.age_s));
        }
        let _ = writeln!(out, "{line}");
    }
    for g in &report.gateways {
        let l = &g.link;
        let mut line = format!(
            "gateway {} ({}): {}, {} B read",
            g.name,
            g.path.as_deref().unwrap_or("?"),
            g.state,
            l.bytes_read
        );
        if let Some(r) = g.bytes_per_s {
            let _ = write!(line, " ({:.1} kB/s)", r / 1e3);
        }
        if let Some(f) = l.frames {
            let _ = write!(line, ", {f} frames");
        }
        if let Some(e) = l.errors {
            let _ = write!(line, ", {e} errors");
        }
        let _ = write!(line, ", opens {}, failures {}", l.opens, l.failures);
        let _ = writeln!(out, "{line}");
    }
    if report.motes.is_empty() {
        let _ = writeln!(out, "motes: none");
    } else {
        let _ = writeln!(
            out,
            "{:<16}  {:<5}  {:<8}  {:>8}  {:<24}  {:<17}  {:>6}  {:>4}  {:>8}  {:<40}  TRACKER",
            "MOTE",
            "ALIVE",
            "STATE",
            "POSE AGE",
            "POSITION m",
            "STD mm",
            "FIX/s",
            "LOST",
            "SEQ",
            "CLOCK (rate, ppm from nominal, std ppm)",
        );
    }
    for m in &report.motes {
        let alive = match (m.alive, m.stale) {
            (true, false) => "yes",
            (true, true) => "stale",
            (false, _) => "no",
        };
        let age = m
            .pose_age_s
            .map_or_else(|| "-".into(), |a| format!("{a:.2}s"));
        let pos = m.position_m.map_or_else(
            || "-".into(),
            |p| format!("{:+.3} {:+.3} {:+.3}", p[0], p[1], p[2]),
        );
        let std = m.std_m.map_or_else(
            || "-".into(),
            |s| format!("{:.1} {:.1} {:.1}", s[0] * 1e3, s[1] * 1e3, s[2] * 1e3),
        );
        let clock = m.clock.as_ref().map_or_else(|| "-".into(), ClockRow::text);
        let tracker = match (&m.tracker, &m.method) {
            (Some(t), Some(me)) if t != me => format!("{t}/{me}"),
            (Some(t), _) => t.clone(),
            (None, Some(me)) => me.clone(),
            (None, None) => "-".into(),
        };
        let _ = writeln!(
            out,
            "{:<16}  {:<5}  {:<8}  {:>8}  {:<24}  {:<17}  {:>6.1}  {:>4}  {:>8}  {:<40}  {}",
            m.id,
            alive,
            m.state.as_deref().unwrap_or("-"),
            age,
            pos,
            std,
            m.fix_rate_hz,
            m.lost_in_window,
            opt(m.seq),
            clock,
            tracker
        );
    }
    for b in &report.bases {
        let _ = writeln!(out, "base {}: {}", b.index, base_text(&b.info, b.age_s));
    }
    if report.malformed.count > 0 {
        let _ = writeln!(
            out,
            "{} malformed samples: {}",
            report.malformed.count,
            report.malformed.examples.join("; ")
        );
    }
    out
}

/// The message of an unreachable run (exit code 2), with a hint about how to reach a daemon.
pub fn unreachable_message(prefix: &str, window_s: f64, connect: &[String]) -> String {
    let how = if connect.is_empty() {
        "multicast scouting found no daemon (it needs multicast and does not cross routers); \
         give the daemon's or a zenohd router's endpoint with --connect tcp/HOST:7447"
            .to_owned()
    } else {
        format!(
            "connected to {}: is lighthoused running and listening there (zenoh.listen), or \
             the router it publishes to?",
            connect.join(", ")
        )
    };
    format!(
        "no lighthoused reachable: nothing under {prefix}/** answered within {window_s:.1} s; {how}"
    )
}

// ---------------------------------------------------------------------------------------------
// Zenoh side

/// Unix time now, nanoseconds.
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn event_of(sample: &zenoh::sample::Sample, origin: Origin) -> Event {
    Event {
        key: sample.key_expr().as_str().to_owned(),
        origin,
        delete: sample.kind() == zenoh::sample::SampleKind::Delete,
        payload: sample.payload().to_bytes().into_owned(),
        received_unix_ns: unix_now_ns(),
    }
}

enum Incoming {
    Sample(Event),
    ErrorReply(String),
}

/// The subscribers of `lighthouse status` (daemon and gateway status, poses, mote status, base
/// info, the motes' liveliness tokens with their history), kept across windows.
pub struct Listeners {
    prefix: String,
    tx: tokio::sync::mpsc::UnboundedSender<Incoming>,
    rx: tokio::sync::mpsc::UnboundedReceiver<Incoming>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Listeners {
    /// Declares the subscribers on `session` for keys under `prefix`.
    pub async fn declare(session: &zenoh::Session, prefix: &str) -> anyhow::Result<Listeners> {
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let mut subscribers = Vec::new();
        for leaf in [
            "daemon/*/status",
            "gateway/*/status",
            "mote/*/pose",
            "mote/*/status",
            "base/*/info",
        ] {
            let key = format!("{prefix}/{leaf}");
            let tx = tx.clone();
            subscribers.push(
                session
                    .declare_subscriber(&key)
                    .callback(move |s| {
                        let _ = tx.send(Incoming::Sample(event_of(&s, Origin::Live)));
                    })
                    .await
                    .map_err(|e| anyhow!("subscribing to {key}: {e}"))?,
            );
        }
        let key = format!("{prefix}/alive/*");
        let alive_tx = tx.clone();
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(&key)
                .history(true)
                .callback(move |s| {
                    let _ = alive_tx.send(Incoming::Sample(event_of(&s, Origin::Liveliness)));
                })
                .await
                .map_err(|e| anyhow!("subscribing to the liveliness tokens {key}: {e}"))?,
        );
        Ok(Listeners {
            prefix: prefix.to_owned(),
            tx,
            rx,
            _subscribers: subscribers,
        })
    }

    /// Listens for `window`: asks the latest-pose and base-info queryables once, feeds every sample to `agg`
    /// (after [`Aggregator::begin_window`]).
    pub async fn window(
        &mut self,
        session: &zenoh::Session,
        agg: &mut Aggregator,
        window: Duration,
    ) -> anyhow::Result<()> {
        agg.begin_window(unix_now_ns());
        let deadline = tokio::time::Instant::now() + window;
        // The latest pose of every mote and the latest info of every base station (published
        // only when new or changed, so a late joiner asks).
        for leaf in ["mote/*/pose", "base/*/info"] {
            let key = format!("{}/{leaf}", self.prefix);
            let tx = self.tx.clone();
            session
                .get(&key)
                .timeout(window)
                .callback(move |reply| {
                    let _ = tx.send(match reply.result() {
                        Ok(sample) => Incoming::Sample(event_of(sample, Origin::Query)),
                        Err(err) => Incoming::ErrorReply(
                            String::from_utf8_lossy(&err.payload().to_bytes()).into(),
                        ),
                    });
                })
                .await
                .map_err(|e| anyhow!("querying {key}: {e}"))?;
        }
        while let Ok(Some(incoming)) = tokio::time::timeout_at(deadline, self.rx.recv()).await {
            match incoming {
                Incoming::Sample(event) => agg.ingest(event),
                Incoming::ErrorReply(what) => agg.error_reply(&what),
            }
        }
        Ok(())
    }
}

/// The window as a duration: a positive number of seconds, at most a day.
pub fn window_duration(seconds: f64) -> anyhow::Result<Duration> {
    if !(seconds > 0.0 && seconds <= 86_400.0) {
        anyhow::bail!(
            "the window must be a positive number of seconds (at most 86400), not {seconds}"
        );
    }
    Ok(Duration::from_secs_f64(seconds))
}

/// Listens one window on an open `session` and returns the report (the one-shot mode, and what
/// the end-to-end test calls).
pub async fn observe(
    session: &zenoh::Session,
    prefix: &str,
    options: &ReportOptions,
) -> anyhow::Result<Report> {
    let mut listeners = Listeners::declare(session, prefix).await?;
    let mut agg = Aggregator::new(prefix, unix_now_ns());
    listeners
        .window(session, &mut agg, window_duration(options.window_s)?)
        .await?;
    Ok(agg.report(unix_now_ns(), options))
}

fn print(report: &Report, json: bool, clear: bool) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    let text = if json {
        let mut t = serde_json::to_string(report).context("report as JSON")?;
        t.push('\n');
        t
    } else {
        render_table(report)
    };
    if clear {
        // Clear the screen and go home (watch on a terminal).
        write!(out, "\x1b[2J\x1b[H").context("writing to stdout")?;
    }
    out.write_all(text.as_bytes())
        .context("writing to stdout")?;
    out.flush().context("writing to stdout")
}

/// Runs `lighthouse status`; exits the process with code 2 when nothing answered.
pub fn run(args: Args) -> anyhow::Result<()> {
    window_duration(args.window).context("--window")?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let unreachable = runtime.block_on(run_async(&args))?;
    drop(runtime);
    if let Some(message) = unreachable {
        eprintln!("lighthouse status: {message}");
        std::process::exit(2);
    }
    Ok(())
}

/// Returns the unreachable message when nothing answered (one-shot mode).
async fn run_async(args: &Args) -> anyhow::Result<Option<String>> {
    let config = zenoh_config(
        &args.connect,
        &args.listen,
        args.config.as_deref(),
        &args.mode,
    )?;
    let session = match zenoh::open(config).await {
        Ok(s) => s,
        Err(e) => {
            return Ok(Some(format!(
                "{} (cannot open the zenoh session: {e})",
                unreachable_message(&args.prefix, args.window, &args.connect)
            )));
        }
    };
    let options = ReportOptions {
        window_s: args.window,
        stale_after_s: args.stale_after,
        nominal_hz: args.nominal_hz,
    };
    let window = window_duration(args.window)?;
    let result = async {
        if !args.watch {
            let report = observe(&session, &args.prefix, &options).await?;
            if !report.reachable {
                return Ok(Some(unreachable_message(
                    &args.prefix,
                    args.window,
                    &args.connect,
                )));
            }
            print(&report, args.json, false)?;
            return Ok(None);
        }
        let mut listeners = Listeners::declare(&session, &args.prefix).await?;
        let mut agg = Aggregator::new(&args.prefix, unix_now_ns());
        let clear = !args.json && std::io::stdout().is_terminal();
        let watch = async {
            loop {
                listeners.window(&session, &mut agg, window).await?;
                print(&agg.report(unix_now_ns(), &options), args.json, clear)?;
            }
        };
        tokio::select! {
            r = watch => r,
            r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C").map(|()| None),
        }
    }
    .await;
    let closed = session
        .close()
        .await
        .map_err(|e| anyhow!("closing the zenoh session: {e}"));
    let outcome = result?;
    closed?;
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    const MOTE: &str = "00124b0000000001";
    const S: u64 = 1_000_000_000;
    const T0: u64 = 1_800_000_000 * S;

    fn options() -> ReportOptions {
        ReportOptions {
            window_s: 2.0,
            stale_after_s: 1.0,
            nominal_hz: 10.82e6,
        }
    }

    /// A pose with the schema's fields; `covariance` adds an EKF covariance.
    fn pose(seq: u64, host_ns: u64, ticks: u64, rate_hz: f64, covariance: bool) -> Value {
        json!({
            "mote": MOTE,
            "seq": seq,
            "time": { "host_unix_ns": host_ns, "mote_ticks": ticks, "mote_s": ticks as f64 / rate_hz },
            "position_m": [0.1, 0.6, 0.9],
            "uncertainty": {
                "std_m": [0.001, 0.002, 0.003],
                "covariance_m2": if covariance {
                    json!([[1e-6, 0.0, 0.0], [0.0, 4e-6, 0.0], [0.0, 0.0, 9e-6]])
                } else { Value::Null },
            },
            "method": "ekf",
            "tracker": "ekf",
            "quality": { "reprojection_rms_deg": 0.01, "ray_distance_m": null,
                         "max_angle_age_s": 0.02, "angle_ages_s": [[0.01, 0.02], [0.0, 0.01]] },
            "lighthouses": [0, 1],
            "gateway": "gw0",
        })
    }

    fn daemon_status(uptime_s: f64, fixes: u64, refused_stale: u64) -> Value {
        json!({
            "uptime_s": uptime_s,
            "tracker": "ekf",
            "motes": 1,
            "mote_table_bytes": 988,
            "pipeline": { "bytes": 1000, "frames": 10, "crc_errors": 0, "fixes": fixes,
                          "refused_stale": refused_stale, "evictions": 0, "measurements": 40 },
            "published": fixes + 3,
            "publish_errors": 0,
            "queries": 1,
            "gateways": [{ "name": "gw0", "path": "/dev/ttyUSB0", "connected": true,
                           "bytes_read": 1000, "opens": 1, "failures": 0, "frames": 10,
                           "crc_errors": 0, "framing_errors": 0, "radio_errors": 0,
                           "reports": 40 }],
            "sources_done": false,
        })
    }

    /// A live put of `payload` on `key` received at `at`.
    fn raw(key: &str, payload: impl Into<Vec<u8>>, at: u64) -> Event {
        Event {
            key: key.to_owned(),
            origin: Origin::Live,
            delete: false,
            payload: payload.into(),
            received_unix_ns: at,
        }
    }

    fn put(key: &str, v: &Value, at: u64) -> Event {
        raw(key, v.to_string(), at)
    }

    fn key(leaf: &str) -> String {
        format!("lighthouse/{leaf}")
    }

    #[test]
    fn keys_are_classified_under_the_prefix_only() {
        assert_eq!(
            classify("lighthouse", "lighthouse/mote/0001/pose"),
            Some(Topic::Pose("0001".into()))
        );
        assert_eq!(
            classify("lighthouse", "lighthouse/daemon/host/status"),
            Some(Topic::Daemon("host".into()))
        );
        assert_eq!(
            classify("lh", "lh/base/0/info"),
            Some(Topic::Base("0".into()))
        );
        assert_eq!(classify("lighthouse", "lighthouse/mote/0001/angles"), None);
        assert_eq!(classify("lighthouse", "lighthousex/mote/0001/pose"), None);
        assert_eq!(classify("lighthouse", "lighthouse/mote/0001/pose/x"), None);
        assert_eq!(classify("lighthouse", "other/mote/0001/pose"), None);
    }

    #[test]
    fn fix_rate_lost_age_and_clock_from_a_window_of_poses() {
        let rate = 10.82e6 * (1.0 + 250e-6);
        let mut agg = Aggregator::new("lighthouse", T0);
        agg.ingest(Event {
            origin: Origin::Liveliness,
            ..raw(&key(&format!("alive/{MOTE}")), Vec::new(), T0)
        });
        // 0.5 s of poses at 100 Hz, seq 10..=60 with 5 missing.
        let mut received = 0;
        for i in 0..=50u64 {
            if (20..25).contains(&i) {
                continue;
            }
            let host = T0 + i * S / 100;
            let ticks = 1_000_000 + (i as f64 * rate / 100.0) as u64;
            agg.ingest(put(
                &key(&format!("mote/{MOTE}/pose")),
                &pose(10 + i, host, ticks, rate, true),
                host,
            ));
            received += 1;
        }
        let now = T0 + 2 * S;
        let r = agg.report(now, &options());
        assert!(r.reachable);
        assert_eq!(r.motes.len(), 1);
        let m = &r.motes[0];
        assert_eq!(m.id, MOTE);
        assert!(m.alive);
        assert_eq!(m.fixes_in_window, received);
        assert!((m.fix_rate_hz - received as f64 / 2.0).abs() < 1e-9);
        assert_eq!(m.lost_in_window, 5);
        assert_eq!(m.seq, Some(60));
        // The latest pose was measured at 0.5 s: 1.5 s old at 2 s, past the 1 s stale limit.
        assert!((m.pose_age_s.unwrap() - 1.5).abs() < 1e-6);
        assert!(m.stale);
        assert_eq!(m.std_m, Some([0.001, 0.002, 0.003]));
        let clock = m.clock.as_ref().expect("a clock from the ticks");
        assert!((clock.ppm - 250.0).abs() < 1.0, "{clock:?}");
        assert_eq!(clock.source, "pose ticks per mote second");
        assert!(clock.std_ppm.is_none());
        // Fresh enough at 0.9 s.
        let r = agg.report(T0 + S * 14 / 10, &options());
        assert!(!r.motes[0].stale);
    }

    #[test]
    fn a_pose_without_covariance_has_no_std_and_its_published_clock_wins() {
        let mut v = pose(0, T0, 100, 10.82e6, false);
        // The daemon's pose clock: the rate that converted the angles, its std in ppm.
        v["clock"] = json!({ "rate_hz": 10.83e6, "std_ppm": 3.5 });
        let mut agg = Aggregator::new("lighthouse", T0);
        agg.ingest(put(&key(&format!("mote/{MOTE}/pose")), &v, T0));
        let r = agg.report(T0 + S / 10, &options());
        let m = &r.motes[0];
        assert_eq!(m.std_m, None);
        assert!(!m.alive, "no liveliness token seen");
        let c = m.clock.as_ref().unwrap();
        assert_eq!(c.source, "pose");
        assert_eq!(c.std_ppm, Some(3.5));
        assert_eq!(c.locked, None);
        assert!((c.ppm - (10.83 / 10.82 - 1.0) * 1e6).abs() < 1e-6);
        assert!(render_table(&r).contains("10.8300 MHz +924 ppm +-3.5  "));
    }

    /// A mote status as the daemon publishes it (schema mote-status.schema.json).
    fn mote_status(state: &str, host_ns: u64, rate_hz: f64, std_ppm: Option<f64>) -> Value {
        let fixed = std_ppm.is_none();
        json!({
            "mote": MOTE, "gateway": "gw0", "state": state, "recent_s": 1.0,
            "host_unix_ns": host_ns, "last_heard_age_s": 0.01, "last_fix_age_s": 0.02,
            "last_fix_seq": 41, "last_position_m": [0.1, 0.6, 0.9], "mote_s": 12.5,
            "tracker": "ekf",
            "counters": { "reports": 5000, "rejected": 3, "refused_stale": 1, "restarts": 2,
                          "fixes": 42, "measurements": 4997 },
            "clock": {
                "mode": if fixed { "fixed" } else { "estimate" }, "nominal_hz": 10.82e6,
                "rate_hz": rate_hz, "std_ppm": std_ppm,
                "ppm_from_nominal": (rate_hz / 10.82e6 - 1.0) * 1e6,
                "locked": std_ppm.is_some_and(|s| s <= 20.0), "lock_std_ppm": 20.0,
                "events": if fixed { Value::Null }
                          else { json!({ "accepted": 4000, "anchored": 3, "rejected": 7 }) },
            },
        })
    }

    #[test]
    fn the_mote_status_gives_state_rate_ppm_and_std_over_the_pose_clock() {
        let mut agg = Aggregator::new("lighthouse", T0);
        let mut p = pose(3, T0, 100, 10.82e6, true);
        p["clock"] = json!({ "rate_hz": 10.80e6, "std_ppm": 9.0 });
        agg.ingest(put(&key(&format!("mote/{MOTE}/pose")), &p, T0));
        let k = key(&format!("mote/{MOTE}/status"));
        let rate = 10.82e6 * (1.0 - 640e-6);
        agg.ingest(put(&k, &mote_status("coasting", T0, rate, Some(25.0)), T0));
        agg.ingest(put(
            &k,
            &mote_status("tracking", T0 + S / 5, rate, Some(1.7)),
            T0 + S / 5,
        ));
        // An older status arriving late does not replace the newer one.
        agg.ingest(put(
            &k,
            &mote_status("lost", T0 + S / 10, 1e7, None),
            T0 + S / 4,
        ));
        let r = agg.report(T0 + S / 2, &options());
        let m = &r.motes[0];
        assert_eq!(m.state.as_deref(), Some("tracking"));
        assert!((m.status_age_s.unwrap() - 0.3).abs() < 1e-9);
        assert_eq!(m.restarts, Some(2));
        let c = m.clock.as_ref().unwrap();
        assert_eq!(c.source, "mote status");
        assert_eq!(c.rate_hz, rate);
        assert!((c.ppm + 640.0).abs() < 1e-6, "{c:?}");
        assert_eq!(c.std_ppm, Some(1.7));
        assert_eq!(c.mode.as_deref(), Some("estimate"));
        assert_eq!(c.locked, Some(true));
        let table = render_table(&r);
        assert!(table.contains("tracking"), "{table}");
        assert!(
            table.contains("10.8131 MHz -640 ppm +-1.7 locked"),
            "{table}"
        );
        // The JSON report carries the same.
        let v: Value = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(v["motes"][0]["clock"]["std_ppm"], 1.7);
        assert_eq!(v["motes"][0]["state"], "tracking");
        // A fixed rate: no std, shown as fixed; a status alone lists the mote (no pose yet).
        let mut agg = Aggregator::new("lighthouse", T0);
        agg.ingest(put(&k, &mote_status("coasting", T0, 10.82e6, None), T0));
        let r = agg.report(T0, &options());
        let m = &r.motes[0];
        assert_eq!(m.id, MOTE);
        assert_eq!(m.position_m, None);
        assert_eq!(m.tracker.as_deref(), Some("ekf"));
        let c = m.clock.as_ref().unwrap();
        assert_eq!((c.std_ppm, c.locked), (None, Some(false)));
        let table = render_table(&r);
        assert!(table.contains("10.8200 MHz +0 ppm fixed"), "{table}");
        assert!(table.contains("coasting"), "{table}");
    }

    #[test]
    fn a_malformed_mote_status_is_counted() {
        let mut agg = Aggregator::new("lighthouse", T0);
        let k = key(&format!("mote/{MOTE}/status"));
        let mut no_rate = mote_status("tracking", T0, 10.82e6, Some(1.0));
        no_rate["clock"]["rate_hz"] = Value::Null;
        let mut other_mote = mote_status("tracking", T0, 10.82e6, Some(1.0));
        other_mote["mote"] = json!("0002");
        let mut no_state = mote_status("tracking", T0, 10.82e6, Some(1.0));
        no_state.as_object_mut().unwrap().remove("state");
        for v in [no_rate, other_mote, no_state] {
            agg.ingest(put(&k, &v, T0));
        }
        let r = agg.report(T0, &options());
        assert_eq!(r.malformed.count, 3, "{:?}", r.malformed);
        assert!(r.motes.is_empty());
    }

    #[test]
    fn query_replies_give_the_latest_pose_but_no_rate() {
        let mut agg = Aggregator::new("lighthouse", T0);
        let k = key(&format!("mote/{MOTE}/pose"));
        agg.ingest(Event {
            origin: Origin::Query,
            ..put(&k, &pose(7, T0 - S / 2, 5, 10.82e6, true), T0)
        });
        // An older live pose (reordered) does not replace the newer latest.
        agg.ingest(put(&k, &pose(6, T0 - S, 4, 10.82e6, true), T0));
        let r = agg.report(T0 + S, &options());
        let m = &r.motes[0];
        assert_eq!(m.seq, Some(7));
        assert_eq!(m.fixes_in_window, 1);
        assert!((m.pose_age_s.unwrap() - 1.5).abs() < 1e-9);
    }

    #[test]
    fn liveliness_delete_marks_a_mote_not_alive() {
        let mut agg = Aggregator::new("lighthouse", T0);
        let k = key("alive/0007");
        let alive = Event {
            origin: Origin::Liveliness,
            ..raw(&k, Vec::new(), T0)
        };
        agg.ingest(alive.clone());
        assert!(agg.report(T0, &options()).motes[0].alive);
        agg.ingest(Event {
            delete: true,
            ..alive
        });
        let r = agg.report(T0, &options());
        assert!(!r.motes[0].alive);
        assert!(r.motes[0].stale, "no pose at all is stale");
        assert_eq!(r.motes[0].pose_age_s, None);
    }

    #[test]
    fn attack_counters_are_trouble_and_normal_ones_are_not() {
        for name in [
            "candidates_discarded",
            "admissions_throttled",
            "station_info_invalid",
            "station_info_conflicts",
            "timeline_rewinds",
            "liveliness_refused",
            "shutdown_dropped_bytes",
        ] {
            assert!(is_trouble(name), "{name}");
        }
        // a second gateway's copies and motes joining are normal
        for name in [
            "duplicate_frames",
            "candidate_reports",
            "station_info_pending",
            "fixes",
        ] {
            assert!(!is_trouble(name), "{name}");
        }
    }

    #[test]
    fn daemon_rates_trouble_and_gateways_from_status_samples() {
        let mut agg = Aggregator::new("lighthouse", T0);
        let k = key("daemon/lab1/status");
        agg.ingest(put(&k, &daemon_status(10.0, 1000, 0), T0));
        agg.ingest(put(&k, &daemon_status(11.0, 1350, 4), T0 + S));
        let g = key("gateway/gw0/status");
        let gw = |bytes: u64, connected: bool| {
            json!({ "name": "gw0", "path": "/dev/ttyUSB0", "connected": connected,
                    "bytes_read": bytes, "opens": 1, "failures": 1, "frames": bytes / 100,
                    "crc_errors": 2, "framing_errors": 1, "radio_errors": 4, "reports": 7 })
        };
        agg.ingest(put(&g, &gw(1000, true), T0));
        agg.ingest(put(&g, &gw(12_520, false), T0 + S / 2));
        let r = agg.report(T0 + S, &options());
        assert_eq!(r.daemons.len(), 1);
        let d = &r.daemons[0];
        assert_eq!(d.id, "lab1");
        assert!((d.fixes_per_s.unwrap() - 350.0).abs() < 1e-9);
        assert_eq!(d.fixes, Some(1350));
        assert_eq!(d.published, Some(1353));
        assert_eq!(
            d.trouble.iter().collect::<Vec<_>>(),
            vec![(&"refused_stale".to_string(), &4)]
        );
        assert_eq!(r.gateways.len(), 1);
        let gw = &r.gateways[0];
        assert_eq!(gw.state, "reconnecting");
        assert_eq!(gw.from, "gateway status");
        assert!((gw.bytes_per_s.unwrap() - 23_040.0).abs() < 1e-6);
        let table = render_table(&r);
        assert!(table.contains("daemon lab1: up 11.0s"), "{table}");
        assert_eq!(d.tracker.as_deref(), Some("ekf"));
        assert!(table.contains(", tracker ekf,"), "{table}");
        assert!(table.contains("350.0 fixes/s"), "{table}");
        assert!(table.contains("trouble: refused_stale 4"), "{table}");
        assert!(
            table.contains("gateway gw0 (/dev/ttyUSB0): reconnecting"),
            "{table}"
        );
        // The daemon's per-gateway decode counters: frames, and every `*error*` summed.
        assert!(table.contains(", 125 frames, 7 errors,"), "{table}");
        // A new window forgets the first samples: no rate from one sample.
        agg.begin_window(T0 + S);
        agg.ingest(put(&k, &daemon_status(12.0, 1700, 4), T0 + 2 * S));
        assert_eq!(
            agg.report(T0 + 2 * S, &options()).daemons[0].fixes_per_s,
            None
        );
    }

    #[test]
    fn gateways_fall_back_to_the_daemon_status_entries() {
        let mut agg = Aggregator::new("lighthouse", T0);
        agg.ingest(put(&key("daemon/x/status"), &daemon_status(1.0, 0, 0), T0));
        let r = agg.report(T0, &options());
        assert_eq!(r.gateways.len(), 1);
        assert_eq!(r.gateways[0].name, "gw0");
        assert_eq!(r.gateways[0].state, "open");
        assert_eq!(r.gateways[0].from, "daemon status");
        assert!(r.daemons[0].trouble.is_empty());
        assert!(render_table(&r).contains("trouble: none"));
    }

    #[test]
    fn malformed_samples_are_counted_never_fatal() {
        let mut agg = Aggregator::new("lighthouse", T0);
        let bad: Vec<(String, Vec<u8>)> = vec![
            (key(&format!("mote/{MOTE}/pose")), b"{not json".to_vec()),
            (key(&format!("mote/{MOTE}/pose")), vec![0xff, 0xfe, 0x00]),
            (key(&format!("mote/{MOTE}/pose")), b"[1,2,3]".to_vec()),
            (
                key(&format!("mote/{MOTE}/pose")),
                json!({"seq": 1, "time": {"host_unix_ns": 5}, "position_m": [1.0, "x", 2.0]})
                    .to_string()
                    .into_bytes(),
            ),
            (
                key("mote/0002/pose"),
                pose(1, T0, 1, 1.0, false).to_string().into_bytes(),
            ),
            (key("daemon/d/status"), b"{\"motes\": 3}".to_vec()),
            (
                key("gateway/g/status"),
                b"{\"connected\": \"yes\"}".to_vec(),
            ),
            (key("base/0/info"), b"42".to_vec()),
        ];
        let n = bad.len() as u64;
        for (k, payload) in bad {
            agg.ingest(raw(&k, payload, T0));
        }
        // Not ours: ignored, not malformed.
        agg.ingest(raw("lighthouse/mote/x/angles", b"garbage".to_vec(), T0));
        agg.ingest(put(
            &key(&format!("mote/{MOTE}/pose")),
            &pose(3, T0, 9, 10.82e6, false),
            T0,
        ));
        let r = agg.report(T0, &options());
        assert_eq!(r.malformed.count, n);
        assert_eq!(r.malformed.examples.len(), MALFORMED_EXAMPLES);
        assert!(
            r.malformed.examples[0].contains("not JSON"),
            "{:?}",
            r.malformed
        );
        assert!(r.reachable);
        // The mote whose id did not match its key's is not listed; the good pose is.
        let ids: Vec<&str> = r.motes.iter().map(|m| m.id.as_str()).collect();
        assert_eq!(ids, vec![MOTE]);
        assert!(r.daemons.is_empty() && r.gateways.is_empty() && r.bases.is_empty());
        assert!(render_table(&r).contains(&format!("{n} malformed samples")));
    }

    #[test]
    fn nothing_received_is_unreachable() {
        let agg = Aggregator::new("lighthouse", T0);
        let r = agg.report(T0 + 2 * S, &options());
        assert!(!r.reachable);
        assert!(render_table(&r).starts_with("no lighthoused reachable"));
        let m = unreachable_message("lighthouse", 2.0, &[]);
        assert!(m.starts_with("no lighthoused reachable: "), "{m}");
        assert!(m.contains("--connect"), "{m}");
        let m = unreachable_message("lighthouse", 2.0, &["tcp/10.0.0.1:7447".into()]);
        assert!(m.contains("tcp/10.0.0.1:7447"), "{m}");
    }

    #[test]
    fn base_info_is_shown_as_published_and_the_json_report_parses() {
        let mut agg = Aggregator::new("lighthouse", T0);
        // The daemon's station-info fields (schema station-info.schema.json).
        agg.ingest(put(
            &key("base/1/info"),
            &json!({ "lighthouse": 1, "id": "1234abcd", "fw_version": 563, "protocol_version": 6,
                     "mode": 1, "hw_version": 9, "accel_dir": [0, 127, 0], "sys_faults": 0,
                     "sys_unlock_count": 3, "fcal": [], "mote": MOTE, "gateway": "gw0",
                     "host_unix_ns": T0 - 4 * S }),
            T0,
        ));
        // Something else entirely: shown field by field.
        agg.ingest(put(&key("base/7/info"), &json!({ "colour": "red" }), T0));
        let r = agg.report(T0 + S, &options());
        assert_eq!(r.bases.len(), 2);
        assert!(
            (r.bases[0].age_s - 5.0).abs() < 1e-9,
            "age from host_unix_ns"
        );
        let table = render_table(&r);
        assert!(
            table.contains("base 1: id 1234abcd, fw version 563, protocol version 6, mode B"),
            "{table}"
        );
        assert!(
            table.contains(&format!("mote {MOTE}, gateway gw0, 5.0s ago")),
            "{table}"
        );
        assert!(table.contains("base 7: colour red, 1.0s ago"), "{table}");
        let v: Value = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(v["bases"][0]["info"]["fw_version"], 563);
        assert_eq!(v["bases"][0]["index"], "1");
        assert_eq!(v["reachable"], true);
    }

    #[test]
    fn lost_counts_gaps_only_forward() {
        assert_eq!(lost_in_sequence([1, 2, 3]), 0);
        assert_eq!(lost_in_sequence([1, 4, 5, 9]), 5);
        assert_eq!(
            lost_in_sequence([10, 11, 0, 1, 3]),
            1,
            "restart counts nothing"
        );
        assert_eq!(lost_in_sequence([]), 0);
    }

    #[test]
    fn durations_read_well() {
        assert!(window_duration(2.0).is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e30] {
            assert!(window_duration(bad).is_err(), "{bad}");
        }
        assert_eq!(duration_text(4.31), "4.3s");
        assert_eq!(duration_text(125.0), "2m05s");
        assert_eq!(duration_text(3723.0), "1h02m03s");
        assert_eq!(duration_text(f64::NAN), "?");
    }

    #[test]
    fn connection_flags_build_the_zenoh_config() {
        let c = zenoh_config(&["tcp/127.0.0.1:7447".into()], &[], None, "client").unwrap();
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert!(c.get_json("mode").unwrap().contains("client"));
        assert!(zenoh_config(&[], &[], None, "sideways").is_err());
    }
}
