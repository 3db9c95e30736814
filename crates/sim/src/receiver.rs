//! The mote's optical receiver: detection probability vs distance and incidence, timing jitter,
//! laser pulse widths, spurious pulses (outliers) and occlusions.
//!
//! Detection (paper Fig. 10 and 11): the optical power on the photodiode goes as
//! `cos(incidence) / distance^2`. A pulse is detected with probability
//! `p_max / (1 + exp(-m / s))`, `m = ln(cos(incidence) * range^2 / distance^2)` the log power
//! margin over the receiver's threshold, `s` the softness. With the laser range at 1 m and
//! `s = 0.1`, reception falls from 90 % at ~0.9 m to 10 % at ~1.1 m facing the station (Fig. 10:
//! "drops off at around 1 m"), and at the 0.47 m of Fig. 11 it stays above 98 % up to 70 deg of
//! incidence and collapses between 74 and 80 deg (Fig. 11: "rapid drop-off > 70 deg"): one power
//! model explains both figures. The sync flash (an LED array, brighter than the swept line at a
//! point) has its own, longer range.
//!
//! Jitter (paper §IV: "up to +-5 us of variation in lighthouse pulse timing, +-0.2 deg"): each
//! detected pulse is shifted as a whole by a normal delay truncated at +-`jitter_max_us`, so the
//! difference of a sync and a laser edge varies by up to +-10 us (+-0.22 deg, the paper's figure).
//! The falling edge has an extra small independent jitter, so widths stay inside their classes.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The receiver model's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReceiverConfig {
    /// Distance (facing the station) at which half of the laser pulses are detected, metres.
    pub laser_range_m: f64,
    /// Same for the sync flash, metres.
    pub sync_range_m: f64,
    /// Softness `s` of the detection curve (in units of log power).
    pub softness: f64,
    /// Detection probability well inside the range (other random misses).
    pub max_detect_prob: f64,
    /// Standard deviation of the timing jitter of a whole pulse, microseconds.
    pub jitter_std_us: f64,
    /// Bound of the timing jitter, microseconds (the paper's +-5 us).
    pub jitter_max_us: f64,
    /// Standard deviation of the extra falling-edge jitter, microseconds (bounded at 3 sigma).
    pub width_jitter_std_us: f64,
    /// Extra angle noise of the laser hits only (not the sync flashes), 1 sigma in degrees,
    /// bounded at 3 sigma: a receiver whose hit timing is worse than `jitter_max_us` allows
    /// for every pulse (a slow photodiode front end, a diffuser). Default 0.
    pub hit_noise_deg: f64,
    /// Half of the lighthouse's field of view, per axis, degrees (v1: ~120 deg in total).
    pub fov_half_deg: f64,
    /// Laser line thickness at the rotor, metres (pulse width model, see [`ReceiverConfig::laser_width_s`]).
    pub beam_width_m: f64,
    /// Laser line divergence, radians.
    pub beam_divergence_rad: f64,
    /// Probability, per sweep a mote sees, that the direct laser hit is replaced by a laser-like
    /// pulse at a random time of the sweep (a reflection seen while the direct path fades, IR
    /// interference masking the hit): the paper's > 10 deg outliers, which the firmware cannot
    /// tell from a real hit.
    pub outlier_prob: f64,
    /// Probability, per sweep a mote sees, of an extra laser-like pulse at a random time of the
    /// sweep besides the real hit (the firmware can tell them apart by the previous sweep).
    pub spurious_prob: f64,
    /// Random occlusions (a hand, a body) per mote: mean rate of onsets, per second.
    pub occlusion_rate_per_s: f64,
    /// Mean duration of a random occlusion, seconds (exponential).
    pub occlusion_mean_s: f64,
}

impl Default for ReceiverConfig {
    fn default() -> Self {
        ReceiverConfig {
            laser_range_m: 1.0,
            sync_range_m: 2.0,
            softness: 0.1,
            max_detect_prob: 0.995,
            jitter_std_us: 2.0,
            jitter_max_us: 5.0,
            width_jitter_std_us: 0.3,
            hit_noise_deg: 0.0,
            fov_half_deg: 60.0,
            beam_width_m: 0.002,
            beam_divergence_rad: 0.0025,
            outlier_prob: 0.003,
            spurious_prob: 0.003,
            occlusion_rate_per_s: 0.02,
            occlusion_mean_s: 0.5,
        }
    }
}

impl ReceiverConfig {
    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), String> {
        let pos = [
            ("laser_range_m", self.laser_range_m),
            ("sync_range_m", self.sync_range_m),
            ("softness", self.softness),
            ("fov_half_deg", self.fov_half_deg),
            ("beam_width_m", self.beam_width_m),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("receiver.{name} must be positive, is {v}"));
            }
        }
        let nonneg = [
            ("jitter_std_us", self.jitter_std_us),
            ("jitter_max_us", self.jitter_max_us),
            ("width_jitter_std_us", self.width_jitter_std_us),
            ("beam_divergence_rad", self.beam_divergence_rad),
            ("occlusion_rate_per_s", self.occlusion_rate_per_s),
            ("occlusion_mean_s", self.occlusion_mean_s),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("receiver.{name} must be >= 0, is {v}"));
            }
        }
        for (name, v) in [
            ("max_detect_prob", self.max_detect_prob),
            ("outlier_prob", self.outlier_prob),
            ("spurious_prob", self.spurious_prob),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("receiver.{name} must be in [0, 1], is {v}"));
            }
        }
        if self.fov_half_deg >= 80.0 {
            return Err(
                "receiver.fov_half_deg must be below 80 (sweeps must clear the sync pulses)".into(),
            );
        }
        if !(self.hit_noise_deg.is_finite() && (0.0..=5.0).contains(&self.hit_noise_deg)) {
            return Err(format!(
                "receiver.hit_noise_deg must be in 0..=5 (3 sigma must keep the hits clear of the \
                 sync pulses), is {}",
                self.hit_noise_deg
            ));
        }
        if self.jitter_max_us > 20.0 {
            return Err("receiver.jitter_max_us above 20 us would reorder pulses".into());
        }
        Ok(())
    }

    /// Probability of detecting a pulse from a source of range `range_m` at `distance_m`, seen
    /// at `cos_incidence` (cosine of the angle between the mote's face normal and the source).
    #[inline]
    pub fn detect_prob(&self, range_m: f64, distance_m: f64, cos_incidence: f64) -> f64 {
        if cos_incidence <= 0.0 || distance_m <= 0.0 {
            return 0.0;
        }
        let ratio = cos_incidence * (range_m * range_m) / (distance_m * distance_m);
        // exp(-ln(ratio) / s) = ratio^(-1/s): integer powers (s = 0.1 -> 10) need no ln/exp
        let inv = 1.0 / self.softness;
        let k = inv.round();
        let tail = if (inv - k).abs() < 1e-12 && (1.0..=64.0).contains(&k) {
            ratio.powi(-(k as i32))
        } else {
            (-ratio.ln() * inv).exp()
        };
        self.max_detect_prob / (1.0 + tail)
    }

    /// The laser detection probability (see [`detect_prob`](Self::detect_prob)).
    #[inline]
    pub fn laser_prob(&self, distance_m: f64, cos_incidence: f64) -> f64 {
        self.detect_prob(self.laser_range_m, distance_m, cos_incidence)
    }

    /// The sync flash detection probability.
    #[inline]
    pub fn sync_prob(&self, distance_m: f64, cos_incidence: f64) -> f64 {
        self.detect_prob(self.sync_range_m, distance_m, cos_incidence)
    }

    /// Beyond this distance neither pulse is detected with probability above 1e-6.
    pub fn cutoff_m(&self) -> f64 {
        // p < 1e-6 when margin < -s ln(1e6)
        self.laser_range_m.max(self.sync_range_m) * (self.softness * 6.0 * 10f64.ln() / 2.0).exp()
    }

    /// Draws the timing jitter of one pulse, seconds (truncated normal).
    #[inline]
    pub fn draw_jitter_s(&self, rng: &mut impl Rng) -> f64 {
        if self.jitter_std_us <= 0.0 || self.jitter_max_us <= 0.0 {
            return 0.0;
        }
        for _ in 0..16 {
            let z: f64 = StandardNormal.sample(rng);
            let j = z * self.jitter_std_us;
            if j.abs() <= self.jitter_max_us {
                return j * 1e-6;
            }
        }
        0.0
    }

    /// Draws the extra hit noise of a laser pulse ([`ReceiverConfig::hit_noise_deg`]) as a time,
    /// seconds (the rotor turns 360 deg in 1/60 s); no draw when it is 0.
    #[inline]
    pub fn draw_hit_noise_s(&self, rng: &mut impl Rng) -> f64 {
        if self.hit_noise_deg <= 0.0 {
            return 0.0;
        }
        let z: f64 = StandardNormal.sample(rng);
        z.clamp(-3.0, 3.0) * self.hit_noise_deg / (360.0 * 60.0)
    }

    /// Draws the extra falling-edge jitter, seconds.
    #[inline]
    pub fn draw_width_jitter_s(&self, rng: &mut impl Rng) -> f64 {
        let z: f64 = StandardNormal.sample(rng);
        z.clamp(-3.0, 3.0) * self.width_jitter_std_us * 1e-6
    }

    /// Duration of a laser pulse at `distance_m`: the line's angular thickness
    /// (`beam_width / d + divergence`) swept at 2 pi 60 rad/s, kept in 12..50 us (the
    /// photodiode's response stretches very short pulses; the classifier's laser window is
    /// 10..58.5 us at nominal rate).
    #[inline]
    pub fn laser_width_s(&self, distance_m: f64) -> f64 {
        let angular = self.beam_width_m / distance_m.max(0.01) + self.beam_divergence_rad;
        (angular / (core::f64::consts::TAU * 60.0)).clamp(12e-6, 50e-6)
    }
}

/// A time interval during which a mote cannot see some stations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Occlusion {
    /// Start, seconds of simulated time.
    pub from_s: f64,
    /// End, seconds.
    pub to_s: f64,
    /// Indices of the stations hidden; empty means all.
    #[serde(default)]
    pub stations: Vec<usize>,
}

impl Occlusion {
    /// Whether station `station` is hidden at `t_s`.
    #[inline]
    pub fn hides(&self, station: usize, t_s: f64) -> bool {
        t_s >= self.from_s
            && t_s < self.to_s
            && (self.stations.is_empty() || self.stations.contains(&station))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn detection_matches_the_papers_figures() {
        let r = ReceiverConfig::default();
        // Fig. 10: facing the station
        assert!(r.laser_prob(0.5, 1.0) > 0.98);
        assert!(r.laser_prob(0.9, 1.0) > 0.85);
        assert!((r.laser_prob(1.0, 1.0) - 0.5 * r.max_detect_prob).abs() < 1e-9);
        assert!(r.laser_prob(1.1, 1.0) < 0.15);
        assert!(r.laser_prob(1.3, 1.0) < 0.01);
        // Fig. 11: 0.47 m away, turned
        let cos = |deg: f64| deg.to_radians().cos();
        assert!(r.laser_prob(0.47, cos(60.0)) > 0.98);
        assert!(r.laser_prob(0.47, cos(70.0)) > 0.95);
        assert!(r.laser_prob(0.47, cos(80.0)) < 0.1);
        assert_eq!(r.laser_prob(0.47, cos(95.0)), 0.0);
        // the cutoff really is a cutoff
        assert!(r.sync_prob(r.cutoff_m(), 1.0) < 1.1e-6);
    }

    #[test]
    fn jitter_is_bounded_and_centred() {
        let r = ReceiverConfig::default();
        let mut rng = rand::rngs::SmallRng::seed_from_u64(1);
        let n = 100_000;
        let draws: Vec<f64> = (0..n).map(|_| r.draw_jitter_s(&mut rng)).collect();
        assert!(draws.iter().all(|j| j.abs() <= 5e-6));
        let mean = draws.iter().sum::<f64>() / n as f64;
        let std = (draws.iter().map(|j| (j - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!(mean.abs() < 0.05e-6);
        // truncation at 2.5 sigma trims the std a little below 2 us
        assert!((1.7e-6..2.0e-6).contains(&std), "std {std}");
    }

    #[test]
    fn laser_widths_are_laser_class() {
        let r = ReceiverConfig::default();
        for d in [0.05, 0.2, 0.5, 1.0, 2.0, 5.0] {
            let w = r.laser_width_s(d);
            assert!((12e-6..=50e-6).contains(&w));
        }
        assert!(r.laser_width_s(0.3) > r.laser_width_s(1.0));
    }
}
