//! Tests of the EKF tracker on synthetic take 5 scenes.

use super::*;
use crate::model::position_crb;
use crate::trackers::LatestTracker;
use crate::trackers::scene::{self, Noise, Sample};
use crate::{Axis, PRIOR_ANGLE_STD_DEG, TrackerConfig};
use nalgebra::Vector3;

/// Test noise: 0.1 deg on every stream, the config told the truth.
const SIGMA_DEG: f64 = 0.1;

/// The default config, with the angle noise told the truth.
fn config(sigma_deg: f64) -> TrackerConfig {
    let mut config = TrackerConfig::default();
    config.ekf.angle_std_deg = Some([[sigma_deg; 2]; MAX_LIGHTHOUSES]);
    config
}

fn noise(outlier_fraction: f64) -> Noise {
    Noise {
        sigma_rad: SIGMA_DEG.to_radians(),
        outlier_fraction,
        drop_fraction: 0.02,
    }
}

/// RMSE of the tracker's fixes against truth for samples after `settle_s`.
fn run(tracker: &mut dyn Tracker, samples: &[Sample], settle_s: f64) -> (f64, usize) {
    let mut errors = Vec::new();
    for s in samples {
        if let Some(fix) = tracker.update(&s.measurement)
            && s.measurement.time_s >= settle_s
        {
            errors.push(scene::error_m(fix.position_m, &s.truth));
        }
    }
    (scene::rmse(&errors), errors.len())
}

/// sqrt(trace) of the CRB of one set of the four angles at `p`.
fn crb_rmse(p: &Point3<f64>) -> f64 {
    let poses = scene::take5_poses();
    let sigma = SIGMA_DEG.to_radians();
    let angles = [
        (0, Axis::Azimuth),
        (0, Axis::Elevation),
        (1, Axis::Azimuth),
        (1, Axis::Elevation),
    ]
    .map(|(l, a)| (&poses[l], a, sigma));
    position_crb(p, angles).unwrap().trace().sqrt()
}

fn circle(t: f64) -> Point3<f64> {
    // Radius 0.1 m, period 4 s: 0.16 m/s, 0.25 m/s^2, a slow hand-moved mote.
    let w = 2.0 * core::f64::consts::PI / 4.0;
    scene::centre()
        + Vector3::new(
            0.1 * (w * t).cos(),
            0.1 * (w * t).sin(),
            0.03 * (w * t).sin(),
        )
}

#[test]
fn single_dlt_fix_is_within_1_3x_of_the_cramer_rao_bound() {
    let poses = scene::take5_poses();
    let c = scene::centre();
    let mut errors = Vec::new();
    for trial in 0..2000 {
        let mut tracker = LatestTracker::new(poses.clone(), &config(SIGMA_DEG)).unwrap();
        let samples = scene::stream(
            &poses,
            |_| c,
            0.0,
            4,
            Noise {
                drop_fraction: 0.0,
                ..noise(0.0)
            },
            trial,
        );
        let fix = samples
            .iter()
            .filter_map(|s| tracker.update(&s.measurement))
            .last()
            .unwrap();
        errors.push(scene::error_m(fix.position_m, &c));
    }
    let rmse = scene::rmse(&errors);
    let bound = crb_rmse(&c);
    eprintln!(
        "single DLT fix: RMSE {rmse:.5} m, CRB {bound:.5} m, ratio {:.3}",
        rmse / bound
    );
    assert!(
        rmse < 1.3 * bound && rmse > 0.8 * bound,
        "DLT RMSE {rmse} vs CRB {bound}"
    );
}

#[test]
fn static_steady_state_is_below_the_single_fix_bound() {
    let poses = scene::take5_poses();
    let c = scene::centre();
    let samples = scene::stream(&poses, |_| c, 0.0, 1200, noise(0.0), 11);
    let mut tracker = EkfTracker::new(poses.clone(), &config(SIGMA_DEG)).unwrap();
    let (rmse, n) = run(&mut tracker, &samples, 3.0);
    assert!(n > 800);
    let bound = crb_rmse(&c);
    eprintln!("static EKF: steady-state RMSE {rmse:.5} m vs single-fix CRB {bound:.5} m");
    assert!(
        rmse < bound,
        "EKF steady-state RMSE {rmse} vs single-fix CRB {bound}"
    );
    // Its reported covariance is consistent with its error (NEES-like check on the trace).
    let cov = Matrix3::from(tracker.state().unwrap().position_covariance());
    assert!(cov.trace().sqrt() < 3.0 * bound && cov.trace().sqrt() > 0.1 * rmse);
}

#[test]
fn moving_mote_rmse_is_below_the_single_fix_bound() {
    let poses = scene::take5_poses();
    let samples = scene::stream(&poses, circle, 0.0, 1200, noise(0.0), 12);
    let mut ekf = EkfTracker::new(poses.clone(), &config(SIGMA_DEG)).unwrap();
    let (rmse, n) = run(&mut ekf, &samples, 2.0);
    assert!(n > 900, "fixes {n}");
    let bound = crb_rmse(&scene::centre());
    eprintln!("moving EKF (0.16 m/s circle): RMSE {rmse:.5} m vs single-fix CRB {bound:.5} m");
    // The stated bound for a moving mote (0.16 m/s, 0.25 m/s^2): the single-fix CRB.
    assert!(rmse < bound, "moving EKF RMSE {rmse} vs CRB {bound}");
}

#[test]
fn five_percent_outliers_move_rmse_by_at_most_10_percent() {
    let poses = scene::take5_poses();
    for (seed, trajectory) in [
        (21u64, circle as fn(f64) -> Point3<f64>),
        (22, |_| scene::centre()),
    ] {
        let clean = scene::stream(&poses, trajectory, 0.0, 2400, noise(0.0), seed);
        let dirty = scene::stream(&poses, trajectory, 0.0, 2400, noise(0.05), seed);
        let outliers = dirty.iter().filter(|s| s.outlier).count();
        assert!(outliers > 80, "outliers {outliers}");
        let mut a = EkfTracker::new(poses.clone(), &config(SIGMA_DEG)).unwrap();
        let mut b = EkfTracker::new(poses.clone(), &config(SIGMA_DEG)).unwrap();
        let (rmse_clean, _) = run(&mut a, &clean, 2.0);
        let (rmse_dirty, n) = run(&mut b, &dirty, 2.0);
        assert!(n > 1800);
        eprintln!(
            "outliers seed {seed}: clean RMSE {rmse_clean:.5} m, 5% outliers {rmse_dirty:.5} m ({:+.1}%)",
            (rmse_dirty / rmse_clean - 1.0) * 100.0
        );
        assert!(
            rmse_dirty <= 1.1 * rmse_clean,
            "seed {seed}: clean {rmse_clean} dirty {rmse_dirty} {:?} {:?}",
            a.stats(),
            b.stats()
        );
        assert!(b.stats().rejected as usize >= outliers * 9 / 10);
    }
}

#[test]
fn a_mote_that_jumped_is_reacquired() {
    let poses = scene::take5_poses();
    let jump = |t: f64| {
        if t < 2.0 {
            scene::centre()
        } else {
            scene::centre() + Vector3::new(0.3, -0.2, 0.1)
        }
    };
    let samples = scene::stream(&poses, jump, 0.0, 480, noise(0.0), 31);
    let mut ekf = EkfTracker::new(poses.clone(), &config(SIGMA_DEG)).unwrap();
    let mut late = Vec::new();
    for s in &samples {
        let fix = ekf.update(&s.measurement);
        if s.measurement.time_s > 2.5 {
            late.push(scene::error_m(fix.unwrap().position_m, &s.truth));
        }
    }
    assert!(ekf.stats().initialisations >= 2);
    // Half a second after the jump the filter tracks the new position as well as a
    // single fix of four angles would, and no fix is far off.
    let bound = crb_rmse(&(scene::centre() + Vector3::new(0.3, -0.2, 0.1)));
    assert!(
        scene::rmse(&late) < bound,
        "late RMSE {} vs {bound}",
        scene::rmse(&late)
    );
    assert!(late.iter().all(|&e| e < 4.0 * bound));
}

#[test]
fn each_angle_at_its_own_time_beats_sample_and_hold() {
    // Noiseless, fast motion (0.6 m/s): the latest tracker mixes angles of different
    // times; the EKF models the motion between them.
    let poses = scene::take5_poses();
    let fast = |t: f64| scene::centre() + Vector3::new(0.5, 0.3, 0.1) * (t - 1.0);
    let quiet = Noise {
        sigma_rad: 1e-5,
        outlier_fraction: 0.0,
        drop_fraction: 0.0,
    };
    let samples = scene::stream(&poses, fast, 0.0, 240, quiet, 41);
    let mut ekf = EkfTracker::new(poses.clone(), &config(0.01)).unwrap();
    let mut latest = LatestTracker::new(poses.clone(), &config(0.01)).unwrap();
    let (rmse_ekf, _) = run(&mut ekf, &samples, 1.0);
    let (rmse_latest, _) = run(&mut latest, &samples, 1.0);
    assert!(
        rmse_ekf < 0.2 * rmse_latest,
        "ekf {rmse_ekf} latest {rmse_latest} {:?}",
        ekf.stats()
    );
    assert!(rmse_ekf < 1e-3);
}

#[test]
fn small_enough_for_a_mote_table() {
    assert!(
        core::mem::size_of::<EkfTracker>() <= 1024,
        "{}",
        core::mem::size_of::<EkfTracker>()
    );
}

#[test]
fn predict_matches_the_constant_velocity_model() {
    let mut state = EkfState::at_rest(
        Point3::new(1.0, 2.0, 3.0),
        Matrix3::identity() * 1e-4,
        0.5,
        0.0,
    );
    state.mean[3] = 0.2;
    let p0 = state.covariance;
    let cv = ProcessModel {
        accel_psd_m2_s3: 2.0,
        velocity_decay_s: 0.0,
    };
    state.predict(0.5, &cv, Some(Vector3::new(0.0, 0.0, 1.0)));
    assert!((state.mean[0] - 1.1).abs() < 1e-12);
    assert!((state.mean[2] - (3.0 + 0.5 * 0.25)).abs() < 1e-12);
    assert!((state.mean[5] - 0.5).abs() < 1e-12);
    // Dense F P F^T + Q for comparison.
    let mut f = Matrix6::identity();
    for k in 0..3 {
        f[(k, k + 3)] = 0.5;
    }
    let mut q = Matrix6::zeros();
    for k in 0..3 {
        q[(k, k)] = 2.0 * 0.125 / 3.0;
        q[(k, k + 3)] = 2.0 * 0.25 / 2.0;
        q[(k + 3, k)] = 2.0 * 0.25 / 2.0;
        q[(k + 3, k + 3)] = 2.0 * 0.5;
    }
    let expected = f * p0 * f.transpose() + q;
    assert!((state.covariance - expected).abs().max() < 1e-15);
    // Going back in time changes nothing.
    let before = state;
    state.predict(0.1, &cv, None);
    assert_eq!(state, before);
}

#[test]
fn a_packed_model_round_trips_a_symmetric_covariance_to_f32_precision() {
    let mut cov = Matrix6::from_fn(|i, j| 1e-3 * (i as f64 + 1.0) / (1.0 + (i + j) as f64));
    cov = (cov + cov.transpose()) * 0.5;
    let state = EkfState {
        mean: Vector6::from_fn(|i, _| i as f64 - 2.5),
        covariance: cov,
        time_s: 12.5,
    };
    let packed = PackedModel::pack(&state);
    let back = packed.unpack(12.5);
    assert_eq!(back.time_s, 12.5);
    // Symmetric, and every entry within f32 rounding (2^-24 relative) of the original.
    assert_eq!(back.covariance, back.covariance.transpose());
    for (a, b) in back.covariance.iter().zip(state.covariance.iter()) {
        assert!((a - b).abs() <= b.abs() * 6e-8, "{a} vs {b}");
    }
    for (a, b) in back.mean.iter().zip(state.mean.iter()) {
        assert!((a - b).abs() <= b.abs() * 6e-8, "{a} vs {b}");
    }
    assert!(std::mem::size_of::<PackedModel>() <= 108);
}

/// The NEES `e^T C^-1 e` of every fix after `settle_s` of `samples` run through `tracker`.
fn nees_after(tracker: &mut EkfTracker, samples: &[Sample], settle_s: f64) -> Vec<f64> {
    let mut nees = Vec::new();
    for s in samples {
        if let Some(fix) = tracker.update(&s.measurement)
            && s.measurement.time_s > settle_s
        {
            let e = Vector3::from(fix.position_m) - s.truth.coords;
            let c = Matrix3::from(fix.covariance_m2.unwrap());
            nees.push((e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)]);
        }
    }
    nees
}

/// Issue 14: from the 0.5 deg prior, the online estimate finds a receiver 15x better and one 2x
/// worse, and the filter's claimed covariance then describes its errors to within a factor of a
/// few (NEES near 3 is honest), without any config change.
#[test]
fn the_angle_noise_adapts_from_the_prior_to_the_receiver() {
    let poses = scene::take5_poses();
    for (sigma_deg, seed) in [(0.03, 21), (1.0, 22)] {
        let samples = scene::stream(
            &poses,
            circle,
            0.0,
            120 * 40,
            Noise {
                sigma_rad: f64::to_radians(sigma_deg),
                outlier_fraction: 0.0,
                drop_fraction: 0.02,
            },
            seed,
        );
        let mut tracker = EkfTracker::new(poses.clone(), &TrackerConfig::default()).unwrap();
        let nees = nees_after(&mut tracker, &samples, 10.0);
        let adapted = tracker.angle_std_deg();
        for (l, streams) in adapted.iter().take(2).enumerate() {
            for (a, &std) in streams.iter().enumerate() {
                let ratio = std / sigma_deg;
                assert!(
                    (0.7..1.4).contains(&ratio),
                    "{sigma_deg} deg receiver: lighthouse {l} axis {a} adapted to {std:.4} deg"
                );
            }
        }
        let mean = nees.iter().sum::<f64>() / nees.len() as f64;
        eprintln!(
            "{sigma_deg} deg: adapted {adapted:?}, mean NEES {mean:.2} over {}",
            nees.len()
        );
        assert!(nees.len() > 3000, "{}", nees.len());
        // Honest would be 3; the motion models' process noise is larger than this slow circle
        // needs, so the claim stays somewhat conservative (0.9 measured at 0.03 deg), but within
        // a factor of ~3, where the fixed prior is 50x off (the test below).
        assert!(
            (0.5..6.0).contains(&mean),
            "{sigma_deg} deg: mean NEES {mean}"
        );
    }
}

/// Without adaptation the same prior claims far too much on the good receiver (the filter
/// works, its covariance does not describe it): the adaptation is what the test above measures.
#[test]
fn without_adaptation_the_prior_misstates_a_good_receiver() {
    let poses = scene::take5_poses();
    let samples = scene::stream(
        &poses,
        circle,
        0.0,
        120 * 20,
        Noise {
            sigma_rad: 0.03f64.to_radians(),
            outlier_fraction: 0.0,
            drop_fraction: 0.02,
        },
        21,
    );
    let mut config = TrackerConfig::default();
    config.ekf.adapt_noise = false;
    let mut tracker = EkfTracker::new(poses, &config).unwrap();
    let nees = nees_after(&mut tracker, &samples, 10.0);
    let mean = nees.iter().sum::<f64>() / nees.len() as f64;
    assert!(mean < 0.2, "mean NEES {mean}");
    for std in tracker.angle_std_deg()[0] {
        assert!((std - PRIOR_ANGLE_STD_DEG).abs() < 1e-6, "{std}");
    }
}

/// Every measurement after initialisation gives a fix with a class: one lighthouse hidden
/// makes the range unobservable, and the class says so.
#[test]
fn every_fix_is_published_with_its_quality_class() {
    let poses = scene::take5_poses();
    let samples = scene::stream(&poses, circle, 0.0, 120 * 10, noise(0.0), 5);
    let mut tracker = EkfTracker::new(poses, &TrackerConfig::default()).unwrap();
    let (mut fixes, mut after_init, mut unobservable, mut good) = (0, 0, 0, 0);
    for s in &samples {
        let t = s.measurement.time_s;
        // Lighthouse B hidden from 4 s to 5 s.
        if (4.0..5.0).contains(&t) && s.measurement.lighthouse == 1 {
            continue;
        }
        let fix = tracker.update(&s.measurement);
        if tracker.state().is_some() {
            after_init += 1;
        }
        let Some(fix) = fix else { continue };
        fixes += 1;
        if (4.2..5.0).contains(&t) {
            assert_eq!(fix.quality, Quality::UnobservableRange, "at {t}");
            unobservable += 1;
        }
        if t > 6.0 && fix.quality == Quality::Good {
            good += 1;
        }
    }
    assert!(fixes + 2 >= after_init, "{fixes} fixes of {after_init}");
    assert!(unobservable > 40, "{unobservable}");
    assert!(good > 400, "{good}");
}

/// The noise estimate's fixed point: `E[ln clip(z^2, 1e-4, 9)]` for a unit normal `z`, by
/// Simpson's rule on `[0, 10]` (the tail beyond is clipped at ln 9 and weighs < 2e-23).
#[test]
fn the_log_noise_estimate_is_unbiased_for_gaussian_innovations() {
    let density = |z: f64| (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let f = |z: f64| 2.0 * (z * z).clamp(NIS_CLIP[0], NIS_CLIP[1]).ln() * density(z);
    // Split at the clip points (kinks) so each piece is smooth.
    let simpson = |a: f64, b: f64, n: usize| {
        let h = (b - a) / n as f64;
        let mut sum = f(a) + f(b);
        for k in 1..n {
            sum += f(a + h * k as f64) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        sum * h / 3.0
    };
    let z_low = NIS_CLIP[0].sqrt();
    let z_high = NIS_CLIP[1].sqrt();
    let mean =
        simpson(0.0, z_low, 1000) + simpson(z_low, z_high, 200_000) + simpson(z_high, 10.0, 20_000);
    assert!(
        (mean - MEAN_LN_CLIPPED_CHI2_1).abs() < 5e-4,
        "E[ln clip(chi2_1)] = {mean}"
    );
}

/// Issue 14: a receiver 17x better than the 0.5 deg prior is learned within 10 s of its
/// measurements (the residual-based update needed minutes: it can shrink the variance by at
/// most 1/64 per measurement).
#[test]
fn a_much_better_receiver_is_learned_within_seconds() {
    let poses = scene::take5_poses();
    let samples = scene::stream(
        &poses,
        circle,
        0.0,
        120 * 10,
        Noise {
            sigma_rad: 0.03f64.to_radians(),
            outlier_fraction: 0.0,
            drop_fraction: 0.02,
        },
        23,
    );
    let span = samples.last().unwrap().measurement.time_s - samples[0].measurement.time_s;
    assert!(span < 10.5, "{span} s of measurements");
    let mut tracker = EkfTracker::new(poses, &TrackerConfig::default()).unwrap();
    for s in &samples {
        tracker.update(&s.measurement);
    }
    for streams in tracker.angle_std_deg().iter().take(2) {
        for &std in streams {
            assert!(
                (0.6..1.6).contains(&(std / 0.03)),
                "{:?}",
                tracker.angle_std_deg()
            );
        }
    }
}

/// Issue 14: with a calibration that says the receiver's errors are white (its jitter equals
/// its residuals), the steady model's process noise comes down to the slow circle's, and the
/// covariance is then honest (NEES near 3, not the conservative ~1 of the fixed 0.1 m^2/s^3);
/// a calibration whose residuals are mostly slowly varying (take 5's: jitter a tenth of them)
/// leaves the motion model alone.
#[test]
fn a_white_calibration_lets_the_steady_model_learn_the_motion() {
    let poses = scene::take5_poses();
    let samples = scene::stream(
        &poses,
        circle,
        0.0,
        120 * 40,
        Noise {
            sigma_rad: 0.03f64.to_radians(),
            outlier_fraction: 0.0,
            drop_fraction: 0.02,
        },
        24,
    );
    let run = |floor: f64, jitter: f64| {
        let mut config = TrackerConfig::default();
        config.apply_file_noise(&[Some([floor; 2]), Some([floor; 2])]);
        config.apply_file_jitter(&[Some([jitter; 2]), Some([jitter; 2])]);
        let mut tracker = EkfTracker::new(poses.clone(), &config).unwrap();
        let nees = nees_after(&mut tracker, &samples, 10.0);
        let mean = nees.iter().sum::<f64>() / nees.len() as f64;
        (tracker.steady_process_scale(), mean)
    };
    let (white_scale, white_nees) = run(0.03, 0.03);
    let (slow_scale, slow_nees) = run(0.3, 0.03);
    eprintln!(
        "white: scale {white_scale:.3} NEES {white_nees:.2}; slow: scale {slow_scale:.3} NEES {slow_nees:.2}"
    );
    assert!(white_scale < 0.5, "{white_scale}");
    assert!((2.0..4.5).contains(&white_nees), "{white_nees}");
    assert_eq!(slow_scale, 1.0);
    // Without a calibration (the prior), the innovations' whiteness brings the steady model's
    // noise down instead (a gain too high for the slow circle makes consecutive innovations of
    // a stream correlate negatively); without it the angle noise estimate would sink below the
    // receiver's and the covariance would grow overconfident by the minute.
    let mut tracker = EkfTracker::new(poses.clone(), &TrackerConfig::default()).unwrap();
    let nees = nees_after(&mut tracker, &samples, 10.0);
    let prior_nees = nees.iter().sum::<f64>() / nees.len() as f64;
    let prior_scale = tracker.steady_process_scale();
    let noise = tracker.angle_std_deg();
    eprintln!("prior: scale {prior_scale:.3} NEES {prior_nees:.2} noise {noise:?}");
    assert!(prior_scale < 0.5, "{prior_scale}");
    assert!((2.0..4.5).contains(&prior_nees), "{prior_nees}");
    for streams in noise.iter().take(2) {
        for &std in streams {
            assert!((0.7..1.4).contains(&(std / 0.03)), "{noise:?}");
        }
    }
}

/// Issue 14: the same receiver without a calibration, its angle noise fixed at the true level,
/// and the steady model's process noise configured at the default 0.1, ten times more, or a
/// hundred times less (m^2/s^3): the whiteness test alone (the noise cannot move) brings the
/// first two down towards the same learned level, and leaves the third alone.
#[test]
fn the_innovations_whiteness_tells_a_gain_too_high_from_one_too_low() {
    let poses = scene::take5_poses();
    let samples = scene::stream(
        &poses,
        circle,
        0.0,
        120 * 30,
        Noise {
            sigma_rad: 0.03f64.to_radians(),
            outlier_fraction: 0.0,
            drop_fraction: 0.02,
        },
        25,
    );
    let run = |steady: f64| {
        let mut config = TrackerConfig::default();
        config.ekf.imm_accel_psd_m2_s3[0] = steady;
        config.ekf.angle_std_deg = Some([[0.03; 2]; crate::MAX_LIGHTHOUSES]);
        config.ekf.noise_bounds_deg = [0.0299, 0.0301];
        let mut tracker = EkfTracker::new(poses.clone(), &config).unwrap();
        for s in &samples {
            tracker.update(&s.measurement);
        }
        tracker.steady_process_scale() * steady
    };
    let from_high = run(1.0);
    let from_default = run(0.1);
    let from_low = run(0.001);
    eprintln!(
        "learned steady process noise: from 1.0 {from_high:.4}, from 0.1 {from_default:.4}, from 0.001 {from_low:.4}"
    );
    // From the default the scale settles inside its bounds; from ten times more it comes down
    // as far as they allow (1/30), on the same side of the default's settling point.
    assert!((0.003..0.03).contains(&from_default), "{from_default}");
    assert!(from_high < 1.0 / 30.0 * 1.05, "{from_high}");
    // A steady model already below the motion's needs is left where it is: the scale never
    // raises it above its configured noise.
    assert!(from_low >= 0.001 * 0.99, "{from_low}");
}
