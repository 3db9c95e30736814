//! The mote's crystal-free clock: nominally 10 MHz, really about 10.82 MHz, drifting slowly.
//!
//! SCuM's RF timer runs from an on-chip oscillator with no crystal (FACTS.md §3): the paper's
//! data convert ticks to seconds with 10.82 MHz and the rate wanders with temperature. The model
//! is a base rate `f0` drawn per mote, modulated by a slow sinusoid (a temperature cycle):
//! `f(t) = f0 (1 + a sin(w t + phi))`, whose integral gives the tick count in closed form, so the
//! counter can be read at any simulated time without stepping and without accumulating error.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// How the motes' clocks are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockConfig {
    /// The datasheet rate, Hz (what a decoder that knows nothing assumes).
    pub nominal_hz: f64,
    /// Mean of the true rates, Hz (the paper measured ~10.82 MHz).
    pub mean_hz: f64,
    /// Standard deviation of the true rates across motes, Hz (truncated at 3 sigma).
    pub std_hz: f64,
    /// Amplitude of the slow drift, parts per million of the rate.
    pub drift_ppm: f64,
    /// Period of the slow drift, seconds.
    pub drift_period_s: f64,
    /// The rate the firmware's pulse classifier assumes, Hz (SCuM's firmware scales widths by
    /// 924/1000, i.e. assumes ~10.82 MHz). `None`: the mean true rate.
    pub firmware_assumed_hz: Option<f64>,
}

impl Default for ClockConfig {
    fn default() -> Self {
        ClockConfig {
            nominal_hz: 10.0e6,
            mean_hz: 10.82e6,
            std_hz: 20.0e3,
            drift_ppm: 40.0,
            drift_period_s: 240.0,
            firmware_assumed_hz: None,
        }
    }
}

/// One mote's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoteClock {
    base_hz: f64,
    drift: f64,
    omega: f64,
    phase: f64,
    offset_ticks: f64,
}

impl MoteClock {
    /// A clock running at exactly `rate_hz`, reading `offset_ticks` at t = 0, without drift.
    pub fn fixed(rate_hz: f64, offset_ticks: u32) -> MoteClock {
        MoteClock {
            base_hz: rate_hz,
            drift: 0.0,
            omega: 1.0,
            phase: 0.0,
            offset_ticks: offset_ticks as f64,
        }
    }

    /// Draws a clock from `config`.
    pub fn draw(config: &ClockConfig, rng: &mut impl Rng) -> MoteClock {
        let z: f64 = Normal::new(0.0, 1.0).map(|n| n.sample(rng)).unwrap_or(0.0);
        let base_hz = config.mean_hz + config.std_hz * z.clamp(-3.0, 3.0);
        let period = if config.drift_period_s > 0.0 {
            config.drift_period_s
        } else {
            1.0
        };
        MoteClock {
            base_hz,
            drift: config.drift_ppm * 1e-6,
            omega: core::f64::consts::TAU / period,
            phase: rng.random_range(0.0..core::f64::consts::TAU),
            offset_ticks: rng.random_range(0.0..4_294_967_296.0),
        }
    }

    /// The mean rate of this clock, Hz (before drift).
    pub fn base_hz(&self) -> f64 {
        self.base_hz
    }

    /// The instantaneous rate at simulated time `t_s`, Hz.
    #[inline]
    pub fn rate_hz(&self, t_s: f64) -> f64 {
        self.base_hz * (1.0 + self.drift * (self.omega * t_s + self.phase).sin())
    }

    /// Ticks elapsed since t = 0 plus the start offset, unwrapped (not rounded).
    #[inline]
    pub fn ticks_unwrapped(&self, t_s: f64) -> f64 {
        let wobble =
            self.drift * (self.phase.cos() - (self.omega * t_s + self.phase).cos()) / self.omega;
        self.offset_ticks + self.base_hz * (t_s + wobble)
    }

    /// The 32-bit counter value at `t_s` (floor of the unwrapped count, modulo 2^32).
    #[inline]
    pub fn ticks(&self, t_s: f64) -> u32 {
        let t = self.ticks_unwrapped(t_s).floor();
        (t.rem_euclid(4_294_967_296.0)) as u64 as u32
    }
}

/// The clock over one short interval (a slot) as a quadratic in time, without a `cos` per edge.
/// The neglected cubic term is `f0 a w^2 dt^3 / 6`: ~1e-10 ticks over 10 ms for the default drift
/// (40 ppm over 240 s), 5e-3 ticks for an extreme 2000 ppm over 5 s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalClock {
    t0: f64,
    ticks0: f64,
    rate0: f64,
    half_slope: f64,
}

impl LocalClock {
    /// `clock` around `t0_s`.
    #[inline]
    pub fn around(clock: &MoteClock, t0_s: f64) -> LocalClock {
        let phase = clock.omega * t0_s + clock.phase;
        let (s, c) = phase.sin_cos();
        LocalClock {
            t0: t0_s,
            ticks0: clock.ticks_unwrapped(t0_s),
            rate0: clock.base_hz * (1.0 + clock.drift * s),
            half_slope: 0.5 * clock.base_hz * clock.drift * clock.omega * c,
        }
    }

    /// How long after `t0` this stays within 1e-3 ticks of the exact clock (the cubic term).
    pub fn valid_for_s(clock: &MoteClock) -> f64 {
        let k = clock.base_hz * clock.drift.abs() * clock.omega * clock.omega;
        if k > 0.0 {
            (6e-3 / k).cbrt().min(1.0)
        } else {
            1.0
        }
    }

    /// The instantaneous rate at `t_s`, Hz.
    #[inline]
    pub fn rate_hz(&self, t_s: f64) -> f64 {
        self.rate0 + 2.0 * self.half_slope * (t_s - self.t0)
    }

    /// The 32-bit counter at `t_s` (near `t0`).
    #[inline]
    pub fn ticks(&self, t_s: f64) -> u32 {
        let dt = t_s - self.t0;
        let t = self.ticks0 + dt * (self.rate0 + self.half_slope * dt);
        // t >= 0 (the offset is, and time runs forward): truncation is the floor, and the
        // cast to u32 keeps the low 32 bits (the counter wraps)
        t.max(0.0) as u64 as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn counter_integrates_the_rate() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
        let config = ClockConfig {
            drift_ppm: 500.0,
            drift_period_s: 10.0,
            ..ClockConfig::default()
        };
        let clock = MoteClock::draw(&config, &mut rng);
        // numerical integral of the rate over [0, 7] s against the closed form
        let steps = 700_000;
        let dt = 7.0 / steps as f64;
        let sum: f64 = (0..steps)
            .map(|i| clock.rate_hz((i as f64 + 0.5) * dt) * dt)
            .sum();
        let closed = clock.ticks_unwrapped(7.0) - clock.ticks_unwrapped(0.0);
        assert!((sum - closed).abs() < 1.0, "{sum} vs {closed}");
        assert!((clock.base_hz() - 10.82e6).abs() < 3.0 * 20.0e3 + 1.0);
    }

    #[test]
    fn local_clock_matches_the_exact_one() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(8);
        let config = ClockConfig {
            drift_ppm: 2000.0,
            drift_period_s: 5.0,
            ..ClockConfig::default()
        };
        let clock = MoteClock::draw(&config, &mut rng);
        for k in 0..200 {
            let t0 = k as f64 * 0.37;
            let local = LocalClock::around(&clock, t0);
            for i in 0..50 {
                let t = t0 + i as f64 * 0.0002;
                let exact = clock.ticks_unwrapped(t);
                let dt = t - t0;
                let approx = local.ticks0 + dt * (local.rate0 + local.half_slope * dt);
                assert!((exact - approx).abs() < 1e-2, "{exact} vs {approx}");
                assert!((local.rate_hz(t) / clock.rate_hz(t) - 1.0).abs() < 1e-6);
            }
            // and up to the validity horizon it is within a few 1e-3 ticks
            let t = t0 + LocalClock::valid_for_s(&clock);
            let dt = t - t0;
            let approx = local.ticks0 + dt * (local.rate0 + local.half_slope * dt);
            assert!((clock.ticks_unwrapped(t) - approx).abs() < 2e-3);
        }
        let default = MoteClock::draw(&ClockConfig::default(), &mut rng);
        assert!(LocalClock::valid_for_s(&default) > 0.2);
    }

    #[test]
    fn counter_wraps_at_32_bits() {
        let clock = MoteClock::fixed(10.0e6, u32::MAX - 9);
        assert_eq!(clock.ticks(0.0), u32::MAX - 9);
        assert_eq!(clock.ticks(1.05e-6), 0);
        assert_eq!(clock.ticks(1.15e-6), 1);
    }
}
