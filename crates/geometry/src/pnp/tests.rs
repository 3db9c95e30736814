//! Tests of the PnP calibration on seeded synthetic scenes.

use super::*;
use crate::camera::project;
use crate::testutil::{look_at, random_point};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use rand_distr::{Distribution, Normal};

/// Noise-free recovery tolerance (metres for the centre, radians for the rotation).
const EXACT: f64 = 1e-6;

fn truth() -> LighthousePose {
    look_at(Point3::new(0.3, 1.0, 1.6), Point3::new(0.5, 1.0, 0.7), 0.4)
}

/// `n` points, each giving one angle (alternating axes), as in the real logs.
fn correspondences(rng: &mut SmallRng, pose: &LighthousePose, n: usize) -> Vec<Correspondence> {
    (0..n)
        .map(|i| {
            let world = random_point(rng);
            let (az, el) = project(pose, &world).unwrap();
            let axis = if i % 2 == 0 {
                Axis::Azimuth
            } else {
                Axis::Elevation
            };
            let angle_rad = if axis == Axis::Azimuth { az } else { el };
            Correspondence {
                world,
                axis,
                angle_rad,
            }
        })
        .collect()
}

/// Angle of the rotation between two poses' rotations, radians (asin form: exact near 0,
/// where `acos` of the trace loses digits or goes NaN).
fn rotation_error(a: &LighthousePose, b: &LighthousePose) -> f64 {
    let d = (a.rotation_world_to_lighthouse() - b.rotation_world_to_lighthouse()).norm();
    2.0 * (d / 8f64.sqrt()).min(1.0).asin()
}

#[test]
fn linear_pose_is_exact_without_noise() {
    let mut rng = SmallRng::seed_from_u64(10);
    let t = truth();
    let corr = correspondences(&mut rng, &t, 30);
    let p = linear_pose(&corr).unwrap();
    assert!((p.center_world_m() - t.center_world_m()).norm() < EXACT);
    assert!(rotation_error(&p, &t) < EXACT);
}

#[test]
fn recovers_known_pose_without_noise() {
    let mut rng = SmallRng::seed_from_u64(11);
    let t = truth();
    let corr = correspondences(&mut rng, &t, 200);
    let r = calibrate(&corr, &PnpConfig::default()).unwrap();
    assert!((r.pose.center_world_m() - t.center_world_m()).norm() < EXACT);
    assert!(rotation_error(&r.pose, &t) < EXACT);
    assert_eq!(r.inlier_count, 200);
    assert!(r.reprojection_rms_deg < 1e-6);
}

#[test]
fn refine_converges_from_a_perturbed_start() {
    let mut rng = SmallRng::seed_from_u64(12);
    let t = truth();
    let corr = correspondences(&mut rng, &t, 100);
    let r0 = Rotation3::new(Vector3::new(0.05, -0.03, 0.04)).into_inner()
        * t.rotation_world_to_lighthouse();
    let start =
        LighthousePose::new(r0, t.center_world_m() + Vector3::new(0.1, -0.05, 0.08)).unwrap();
    let r = refine(
        &start,
        &[AxisCorrection::IDENTITY; 2],
        &corr,
        CorrectionFit::None,
        100,
    )
    .unwrap();
    assert!((r.pose.center_world_m() - t.center_world_m()).norm() < EXACT);
    assert!(rotation_error(&r.pose, &t) < EXACT);
}

/// With 0.2 deg noise and 20 % outliers (10-40 deg off) on 400 angles the pose is within
/// 1 cm and 0.15 deg (measured: <= 1.6 mm, <= 0.1 deg), and no outlier is taken as inlier.
#[test]
fn robust_to_noise_and_outliers() {
    const CENTER_BOUND_M: f64 = 0.01;
    const ROTATION_BOUND_DEG: f64 = 0.15;
    let noise = Normal::new(0.0, 0.2f64.to_radians()).unwrap();
    for seed in 0..5 {
        let mut rng = SmallRng::seed_from_u64(100 + seed);
        let t = truth();
        let mut corr = correspondences(&mut rng, &t, 400);
        let mut outlier = vec![false; corr.len()];
        for (c, o) in corr.iter_mut().zip(outlier.iter_mut()) {
            c.angle_rad += noise.sample(&mut rng);
            if rng.random_bool(0.2) {
                let off = rng.random_range(10f64..40.0).to_radians();
                c.angle_rad += if rng.random_bool(0.5) { off } else { -off };
                c.angle_rad = c.angle_rad.clamp(0.01, 3.13);
                *o = true;
            }
        }
        let r = calibrate(
            &corr,
            &PnpConfig {
                inlier_threshold_deg: 1.0,
                ..PnpConfig::default()
            },
        )
        .unwrap();
        let dc = (r.pose.center_world_m() - t.center_world_m()).norm();
        let dr = rotation_error(&r.pose, &t).to_degrees();
        println!(
            "seed {seed}: centre {dc:.4} m, rotation {dr:.4} deg, inliers {} rms {:.3} deg, {} RANSAC iterations",
            r.inlier_count, r.reprojection_rms_deg, r.ransac_iterations
        );
        assert!(dc < CENTER_BOUND_M, "centre off by {dc}");
        assert!(dr < ROTATION_BOUND_DEG, "rotation off by {dr}");
        for (m, o) in r.inliers.iter().zip(&outlier) {
            assert!(!(*m && *o), "an outlier was taken as inlier");
        }
        assert!(r.reprojection_rms_deg < 0.3);
    }
}

#[test]
fn fits_gains_only() {
    let mut rng = SmallRng::seed_from_u64(15);
    let t = truth();
    let k = [
        AxisCorrection {
            phase_rad: 0.0,
            gain: 0.95,
        },
        AxisCorrection {
            phase_rad: 0.0,
            gain: 1.03,
        },
    ];
    let mut corr = correspondences(&mut rng, &t, 400);
    for c in &mut corr {
        c.angle_rad = k[c.axis.index()].apply(c.angle_rad);
    }
    let config = PnpConfig {
        axis_corrections: CorrectionFit::Gain,
        ..PnpConfig::default()
    };
    let fitted = calibrate(&corr, &config).unwrap();
    assert!(
        fitted.reprojection_rms_all_deg < 1e-5,
        "{}",
        fitted.reprojection_rms_all_deg
    );
    for (fit, want) in fitted.corrections.iter().zip(&k) {
        assert!((fit.gain - want.gain).abs() < 1e-6);
        assert_eq!(fit.phase_rad, 0.0, "the phase is not fitted");
    }
    assert!((fitted.pose.center_world_m() - t.center_world_m()).norm() < 1e-5);
}

#[test]
fn fits_axis_corrections() {
    let mut rng = SmallRng::seed_from_u64(13);
    let t = truth();
    let k = [
        AxisCorrection {
            phase_rad: 0.01,
            gain: 0.96,
        },
        AxisCorrection {
            phase_rad: -0.005,
            gain: 1.02,
        },
    ];
    let mut corr = correspondences(&mut rng, &t, 400);
    for c in &mut corr {
        c.angle_rad = k[c.axis.index()].apply(c.angle_rad);
    }
    let plain = calibrate(&corr, &PnpConfig::default()).unwrap();
    let fitted = calibrate(
        &corr,
        &PnpConfig {
            axis_corrections: CorrectionFit::GainAndPhase,
            ..PnpConfig::default()
        },
    )
    .unwrap();
    assert!(
        plain.reprojection_rms_all_deg > 0.05,
        "{}",
        plain.reprojection_rms_all_deg
    );
    assert!(
        fitted.reprojection_rms_all_deg < 1e-5,
        "{}",
        fitted.reprojection_rms_all_deg
    );
    for (fit, want) in fitted.corrections.iter().zip(&k) {
        assert!((fit.gain - want.gain).abs() < 1e-5);
        assert!((fit.phase_rad - want.phase_rad).abs() < 1e-5);
    }
    assert!((fitted.pose.center_world_m() - t.center_world_m()).norm() < 1e-4);
    // correct() inverts apply().
    assert!((k[0].correct(k[0].apply(1.3)) - 1.3).abs() < 1e-12);
}

#[test]
fn bad_input_is_an_error() {
    let mut rng = SmallRng::seed_from_u64(14);
    let t = truth();
    let mut corr = correspondences(&mut rng, &t, 40);
    assert!(matches!(
        calibrate(&corr[..10], &PnpConfig::default()),
        Err(GeometryError::TooFewObservations { .. })
    ));
    corr[3].angle_rad = f64::NAN;
    assert!(matches!(
        calibrate(&corr, &PnpConfig::default()),
        Err(GeometryError::InvalidAngle { index: 3, .. })
    ));
    corr[3].angle_rad = 1.5;
    corr[4].world.x = f64::INFINITY;
    assert_eq!(
        calibrate(&corr, &PnpConfig::default()),
        Err(GeometryError::NonFinite)
    );
    // All points at one place: no pose.
    let same: Vec<_> = corr
        .iter()
        .map(|c| Correspondence {
            world: Point3::new(0.5, 1.0, 0.7),
            ..*c
        })
        .collect();
    assert!(calibrate(&same, &PnpConfig::default()).is_err());
}
