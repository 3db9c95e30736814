//! Benchmarks: one EKF update (single angle: predict, gate, Huber-weighted correction) and one
//! latest-tracker update (store + two-lighthouse DLT), per call in steady state, each also with
//! the stations' factory calibrations set (EKF: distorted prediction; latest: pairwise
//! correction: the `true` case of each), plus one clock estimator event. Run with
//! `cargo bench -p lighthouse-track`; divan prints the medians.

use divan::{Bencher, black_box};
use lighthouse_geometry::{FactoryCalibration, LighthousePose, project};
use lighthouse_track::clock::ClockEstimator;
use lighthouse_track::{Axis, EkfTracker, LatestTracker, Measurement, Tracker, TrackerConfig};
use nalgebra::{Point3, Vector3};
use rand::{SeedableRng, rngs::SmallRng};
use rand_distr::{Distribution, Normal};

fn main() {
    divan::main();
}

fn look_at(c: Point3<f64>, target: Point3<f64>) -> LighthousePose {
    LighthousePose::looking_at(c, target, Vector3::z()).unwrap()
}

/// Two lighthouses 0.54 m apart, 1.2 m above the working volume (the take 5 geometry).
fn poses() -> Vec<LighthousePose> {
    let target = Point3::new(0.55, 1.0, 0.35);
    vec![
        look_at(Point3::new(0.27, 1.0, 1.58), target),
        look_at(Point3::new(0.81, 0.98, 1.59), target),
    ]
}

/// Realistic factory calibrations of the two stations (libsurvive's plotted OOTX magnitudes).
fn calibrations() -> [FactoryCalibration; 2] {
    lighthouse_geometry::EXAMPLE_CALIBRATIONS
}

/// 4096 slots of measurements (A az, A el, B az, B el, ...) of a mote circling slowly, with
/// 0.1 deg noise, measured by stations with the factory calibrations `calibrations` (`None`:
/// ideal); the stream repeats with time shifted by its length.
fn stream_from(
    poses: &[LighthousePose],
    calibrations: Option<&[FactoryCalibration; 2]>,
) -> Vec<Measurement> {
    let mut rng = SmallRng::seed_from_u64(7);
    let noise = Normal::new(0.0, 0.1f64.to_radians()).unwrap();
    (0..4096)
        .map(|slot| {
            let t = slot as f64 / 120.0;
            let w = std::f64::consts::TAU / 4.0;
            let p = Point3::new(0.55 + 0.1 * (w * t).cos(), 1.0 + 0.1 * (w * t).sin(), 0.35);
            let lighthouse = (slot % 4) / 2;
            let axis = if slot % 2 == 0 {
                Axis::Azimuth
            } else {
                Axis::Elevation
            };
            let (az, el) = project(&poses[lighthouse], &p).unwrap();
            let angle = match calibrations {
                Some(c) => c[lighthouse].distort_axis(axis, [az, el]),
                None if axis == Axis::Azimuth => az,
                None => el,
            };
            Measurement {
                lighthouse,
                axis,
                angle_rad: angle + noise.sample(&mut rng),
                time_s: t,
            }
        })
        .collect()
}

/// Feeds the tracker one measurement per iteration, in time order, after a warm-up; with
/// `calibrated`, the stations have (and the tracker knows) [`calibrations`].
fn bench_tracker(bencher: Bencher, mut tracker: impl Tracker, calibrated: bool) {
    let cals = calibrations();
    let measurements = stream_from(&poses(), calibrated.then_some(&cals));
    if calibrated {
        for (i, c) in cals.iter().enumerate() {
            tracker.set_factory_calibration(i, Some(*c));
        }
    }
    let measurements = &measurements[..];
    let period = measurements.len() as f64 / 120.0;
    let warm = measurements
        .iter()
        .map(|m| tracker.update(m))
        .filter(Option::is_some)
        .count();
    assert!(
        warm > measurements.len() * 9 / 10,
        "the tracker must be tracking: {warm} fixes"
    );
    let mut i = measurements.len();
    bencher.bench_local(move || {
        let mut m = measurements[i % measurements.len()];
        m.time_s += (i / measurements.len()) as f64 * period;
        i += 1;
        black_box(tracker.update(black_box(&m)))
    });
}

/// The default config with the angle noise set to the stream's 0.1 deg.
fn config() -> TrackerConfig {
    let mut config = TrackerConfig::default();
    config.ekf.angle_std_deg = Some([[0.1; 2]; lighthouse_track::MAX_LIGHTHOUSES]);
    config
}

/// `calibrated`: with the stations' factory calibrations (the EKF predicts distorted angles).
#[divan::bench(args = [false, true])]
fn ekf_update(bencher: Bencher, calibrated: bool) {
    bench_tracker(
        bencher,
        EkfTracker::new(poses(), &config()).unwrap(),
        calibrated,
    );
}

/// `ekf_update` with a calibration that says the receiver's errors are white (the poses file's
/// noise and jitter equal): the steady model's process noise adapts too.
#[divan::bench]
fn ekf_update_white_calibration(bencher: Bencher) {
    let mut config = TrackerConfig::default();
    config.apply_file_noise(&[Some([0.1; 2]), Some([0.1; 2])]);
    config.apply_file_jitter(&[Some([0.1; 2]), Some([0.1; 2])]);
    let tracker = EkfTracker::new(poses(), &config).unwrap();
    assert!(tracker.adaptation().unwrap().steady_process_scale.is_some());
    bench_tracker(bencher, tracker, false);
}

/// The baseline of `ekf_update` in the same run: one motion model (the IMM off), no noise
/// adaptation (the update before issue 14).
#[divan::bench]
fn ekf_update_one_model_fixed_noise(bencher: Bencher) {
    let mut config = config();
    config.ekf.interacting_models = false;
    config.ekf.adapt_noise = false;
    bench_tracker(bencher, EkfTracker::new(poses(), &config).unwrap(), false);
}

/// `calibrated`: with the stations' factory calibrations (pairwise correction before the DLT).
#[divan::bench(args = [false, true])]
fn latest_update(bencher: Bencher, calibrated: bool) {
    bench_tracker(
        bencher,
        LatestTracker::new(poses(), &config()).unwrap(),
        calibrated,
    );
}

#[divan::bench]
fn clock_observe_sync(bencher: Bencher) {
    // 10.82 MHz mote, lighthouse A sweeping slots 0, 1 and B (417 us later) slots 2, 3.
    let events: Vec<(usize, u32)> = (0..4096u64)
        .map(|slot| {
            let lighthouse = ((slot % 4) / 2) as usize;
            let t = slot as f64 / 120.0 + if lighthouse == 1 { 417e-6 } else { 0.0 };
            (lighthouse, (t * 10.82e6) as u64 as u32)
        })
        .collect();
    let mut clock = ClockEstimator::new(10e6);
    for &(l, ticks) in &events {
        clock.observe_sync(l, ticks);
    }
    let span = (events.len() as f64 / 120.0 * 10.82e6) as u64;
    let mut i = events.len();
    bencher.bench_local(move || {
        let (l, ticks) = events[i % events.len()];
        let shifted = ticks.wrapping_add(((i / events.len()) as u64 * span) as u32);
        i += 1;
        black_box(clock.observe_sync(l, black_box(shifted)))
    });
}
