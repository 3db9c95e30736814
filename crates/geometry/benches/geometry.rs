//! Benchmarks: a two-lighthouse fix (`triangulate2`, `triangulate2_image`), N-lighthouse DLT,
//! one PnP calibration, the factory calibration's `distort` and `correct`. Run with
//! `cargo bench -p lighthouse-geometry`; divan prints the medians.

use divan::black_box;
use lighthouse_geometry::pnp::{Correspondence, PnpConfig, calibrate};
use lighthouse_geometry::{
    AngleObservation, Axis, FactoryCalibration, LighthousePose, angle_to_image, project,
    triangulate, triangulate2, triangulate2_image,
};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use rand_distr::{Distribution, Normal};

fn main() {
    divan::main();
}

/// Runs `f` on the inputs in turn, one per iteration.
fn cycle<T, R>(bencher: divan::Bencher, inputs: &[T], f: impl Fn(&T) -> R) {
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) % inputs.len();
        f(black_box(&inputs[i]))
    });
}

fn look_at(c: Point3<f64>, target: Point3<f64>) -> LighthousePose {
    LighthousePose::looking_at(c, target, Vector3::z()).unwrap()
}

/// Lighthouses about 1.2 m around and 1 m above the working volume, like the seed setup.
fn poses(n: usize) -> Vec<LighthousePose> {
    let target = Point3::new(0.5, 1.0, 0.7);
    (0..n)
        .map(|i| {
            let phi = i as f64 * std::f64::consts::TAU / n as f64;
            look_at(
                Point3::new(0.5 + 1.2 * phi.cos(), 1.0 + 1.2 * phi.sin(), 1.6),
                target,
            )
        })
        .collect()
}

/// 1024 noisy observation sets (0.2 deg) of random points.
fn observations(poses: &[LighthousePose]) -> Vec<Vec<AngleObservation>> {
    let mut rng = SmallRng::seed_from_u64(7);
    let noise = Normal::new(0.0, 0.2f64.to_radians()).unwrap();
    (0..1024)
        .map(|_| {
            let x = Point3::new(
                rng.random_range(0.0..1.0),
                rng.random_range(0.5..1.5),
                rng.random_range(0.3..1.1),
            );
            poses
                .iter()
                .enumerate()
                .flat_map(|(i, p)| {
                    let (az, el) = project(p, &x).unwrap();
                    [(Axis::Azimuth, az), (Axis::Elevation, el)].map(|(axis, a)| AngleObservation {
                        lighthouse: i,
                        axis,
                        angle_rad: a + noise.sample(&mut rng),
                    })
                })
                .collect()
        })
        .collect()
}

/// The 1024 angle sets `[az_a, el_a, az_b, el_b]` of two lighthouses.
fn angle_sets(poses: &[LighthousePose]) -> Vec<[f64; 4]> {
    observations(poses)
        .iter()
        .map(|o| core::array::from_fn(|k| o[k].angle_rad))
        .collect()
}

#[divan::bench]
fn fix_two_lighthouses_fast(bencher: divan::Bencher) {
    let poses = poses(2);
    cycle(bencher, &angle_sets(&poses), |angles| {
        triangulate2(black_box(&poses[0]), black_box(&poses[1]), angles)
    });
}

/// The same fix from image-plane coordinates (a tracker converting each angle once on arrival).
#[divan::bench]
fn fix_two_lighthouses_image(bencher: divan::Bencher) {
    let poses = poses(2);
    let sets: Vec<[f64; 4]> = angle_sets(&poses)
        .iter()
        .map(|a| a.map(angle_to_image))
        .collect();
    cycle(bencher, &sets, |image| {
        triangulate2_image(black_box(&poses[0]), black_box(&poses[1]), image)
    });
}

/// Four angles to image coordinates with the library `tan`.
#[divan::bench]
fn image_from_angles(bencher: divan::Bencher) {
    cycle(bencher, &angle_sets(&poses(2)), |angles| {
        angles.map(angle_to_image)
    });
}

#[divan::bench(args = [2, 3, 4])]
fn dlt_n_lighthouses(bencher: divan::Bencher, n: usize) {
    let poses = poses(n);
    cycle(bencher, &observations(&poses), |obs| {
        triangulate(black_box(&poses), obs)
    });
}

/// One calibration: 1000 single angles, 0.2 deg noise, 20 % outliers.
#[divan::bench(sample_count = 20)]
fn calibrate_one_lighthouse(bencher: divan::Bencher) {
    let truth = poses(2)[0];
    let mut rng = SmallRng::seed_from_u64(9);
    let noise = Normal::new(0.0, 0.2f64.to_radians()).unwrap();
    let corr: Vec<Correspondence> = (0..1000)
        .map(|i| {
            let world = Point3::new(
                rng.random_range(0.0..1.0),
                rng.random_range(0.5..1.5),
                rng.random_range(0.3..1.1),
            );
            let (az, el) = project(&truth, &world).unwrap();
            let (axis, mut a) = if i % 2 == 0 {
                (Axis::Azimuth, az)
            } else {
                (Axis::Elevation, el)
            };
            a += noise.sample(&mut rng);
            if rng.random_bool(0.2) {
                a = (a + rng.random_range(10f64..30.0).to_radians()).min(3.1);
            }
            Correspondence {
                world,
                axis,
                angle_rad: a,
            }
        })
        .collect();
    let config = PnpConfig {
        inlier_threshold_deg: 1.0,
        ..PnpConfig::default()
    };
    bencher.bench_local(|| calibrate(black_box(&corr), black_box(&config)).unwrap());
}

/// A realistic v1 station calibration.
fn factory_calibration() -> FactoryCalibration {
    lighthouse_geometry::EXAMPLE_CALIBRATIONS[0]
}

/// 1024 measured angle pairs over +-60 degrees.
fn distorted_pairs(c: &FactoryCalibration) -> Vec<[f64; 2]> {
    let mut rng = SmallRng::seed_from_u64(11);
    (0..1024)
        .map(|_| {
            let h = std::f64::consts::FRAC_PI_2;
            c.distort([
                h + rng.random_range(-1.0..1.0),
                h + rng.random_range(-1.0..1.0),
            ])
        })
        .collect()
}

#[divan::bench]
fn factory_correct(bencher: divan::Bencher) {
    let c = factory_calibration();
    cycle(bencher, &distorted_pairs(&c), |pair| {
        black_box(&c).correct(*pair)
    });
}

#[divan::bench]
fn factory_distort_with_jacobian(bencher: divan::Bencher) {
    let c = factory_calibration();
    cycle(bencher, &distorted_pairs(&c), |pair| {
        black_box(&c).distort_with_jacobian(*pair)
    });
}
