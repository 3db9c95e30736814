//! The synchronous host pipeline, without I/O: gateway bytes -> reports -> validated
//! measurements -> mote table -> per-mote tracker -> pose and angle JSON handed to a [`Sink`].
//! The daemon's engine task and the `pipeline` bench drive the same code.
use std::f64::consts::PI;
use std::sync::Arc;

use lighthouse_geometry::LighthousePose;
use lighthouse_proto::Axis;
use lighthouse_track::{Fix, MAX_LIGHTHOUSES, Measurement, TrackerConfig, trackers::Poses};
use serde::Serialize;

use crate::MoteId;
use crate::config::{ClockMode, Config};
use crate::decode::{Decoded, GatewayDecoder};
use crate::sample::{AxisName, SampleTime, Uncertainty};
use crate::stats::PipelineCounters;
use crate::table::{AngleSlot, LastPose, Mote, MoteTable, Removal, TickStep};

/// Errors of building a pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The tracker could not be built (unknown name, bad pose count, bad tracker config).
    #[error("tracker `{name}`: {source}")]
    Tracker {
        /// The configured tracker name.
        name: String,
        /// The tracker crate's error.
        source: lighthouse_track::TrackError,
    },
    /// More lighthouse poses than the trackers handle, or fewer than two.
    #[error("{got} lighthouse poses given; 2 to {max} are supported")]
    PoseCount {
        /// How many were given.
        got: usize,
        /// The most supported.
        max: usize,
    },
    /// The tick-rate mode is not available.
    #[error("{0}")]
    Clock(String),
}

/// Receives what the pipeline produces. Default methods ignore the event.
pub trait Sink {
    /// A fix of `mote`, serialised as a [`crate::PoseSample`].
    fn pose(&mut self, mote: MoteId, json: &[u8]);
    /// A decoded measurement of `mote`, serialised as a [`crate::AnglesSample`] (only when
    /// angle publishing is on).
    fn angles(&mut self, _mote: MoteId, _json: &[u8]) {}
    /// `mote` entered the table.
    fn mote_added(&mut self, _mote: MoteId) {}
    /// `mote` left the table (evicted at the cap or expired).
    fn mote_removed(&mut self, _mote: MoteId, _why: crate::table::Removal) {}
}

/// A mote's tick rate: fixed, or (mode `estimate`) estimated from the lighthouses' cadence.
#[derive(Debug, Clone)]
pub(crate) struct MoteClock {
    nominal_hz: f64,
}

impl MoteClock {
    fn rate_hz(&self) -> f64 {
        self.nominal_hz
    }
    fn observe_sync(&mut self, _lighthouse: usize, _sync_ticks: u64) {}
    pub(crate) fn reset(&mut self) {}
}

/// One gateway's decoder and name.
struct Gateway {
    name: Arc<str>,
    decoder: GatewayDecoder,
}

/// The whole host pipeline for one daemon (any number of gateways, one mote table).
pub struct Pipeline {
    gateways: Vec<Gateway>,
    table: MoteTable,
    counters: PipelineCounters,
    poses: Poses,
    tracker_name: String,
    tracker_config: TrackerConfig,
    tick_hz: f64,
    max_age_s: Option<f64>,
    min_angle_rad: f64,
    max_angle_rad: f64,
    restart_backstep_s: f64,
    publish_angles: bool,
    decoded: Vec<Decoded>,
    json: Vec<u8>,
}

impl Pipeline {
    /// A pipeline with the tracking, table and validation settings of `config` and the
    /// lighthouse `poses` (index 0 = A). Gateways are added with [`Pipeline::add_gateway`].
    pub fn new(config: &Config, poses: Vec<LighthousePose>) -> Result<Pipeline, PipelineError> {
        if poses.len() < 2 || poses.len() > MAX_LIGHTHOUSES {
            return Err(PipelineError::PoseCount {
                got: poses.len(),
                max: MAX_LIGHTHOUSES,
            });
        }
        let tracking = &config.tracking;
        if tracking.clock == ClockMode::Estimate {
            return Err(PipelineError::Clock(
                "tracking.clock = \"estimate\" is not available yet in this build; use \"fixed\""
                    .into(),
            ));
        }
        let max_age_s =
            (tracking.max_angle_age_ms > 0.0).then_some(tracking.max_angle_age_ms / 1000.0);
        let tracker_config = TrackerConfig {
            max_age_s: max_age_s.unwrap_or(lighthouse_track::DEFAULT_MAX_AGE_S),
            ..TrackerConfig::default()
        };
        let poses: Poses = poses.into();
        // Build one tracker now so a bad name or config is a startup error, not a per-mote one.
        lighthouse_track::tracker_by_name(&tracking.tracker, poses.clone(), &tracker_config)
            .map_err(|source| PipelineError::Tracker {
                name: tracking.tracker.clone(),
                source,
            })?;
        Ok(Pipeline {
            gateways: Vec::new(),
            table: MoteTable::new(config.motes.max_motes, config.motes.idle_expiry_s),
            counters: PipelineCounters::default(),
            poses,
            tracker_name: tracking.tracker.clone(),
            tracker_config,
            tick_hz: tracking.tick_hz,
            max_age_s,
            min_angle_rad: config.validation.min_angle_deg.to_radians(),
            max_angle_rad: config.validation.max_angle_deg.to_radians(),
            restart_backstep_s: config.validation.restart_backstep_ms / 1000.0,
            publish_angles: config.zenoh.publish_angles,
            decoded: Vec::with_capacity(64),
            json: Vec::with_capacity(1024),
        })
    }

    /// Adds a gateway byte stream; returns its index for [`Pipeline::push`]. Its legacy
    /// (address-less) frames are given `legacy_mote`; `check_fcs` selects whether the trailing
    /// 802.15.4 FCS is checked.
    pub fn add_gateway(&mut self, name: &str, legacy_mote: MoteId, check_fcs: bool) -> usize {
        self.gateways.push(Gateway {
            name: name.into(),
            decoder: GatewayDecoder::new(legacy_mote, check_fcs),
        });
        self.gateways.len() - 1
    }

    /// Names of the gateways, by index.
    pub fn gateway_names(&self) -> impl Iterator<Item = &str> {
        self.gateways.iter().map(|g| &*g.name)
    }

    /// Feeds bytes read from gateway `gateway` at host time `host_unix_ns` (any chunking).
    /// An unknown gateway index is ignored.
    pub fn push(&mut self, gateway: usize, bytes: &[u8], host_unix_ns: u64, sink: &mut impl Sink) {
        let Some(gw) = self.gateways.get_mut(gateway) else {
            return;
        };
        let mut decoded = std::mem::take(&mut self.decoded);
        decoded.clear();
        gw.decoder
            .push(bytes, &mut self.counters, |d| decoded.push(d));
        for item in decoded.drain(..) {
            if let Decoded::Report {
                mote,
                lighthouse,
                axis,
                sync_ticks,
                sweep_ticks,
            } = item
            {
                self.on_report(
                    gateway as u16,
                    host_unix_ns,
                    mote,
                    lighthouse,
                    axis,
                    sync_ticks,
                    sweep_ticks,
                    sink,
                );
            }
        }
        self.decoded = decoded;
    }

    /// Expires motes silent for longer than the idle expiry (call periodically).
    pub fn expire(&mut self, now_unix_ns: u64, sink: &mut impl Sink) {
        let counters = &mut self.counters;
        self.table.expire(now_unix_ns, |id, why| {
            counters.expired += 1;
            tracing::info!(mote = %id, "mote expired");
            sink.mote_removed(id, why);
        });
    }

    /// The counters since start.
    pub fn counters(&self) -> PipelineCounters {
        self.counters
    }

    /// How many motes are in the table.
    pub fn mote_count(&self) -> usize {
        self.table.len()
    }

    /// The ids of the motes in the table (any order).
    pub fn motes(&self) -> impl Iterator<Item = MoteId> + '_ {
        self.table.iter().map(|(id, _)| *id)
    }

    /// Bytes taken by the mote table's entries and their trackers' inline state.
    pub fn table_bytes(&self) -> usize {
        self.table.bytes()
    }

    /// The latest pose of `mote` serialised as a [`crate::PoseSample`], if it has one.
    pub fn latest_pose_json(&self, mote: MoteId) -> Option<Vec<u8>> {
        let m = self.table.get(&mote)?;
        let last = m.last_pose.as_ref()?;
        let gateway = self
            .gateways
            .get(usize::from(last.gateway))
            .map_or("", |g| &g.name);
        let mut out = Vec::with_capacity(512);
        write_pose(
            &mut out,
            mote,
            last,
            &self.tracker_name,
            gateway,
            &self.poses,
        );
        Some(out)
    }

    /// The state of one mote: its latest angle per lighthouse and axis with their times, and
    /// its counters.
    pub fn mote_state(&self, mote: MoteId) -> Option<MoteState> {
        let m = self.table.get(&mote)?;
        let mut angles = Vec::new();
        for (lighthouse, slots) in m.angles.iter().enumerate() {
            for (a, slot) in slots.iter().enumerate() {
                if slot.is_set() {
                    angles.push(LatestAngle {
                        lighthouse,
                        axis: if a == 0 {
                            Axis::Azimuth
                        } else {
                            Axis::Elevation
                        },
                        angle_rad: slot.angle_rad,
                        mote_ticks: slot.mote_ticks,
                        mote_s: slot.mote_s,
                        host_unix_ns: slot.host_ns,
                    });
                }
            }
        }
        Some(MoteState {
            gateway: self
                .gateways
                .get(usize::from(m.gateway))
                .map_or("", |g| &g.name)
                .to_string(),
            last_host_unix_ns: m.last_host_ns,
            angles,
            reports: m.counters.reports,
            fixes: m.counters.fixes,
            refused_stale: m.counters.refused_stale,
            rejected: m.counters.rejected,
            last_position_m: m.last_pose.map(|p| p.fix.position_m),
            bytes: m.bytes(),
        })
    }

    /// The latest position of some mote with a pose (for the summary line).
    pub fn sample_position(&self) -> Option<(MoteId, [f64; 3])> {
        self.table
            .iter()
            .filter_map(|(id, m)| m.last_pose.map(|p| (*id, p.fix.position_m)))
            .min_by_key(|(id, _)| *id)
    }

    #[allow(clippy::too_many_arguments)]
    fn on_report(
        &mut self,
        gateway: u16,
        host_ns: u64,
        mote_id: MoteId,
        lighthouse: u8,
        axis: Axis,
        sync_ticks: u32,
        sweep_ticks: u32,
        sink: &mut impl Sink,
    ) {
        let lighthouse = usize::from(lighthouse);
        if lighthouse >= self.poses.len() {
            self.counters.bad_lighthouse += 1;
            return;
        }
        if self.table.get(&mote_id).is_none() {
            let counters = &mut self.counters;
            self.table.make_room(|id, why| {
                counters.evictions += 1;
                tracing::debug!(mote = %id, "mote evicted: table full");
                sink.mote_removed(id, why);
            });
            let tracker = match lighthouse_track::tracker_by_name(
                &self.tracker_name,
                self.poses.clone(),
                &self.tracker_config,
            ) {
                Ok(t) => t,
                // Cannot happen after the check in `new`; count rather than panic.
                Err(_) => {
                    self.counters.bad_lighthouse += 1;
                    return;
                }
            };
            let clock = MoteClock {
                nominal_hz: self.tick_hz,
            };
            self.table
                .insert(mote_id, Mote::new(gateway, host_ns, clock, tracker));
            self.counters.motes_added += 1;
            sink.mote_added(mote_id);
        }
        let Some(mote) = self.table.get_mut(&mote_id) else {
            return;
        };
        mote.gateway = gateway;
        mote.last_host_ns = host_ns;
        mote.counters.reports = mote.counters.reports.wrapping_add(1);

        let rate = mote.clock.rate_hz();
        let angle_rad = lighthouse_proto::pulse::sweep_ticks_to_angle_rad(sweep_ticks, rate);
        if !(angle_rad > self.min_angle_rad && angle_rad < self.max_angle_rad) {
            self.counters.invalid_angles += 1;
            mote.counters.rejected = mote.counters.rejected.wrapping_add(1);
            return;
        }
        let backstep_ticks = (self.restart_backstep_s * rate) as u64;
        let ticks = match mote.ticks.step(sync_ticks, backstep_ticks) {
            TickStep::Forward(t) => t,
            TickStep::Backward => {
                self.counters.bad_ticks += 1;
                mote.counters.rejected = mote.counters.rejected.wrapping_add(1);
                return;
            }
            TickStep::Restart => {
                self.counters.clock_resets += 1;
                tracing::info!(mote = %mote_id, "mote clock went back: restart, state reset");
                mote.reset();
                match mote.ticks.step(sync_ticks, backstep_ticks) {
                    TickStep::Forward(t) => t,
                    _ => return,
                }
            }
        };
        mote.clock.observe_sync(lighthouse, ticks);
        // Keep the mote's time non-decreasing even if the rate estimate moves.
        let mote_s = (ticks as f64 / rate).max(mote.last_mote_s);
        mote.last_mote_s = mote_s;
        mote.angles[lighthouse][axis.index()] = AngleSlot {
            angle_rad,
            mote_ticks: ticks,
            mote_s,
            host_ns,
        };
        self.counters.measurements += 1;
        let time = SampleTime {
            host_unix_ns: host_ns,
            mote_ticks: ticks,
            mote_s,
        };
        let gateway_name = self
            .gateways
            .get(usize::from(gateway))
            .map_or("", |g| &g.name);

        if self.publish_angles {
            self.json.clear();
            let mut id_buf = IdBuf::default();
            let sample = AnglesRef {
                mote: id_buf.format(mote_id),
                seq: mote.measurement_seq,
                time,
                lighthouse: lighthouse as u8,
                axis: axis.into(),
                angle_rad,
                sweep_ticks,
                gateway: gateway_name,
            };
            if serde_json::to_writer(&mut self.json, &sample).is_ok() {
                sink.angles(mote_id, &self.json);
            }
        }
        mote.measurement_seq += 1;

        let measurement = Measurement {
            lighthouse,
            axis,
            angle_rad,
            time_s: mote_s,
        };
        let Some(fix) = mote.tracker.update(&measurement) else {
            return;
        };
        if self.max_age_s.is_some_and(|max| fix.max_age_s > max) {
            self.counters.refused_stale += 1;
            mote.counters.refused_stale = mote.counters.refused_stale.wrapping_add(1);
            return;
        }
        if !fix.position_m.iter().all(|v| v.is_finite()) {
            self.counters.invalid_angles += 1;
            return;
        }
        let mut ages_s = [[f32::NAN; 2]; MAX_LIGHTHOUSES];
        for (l, slots) in mote.angles.iter().enumerate() {
            for (a, slot) in slots.iter().enumerate() {
                if slot.is_set() {
                    ages_s[l][a] = (fix.time_s - slot.mote_s).max(0.0) as f32;
                }
            }
        }
        let last = LastPose {
            fix,
            seq: mote.fix_seq,
            mote_ticks: ticks,
            host_ns,
            gateway,
            ages_s,
        };
        mote.last_pose = Some(last);
        mote.fix_seq += 1;
        mote.counters.fixes = mote.counters.fixes.wrapping_add(1);
        self.counters.fixes += 1;
        self.json.clear();
        write_pose(
            &mut self.json,
            mote_id,
            &last,
            &self.tracker_name,
            gateway_name,
            &self.poses,
        );
        sink.pose(mote_id, &self.json);
    }
}

/// The latest measurement of one lighthouse axis of a mote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatestAngle {
    /// Lighthouse index.
    pub lighthouse: usize,
    /// Which sweep.
    pub axis: Axis,
    /// The angle, radians.
    pub angle_rad: f64,
    /// Unwrapped mote ticks of its sync pulse.
    pub mote_ticks: u64,
    /// The same on the mote's clock, seconds.
    pub mote_s: f64,
    /// Host time the bytes were read, UNIX ns.
    pub host_unix_ns: u64,
}

/// What the table holds about one mote (see [`Pipeline::mote_state`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MoteState {
    /// The gateway it was last heard through.
    pub gateway: String,
    /// Host time it was last heard, UNIX ns.
    pub last_host_unix_ns: u64,
    /// Its latest angle per lighthouse and axis (only those measured since the last reset).
    pub angles: Vec<LatestAngle>,
    /// Reports received (wrapping).
    pub reports: u32,
    /// Fixes published (wrapping).
    pub fixes: u32,
    /// Fixes refused as stale (wrapping).
    pub refused_stale: u32,
    /// Reports refused (invalid angle, impossible ticks; wrapping).
    pub rejected: u32,
    /// Position of its last published fix.
    pub last_position_m: Option<[f64; 3]>,
    /// Bytes its table entry and tracker take (inline sizes).
    pub bytes: usize,
}

/// A stack buffer for a mote id's hex text.
#[derive(Default)]
struct IdBuf([u8; 16]);

impl IdBuf {
    fn format(&mut self, id: MoteId) -> &str {
        const HEX: &[u8; 16] = b"0123456789abcdef";
        let (value, digits) = match id {
            MoteId::Extended(a) => (a, 16),
            MoteId::Short(a) => (u64::from(a), 4),
        };
        for i in 0..digits {
            self.0[digits - 1 - i] = HEX[((value >> (4 * i)) & 0xf) as usize];
        }
        std::str::from_utf8(&self.0[..digits]).unwrap_or("")
    }
}

/// Borrowed form of [`crate::AnglesSample`] (same JSON), serialised without allocating.
#[derive(Serialize)]
struct AnglesRef<'a> {
    mote: &'a str,
    seq: u64,
    time: SampleTime,
    lighthouse: u8,
    axis: AxisName,
    angle_rad: f64,
    sweep_ticks: u32,
    gateway: &'a str,
}

/// Borrowed form of [`crate::PoseSample`] (same JSON), serialised without allocating.
#[derive(Serialize)]
struct PoseRef<'a> {
    mote: &'a str,
    seq: u64,
    time: SampleTime,
    position_m: [f64; 3],
    uncertainty: Uncertainty,
    method: lighthouse_track::Method,
    tracker: &'a str,
    quality: QualityRef<'a>,
    lighthouses: &'a [u8],
    gateway: &'a str,
}

#[derive(Serialize)]
struct QualityRef<'a> {
    reprojection_rms_deg: Option<f64>,
    ray_distance_m: Option<f64>,
    max_angle_age_s: f64,
    angle_ages_s: &'a [[Option<f64>; 2]],
}

/// Serialises a pose sample into `out`.
fn write_pose(
    out: &mut Vec<u8>,
    mote: MoteId,
    last: &LastPose,
    tracker: &str,
    gateway: &str,
    poses: &[LighthousePose],
) {
    let fix: &Fix = &last.fix;
    let mut lighthouses = [0u8; MAX_LIGHTHOUSES];
    let mut ages = [[None; 2]; MAX_LIGHTHOUSES];
    let mut n = 0;
    for l in fix.lighthouses.iter().filter(|l| *l < MAX_LIGHTHOUSES) {
        lighthouses[n] = l as u8;
        for a in 0..2 {
            let age = last.ages_s[l][a];
            ages[n][a] = (!age.is_nan()).then_some(f64::from(age));
        }
        n += 1;
    }
    let mut id_buf = IdBuf::default();
    let sample = PoseRef {
        mote: id_buf.format(mote),
        seq: last.seq,
        time: SampleTime {
            host_unix_ns: last.host_ns,
            mote_ticks: last.mote_ticks,
            mote_s: fix.time_s,
        },
        position_m: fix.position_m,
        uncertainty: uncertainty(fix, &lighthouses[..n], poses),
        method: fix.method,
        tracker,
        quality: QualityRef {
            reprojection_rms_deg: fix.reprojection_rms_deg.filter(|v| v.is_finite()),
            ray_distance_m: fix.ray_distance_m.filter(|v| v.is_finite()),
            max_angle_age_s: fix.max_age_s.max(0.0),
            angle_ages_s: &ages[..n],
        },
        lighthouses: &lighthouses[..n],
        gateway,
    };
    // Serialising plain numbers and strings into a Vec cannot fail (non-finite floats are
    // written as null, which the schema refuses only for position: positions are checked).
    let _ = serde_json::to_writer(out, &sample);
}

/// Per-axis std of a fix: from the covariance, else (DLT) the reprojection RMS in radians
/// times the mean range to the lighthouses used (a rough isotropic figure).
fn uncertainty(fix: &Fix, lighthouses: &[u8], poses: &[LighthousePose]) -> Uncertainty {
    if let Some(cov) = fix
        .covariance_m2
        .filter(|c| c.iter().flatten().all(|v| v.is_finite()))
    {
        return Uncertainty {
            std_m: [
                cov[0][0].max(0.0).sqrt(),
                cov[1][1].max(0.0).sqrt(),
                cov[2][2].max(0.0).sqrt(),
            ],
            covariance_m2: Some(cov),
        };
    }
    let rms_rad = fix
        .reprojection_rms_deg
        .filter(|v| v.is_finite())
        .unwrap_or(0.0)
        * PI
        / 180.0;
    let p = fix.position_m;
    let ranges: Vec<f64> = lighthouses
        .iter()
        .filter_map(|l| poses.get(usize::from(*l)))
        .map(|pose| {
            let c = pose.center_world_m();
            ((p[0] - c.x).powi(2) + (p[1] - c.y).powi(2) + (p[2] - c.z).powi(2)).sqrt()
        })
        .collect();
    let mean_range = if ranges.is_empty() {
        0.0
    } else {
        ranges.iter().sum::<f64>() / ranges.len() as f64
    };
    let std = (rms_rad * mean_range).max(0.0);
    Uncertainty {
        std_m: [std; 3],
        covariance_m2: None,
    }
}

impl Removal {
    /// `evicted` or `expired`.
    pub fn as_str(self) -> &'static str {
        match self {
            Removal::Evicted => "evicted",
            Removal::Expired => "expired",
        }
    }
}

#[cfg(test)]
#[path = "pipeline_tests.rs"]
mod tests;
