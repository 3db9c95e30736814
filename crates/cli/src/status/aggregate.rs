//! The aggregation of `lighthouse status`: the samples of a window (and the latest of
//! everything across windows) in, the [`Report`] out. Pure: no I/O, no clock.
use std::collections::BTreeMap;

use lighthouse_api::Key;
use serde_json::Value;

use super::report::{
    BaseRow, ClockRow, DaemonRow, GatewayRow, Malformed, MoteRow, Report, ReportOptions,
};
use super::samples::{
    DaemonObs, Event, GatewayObs, MALFORMED_EXAMPLES, MoteStatusObs, Origin, PoseObs,
    PublishedClock, is_trouble, parse_daemon, parse_gateway, parse_mote_status, parse_object,
    parse_pose, short,
};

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
        let Some(key) = Key::parse(&self.prefix, &event.key) else {
            return;
        };
        self.samples += 1;
        let at = event.received_unix_ns;
        match key {
            Key::Alive(id) => {
                self.motes.entry(id.to_string()).or_default().alive = !event.delete;
            }
            _ if event.delete => {}
            // a forwarder's binary batches: not status
            Key::GatewayFrames(_) => {}
            Key::DaemonStatus(id) => match parse_daemon(&event.payload) {
                Ok(obs) => match self.daemons.get_mut(&id) {
                    Some(seen) => seen.update(at, obs),
                    None => {
                        self.daemons.insert(id, Seen::new(at, obs));
                    }
                },
                Err(why) => self.malformed(&event.key, why),
            },
            Key::GatewayStatus(name) => match parse_gateway(&event.payload) {
                Ok(obs) => match self.gateways.get_mut(&name) {
                    Some(seen) => seen.update(at, obs),
                    None => {
                        self.gateways.insert(name, Seen::new(at, obs));
                    }
                },
                Err(why) => self.malformed(&event.key, why),
            },
            Key::Pose(id) => match parse_pose(id, &event.payload) {
                Ok(pose) => {
                    let acc = self.motes.entry(id.to_string()).or_default();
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
            Key::MoteStatus(id) => match parse_mote_status(id, &event.payload) {
                Ok(status) => {
                    let acc = self.motes.entry(id.to_string()).or_default();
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
            Key::BaseInfo(index) => match parse_object(&event.payload) {
                Ok(map) => {
                    self.bases
                        .insert(index.to_string(), (at, Value::Object(map)));
                }
                Err(why) => self.malformed(&event.key, why),
            },
            // The status does not read the angles or the stations' poses.
            Key::Angles(_) | Key::BasePose(_) => {}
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
                age_s: age(info
                    .get("host_unix_ns")
                    .and_then(Value::as_u64)
                    .unwrap_or(*at)),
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
        class: latest.and_then(|p| p.class.clone()),
        adaptation: status.and_then(|s| s.adaptation.clone()),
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
