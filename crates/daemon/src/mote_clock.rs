//! A mote's tick rate as the pipeline keeps it: the configured fixed rate, or an estimate from
//! the lighthouses' 120 Hz cadence (the track crate's `ClockEstimator`), and what a mote status
//! says about it.
use crate::config::ClockMode;
use crate::sample::{ClockEventsSample, ClockModeName, MoteClockSample};

/// A mote's clock estimate is `locked` once its standard deviation is at most this, ppm.
/// (The estimator reaches a few ppm within seconds of two lighthouses' syncs; 20 ppm is 20 um
/// of sweep angle at 1 m, well below the angle noise.)
pub const CLOCK_LOCK_STD_PPM: f64 = 20.0;

/// A mote's tick rate: the pipeline's fixed rate, or (mode `estimate`) estimated from the
/// lighthouses' 120 Hz cadence by the track crate's
/// [`ClockEstimator`](lighthouse_track::clock::ClockEstimator) (boxed: the fixed mode stays
/// 8 bytes).
#[derive(Debug, Clone)]
pub(crate) struct MoteClock(Option<Box<lighthouse_track::clock::ClockEstimator>>);

impl MoteClock {
    pub(crate) fn new(mode: ClockMode, nominal_hz: f64) -> MoteClock {
        MoteClock(match mode {
            ClockMode::Fixed => None,
            ClockMode::Estimate => Some(Box::new(lighthouse_track::clock::ClockEstimator::new(
                nominal_hz,
            ))),
        })
    }
    /// The rate, Hz (`fixed_hz` in the fixed mode).
    pub(crate) fn rate_hz(&self, fixed_hz: f64) -> f64 {
        self.0.as_ref().map_or(fixed_hz, |e| e.rate_hz())
    }
    /// The 1-sigma uncertainty of the rate, ppm (`None` in the fixed mode).
    pub(crate) fn std_ppm(&self) -> Option<f64> {
        self.0.as_ref().map(|e| e.std_ppm())
    }
    /// What a status says about the clock; `nominal_hz` is `tracking.tick_hz`.
    pub(crate) fn sample(&self, nominal_hz: f64) -> MoteClockSample {
        let rate_hz = self.rate_hz(nominal_hz);
        let finite = |v: f64| v.is_finite().then_some(v);
        MoteClockSample {
            mode: match self.0 {
                Some(_) => ClockModeName::Estimate,
                None => ClockModeName::Fixed,
            },
            nominal_hz,
            rate_hz,
            std_ppm: self.std_ppm().and_then(finite),
            ppm_from_nominal: (rate_hz / nominal_hz - 1.0) * 1e6,
            locked: self
                .0
                .as_ref()
                .is_some_and(|e| e.is_locked(CLOCK_LOCK_STD_PPM)),
            lock_std_ppm: CLOCK_LOCK_STD_PPM,
            events: self.0.as_ref().map(|e| {
                let s = e.stats();
                ClockEventsSample {
                    accepted: s.accepted,
                    anchored: s.anchored,
                    rejected: s.rejected,
                }
            }),
        }
    }
    /// Takes a sync time; returns the measurement's mote time in seconds.
    pub(crate) fn observe_sync(
        &mut self,
        lighthouse: usize,
        raw_ticks: u32,
        unwrapped: u64,
        fixed_hz: f64,
    ) -> f64 {
        match &mut self.0 {
            None => unwrapped as f64 / fixed_hz,
            Some(e) => {
                e.observe_sync(lighthouse, raw_ticks);
                e.ticks_to_seconds(raw_ticks)
            }
        }
    }
    pub(crate) fn reset(&mut self) {
        if let Some(e) = &mut self.0 {
            **e = lighthouse_track::clock::ClockEstimator::new(e.nominal_hz());
        }
    }
    /// Heap bytes besides the inline pointer.
    pub(crate) fn heap_bytes(&self) -> usize {
        self.0.as_ref().map_or(0, |e| std::mem::size_of_val(&**e))
    }
}
