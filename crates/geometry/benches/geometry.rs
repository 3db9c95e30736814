//! Benchmarks: a two-lighthouse fix (the previous iterative path `old_*`, the closed-form
//! `triangulate2*` and `PreparedPair`), N-lighthouse DLT, one PnP calibration, the factory
//! calibration's `distort` and `correct`. Run with
//! `cargo bench -p lighthouse-geometry`; divan prints the medians.

use divan::black_box;
use lighthouse_geometry::pnp::{Correspondence, PnpConfig, calibrate};
use lighthouse_geometry::{
    AngleObservation, Axis, FactoryCalibration, LighthousePose, PreparedPair, angle_to_image,
    angle_to_image_fast, project, triangulate, triangulate2, triangulate2_image,
    triangulate2_image_iterative,
};
use nalgebra::{Matrix3, Point3, Vector3};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use rand_distr::{Distribution, Normal};

fn main() {
    divan::main();
}

fn look_at(c: Point3<f64>, target: Point3<f64>) -> LighthousePose {
    let z = (target - c).normalize();
    let x = Vector3::z().cross(&z).normalize();
    let y = z.cross(&x);
    LighthousePose::new(
        Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]),
        c,
    )
    .unwrap()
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

#[divan::bench]
fn fix_two_lighthouses_fast(bencher: divan::Bencher) {
    let poses = poses(2);
    let sets: Vec<[f64; 4]> = observations(&poses)
        .iter()
        .map(|o| {
            [
                o[0].angle_rad,
                o[1].angle_rad,
                o[2].angle_rad,
                o[3].angle_rad,
            ]
        })
        .collect();
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        triangulate2(
            black_box(&poses[0]),
            black_box(&poses[1]),
            black_box(&sets[i]),
        )
    });
}

/// The same fix from image-plane coordinates (a tracker converting each angle once on arrival).
#[divan::bench]
fn fix_two_lighthouses_image(bencher: divan::Bencher) {
    let poses = poses(2);
    let sets: Vec<[f64; 4]> = observations(&poses)
        .iter()
        .map(|o| {
            [
                o[0].angle_rad,
                o[1].angle_rad,
                o[2].angle_rad,
                o[3].angle_rad,
            ]
            .map(angle_to_image)
        })
        .collect();
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        triangulate2_image(
            black_box(&poses[0]),
            black_box(&poses[1]),
            black_box(&sets[i]),
        )
    });
}

/// The 1024 angle sets `[az_a, el_a, az_b, el_b]` of two lighthouses.
fn angle_sets(poses: &[LighthousePose]) -> Vec<[f64; 4]> {
    observations(poses)
        .iter()
        .map(|o| core::array::from_fn(|k| o[k].angle_rad))
        .collect()
}

/// Baseline: the previous `triangulate2` (library `tan` per angle, iterative Newton).
#[divan::bench]
fn old_fix_two_lighthouses(bencher: divan::Bencher) {
    let poses = poses(2);
    let sets = angle_sets(&poses);
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        let image = black_box(&sets[i]).map(angle_to_image);
        triangulate2_image_iterative(black_box(&poses[0]), black_box(&poses[1]), &image)
    });
}

/// Baseline: the previous `triangulate2_image` (iterative Newton, 3x3 solve per step).
#[divan::bench]
fn old_fix_two_lighthouses_image(bencher: divan::Bencher) {
    let poses = poses(2);
    let sets: Vec<[f64; 4]> = angle_sets(&poses)
        .iter()
        .map(|a| a.map(angle_to_image))
        .collect();
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        triangulate2_image_iterative(
            black_box(&poses[0]),
            black_box(&poses[1]),
            black_box(&sets[i]),
        )
    });
}

/// `PreparedPair` from angles: fix and quality figures.
#[divan::bench]
fn prepared_fix(bencher: divan::Bencher) {
    let poses = poses(2);
    let pair = PreparedPair::new(&poses[0], &poses[1]);
    let sets = angle_sets(&poses);
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        black_box(&pair).triangulate(black_box(&sets[i]))
    });
}

/// `PreparedPair` from image coordinates: fix and quality figures.
#[divan::bench]
fn prepared_fix_image(bencher: divan::Bencher) {
    let poses = poses(2);
    let pair = PreparedPair::new(&poses[0], &poses[1]);
    let sets: Vec<[f64; 4]> = angle_sets(&poses)
        .iter()
        .map(|a| a.map(angle_to_image))
        .collect();
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        black_box(&pair).triangulate_image(black_box(&sets[i]))
    });
}

/// `PreparedPair` from angles, position only.
#[divan::bench]
fn prepared_position(bencher: divan::Bencher) {
    let poses = poses(2);
    let pair = PreparedPair::new(&poses[0], &poses[1]);
    let sets = angle_sets(&poses);
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        black_box(&pair).position(black_box(&sets[i]))
    });
}

/// `PreparedPair` from image coordinates, position only.
#[divan::bench]
fn prepared_position_image(bencher: divan::Bencher) {
    let poses = poses(2);
    let pair = PreparedPair::new(&poses[0], &poses[1]);
    let sets: Vec<[f64; 4]> = angle_sets(&poses)
        .iter()
        .map(|a| a.map(angle_to_image))
        .collect();
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        black_box(&pair).position_image(black_box(&sets[i]))
    });
}

/// Four angles to image coordinates with the library `tan`.
#[divan::bench]
fn image_from_angles_libm(bencher: divan::Bencher) {
    let sets = angle_sets(&poses(2));
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        black_box(&sets[i]).map(angle_to_image)
    });
}

/// Four angles to image coordinates with `angle_to_image_fast`.
#[divan::bench]
fn image_from_angles_fast(bencher: divan::Bencher) {
    let sets = angle_sets(&poses(2));
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        black_box(&sets[i]).map(angle_to_image_fast)
    });
}

#[divan::bench(args = [2, 3, 4])]
fn dlt_n_lighthouses(bencher: divan::Bencher, n: usize) {
    let poses = poses(n);
    let sets = observations(&poses);
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) & 1023;
        triangulate(black_box(&poses), black_box(&sets[i]))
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
    let pairs = distorted_pairs(&c);
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) % pairs.len();
        black_box(&c).correct(black_box(pairs[i]))
    });
}

#[divan::bench]
fn factory_distort_with_jacobian(bencher: divan::Bencher) {
    let c = factory_calibration();
    let pairs = distorted_pairs(&c);
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) % pairs.len();
        black_box(&c).distort_with_jacobian(black_box(pairs[i]))
    });
}
