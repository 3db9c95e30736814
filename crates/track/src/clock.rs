//! Online estimate of a crystal-free mote's tick rate from the lighthouse cadence, and the
//! mote clock built on it ([`TickUnwrap`], [`TickClock`]).
//!
//! The SCuM's RF timer runs from a free-running oscillator: nominally 10 MHz, ~10.82 MHz on the
//! seed motes, drifting with temperature (FACTS.md section 3). The lighthouses are the precise
//! clock: every sweep slot is 1/120 s (FACTS.md section 2), so the sync times of the reports of
//! one lighthouse are whole multiples of a slot apart, and another lighthouse's syncs sit on the
//! same grid shifted by a fixed offset (~417 us for A/B).
//!
//! It starts with a coarse acquisition: consecutive events of any stream are a small whole
//! number of slots apart plus the difference of the two streams' offsets, which cancels over
//! whole rounds of the streams, so the summed gaps over the summed slot counts converge on the
//! period within about half a second, even 8% off the nominal rate. Then the estimator is a
//! two-state Kalman filter on `[phase, period]` (ticks of the latest slot
//! boundary on the grid; ticks per slot), the usual phase/frequency model of clock steering:
//! each event's slot count `n` is resolved as the nearest integer to `(t - phase - offset) /
//! period`, but only when the prediction is sharp enough for that to be unambiguous
//! (`sigma < 0.15` slot); the epoch then moves `n` slots (`F = [1 n; 0 1]`, with period random
//! walk for drift and phase random walk for wander), and the event measures the phase. An event
//! far from the grid (Mahalanobis distance over 5) is rejected as an outlier. An event the grid
//! cannot take (an ambiguous or long gap, out of order, or many rejections in a row) is held:
//! if the next event lies on the grid relative to it, the phase is re-anchored on it and the
//! period kept, so one garbage tick value never moves the estimate.
//! Each event stream (lighthouse) has its own offset from the grid, learnt on its first event.

use serde::{Deserialize, Serialize};

mod tick;

pub use tick::{TickStep, TickUnwrap, signed_step};

/// Seconds per lighthouse sweep slot.
pub const SLOT_S: f64 = 1.0 / 120.0;

/// The most event streams (lighthouses, or lighthouse-axis pairs) one estimator tracks.
pub const MAX_CLOCK_STREAMS: usize = 8;

/// Noise model of the clock estimator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClockConfig {
    /// Relative uncertainty of the nominal rate (1 sigma). Default 0.1: the seed motes run
    /// 8.2% fast of their nominal 10 MHz.
    pub initial_rate_std: f64,
    /// Timing noise of one event, seconds (1 sigma): edge jitter of the receiver, ~+-5 us at
    /// worst in the paper. Default 3 us.
    pub event_jitter_s: f64,
    /// Random walk of the rate, ppm per sqrt(second): the oscillator's temperature drift.
    /// Default 2 (tens of ppm over a minute are followed).
    pub rate_walk_ppm_per_sqrt_s: f64,
    /// Random walk of the grid phase, seconds per sqrt(second) (slow wander of an event's
    /// position in its slot). Default 1 us.
    pub phase_walk_s_per_sqrt_s: f64,
    /// Mahalanobis distance (in sigmas) beyond which an event is an outlier. Default 5.
    pub gate_sigma: f64,
}

/// The default noise model (see the fields of [`ClockConfig`]).
const DEFAULT_CONFIG: ClockConfig = ClockConfig {
    initial_rate_std: 0.1,
    event_jitter_s: 3e-6,
    rate_walk_ppm_per_sqrt_s: 2.0,
    phase_walk_s_per_sqrt_s: 1e-6,
    gate_sigma: 5.0,
};

impl Default for ClockConfig {
    fn default() -> Self {
        DEFAULT_CONFIG
    }
}

/// What one event did to the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockEvent {
    /// The event updated the estimate; `slots` after the previous epoch, `residual_ticks` off
    /// the predicted grid.
    Accepted {
        /// Whole slots since the previous accepted epoch.
        slots: u64,
        /// Measured minus predicted ticks.
        residual_ticks: f64,
    },
    /// The event (re-)anchored the phase (first event, a new stream, or an ambiguous gap).
    Anchored,
    /// The event was rejected: off the grid, out of order, or an unknown stream index.
    Rejected,
}

/// Counters of one estimator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ClockStats {
    /// Events that updated the estimate.
    pub accepted: u64,
    /// Events that (re-)anchored the phase.
    pub anchored: u64,
    /// Events rejected.
    pub rejected: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Grid {
    /// Extended ticks of the latest epoch (a slot boundary of the reference stream).
    phase: f64,
    /// Ticks per slot.
    period: f64,
    /// Covariance of `[phase, period]`.
    cov: [[f64; 2]; 2],
    /// Whole slots from the first event to the epoch.
    slot_index: f64,
}

/// The tick-rate estimator of one mote (see the module docs). Fixed size, no heap.
#[derive(Debug, Clone, PartialEq)]
pub struct ClockEstimator {
    nominal_hz: f64,
    /// `None` = the default noise model (what the daemon's thousands of estimators use: no
    /// copy of it in each); a custom one is boxed.
    config: Option<Box<ClockConfig>>,
    grid: Option<Grid>,
    offsets: Offsets,
    reference_stream: u8,
    last_raw: u32,
    last_ext: f64,
    consecutive_rejections: u32,
    pending: Option<Pending>,
    acquisition: Acquisition,
    stats: Counters,
}

/// The counters as stored (u32, wrapping: 414 days at 120 events/s); [`ClockStats`] widens them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Counters {
    accepted: u32,
    anchored: u32,
    rejected: u32,
}

/// Coarse rate acquisition from consecutive events of any stream (see the module docs).
/// (NaN marks an absent value: 16 bytes less than `Option`s; extended ticks are finite.)
#[derive(Debug, Clone, Copy, PartialEq)]
struct Acquisition {
    /// Sum of the resolved gaps, ticks.
    ticks: f64,
    /// Sum of their slot counts.
    slots: f64,
    /// Extended ticks of the previous event (NaN: none yet).
    last: f64,
    /// Extended ticks of the acquisition's first event and its time, seconds (NaN: none yet).
    origin: (f64, f64),
}

impl Default for Acquisition {
    fn default() -> Self {
        Acquisition {
            ticks: 0.0,
            slots: 0.0,
            last: f64::NAN,
            origin: (f64::NAN, f64::NAN),
        }
    }
}

impl Acquisition {
    fn last(&self) -> Option<f64> {
        (!self.last.is_nan()).then_some(self.last)
    }

    fn origin(&self) -> Option<(f64, f64)> {
        (!self.origin.0.is_nan()).then_some(self.origin)
    }
}

/// Each stream's offset from the grid, ticks; NaN = not learnt yet. Stored as f32 (32 bytes
/// for eight streams instead of 128 as `Option<f64>`): an offset is under one slot (~9e4
/// ticks), where an f32 resolves 0.008 ticks (under 1 ns), far below the 3 us event jitter.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Offsets([f32; MAX_CLOCK_STREAMS]);

impl Offsets {
    const NONE: Offsets = Offsets([f32::NAN; MAX_CLOCK_STREAMS]);

    fn get(&self, stream: usize) -> Option<f64> {
        self.0
            .get(stream)
            .filter(|o| !o.is_nan())
            .map(|&o| f64::from(o))
    }

    fn set(&mut self, stream: usize, offset_ticks: f64) {
        if let Some(o) = self.0.get_mut(stream) {
            *o = offset_ticks as f32;
        }
    }
}

/// An event held as a possible new anchor.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    /// Stream index (< [`MAX_CLOCK_STREAMS`]).
    stream: u8,
    raw: u32,
    ext: f64,
}

/// Ambiguity limit: the predicted event position's sigma, in slots, above which the slot count
/// is not resolved.
const MAX_SLOT_SIGMA: f64 = 0.15;
/// Consecutive gate rejections after which an event may re-anchor the phase (when the next
/// event confirms it).
const MAX_CONSECUTIVE_REJECTIONS: u32 = 20;
/// During acquisition, how far from a whole slot count a gap may be (slots): the offsets of
/// two streams differ by less (A/B: 0.05 slot).
const ACQUISITION_TOLERANCE: f64 = 0.3;
/// Relative period uncertainty at which acquisition hands over to the phase/period filter: a
/// gap of 1/30 s (one round of four streams) is then resolved to 0.02 slot.
const ACQUIRED_REL_STD: f64 = 0.005;
/// Longest gap, in slots (2 s), an event may have to the previous one and update the estimate
/// directly; a longer one must be confirmed by the next event (a garbage tick value far ahead
/// would otherwise fall inside the widened gate).
const MAX_DIRECT_SLOTS: f64 = 240.0;
/// Gain with which a non-reference stream's offset follows its residuals.
const OFFSET_GAIN: f64 = 0.02;

impl ClockEstimator {
    /// An estimator starting from the nominal rate `nominal_hz` (e.g. 10e6), default noise.
    pub fn new(nominal_hz: f64) -> Self {
        Self::with_config(nominal_hz, ClockConfig::default())
    }

    /// An estimator with an explicit noise model. A non-positive or non-finite nominal rate is
    /// replaced by 10 MHz (the SCuM's nominal clock).
    pub fn with_config(nominal_hz: f64, config: ClockConfig) -> Self {
        let nominal_hz = if nominal_hz.is_finite() && nominal_hz > 0.0 {
            nominal_hz
        } else {
            10e6
        };
        ClockEstimator {
            nominal_hz,
            config: (config != DEFAULT_CONFIG).then(|| Box::new(config)),
            grid: None,
            offsets: Offsets::NONE,
            reference_stream: 0,
            last_raw: 0,
            last_ext: 0.0,
            consecutive_rejections: 0,
            pending: None,
            acquisition: Acquisition::default(),
            stats: Counters::default(),
        }
    }

    /// Observes the sync time of a report of lighthouse `lighthouse` (its slot start).
    pub fn observe_sync(&mut self, lighthouse: usize, sync_ticks: u32) -> ClockEvent {
        self.observe_stream(lighthouse, sync_ticks)
    }

    /// Observes an event of stream `stream` (< [`MAX_CLOCK_STREAMS`]) whose times are whole
    /// slots apart plus a fixed per-stream offset. Events must come in time order (the u32
    /// tick counter may wrap; gaps must be under 2^31 ticks).
    pub fn observe_stream(&mut self, stream: usize, ticks: u32) -> ClockEvent {
        let event = self.observe_inner(stream, ticks);
        match event {
            ClockEvent::Accepted { .. } => {
                self.stats.accepted = self.stats.accepted.wrapping_add(1)
            }
            ClockEvent::Anchored => self.stats.anchored = self.stats.anchored.wrapping_add(1),
            ClockEvent::Rejected => self.stats.rejected = self.stats.rejected.wrapping_add(1),
        }
        event
    }

    /// Extends a raw u32 tick count relative to the latest accepted event.
    fn unwrap_ticks(&self, ticks: u32) -> f64 {
        self.last_ext + f64::from(signed_step(self.last_raw, ticks))
    }

    fn jitter_ticks2(&self, period: f64) -> f64 {
        let jitter = self.config().event_jitter_s / SLOT_S * period;
        jitter * jitter
    }

    fn anchor(&mut self, stream: usize, raw: u32, ext: f64) {
        let period = self.grid.map_or(self.nominal_hz * SLOT_S, |g| g.period);
        let period_var = self.grid.map_or_else(
            || (self.config().initial_rate_std * period).powi(2),
            |g| g.cov[1][1],
        );
        let offset = match self.offsets.get(stream) {
            Some(o) => o,
            None => {
                self.offsets.set(stream, 0.0);
                0.0
            }
        };
        // Keep the slot count roughly continuous across the re-anchor (for the time base).
        let slot_index = self.grid.map_or(0.0, |g| {
            g.slot_index + ((ext - offset - g.phase) / g.period).round().max(0.0)
        });
        let r = self.jitter_ticks2(period);
        self.grid = Some(Grid {
            phase: ext - offset,
            period,
            cov: [[r, 0.0], [0.0, period_var]],
            slot_index,
        });
        self.last_raw = raw;
        self.last_ext = ext;
        self.consecutive_rejections = 0;
        self.pending = None;
    }

    /// Whether event `b` lies on the grid relative to the earlier event `a` (a small, resolvable
    /// whole number of slots later): confirms `a` as a new anchor.
    fn consistent(&self, a: &Pending, stream: usize, ext: f64) -> bool {
        let (Some(grid), Some(offset_a), Some(offset_b)) = (
            self.grid,
            self.offsets.get(usize::from(a.stream)),
            self.offsets.get(stream),
        ) else {
            return false;
        };
        let y = ((ext - offset_b) - (a.ext - offset_a)) / grid.period;
        let n = y.round();
        let var = 2.0 * self.jitter_ticks2(grid.period) + n * n * grid.cov[1][1];
        let sigma = var.sqrt();
        n >= 1.0
            && sigma / grid.period <= MAX_SLOT_SIGMA
            && ((y - n) * grid.period).abs() <= self.config().gate_sigma * sigma
    }

    /// An event the grid cannot take: it may be the first of a new phase (after a long gap or
    /// a clock step), confirmed by the next consistent event, or garbage.
    fn hold(&mut self, stream: usize, raw: u32, ext: f64) -> ClockEvent {
        if let Some(pending) = self.pending
            && self.consistent(&pending, stream, ext)
        {
            if self.consecutive_rejections >= MAX_CONSECUTIVE_REJECTIONS {
                // Lock was lost (every event off the grid): the period itself is suspect,
                // acquire it again.
                let time_s = self.ticks_to_seconds(pending.raw);
                self.grid = None;
                self.acquisition = Acquisition {
                    last: pending.ext,
                    origin: (pending.ext, time_s),
                    ..Acquisition::default()
                };
                self.consecutive_rejections = 0;
                self.pending = None;
                return self.acquire(stream, raw, ext);
            }
            self.anchor(usize::from(pending.stream), pending.raw, pending.ext);
            return self.observe_inner(stream, raw);
        }
        // `stream < MAX_CLOCK_STREAMS` (checked in `observe_inner`), so it fits a u8.
        self.pending = Some(Pending {
            stream: stream as u8,
            raw,
            ext,
        });
        ClockEvent::Rejected
    }

    /// Coarse acquisition: the gap from the previous event of any stream is a small whole
    /// number of slots plus the difference of two streams' offsets; over whole rounds of the
    /// streams the offsets cancel, so `sum(gaps) / sum(slots)` converges on the period. Once its
    /// uncertainty (the worst offset difference spread over the slots counted) is below
    /// [`ACQUIRED_REL_STD`], the phase/period filter takes over.
    fn acquire(&mut self, stream: usize, raw: u32, ext: f64) -> ClockEvent {
        let acq = &mut self.acquisition;
        let period = if acq.slots > 0.0 {
            acq.ticks / acq.slots
        } else {
            self.nominal_hz * SLOT_S
        };
        let mut event = if acq.last().is_none() {
            ClockEvent::Anchored
        } else {
            ClockEvent::Rejected
        };
        let origin = match acq.origin() {
            Some(o) => o,
            None => {
                acq.origin = (ext, 0.0);
                acq.origin
            }
        };
        if let Some(previous) = acq.last() {
            let y = (ext - previous) / period;
            let n = y.round();
            if (1.0..=3.0).contains(&n) && (y - n).abs() < ACQUISITION_TOLERANCE {
                acq.ticks += ext - previous;
                acq.slots += n;
                event = ClockEvent::Accepted {
                    slots: n as u64,
                    residual_ticks: (y - n) * period,
                };
            }
        }
        // Always move on to the newest event, so a garbage value costs two gaps, no more.
        acq.last = ext;
        self.last_raw = raw;
        self.last_ext = ext;
        if acq.slots > 0.0 && ACQUISITION_TOLERANCE / acq.slots < ACQUIRED_REL_STD {
            let period = acq.ticks / acq.slots;
            let rel_std = ACQUISITION_TOLERANCE / acq.slots;
            let slots = origin.1 / SLOT_S + (ext - origin.0) / period;
            self.reference_stream = stream as u8;
            self.offsets = Offsets::NONE;
            self.offsets.set(stream, 0.0);
            self.grid = Some(Grid {
                phase: ext,
                period,
                cov: [
                    [self.jitter_ticks2(period), 0.0],
                    [0.0, (rel_std * period).powi(2)],
                ],
                slot_index: slots,
            });
            self.consecutive_rejections = 0;
            self.pending = None;
            return ClockEvent::Anchored;
        }
        event
    }

    fn observe_inner(&mut self, stream: usize, raw: u32) -> ClockEvent {
        if stream >= MAX_CLOCK_STREAMS {
            return ClockEvent::Rejected;
        }
        let ext = self.unwrap_ticks(raw);
        let Some(grid) = self.grid else {
            return self.acquire(stream, raw, ext);
        };
        let r = self.jitter_ticks2(grid.period);
        let predicted_sigma_slots = |n: f64| {
            let var = grid.cov[0][0] + 2.0 * n * grid.cov[0][1] + n * n * grid.cov[1][1] + r;
            var.max(0.0).sqrt() / grid.period
        };
        let Some(offset) = self.offsets.get(stream) else {
            // A new stream: learn its offset from the grid when the grid is sharp enough.
            let x = (ext - grid.phase) / grid.period;
            if x < 0.0 || predicted_sigma_slots(x) > MAX_SLOT_SIGMA {
                return ClockEvent::Rejected;
            }
            self.offsets.set(stream, (x - x.round()) * grid.period);
            return ClockEvent::Anchored;
        };
        let x = (ext - grid.phase - offset) / grid.period;
        let n = x.round();
        if !(1.0..=MAX_DIRECT_SLOTS).contains(&n) || predicted_sigma_slots(n) > MAX_SLOT_SIGMA {
            // Out of order, a long gap (or a garbage tick value far ahead), or too long a gap
            // for the current precision: only the next event can confirm it.
            return self.hold(stream, raw, ext);
        }
        // Time update: move the epoch n slots, F = [1 n; 0 1], plus drift and wander.
        let dt_s = n * SLOT_S;
        let rate_walk = self.config().rate_walk_ppm_per_sqrt_s * 1e-6 * grid.period;
        let phase_walk = self.config().phase_walk_s_per_sqrt_s / SLOT_S * grid.period;
        let c = grid.cov;
        let mut cov = [
            [
                c[0][0] + 2.0 * n * c[0][1] + n * n * c[1][1],
                c[0][1] + n * c[1][1],
            ],
            [0.0, c[1][1]],
        ];
        cov[0][0] += phase_walk * phase_walk * dt_s + rate_walk * rate_walk * dt_s * n * n / 3.0;
        cov[0][1] += rate_walk * rate_walk * dt_s * n / 2.0;
        cov[1][0] = cov[0][1];
        cov[1][1] += rate_walk * rate_walk * dt_s;
        let phase = grid.phase + n * grid.period;
        let residual = ext - offset - phase;
        let s = cov[0][0] + r;
        if residual * residual > self.config().gate_sigma * self.config().gate_sigma * s {
            self.consecutive_rejections += 1;
            if self.consecutive_rejections >= MAX_CONSECUTIVE_REJECTIONS {
                return self.hold(stream, raw, ext);
            }
            return ClockEvent::Rejected;
        }
        let k = [cov[0][0] / s, cov[1][0] / s];
        let new_cov = [
            [cov[0][0] - k[0] * cov[0][0], cov[0][1] - k[0] * cov[0][1]],
            [cov[1][0] - k[1] * cov[0][0], cov[1][1] - k[1] * cov[0][1]],
        ];
        let sym = 0.5 * (new_cov[0][1] + new_cov[1][0]);
        self.grid = Some(Grid {
            phase: phase + k[0] * residual,
            period: grid.period + k[1] * residual,
            cov: [[new_cov[0][0], sym], [sym, new_cov[1][1]]],
            slot_index: grid.slot_index + n,
        });
        if stream != usize::from(self.reference_stream)
            && let Some(o) = self.offsets.get(stream)
        {
            self.offsets
                .set(stream, o + OFFSET_GAIN * (1.0 - k[0]) * residual);
        }
        self.last_raw = raw;
        self.last_ext = ext;
        self.consecutive_rejections = 0;
        self.pending = None;
        ClockEvent::Accepted {
            slots: n as u64,
            residual_ticks: residual,
        }
    }

    /// The estimated tick rate, Hz (the nominal rate before the first usable events).
    pub fn rate_hz(&self) -> f64 {
        match self.grid {
            Some(g) => g.period / SLOT_S,
            None if self.acquisition.slots > 0.0 => {
                self.acquisition.ticks / self.acquisition.slots / SLOT_S
            }
            None => self.nominal_hz,
        }
    }

    /// The 1-sigma uncertainty of [`Self::rate_hz`], ppm.
    pub fn std_ppm(&self) -> f64 {
        match self.grid {
            Some(g) => g.cov[1][1].max(0.0).sqrt() / g.period * 1e6,
            None if self.acquisition.slots > 0.0 => {
                (ACQUISITION_TOLERANCE / self.acquisition.slots).min(self.config().initial_rate_std)
                    * 1e6
            }
            None => self.config().initial_rate_std * 1e6,
        }
    }

    /// The nominal rate the estimate started from, Hz.
    pub fn nominal_hz(&self) -> f64 {
        self.nominal_hz
    }

    /// Whether the estimate has converged to `max_std_ppm` or better.
    pub fn is_locked(&self, max_std_ppm: f64) -> bool {
        self.grid.is_some() && self.std_ppm() <= max_std_ppm
    }

    /// Mote time in seconds since the first event of a tick count near the latest events, on
    /// the lighthouse time base: whole slots counted plus the fraction from the estimated
    /// period (so it does not jump when the rate estimate moves). Before any event: ticks /
    /// nominal rate.
    pub fn ticks_to_seconds(&self, ticks: u32) -> f64 {
        let ext = self.unwrap_ticks(ticks);
        match (self.grid, self.acquisition.origin()) {
            (Some(g), _) => (g.slot_index + (ext - g.phase) / g.period) * SLOT_S,
            (None, Some((origin_ext, origin_s))) => origin_s + (ext - origin_ext) / self.rate_hz(),
            (None, None) => f64::from(ticks) / self.nominal_hz,
        }
    }

    /// A tick interval in seconds at the estimated rate (e.g. sweep ticks to sweep time).
    pub fn interval_s(&self, ticks: u32) -> f64 {
        f64::from(ticks) / self.rate_hz()
    }

    /// The estimator's counters (each wraps at 2^32).
    pub fn stats(&self) -> ClockStats {
        ClockStats {
            accepted: u64::from(self.stats.accepted),
            anchored: u64::from(self.stats.anchored),
            rejected: u64::from(self.stats.rejected),
        }
    }

    /// The noise model.
    pub fn config(&self) -> &ClockConfig {
        self.config.as_deref().unwrap_or(&DEFAULT_CONFIG)
    }
}

/// How a mote's tick rate is known (a config value: `fixed` or `estimate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClockMode {
    /// Every mote ticks at the configured rate.
    Fixed,
    /// Estimated per mote from the lighthouses' 120 Hz sync cadence, starting at the configured
    /// rate.
    Estimate,
}

/// A mote's tick rate: the caller's fixed rate, or estimated from the lighthouses' 120 Hz
/// cadence by a [`ClockEstimator`] (boxed: the fixed mode stays 8 bytes, and a mote table's
/// thousands of motes in fixed mode carry no estimator). The fixed rate is not stored: every
/// call that needs it takes it (`fixed_hz`), so the caller keeps one copy for all motes.
#[derive(Debug, Clone, PartialEq)]
pub enum TickClock {
    /// The caller's fixed rate.
    Fixed,
    /// Estimated from the sync times.
    Estimated(Box<ClockEstimator>),
}

impl TickClock {
    /// A clock of `mode`; an estimate starts from `nominal_hz`.
    pub fn new(mode: ClockMode, nominal_hz: f64) -> TickClock {
        match mode {
            ClockMode::Fixed => TickClock::Fixed,
            ClockMode::Estimate => TickClock::Estimated(Box::new(ClockEstimator::new(nominal_hz))),
        }
    }

    /// The clock's mode.
    pub fn mode(&self) -> ClockMode {
        match self {
            TickClock::Fixed => ClockMode::Fixed,
            TickClock::Estimated(_) => ClockMode::Estimate,
        }
    }

    /// The estimator (`None` in the fixed mode).
    pub fn estimator(&self) -> Option<&ClockEstimator> {
        match self {
            TickClock::Fixed => None,
            TickClock::Estimated(e) => Some(e),
        }
    }

    /// The rate, Hz (`fixed_hz` in the fixed mode).
    pub fn rate_hz(&self, fixed_hz: f64) -> f64 {
        self.estimator().map_or(fixed_hz, |e| e.rate_hz())
    }

    /// The 1-sigma uncertainty of the rate, ppm (`None` in the fixed mode).
    pub fn std_ppm(&self) -> Option<f64> {
        self.estimator().map(|e| e.std_ppm())
    }

    /// Whether the estimate has converged to `max_std_ppm` or better (never in the fixed mode).
    pub fn is_locked(&self, max_std_ppm: f64) -> bool {
        self.estimator().is_some_and(|e| e.is_locked(max_std_ppm))
    }

    /// The estimator's counters (`None` in the fixed mode).
    pub fn stats(&self) -> Option<ClockStats> {
        self.estimator().map(|e| e.stats())
    }

    /// Takes a sync time (raw, and unwrapped by the caller's [`TickUnwrap`]) of a report of
    /// `lighthouse`; returns the measurement's mote time in seconds: `unwrapped / fixed_hz` in
    /// the fixed mode, the estimator's time base
    /// ([`ClockEstimator::ticks_to_seconds`] after [`ClockEstimator::observe_sync`]) else.
    pub fn observe_sync(
        &mut self,
        lighthouse: usize,
        raw_ticks: u32,
        unwrapped: u64,
        fixed_hz: f64,
    ) -> f64 {
        match self {
            TickClock::Fixed => unwrapped as f64 / fixed_hz,
            TickClock::Estimated(e) => {
                e.observe_sync(lighthouse, raw_ticks);
                e.ticks_to_seconds(raw_ticks)
            }
        }
    }

    /// Starts the estimate again from its nominal rate (the mote restarted); nothing in the
    /// fixed mode.
    pub fn reset(&mut self) {
        if let TickClock::Estimated(e) = self {
            **e = ClockEstimator::new(e.nominal_hz());
        }
    }

    /// Heap bytes besides the inline pointer.
    pub fn heap_bytes(&self) -> usize {
        self.estimator().map_or(0, size_of_val)
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod take5;
