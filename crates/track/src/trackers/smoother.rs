//! `ekf-smooth`: the EKF followed by a fixed-lag Rauch-Tung-Striebel smoother, for `eval` and
//! recordings (not for live use: each fix comes `smoother_lag` measurements late).
//!
//! After each measurement the filter's last `lag + 1` states are smoothed backwards
//! (Rauch, Tung & Striebel 1965; Sarkka, *Bayesian Filtering and Smoothing*, sec. 8.1):
//! `C = P(k|k) F^T P(k+1|k)^-1`, `x(k|n) = x(k|k) + C (x(k+1|n) - x(k+1|k))`,
//! `P(k|n) = P(k|k) + C (P(k+1|n) - P(k+1|k)) C^T`, and the fix of the state `lag` measurements
//! back is published, with its own time. A re-initialisation of the filter starts a new window.
//! With the EKF's interacting models, the smoother runs on their mixture with the
//! probability-weighted process noise (an approximation of IMM smoothing; for eval only).

use super::ekf::{EkfState, EkfTracker};
use super::poses::Poses;
use crate::{Fix, Measurement, Method, Quality, TrackError, Tracker, TrackerConfig};
use lighthouse_geometry::FactoryCalibration;
use nalgebra::Matrix6;
use std::collections::VecDeque;

/// One filtered state and the prediction made from it to the next measurement.
#[derive(Debug, Clone, Copy)]
struct Step {
    filtered: EkfState,
    /// `(x(k+1|k), P(k+1|k))` and the transition `F = [I f I; 0 a I]`, once the next step came.
    next: Option<(EkfState, f64, f64)>,
    lighthouses: crate::LighthouseSet,
}

/// The EKF with a fixed-lag smoother (see the module docs). Holds `lag + 1` states (~0.7 KiB
/// each): for evaluation and recordings, not for a large mote table.
#[derive(Debug, Clone)]
pub struct SmoothedEkfTracker {
    ekf: EkfTracker,
    lag: usize,
    window: VecDeque<Step>,
}

impl SmoothedEkfTracker {
    /// A smoothing tracker for one mote; the lag is [`crate::EkfConfig::smoother_lag`].
    pub fn new(poses: impl Into<Poses>, config: &TrackerConfig) -> Result<Self, TrackError> {
        Ok(SmoothedEkfTracker {
            ekf: EkfTracker::new(poses, config)?,
            lag: config.ekf.smoother_lag,
            window: VecDeque::with_capacity(config.ekf.smoother_lag + 1),
        })
    }

    /// The smoothed state of the oldest step of the window.
    fn smooth_oldest(&self) -> Option<EkfState> {
        let mut smoothed = self.window.back()?.filtered;
        for step in self.window.iter().rev().skip(1) {
            let (predicted, f, a) = step.next?;
            let mut transition = Matrix6::identity();
            for k in 0..3 {
                transition[(k, k + 3)] = f;
                transition[(k + 3, k + 3)] = a;
            }
            let gain = step.filtered.covariance
                * transition.transpose()
                * predicted.covariance.try_inverse()?;
            smoothed = EkfState {
                mean: step.filtered.mean + gain * (smoothed.mean - predicted.mean),
                covariance: step.filtered.covariance
                    + gain * (smoothed.covariance - predicted.covariance) * gain.transpose(),
                time_s: step.filtered.time_s,
            };
        }
        Some(smoothed)
    }
}

impl Tracker for SmoothedEkfTracker {
    fn name(&self) -> &'static str {
        super::TrackerKind::EkfSmooth.name()
    }

    fn update(&mut self, measurement: &Measurement) -> Option<Fix> {
        let prior = self.ekf.state();
        let initialisations = self.ekf.stats().initialisations;
        let fix = self.ekf.update(measurement);
        let Some(posterior) = self.ekf.state() else {
            self.window.clear();
            return None;
        };
        let restarted = self.ekf.stats().initialisations != initialisations;
        match (prior, self.window.back_mut()) {
            (Some(mut predicted), Some(last)) if !restarted => {
                let (f, a) = predicted.predict(posterior.time_s, &self.ekf.process(), None);
                last.next = Some((predicted, f, a));
            }
            _ => self.window.clear(),
        }
        let lighthouses = fix.map(|f| f.lighthouses).unwrap_or_default();
        self.window.push_back(Step {
            filtered: posterior,
            next: None,
            lighthouses,
        });
        if self.window.len() <= self.lag {
            return None;
        }
        while self.window.len() > self.lag + 1 {
            self.window.pop_front();
        }
        let smoothed = self.smooth_oldest()?;
        let position_cov = smoothed.position_covariance();
        let std = position_cov.trace().sqrt();
        if std.is_nan() || self.ekf.max_position_std_m().is_some_and(|max| std > max) {
            return None;
        }
        let lighthouses = self
            .window
            .front()
            .map(|s| s.lighthouses)
            .unwrap_or_default();
        let covariance_m2: [[f64; 3]; 3] = position_cov.into();
        Some(Fix {
            time_s: smoothed.time_s,
            position_m: [smoothed.mean[0], smoothed.mean[1], smoothed.mean[2]],
            covariance_m2: Some(covariance_m2),
            method: Method::Ekf,
            reprojection_rms_deg: None,
            ray_distance_m: None,
            max_age_s: 0.0,
            lighthouses,
            quality: Quality::classify(
                lighthouses,
                Some(&covariance_m2),
                self.ekf.good_position_std_m(),
            ),
        })
    }

    fn reset(&mut self) {
        self.ekf.reset();
        self.window.clear();
    }

    fn adaptation(&self) -> Option<crate::Adaptation> {
        self.ekf.adaptation()
    }

    fn set_factory_calibration(
        &mut self,
        lighthouse: usize,
        calibration: Option<FactoryCalibration>,
    ) {
        self.ekf.set_factory_calibration(lighthouse, calibration);
        if self.ekf.state().is_none() {
            // The filter restarts under the new model: a new smoothing window too.
            self.window.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MAX_LIGHTHOUSES;
    use crate::trackers::scene::{self, Noise};
    use nalgebra::{Point3, Vector3};

    #[test]
    fn smoothing_beats_filtering_and_keeps_fix_times() {
        let poses = scene::take5_poses();
        let mut config = TrackerConfig::default();
        config.ekf.angle_std_deg = Some([[0.1; 2]; MAX_LIGHTHOUSES]);
        let w = core::f64::consts::TAU / 4.0;
        let circle =
            |t: f64| scene::centre() + Vector3::new(0.1 * (w * t).cos(), 0.1 * (w * t).sin(), 0.0);
        let noise = Noise {
            sigma_rad: 0.1f64.to_radians(),
            outlier_fraction: 0.0,
            drop_fraction: 0.02,
        };
        let samples = scene::stream(&poses, circle, 0.0, 1200, noise, 51);
        let mut ekf = EkfTracker::new(poses.clone(), &config).unwrap();
        let mut smooth = SmoothedEkfTracker::new(poses.clone(), &config).unwrap();
        let (mut e_filter, mut e_smooth) = (Vec::new(), Vec::new());
        let mut last_time = f64::NEG_INFINITY;
        for s in &samples {
            if let Some(f) = ekf.update(&s.measurement)
                && f.time_s > 2.0
            {
                e_filter.push(scene::error_m(f.position_m, &s.truth));
            }
            if let Some(f) = smooth.update(&s.measurement) {
                // The fix is of an earlier measurement, at that measurement's time.
                assert!(f.time_s < s.measurement.time_s && f.time_s > last_time);
                last_time = f.time_s;
                if f.time_s > 2.0 {
                    e_smooth.push(scene::error_m(
                        f.position_m,
                        &Point3::from(circle(f.time_s)),
                    ));
                }
            }
        }
        let (rf, rs) = (scene::rmse(&e_filter), scene::rmse(&e_smooth));
        eprintln!("smoother: filtered RMSE {rf:.5} m, smoothed {rs:.5} m");
        assert!(rs < 0.9 * rf, "filtered {rf} smoothed {rs}");
        assert!(e_smooth.len() > e_filter.len() * 9 / 10);
    }
}
