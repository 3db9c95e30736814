//! What the pipeline tells about one mote of its table: its status sample (state, counters,
//! clock: the track crate's `TickClock`, fixed or estimated) and, for tests and tools, its
//! state (latest angle of every stream, counters).
use lighthouse_proto::Axis;

use crate::MoteId;
use crate::events::Name;
use lighthouse_track::clock::{ClockMode, TickClock};

use crate::sample::{
    ClockEventsSample, ClockModeName, MoteClockSample, MoteCountersSample, MoteStateName,
    MoteStatusSample,
};
use crate::table::{Mote, Removal};

/// A mote's state is `tracking` when its last fix is at most this old (host time), `coasting`
/// when only its last report is, and `lost` otherwise, seconds.
pub const MOTE_RECENT_S: f64 = 1.0;

/// The latest measurement of one lighthouse axis of a mote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatestAngle {
    /// Lighthouse index.
    pub lighthouse: usize,
    /// Which sweep.
    pub axis: Axis,
    /// The angle, radians.
    pub angle_rad: f64,
    /// The mote's raw u32 ticks of its sync pulse, as sent.
    pub mote_ticks: u32,
    /// The same on the mote's clock, seconds.
    pub mote_s: f64,
    /// Host time the bytes were read, UNIX ns.
    pub host_unix_ns: u64,
}

/// What the table holds about one mote (see [`crate::Pipeline::mote_state`]).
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

/// What a mote status needs from the pipeline besides the mote.
pub(crate) struct StatusContext<'a> {
    /// The gateways' names, by index.
    pub gateways: &'a [Name],
    /// The tracker's name.
    pub tracker: &'a str,
    /// `tracking.tick_hz`.
    pub nominal_hz: f64,
}

impl StatusContext<'_> {
    /// The status of `mote` at host time `now_ns`; `removed` gives the final state.
    pub(crate) fn status(
        &self,
        id: MoteId,
        mote: &Mote,
        now_ns: u64,
        removed: Option<Removal>,
    ) -> MoteStatusSample {
        let age = |ns: u64| now_ns.saturating_sub(ns) as f64 / 1e9;
        let heard_age = age(mote.last_host_ns);
        let fix_age = mote.last_pose.map(|p| age(p.host_ns));
        let state = match removed {
            Some(Removal::Expired) => MoteStateName::Expired,
            Some(Removal::Evicted) => MoteStateName::Evicted,
            None if fix_age.is_some_and(|a| a <= MOTE_RECENT_S) => MoteStateName::Tracking,
            None if heard_age <= MOTE_RECENT_S => MoteStateName::Coasting,
            None => MoteStateName::Lost,
        };
        let c = &mote.counters;
        MoteStatusSample {
            mote: id,
            gateway: self
                .gateways
                .get(usize::from(mote.gateway))
                .map_or("", Name::as_str)
                .to_string(),
            state,
            recent_s: MOTE_RECENT_S,
            host_unix_ns: now_ns,
            last_heard_age_s: heard_age,
            last_fix_age_s: fix_age,
            last_fix_seq: mote.last_pose.map(|p| p.seq),
            last_position_m: mote.last_pose.map(|p| p.fix.position_m()),
            mote_s: mote.last_mote_s.is_finite().then_some(mote.last_mote_s),
            tracker: self.tracker.to_string(),
            counters: MoteCountersSample {
                reports: u64::from(c.reports),
                rejected: u64::from(c.rejected),
                refused_stale: u64::from(c.refused_stale),
                restarts: u64::from(c.restarts),
                fixes: u64::from(c.fixes),
                measurements: mote.measurement_seq,
            },
            clock: clock_sample(&mote.clock, self.nominal_hz),
            adaptation: mote.tracker.adaptation().map(|a| {
                lighthouse_api::sample::AdaptationSample {
                    angle_std_deg: a.angle_std_deg[..mote.angles.len().min(a.angle_std_deg.len())]
                        .to_vec(),
                    motion_models: a.motion_models,
                    steady_process_scale: a.steady_process_scale,
                }
            }),
        }
    }
}

impl MoteState {
    /// The state of `m`, last heard through `gateway`.
    pub(crate) fn of(m: &Mote, gateway: &str) -> MoteState {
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
                        angle_rad: f64::from(slot.angle_rad),
                        mote_ticks: slot.mote_ticks,
                        mote_s: slot.mote_s,
                        host_unix_ns: slot.host_ns,
                    });
                }
            }
        }
        MoteState {
            gateway: gateway.to_string(),
            last_host_unix_ns: m.last_host_ns,
            angles,
            reports: m.counters.reports,
            fixes: m.counters.fixes,
            refused_stale: m.counters.refused_stale,
            rejected: m.counters.rejected,
            last_position_m: m.last_pose.map(|p| p.fix.position_m()),
            bytes: m.bytes(),
        }
    }
}

/// A mote's clock estimate is `locked` once its standard deviation is at most this, ppm.
/// (The estimator reaches a few ppm within seconds of two lighthouses' syncs; 20 ppm is 20 um
/// of sweep angle at 1 m, well below the angle noise.)
pub const CLOCK_LOCK_STD_PPM: f64 = 20.0;

/// The clock part of a mote status; `nominal_hz` is `tracking.tick_hz`.
pub(crate) fn clock_sample(clock: &TickClock, nominal_hz: f64) -> MoteClockSample {
    let rate_hz = clock.rate_hz(nominal_hz);
    let finite = |v: f64| v.is_finite().then_some(v);
    MoteClockSample {
        mode: match clock.mode() {
            ClockMode::Estimate => ClockModeName::Estimate,
            ClockMode::Fixed => ClockModeName::Fixed,
        },
        nominal_hz,
        rate_hz,
        std_ppm: clock.std_ppm().and_then(finite),
        ppm_from_nominal: (rate_hz / nominal_hz - 1.0) * 1e6,
        locked: clock.is_locked(CLOCK_LOCK_STD_PPM),
        lock_std_ppm: CLOCK_LOCK_STD_PPM,
        events: clock.stats().map(|s| ClockEventsSample {
            accepted: s.accepted,
            anchored: s.anchored,
            rejected: s.rejected,
        }),
    }
}
