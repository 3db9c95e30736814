//! The view's model of the scene, built from the daemon's Zenoh samples (pure: no I/O, the
//! receipt time is an argument): the stations with their poses and whether any mote sees them,
//! each mote's latest fix with its 95% ellipsoid, the freshness of each of its angle streams,
//! its statuses, and a "why no position" line; it emits the `scene` and `table` messages the
//! page draws.
use std::collections::{BTreeMap, VecDeque};

use lighthouse_api::sample::MoteStateName;
use lighthouse_api::{AnglesSample, AxisName, Key, MoteId, MoteStatusSample, PoseSample};
use nalgebra::{Matrix3, Rotation3, SymmetricEigen, UnitQuaternion};
use serde::Serialize;

/// Chi-square quantile of 3 degrees of freedom at 95%: the squared Mahalanobis radius of the
/// 95% ellipsoid of a 3-D Gaussian.
pub const CHI2_3_95: f64 = 7.815;

/// Most motes the view keeps (new ones beyond it are counted, not drawn).
pub const MAX_MOTES: usize = 4096;
/// Most lighthouse indices a mote's stream table covers.
const MAX_STATIONS: u8 = 16;
/// A mote that left the table (expired / evicted) stays listed this long, seconds.
const GONE_KEEP_S: f64 = 10.0;
/// The window the fix rate is counted over, seconds.
const RATE_WINDOW_S: f64 = 2.0;

/// How fresh is fresh.
#[derive(Debug, Clone)]
pub struct SceneConfig {
    /// The daemon's key prefix.
    pub prefix: String,
    /// An angle stream older than this is stale, seconds (the daemon's default
    /// `tracking.max_angle_age_ms` is 50 ms; a stream a few sweeps late is already useless to a
    /// fix, so 0.5 s marks one that has stopped, not one that jitters).
    pub stale_s: f64,
    /// A mote with no fix for this long is not tracking, seconds (the daemon's `recent_s`
    /// when its status says so).
    pub recent_s: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            prefix: lighthouse_api::keys::DEFAULT_PREFIX.to_string(),
            stale_s: 0.5,
            recent_s: 1.0,
        }
    }
}

/// A station's pose as drawn: centre and lighthouse-to-world rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationPose {
    /// Centre in the world frame, metres.
    pub center_m: [f64; 3],
    /// World-to-lighthouse rotation (as in the poses file).
    pub rotation_world_to_lighthouse: Matrix3<f64>,
}

#[derive(Debug, Clone, Default)]
struct StationView {
    name: Option<String>,
    pose: Option<StationPose>,
    /// The base station's id from its info block.
    id: Option<String>,
}

#[derive(Debug, Clone)]
struct Fix {
    at_s: f64,
    position: [f64; 3],
    std_m: [f64; 3],
    ellipsoid: Ellipsoid,
    lighthouses: Vec<u8>,
    class: Option<lighthouse_api::QualityClass>,
}

#[derive(Debug, Clone, Default)]
struct MoteView {
    /// Receipt time of its first and latest sample (any kind), view seconds.
    first_s: f64,
    last_s: Option<f64>,
    alive: bool,
    gateway: String,
    fix: Option<Fix>,
    fix_times: VecDeque<f64>,
    /// Receipt time of the latest angle per lighthouse index and axis (0 az, 1 el).
    angles: BTreeMap<u8, [Option<f64>; 2]>,
    status: Option<(f64, MoteStatusSample)>,
    prev_status: Option<MoteStatusSample>,
}

/// A 95% ellipsoid: semi-axes (metres) and the orientation of its axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ellipsoid {
    /// Semi-axis lengths along the rotated x, y, z, metres.
    pub r: [f64; 3],
    /// Rotation of the axes, quaternion `[x, y, z, w]` (three.js order).
    pub q: [f64; 4],
}

impl Ellipsoid {
    /// From a position covariance (m^2): the eigenvectors and `sqrt(chi2 x eigenvalue)`. A
    /// covariance that is not finite gives `None`.
    pub fn from_covariance(cov: &[[f64; 3]; 3]) -> Option<Ellipsoid> {
        let m = Matrix3::from_fn(|i, j| 0.5 * (cov[i][j] + cov[j][i]));
        if !m.iter().all(|v| v.is_finite()) {
            return None;
        }
        let eig = SymmetricEigen::new(m);
        let mut axes = eig.eigenvectors;
        if axes.determinant() < 0.0 {
            axes.set_column(2, &(-axes.column(2)));
        }
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
        let r = eig.eigenvalues.map(|l| (CHI2_3_95 * l.max(0.0)).sqrt());
        Some(Ellipsoid {
            r: [r[0], r[1], r[2]],
            q: [q.i, q.j, q.k, q.w],
        })
    }

    /// Axis-aligned, from per-axis standard deviations.
    pub fn from_std(std_m: &[f64; 3]) -> Ellipsoid {
        let k = CHI2_3_95.sqrt();
        Ellipsoid {
            r: std_m.map(|s| if s.is_finite() { k * s.abs() } else { 0.0 }),
            q: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

/// What the view counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SceneCounters {
    /// Samples taken in.
    pub samples: u64,
    /// Samples on our keys whose payload did not parse.
    pub malformed: u64,
    /// Samples on keys that are not ours (ignored).
    pub other_keys: u64,
    /// New motes not kept because [`MAX_MOTES`] were.
    pub motes_refused: u64,
}

/// The scene.
#[derive(Debug, Clone)]
pub struct Scene {
    config: SceneConfig,
    motes: BTreeMap<MoteId, MoteView>,
    stations: BTreeMap<u8, StationView>,
    daemons: BTreeMap<String, (f64, serde_json::Value)>,
    counters: SceneCounters,
    scene_seq: u64,
    table_seq: u64,
}

/// Why a sample was not taken.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The payload is not the JSON its key promises.
    #[error("{key}: {source}")]
    Malformed {
        /// The sample's key.
        key: String,
        /// What serde said.
        source: serde_json::Error,
    },
}

/// One station as the `scene` message has it.
#[derive(Debug, Clone, Serialize)]
pub struct StationMsg {
    /// Lighthouse index (0 = A).
    pub index: u8,
    /// Its name (poses file) or letter.
    pub name: String,
    /// Its base-station id, when an info block came.
    pub id: Option<String>,
    /// Centre, metres (null: pose not known).
    pub center_m: Option<[f64; 3]>,
    /// Lighthouse-to-world rotation, quaternion `[x, y, z, w]`.
    pub q: Option<[f64; 4]>,
    /// Some mote has a fresh angle from it, or a fix that used it.
    pub seen: bool,
}

/// One mote as the `scene` message has it.
#[derive(Debug, Clone, Serialize)]
pub struct MoteMsg {
    /// Its id.
    pub id: String,
    /// `tracking`, `coasting`, `lost`, `expired` or `evicted`.
    pub state: &'static str,
    /// Its latest position, metres (rounded to 0.1 mm).
    pub p: Option<[f64; 3]>,
    /// The 95% ellipsoid of that position.
    pub e: Option<Ellipsoid>,
    /// Seconds since that fix arrived.
    pub age_s: Option<f64>,
}

/// The `scene` message (sent at the view's rate).
#[derive(Debug, Clone, Serialize)]
pub struct SceneMsg {
    /// Always `scene`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// Its sequence number (a client that sees a gap was skipped forward).
    pub seq: u64,
    /// The stations by index.
    pub stations: Vec<StationMsg>,
    /// The motes by id.
    pub motes: Vec<MoteMsg>,
}

/// One row of the side table.
#[derive(Debug, Clone, Serialize)]
pub struct RowMsg {
    /// Its id.
    pub id: String,
    /// As in [`MoteMsg::state`].
    pub state: &'static str,
    /// Gateway it was last heard through.
    pub gateway: String,
    /// Fixes per second over the last 2 s.
    pub fix_rate_hz: f64,
    /// Per-axis 1-sigma of its latest fix, millimetres.
    pub std_mm: Option<[f64; 3]>,
    /// Its latest fix's quality class (`good`, `coarse`, `unobservable-range`), when the
    /// publisher gave one.
    pub class: Option<&'static str>,
    /// Its clock against nominal, ppm (from its status).
    pub clock_ppm: Option<f64>,
    /// Whether its clock estimate has converged.
    pub clock_locked: Option<bool>,
    /// Stations with a fresh angle (either axis), by name.
    pub stations_seen: Vec<String>,
    /// Counter increments between its last two statuses: reports rejected, fixes refused
    /// for stale angles, measurements, fixes.
    pub last_errors: Option<ErrorDeltas>,
    /// Why it has no position now (null when tracking).
    pub why: Option<String>,
}

/// Counter increments between two statuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ErrorDeltas {
    /// Reports refused by validation.
    pub rejected: u64,
    /// Fixes refused for stale angles.
    pub refused_stale: u64,
    /// Measurements given to the tracker.
    pub measurements: u64,
    /// Fixes published.
    pub fixes: u64,
    /// Restarts detected.
    pub restarts: u64,
}

/// The `table` message (sent twice a second).
#[derive(Debug, Clone, Serialize)]
pub struct TableMsg {
    /// Always `table`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// Its sequence number.
    pub seq: u64,
    /// One row per mote.
    pub rows: Vec<RowMsg>,
    /// The daemons heard (their latest status sample's headline figures).
    pub daemons: Vec<serde_json::Value>,
    /// What the view counted.
    pub view: SceneCounters,
    /// What its server counted (set by the server's ticker).
    pub server: Option<super::server::ServerSnapshot>,
}

fn round4(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

fn station_letter(index: u8) -> String {
    if index < 26 {
        char::from(b'A' + index).to_string()
    } else {
        format!("#{index}")
    }
}

impl Scene {
    /// An empty scene.
    pub fn new(config: SceneConfig) -> Scene {
        Scene {
            config,
            motes: BTreeMap::new(),
            stations: BTreeMap::new(),
            daemons: BTreeMap::new(),
            counters: SceneCounters::default(),
            scene_seq: 0,
            table_seq: 0,
        }
    }

    /// The counters.
    pub fn counters(&self) -> SceneCounters {
        self.counters
    }

    /// Motes in the scene.
    pub fn mote_count(&self) -> usize {
        self.motes.len()
    }

    /// Sets a station's pose (from a poses file or a `base/<i>/pose` sample).
    pub fn set_station_pose(&mut self, index: u8, name: Option<String>, pose: StationPose) {
        let station = self.stations.entry(index).or_default();
        if name.is_some() {
            station.name = name;
        }
        station.pose = Some(pose);
    }

    /// No station is known yet, or one has no pose: worth asking the daemons again.
    pub fn needs_station_poses(&self) -> bool {
        self.stations.is_empty() || self.stations.values().any(|s| s.pose.is_none())
    }

    fn mote(&mut self, id: MoteId, now_s: f64) -> Option<&mut MoteView> {
        if !self.motes.contains_key(&id) {
            if self.motes.len() >= MAX_MOTES {
                self.counters.motes_refused += 1;
                return None;
            }
            self.motes.insert(
                id,
                MoteView {
                    first_s: now_s,
                    ..MoteView::default()
                },
            );
        }
        self.motes.get_mut(&id)
    }

    /// A liveliness token appeared (`true`) or went (`false`) at `now_s`.
    pub fn liveliness(&mut self, key: &str, alive: bool, now_s: f64) {
        self.counters.samples += 1;
        match Key::parse(&self.config.prefix, key) {
            Some(Key::Alive(id)) => {
                if let Some(m) = self.mote(id, now_s) {
                    m.alive = alive;
                }
            }
            _ => self.counters.other_keys += 1,
        }
    }

    /// Takes one sample received at `now_s` (the view's clock, seconds: freshness is judged on
    /// the receiver's clock, so a daemon host's clock offset does not matter).
    pub fn ingest(&mut self, key: &str, payload: &[u8], now_s: f64) -> Result<(), IngestError> {
        self.counters.samples += 1;
        let malformed = |source| IngestError::Malformed {
            key: key.to_string(),
            source,
        };
        let result = match Key::parse(&self.config.prefix, key) {
            Some(Key::Pose(id)) => serde_json::from_slice::<PoseSample>(payload)
                .map_err(malformed)
                .map(|pose| self.take_pose(id, &pose, now_s)),
            Some(Key::Angles(id)) => serde_json::from_slice::<AnglesSample>(payload)
                .map_err(malformed)
                .map(|angles| self.take_angles(id, &angles, now_s)),
            Some(Key::MoteStatus(id)) => serde_json::from_slice::<MoteStatusSample>(payload)
                .map_err(malformed)
                .map(|status| self.take_status(id, status, now_s)),
            Some(Key::BaseInfo(index)) => {
                serde_json::from_slice::<lighthouse_api::StationInfoSample>(payload)
                    .map_err(malformed)
                    .map(|info| {
                        self.stations.entry(index).or_default().id = Some(info.id);
                    })
            }
            // the daemon's own poses: the frame its motes' positions are in
            Some(Key::BasePose(index)) => {
                serde_json::from_slice::<lighthouse_api::StationPoseSample>(payload)
                    .map_err(malformed)
                    .map(|sample| {
                        let r = sample.rotation_lighthouse_to_world;
                        let pose = StationPose {
                            center_m: sample.position_m,
                            rotation_world_to_lighthouse: Matrix3::from_fn(|i, j| r[j][i]),
                        };
                        self.set_station_pose(index, Some(sample.name), pose);
                    })
            }
            Some(Key::DaemonStatus(name)) => serde_json::from_slice::<serde_json::Value>(payload)
                .map_err(malformed)
                .map(|status| {
                    if self.daemons.len() < 64 || self.daemons.contains_key(&name) {
                        self.daemons.insert(name, (now_s, status));
                    }
                }),
            Some(Key::GatewayStatus(_)) | Some(Key::GatewayFrames(_)) | Some(Key::Alive(_)) => {
                Ok(())
            }
            None => {
                self.counters.other_keys += 1;
                Ok(())
            }
        };
        if result.is_err() {
            self.counters.malformed += 1;
        }
        result
    }

    fn take_pose(&mut self, id: MoteId, pose: &PoseSample, now_s: f64) {
        let ellipsoid = pose
            .uncertainty
            .covariance_m2
            .as_ref()
            .and_then(Ellipsoid::from_covariance)
            .unwrap_or_else(|| Ellipsoid::from_std(&pose.uncertainty.std_m));
        let Some(m) = self.mote(id, now_s) else {
            return;
        };
        m.last_s = Some(now_s);
        if m.gateway != pose.gateway {
            m.gateway.clone_from(&pose.gateway);
        }
        m.fix = Some(Fix {
            at_s: now_s,
            position: pose.position_m,
            std_m: pose.uncertainty.std_m,
            ellipsoid,
            lighthouses: pose.lighthouses.clone(),
            class: pose.quality.class,
        });
        m.fix_times.push_back(now_s);
        while m
            .fix_times
            .front()
            .is_some_and(|t| *t < now_s - RATE_WINDOW_S)
        {
            m.fix_times.pop_front();
        }
    }

    fn take_angles(&mut self, id: MoteId, angles: &AnglesSample, now_s: f64) {
        if angles.lighthouse >= MAX_STATIONS {
            self.counters.malformed += 1;
            return;
        }
        self.stations.entry(angles.lighthouse).or_default();
        let Some(m) = self.mote(id, now_s) else {
            return;
        };
        m.last_s = Some(now_s);
        if m.gateway != angles.gateway {
            m.gateway.clone_from(&angles.gateway);
        }
        let axis = match angles.axis {
            AxisName::Azimuth => 0,
            AxisName::Elevation => 1,
        };
        m.angles.entry(angles.lighthouse).or_default()[axis] = Some(now_s);
    }

    fn take_status(&mut self, id: MoteId, status: MoteStatusSample, now_s: f64) {
        let Some(m) = self.mote(id, now_s) else {
            return;
        };
        if status.last_heard_age_s < status.recent_s {
            m.last_s = Some(m.last_s.unwrap_or(0.0).max(now_s - status.last_heard_age_s));
        }
        m.gateway.clone_from(&status.gateway);
        m.prev_status = m.status.take().map(|(_, s)| s);
        m.status = Some((now_s, status));
    }

    fn state(&self, m: &MoteView, now_s: f64) -> &'static str {
        if let Some((_, s)) = &m.status {
            match s.state {
                MoteStateName::Expired => return "expired",
                MoteStateName::Evicted => return "evicted",
                _ => {}
            }
        }
        let recent = self.recent_s(m);
        if m.fix.as_ref().is_some_and(|f| now_s - f.at_s <= recent) {
            "tracking"
        } else if m.last_s.is_some_and(|t| now_s - t <= recent) {
            "coasting"
        } else {
            "lost"
        }
    }

    fn recent_s(&self, m: &MoteView) -> f64 {
        m.status
            .as_ref()
            .map_or(self.config.recent_s, |(_, s)| s.recent_s)
            .max(self.config.recent_s)
    }

    fn station_name(&self, index: u8) -> String {
        self.stations
            .get(&index)
            .and_then(|s| s.name.clone())
            .unwrap_or_else(|| station_letter(index))
    }

    /// Lighthouse indices with a fresh angle (either axis) or in a fresh fix of `m`.
    fn fresh_stations(&self, m: &MoteView, now_s: f64) -> Vec<u8> {
        let stale = self.config.stale_s;
        let mut seen: Vec<u8> = m
            .angles
            .iter()
            .filter(|(_, axes)| axes.iter().flatten().any(|t| now_s - t <= stale))
            .map(|(i, _)| *i)
            .collect();
        if let Some(fix) = m.fix.as_ref().filter(|f| now_s - f.at_s <= stale) {
            seen.extend(fix.lighthouses.iter().copied());
        }
        seen.sort_unstable();
        seen.dedup();
        seen
    }

    /// Drops motes that left the daemon's table [`GONE_KEEP_S`] ago.
    fn prune(&mut self, now_s: f64) {
        self.motes.retain(|_, m| match &m.status {
            Some((at, s)) if matches!(s.state, MoteStateName::Expired | MoteStateName::Evicted) => {
                now_s - at <= GONE_KEEP_S
            }
            _ => true,
        });
        self.daemons.retain(|_, (at, _)| now_s - *at <= 60.0);
    }

    /// The `scene` message at `now_s`.
    pub fn scene_message(&mut self, now_s: f64) -> SceneMsg {
        self.prune(now_s);
        self.scene_seq += 1;
        let mut seen = [false; MAX_STATIONS as usize];
        let mut motes = Vec::with_capacity(self.motes.len());
        for (id, m) in &self.motes {
            for i in self.fresh_stations(m, now_s) {
                seen[usize::from(i.min(MAX_STATIONS - 1))] = true;
            }
            motes.push(MoteMsg {
                id: id.to_string(),
                state: self.state(m, now_s),
                p: m.fix.as_ref().map(|f| f.position.map(round4)),
                e: m.fix.as_ref().map(|f| Ellipsoid {
                    r: f.ellipsoid.r.map(round4),
                    q: f.ellipsoid.q.map(round4),
                }),
                age_s: m.fix.as_ref().map(|f| round4(now_s - f.at_s)),
            });
        }
        let stations = self
            .stations
            .iter()
            .map(|(index, s)| {
                let q = s.pose.map(|p| {
                    let to_world = p.rotation_world_to_lighthouse.transpose();
                    let q = UnitQuaternion::from_rotation_matrix(
                        &Rotation3::from_matrix_unchecked(to_world),
                    );
                    [q.i, q.j, q.k, q.w].map(round4)
                });
                StationMsg {
                    index: *index,
                    name: self.station_name(*index),
                    id: s.id.clone(),
                    center_m: s.pose.map(|p| p.center_m.map(round4)),
                    q,
                    seen: seen[usize::from((*index).min(MAX_STATIONS - 1))],
                }
            })
            .collect();
        SceneMsg {
            kind: "scene",
            seq: self.scene_seq,
            stations,
            motes,
        }
    }

    /// The `table` message at `now_s`.
    pub fn table_message(&mut self, now_s: f64) -> TableMsg {
        self.prune(now_s);
        self.table_seq += 1;
        let rows = self
            .motes
            .iter()
            .map(|(id, m)| {
                let state = self.state(m, now_s);
                let fixes = m
                    .fix_times
                    .iter()
                    .filter(|t| **t >= now_s - RATE_WINDOW_S)
                    .count();
                let window = RATE_WINDOW_S.min((now_s - m.first_s).max(0.5));
                let status = m.status.as_ref().map(|(_, s)| s);
                let deltas = match (status, &m.prev_status) {
                    (Some(new), Some(old)) => Some(ErrorDeltas {
                        rejected: new.counters.rejected.wrapping_sub(old.counters.rejected),
                        refused_stale: new
                            .counters
                            .refused_stale
                            .wrapping_sub(old.counters.refused_stale),
                        measurements: new
                            .counters
                            .measurements
                            .wrapping_sub(old.counters.measurements),
                        fixes: new.counters.fixes.wrapping_sub(old.counters.fixes),
                        restarts: new.counters.restarts.wrapping_sub(old.counters.restarts),
                    }),
                    _ => None,
                };
                RowMsg {
                    id: id.to_string(),
                    state,
                    gateway: m.gateway.clone(),
                    fix_rate_hz: round4(fixes as f64 / window),
                    std_mm: m.fix.as_ref().map(|f| f.std_m.map(|s| round4(s * 1e3))),
                    class: m.fix.as_ref().and_then(|f| f.class).map(|c| c.as_str()),
                    clock_ppm: status.map(|s| round4(s.clock.ppm_from_nominal)),
                    clock_locked: status.map(|s| s.clock.locked),
                    stations_seen: self
                        .fresh_stations(m, now_s)
                        .into_iter()
                        .map(|i| self.station_name(i))
                        .collect(),
                    last_errors: deltas,
                    why: (state != "tracking").then(|| self.why(m, state, deltas, now_s)),
                }
            })
            .collect();
        let daemons = self
            .daemons
            .iter()
            .map(|(name, (at, s))| {
                serde_json::json!({
                    "name": name,
                    "age_s": round4(now_s - at),
                    "uptime_s": s.get("uptime_s"),
                    "tracker": s.get("tracker"),
                    "motes": s.get("motes"),
                    "published": s.get("published"),
                })
            })
            .collect();
        TableMsg {
            kind: "table",
            seq: self.table_seq,
            rows,
            daemons,
            view: self.counters,
            server: None,
        }
    }

    /// The "why no position" line of a mote that is not tracking.
    fn why(
        &self,
        m: &MoteView,
        state: &'static str,
        deltas: Option<ErrorDeltas>,
        now_s: f64,
    ) -> String {
        let status = m.status.as_ref().map(|(_, s)| s);
        if state == "expired" || state == "evicted" {
            return format!(
                "{state} by the daemon (motes.{})",
                if state == "expired" {
                    "idle_expiry_s"
                } else {
                    "max_motes"
                }
            );
        }
        let Some(last) = m.last_s else {
            return if m.alive {
                "only its liveliness token: no pose, angles or status received (is the view on \
                 the daemon's key prefix?)"
                    .to_string()
            } else {
                "nothing received".to_string()
            };
        };
        let mut reasons = Vec::new();
        if now_s - last > self.recent_s(m) {
            reasons.push(format!(
                "nothing heard for {:.1} s (last through {})",
                now_s - last,
                if m.gateway.is_empty() {
                    "?"
                } else {
                    &m.gateway
                }
            ));
        }
        // Which streams are missing: every station the scene knows of, both axes.
        let mut missing = Vec::new();
        for index in self.stations.keys().copied() {
            let axes = m.angles.get(&index).copied().unwrap_or_default();
            for (axis, name) in [(0, "az"), (1, "el")] {
                let station = self.station_name(index);
                match axes[axis] {
                    None => missing.push(format!("{station} {name} never received")),
                    Some(t) if now_s - t > self.config.stale_s => {
                        missing.push(format!("{station} {name} stale {:.1} s", now_s - t));
                    }
                    Some(_) => {}
                }
            }
        }
        if !m.angles.is_empty() && !missing.is_empty() {
            reasons.push(format!("streams: {}", missing.join(", ")));
        } else if m.angles.is_empty() && reasons.is_empty() {
            reasons.push("no angles received (the daemon's zenoh.publish_angles off?)".to_string());
        }
        if let Some(d) = deltas {
            if d.rejected > 0 {
                reasons.push(format!("{} reports rejected by validation", d.rejected));
            }
            if d.refused_stale > 0 {
                reasons.push(format!(
                    "{} fixes refused for stale angles",
                    d.refused_stale
                ));
            }
            if d.restarts > 0 {
                reasons.push(format!("{} restarts (clock went back)", d.restarts));
            }
            if d.measurements > 0 && d.fixes == 0 {
                reasons.push(format!(
                    "{} measurements without a fix between two statuses (tracker starting, or \
                     its fixes withheld)",
                    d.measurements
                ));
            }
        }
        if let Some(s) = status.filter(|s| !s.clock.locked && s.clock.std_ppm.is_some()) {
            reasons.push(format!(
                "clock not locked (std {:.0} ppm)",
                s.clock.std_ppm.unwrap_or(f64::NAN)
            ));
        }
        if reasons.is_empty() {
            reasons.push("the tracker gives no fix (no recent pose)".to_string());
        }
        reasons.join("; ")
    }
}

#[cfg(test)]
mod tests;
