//! What a mote status says about a mote's clock (the track crate's
//! [`TickClock`](lighthouse_track::clock::TickClock): the configured fixed rate, or an estimate
//! from the lighthouses' 120 Hz cadence).
use lighthouse_track::clock::{ClockMode, TickClock};

use crate::sample::{ClockEventsSample, ClockModeName, MoteClockSample};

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
