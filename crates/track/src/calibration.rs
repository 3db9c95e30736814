//! Per-lighthouse base-station factory calibrations of a tracker, and the correction of a DLT
//! angle selection with them (the EKF instead distorts its prediction: `model`).

#[cfg(test)]
use crate::angles::LatestAngles;
use crate::angles::{AngleStore, Selection, StoredAngle};
use crate::{Axis, MAX_LIGHTHOUSES};
use core::f64::consts::FRAC_PI_2;
use lighthouse_geometry::FactoryCalibration;

/// The factory calibration of each lighthouse index (`None` = uncorrected). A zero calibration
/// is stored as `None`, so an identity costs nothing.
pub(crate) type Calibrations = [Option<FactoryCalibration>; MAX_LIGHTHOUSES];

/// No calibration for any lighthouse.
pub(crate) const NO_CALIBRATIONS: Calibrations = [None; MAX_LIGHTHOUSES];

/// The stored form of `calibration` (zero and non-finite calibrations as `None`).
pub(crate) fn normalised(calibration: Option<FactoryCalibration>) -> Option<FactoryCalibration> {
    calibration.filter(|c| !c.is_zero() && c.is_finite())
}

/// Whether setting `calibration` for `lighthouse` would change `calibrations` (an out-of-range
/// index never does).
pub(crate) fn changes(
    calibrations: &Calibrations,
    lighthouse: usize,
    calibration: Option<FactoryCalibration>,
) -> bool {
    calibrations
        .get(lighthouse)
        .is_some_and(|current| *current != normalised(calibration))
}

/// Sets the calibration of `lighthouse` (out of range: ignored).
pub(crate) fn set(
    calibrations: &mut Calibrations,
    lighthouse: usize,
    calibration: Option<FactoryCalibration>,
) {
    if let Some(slot) = calibrations.get_mut(lighthouse) {
        *slot = normalised(calibration);
    }
}

/// Replaces the measured angles of a selection by their corrected (ideal) values.
///
/// A lighthouse's two angles are corrected together (the correction of one angle depends on
/// the other). When the selection holds only one angle of a calibrated lighthouse, its partner
/// is the latest stored angle of the other axis, whatever its age (boresight, pi/2, if there is
/// none): the correction's dependence on the other angle is weak (tilt and curve terms, about
/// 1e-2 rad per rad), so a stale partner costs little. Returns `false` when a correction fails
/// (the caller gives no fix).
pub(crate) fn correct_selection(
    selection: &mut Selection,
    latest: &AngleStore<impl StoredAngle>,
    calibrations: &Calibrations,
) -> bool {
    let rows = selection.rows;
    let mut i = 0;
    while i < rows {
        let first = selection.observations[i];
        let Some(calibration) = calibrations.get(first.lighthouse).copied().flatten() else {
            i += 1;
            continue;
        };
        // Observations come ordered by lighthouse, azimuth before elevation.
        let paired = i + 1 < rows
            && selection.observations[i + 1].lighthouse == first.lighthouse
            && first.axis == Axis::Azimuth;
        let measured = if paired {
            [first.angle_rad, selection.observations[i + 1].angle_rad]
        } else {
            let other = match first.axis {
                Axis::Azimuth => Axis::Elevation,
                Axis::Elevation => Axis::Azimuth,
            };
            let partner = latest
                .get(first.lighthouse, other)
                .map_or(FRAC_PI_2, |s| s.angle_rad);
            match first.axis {
                Axis::Azimuth => [first.angle_rad, partner],
                Axis::Elevation => [partner, first.angle_rad],
            }
        };
        let Ok(ideal) = calibration.correct(measured) else {
            return false;
        };
        if paired {
            selection.observations[i].angle_rad = ideal[0];
            selection.observations[i + 1].angle_rad = ideal[1];
            i += 2;
        } else {
            selection.observations[i].angle_rad = ideal[first.axis.index()];
            i += 1;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trackers::scene::{self, Noise, Sample};
    use crate::{
        Measurement, Tracker, TrackerConfig, TrackerFactory, TrackerKind, tracker_by_name,
    };
    use nalgebra::{Point3, Vector3};

    /// Two stations with calibrations of the size real v1 stations report (libsurvive's
    /// plotted OOTX values): up to ~2 degrees of distortion.
    fn realistic() -> [Option<FactoryCalibration>; 2] {
        lighthouse_geometry::EXAMPLE_CALIBRATIONS.map(Some)
    }

    fn config() -> TrackerConfig {
        let mut config = TrackerConfig::default();
        config.ekf.angle_std_deg = Some([[0.1; 2]; MAX_LIGHTHOUSES]);
        config
    }

    fn circle(t: f64) -> Point3<f64> {
        let w = core::f64::consts::TAU / 8.0;
        scene::centre() + Vector3::new(0.1 * (w * t).cos(), 0.1 * (w * t).sin(), 0.0)
    }

    /// RMSE (and mean error vector length) of the fixes after 1 s.
    fn score(tracker: &mut dyn Tracker, samples: &[Sample]) -> (f64, f64) {
        let mut errors = Vec::new();
        let mut bias = Vector3::zeros();
        for s in samples {
            if let Some(fix) = tracker.update(&s.measurement)
                && s.measurement.time_s > 1.0
            {
                let d = Point3::from(fix.position_m) - s.truth;
                errors.push(d.norm());
                bias += d;
            }
        }
        assert!(errors.len() > 500, "{} fixes", errors.len());
        (scene::rmse(&errors), bias.norm() / errors.len() as f64)
    }

    #[test]
    fn calibrated_trackers_are_as_accurate_as_without_distortion_and_biased_without() {
        let poses = scene::take5_poses();
        let cals = realistic();
        let noise = Noise {
            sigma_rad: 0.1f64.to_radians(),
            outlier_fraction: 0.0,
            drop_fraction: 0.02,
        };
        let ideal = scene::stream(&poses, circle, 0.0, 1200, noise, 5);
        let distorted = scene::stream_calibrated(&poses, &cals, circle, 0.0, 1200, noise, 5);
        // The distortion is far above the noise.
        let shift = ideal
            .iter()
            .zip(&distorted)
            .map(|(a, b)| (a.measurement.angle_rad - b.measurement.angle_rad).abs())
            .fold(0.0, f64::max);
        assert!(shift > 0.02, "{shift}");
        for name in TrackerKind::ALL.map(TrackerKind::name) {
            let (reference, _) = score(
                &mut *tracker_by_name(name, poses.clone(), &config()).unwrap(),
                &ideal,
            );
            let mut calibrated = tracker_by_name(name, poses.clone(), &config()).unwrap();
            for (i, c) in cals.iter().enumerate() {
                calibrated.set_factory_calibration(i, *c);
            }
            let (corrected, corrected_bias) = score(&mut *calibrated, &distorted);
            let (raw, raw_bias) = score(
                &mut *tracker_by_name(name, poses.clone(), &config()).unwrap(),
                &distorted,
            );
            eprintln!(
                "{name}: rmse {reference:.5} m ideal, {corrected:.5} m calibrated, {raw:.5} m \
                 uncorrected (bias {corrected_bias:.5} / {raw_bias:.5} m)"
            );
            assert!(
                corrected <= 1.1 * reference + 2e-4,
                "{name}: calibrated {corrected} m vs {reference} m without distortion"
            );
            assert!(
                raw > 5.0 * reference && raw_bias > 0.01 && corrected_bias < 0.2 * raw_bias,
                "{name}: uncorrected {raw} m (bias {raw_bias}), reference {reference} m, \
                 corrected bias {corrected_bias}"
            );
        }
    }

    #[test]
    fn setting_the_calibration_mid_stream_restarts_the_filter_onto_the_corrected_track() {
        let poses = scene::take5_poses();
        let cals = realistic();
        let noise = Noise {
            sigma_rad: 0.1f64.to_radians(),
            outlier_fraction: 0.0,
            drop_fraction: 0.0,
        };
        let samples = scene::stream_calibrated(&poses, &cals, circle, 0.0, 1200, noise, 8);
        for name in ["ekf", "ekf-smooth"] {
            let mut tracker = tracker_by_name(name, poses.clone(), &config()).unwrap();
            let (mut before, mut after) = (Vec::new(), Vec::new());
            for (i, s) in samples.iter().enumerate() {
                if i == 600 {
                    // The station info arrives (the daemon's OOTX hookup) while tracking.
                    tracker.set_factory_calibration(0, cals[0]);
                    tracker.set_factory_calibration(1, cals[1]);
                }
                if let Some(fix) = tracker.update(&s.measurement) {
                    let e = scene::error_m(fix.position_m, &s.truth);
                    match i {
                        300..600 => before.push(e),
                        700.. => after.push(e),
                        _ => {}
                    }
                }
            }
            let (b, a) = (scene::rmse(&before), scene::rmse(&after));
            assert!(b > 0.05 && a < 0.01, "{name}: before {b} m, after {a} m");
            assert!(after.len() > 450, "{name}: {} fixes after", after.len());
        }
    }

    #[test]
    fn noise_free_dlt_with_calibration_is_exact() {
        let poses = scene::take5_poses();
        let cals = realistic();
        let quiet = Noise {
            sigma_rad: 0.0,
            outlier_fraction: 0.0,
            drop_fraction: 0.0,
        };
        let p = scene::centre() + Vector3::new(0.2, -0.15, 0.1);
        let samples = scene::stream_calibrated(&poses, &cals, |_| p, 0.0, 40, quiet, 1);
        for name in ["latest", "fresh-dlt"] {
            let mut tracker = tracker_by_name(name, poses.clone(), &config()).unwrap();
            tracker.set_factory_calibration(0, cals[0]);
            tracker.set_factory_calibration(1, cals[1]);
            let mut fixes = 0;
            for s in &samples {
                if let Some(fix) = tracker.update(&s.measurement) {
                    assert!(scene::error_m(fix.position_m, &p) < 1e-9, "{name}");
                    fixes += 1;
                }
            }
            assert!(fixes > 30);
        }
    }

    #[test]
    fn none_out_of_range_and_zero_leave_the_tracker_uncorrected() {
        let poses = scene::take5_poses();
        let noise = Noise {
            sigma_rad: 0.002,
            outlier_fraction: 0.02,
            drop_fraction: 0.02,
        };
        let samples = scene::stream(&poses, circle, 0.0, 400, noise, 9);
        let cals = realistic();
        for name in TrackerKind::ALL.map(TrackerKind::name) {
            let mut plain = tracker_by_name(name, poses.clone(), &config()).unwrap();
            let mut cleared = tracker_by_name(name, poses.clone(), &config()).unwrap();
            cleared.set_factory_calibration(0, cals[0]);
            cleared.set_factory_calibration(1, cals[1]);
            cleared.set_factory_calibration(0, None);
            cleared.set_factory_calibration(1, Some(FactoryCalibration::default()));
            // Index 2 has no pose, 9 is beyond MAX_LIGHTHOUSES: both ignored, no panic.
            cleared.set_factory_calibration(2, cals[0]);
            cleared.set_factory_calibration(9, cals[0]);
            let mut fixes = 0;
            for s in &samples {
                let want = plain.update(&s.measurement);
                assert_eq!(cleared.update(&s.measurement), want, "{name}");
                fixes += want.is_some() as usize;
            }
            assert!(fixes > 100, "{name}");
        }
    }

    #[test]
    fn a_calibrated_factory_builds_calibrated_trackers() {
        let poses = scene::take5_poses();
        let cals = realistic();
        let noise = Noise {
            sigma_rad: 0.002,
            outlier_fraction: 0.0,
            drop_fraction: 0.0,
        };
        let samples = scene::stream_calibrated(&poses, &cals, circle, 0.0, 300, noise, 3);
        for name in TrackerKind::ALL.map(TrackerKind::name) {
            let mut factory = TrackerFactory::new(name, poses.clone(), &config()).unwrap();
            let before = factory.build();
            factory.set_factory_calibration(0, cals[0]);
            factory.set_factory_calibration(1, cals[1]);
            let mut built = factory.build();
            let mut reference = tracker_by_name(name, poses.clone(), &config()).unwrap();
            reference.set_factory_calibration(0, cals[0]);
            reference.set_factory_calibration(1, cals[1]);
            let mut uncalibrated = before;
            let mut differ = 0;
            for s in &samples {
                let want = reference.update(&s.measurement);
                assert_eq!(built.update(&s.measurement), want, "{name}");
                differ += (uncalibrated.update(&s.measurement) != want) as usize;
            }
            // The tracker built before the calibration was set stays uncalibrated.
            assert!(differ > 100, "{name}: {differ}");
        }
    }

    #[test]
    fn a_single_angle_is_corrected_with_the_latest_partner() {
        let cal = realistic()[0].unwrap();
        let ideal = [1.4, 1.8];
        let measured = cal.distort(ideal);
        let mut latest = LatestAngles::new();
        let m = |axis, angle_rad| Measurement {
            lighthouse: 0,
            axis,
            angle_rad,
            time_s: 0.0,
        };
        latest.insert(&m(Axis::Azimuth, measured[0]));
        latest.insert(&m(Axis::Elevation, measured[1]));
        let mut cals = NO_CALIBRATIONS;
        set(&mut cals, 0, Some(cal));
        // Only the elevation is fresh: its partner is the stored azimuth.
        let mut only_el = latest.select(1, 1.0, Some(0.5));
        assert_eq!(only_el.rows, 0);
        only_el.observations[0] = lighthouse_geometry::AngleObservation {
            lighthouse: 0,
            axis: Axis::Elevation,
            angle_rad: measured[1],
        };
        only_el.rows = 1;
        assert!(correct_selection(&mut only_el, &latest, &cals));
        assert!((only_el.observations[0].angle_rad - ideal[1]).abs() < 1e-12);
        // Both angles: corrected as a pair.
        let mut both = latest.select(1, 0.0, None);
        assert!(correct_selection(&mut both, &latest, &cals));
        assert!((both.observations[0].angle_rad - ideal[0]).abs() < 1e-12);
        assert!((both.observations[1].angle_rad - ideal[1]).abs() < 1e-12);
        // A non-finite calibration is stored as none.
        let mut bad = cal;
        bad.axes[0].tilt = f64::NAN;
        set(&mut cals, 0, Some(bad));
        assert_eq!(cals[0], None);
    }
}
