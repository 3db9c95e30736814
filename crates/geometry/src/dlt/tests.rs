//! Tests of the DLT triangulation against the SVD reference on seeded synthetic scenes.

use super::*;
use crate::camera::project;
use crate::testutil::{look_at, random_point, scene};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use rand_distr::{Distribution, Normal};

/// Noise-free triangulation must be exact to this (metres).
const EXACT_M: f64 = 1e-9;

fn observe(poses: &[LighthousePose], x: &Point3<f64>) -> Vec<AngleObservation> {
    let mut obs = Vec::new();
    for (i, pose) in poses.iter().enumerate() {
        let (az, el) = project(pose, x).unwrap();
        obs.push(AngleObservation {
            lighthouse: i,
            axis: Axis::Azimuth,
            angle_rad: az,
        });
        obs.push(AngleObservation {
            lighthouse: i,
            axis: Axis::Elevation,
            angle_rad: el,
        });
    }
    obs
}

#[test]
fn exact_without_noise_for_2_3_4_lighthouses() {
    let mut rng = SmallRng::seed_from_u64(1);
    for n in [2, 3, 4] {
        for _ in 0..200 {
            let poses = scene(&mut rng, n);
            let x = random_point(&mut rng);
            let t = triangulate(&poses, &observe(&poses, &x)).unwrap();
            assert!(
                (t.position - x).norm() < EXACT_M,
                "n={n}: {} vs {x}",
                t.position
            );
            assert!(t.reprojection_rms_deg < 1e-9);
            assert!(t.algebraic_residual < 1e-9);
            assert_eq!(t.ray_distance_m.is_some(), n == 2);
            if let Some(d) = t.ray_distance_m {
                assert!(d < EXACT_M);
            }
        }
    }
}

#[test]
fn any_three_rows_from_two_lighthouses_are_exact() {
    let mut rng = SmallRng::seed_from_u64(7);
    let mut solved = 0;
    let trials = 500;
    for _ in 0..trials {
        let n = rng.random_range(2..=4);
        let poses = scene(&mut rng, n);
        let x = random_point(&mut rng);
        let all = observe(&poses, &x);
        // A random subset of >= 3 rows that spans >= 2 lighthouses.
        let subset: Vec<_> = loop {
            let s: Vec<_> = all
                .iter()
                .copied()
                .filter(|_| rng.random_bool(0.6))
                .collect();
            let first = s.first().map(|o| o.lighthouse);
            if s.len() >= 3 && s.iter().any(|o| Some(o.lighthouse) != first) {
                break s;
            }
        };
        match triangulate(&poses, &subset) {
            Ok(t) => {
                assert!(
                    (t.position - x).norm() < EXACT_M,
                    "{subset:?} {} {x} {:?}",
                    t.position,
                    triangulate_svd(&poses, &subset)
                );
                solved += 1;
            }
            Err(e) => assert!(matches!(e, GeometryError::Degenerate(_)), "{e:?}"),
        }
    }
    // Generic positions: every subset determines the point.
    assert_eq!(solved, trials);
}

#[test]
fn general_path_never_nan_on_random_input() {
    let mut rng = SmallRng::seed_from_u64(8);
    let poses = scene(&mut rng, 3);
    for _ in 0..2000 {
        let k = rng.random_range(0..8);
        let obs: Vec<_> = (0..k)
            .map(|_| AngleObservation {
                lighthouse: rng.random_range(0..3),
                axis: if rng.random_bool(0.5) {
                    Axis::Azimuth
                } else {
                    Axis::Elevation
                },
                angle_rad: rng.random_range(-0.2..3.4),
            })
            .collect();
        if let Ok(t) = triangulate(&poses, &obs) {
            assert!(t.position.iter().all(|c| c.is_finite()));
            assert!(t.reprojection_rms_deg.is_finite() && t.algebraic_residual.is_finite());
        }
    }
}

#[test]
fn three_rows_suffice() {
    let mut rng = SmallRng::seed_from_u64(2);
    let poses = scene(&mut rng, 2);
    let x = random_point(&mut rng);
    let mut obs = observe(&poses, &x);
    obs.remove(3); // drop B elevation
    let t = triangulate(&poses, &obs).unwrap();
    assert!((t.position - x).norm() < EXACT_M);
    assert_eq!(t.ray_distance_m, None);
}

#[test]
fn fast_path_matches_general_path() {
    let mut rng = SmallRng::seed_from_u64(3);
    let noise = Normal::new(0.0, 0.5f64.to_radians()).unwrap();
    let mut worst: f64 = 0.0;
    let mut fallbacks = 0;
    for trial in 0..2000 {
        let poses = scene(&mut rng, 2);
        let x = random_point(&mut rng);
        let mut obs = observe(&poses, &x);
        // Half the trials noise-free, half with 0.5 deg noise and an occasional 10 deg outlier.
        if trial % 2 == 1 {
            for o in &mut obs {
                o.angle_rad += noise.sample(&mut rng);
            }
            if trial % 10 == 1 {
                obs[trial % 4].angle_rad += 10f64.to_radians();
            }
        }
        let angles = [
            obs[0].angle_rad,
            obs[1].angle_rad,
            obs[2].angle_rad,
            obs[3].angle_rad,
        ];
        // The reference is the SVD; both Newton paths must agree with it.
        let general = triangulate_svd(&poses, &obs);
        let fast = triangulate2(&poses[0], &poses[1], &angles);
        match (&general, &triangulate(&poses, &obs)) {
            (Ok(g), Ok(n)) => assert!((g.position - n.position).norm() < EXACT_M),
            (Err(g), Err(n)) => assert_eq!(g, n),
            (g, n) => panic!("trial {trial}: svd {g:?} vs triangulate {n:?}"),
        }
        if newton2(&poses[0], &poses[1], &angles.map(angle_to_image)).is_none() {
            fallbacks += 1;
        }
        match (general, fast) {
            (Ok(g), Ok(f)) => {
                let d = (g.position - f.position).norm();
                worst = worst.max(d);
                assert!(d < EXACT_M, "trial {trial}: {d}");
                assert!((g.reprojection_rms_deg - f.reprojection_rms_deg).abs() < 1e-6);
                assert!((g.algebraic_residual - f.algebraic_residual).abs() < 1e-9);
                assert!((g.ray_distance_m.unwrap() - f.ray_distance_m.unwrap()).abs() < 1e-12);
                if trial % 2 == 0 {
                    assert!((f.position - x).norm() < EXACT_M);
                }
            }
            (Err(g), Err(f)) => assert_eq!(g, f),
            (g, f) => panic!("trial {trial}: general {g:?} vs fast {f:?}"),
        }
    }
    println!("worst fast-vs-general difference: {worst:e} m, {fallbacks} fallbacks to the SVD");
    // The fast path must really be the one answering.
    assert!(fallbacks <= 20, "{fallbacks} of 2000 fell back");
}

#[test]
fn newton_matches_svd_for_3_and_4_lighthouses() {
    let mut rng = SmallRng::seed_from_u64(9);
    let noise = Normal::new(0.0, 0.5f64.to_radians()).unwrap();
    let mut worst: f64 = 0.0;
    for trial in 0..1000 {
        let n = 3 + trial % 2;
        let poses = scene(&mut rng, n);
        let x = random_point(&mut rng);
        let mut obs = observe(&poses, &x);
        for o in &mut obs {
            o.angle_rad += noise.sample(&mut rng);
        }
        if trial % 5 == 0 {
            let k = trial % obs.len();
            obs[k].angle_rad += 12f64.to_radians();
        }
        let rows: Vec<_> = obs
            .iter()
            .map(|o| {
                let p = &poses[o.lighthouse];
                split_row(
                    p.rotation_world_to_lighthouse(),
                    p.center_world_m(),
                    angle_to_image(o.angle_rad),
                    o.axis.index(),
                )
            })
            .collect();
        assert!(
            newton_null_vector(&normal_equations(&rows)).is_some(),
            "trial {trial} fell back"
        );
        let (g, t) = (
            triangulate_svd(&poses, &obs).unwrap(),
            triangulate(&poses, &obs).unwrap(),
        );
        let d = (g.position - t.position).norm();
        worst = worst.max(d);
        assert!(d < EXACT_M, "trial {trial}: {d}");
        assert!((g.algebraic_residual - t.algebraic_residual).abs() < 1e-9);
        assert!((g.reprojection_rms_deg - t.reprojection_rms_deg).abs() < 1e-6);
    }
    println!("worst Newton-vs-SVD difference (3, 4 lighthouses): {worst:e} m");
}

#[test]
fn noise_gives_small_error_and_residuals() {
    let mut rng = SmallRng::seed_from_u64(4);
    let noise = Normal::new(0.0, 0.1f64.to_radians()).unwrap();
    let poses = scene(&mut rng, 3);
    let x = random_point(&mut rng);
    let mut obs = observe(&poses, &x);
    for o in &mut obs {
        o.angle_rad += noise.sample(&mut rng);
    }
    let t = triangulate(&poses, &obs).unwrap();
    assert!((t.position - x).norm() < 0.02);
    assert!(t.reprojection_rms_deg > 1e-4 && t.reprojection_rms_deg < 0.5);
    assert!(t.algebraic_residual > 0.0);
}

#[test]
fn degenerate_inputs_are_errors() {
    let mut rng = SmallRng::seed_from_u64(5);
    let poses = scene(&mut rng, 2);
    let x = random_point(&mut rng);
    let obs = observe(&poses, &x);
    let angles = [
        obs[0].angle_rad,
        obs[1].angle_rad,
        obs[2].angle_rad,
        obs[3].angle_rad,
    ];

    // Too few rows / lighthouses.
    assert!(matches!(
        triangulate(&poses, &obs[..2]),
        Err(GeometryError::TooFewObservations { .. })
    ));
    assert!(matches!(
        triangulate(&poses, &[]),
        Err(GeometryError::TooFewObservations { .. })
    ));
    let one_lh = [obs[0], obs[1], obs[0]];
    assert!(matches!(
        triangulate(&poses, &one_lh),
        Err(GeometryError::TooFewObservations { .. })
    ));

    // NaN, infinite, out of range angles.
    for bad in [
        f64::NAN,
        f64::INFINITY,
        0.0,
        -0.5,
        std::f64::consts::PI,
        4.0,
    ] {
        let mut o = obs.clone();
        o[2].angle_rad = bad;
        assert!(matches!(
            triangulate(&poses, &o),
            Err(GeometryError::InvalidAngle { index: 2, .. })
        ));
        let mut a = angles;
        a[2] = bad;
        assert!(matches!(
            triangulate2(&poses[0], &poses[1], &a),
            Err(GeometryError::InvalidAngle { index: 2, .. })
        ));
    }

    // Unknown lighthouse.
    let mut o = obs.clone();
    o[3].lighthouse = 7;
    assert!(matches!(
        triangulate(&poses, &o),
        Err(GeometryError::UnknownLighthouse { .. })
    ));

    // Parallel rays: two lighthouses with the same orientation, both looking at infinity
    // along the same direction (identical image points).
    let r = *poses[0].rotation_world_to_lighthouse();
    let a = LighthousePose::new(r, Point3::new(0.0, 0.0, 2.0)).unwrap();
    let b = LighthousePose::new(r, Point3::new(0.5, 0.0, 2.0)).unwrap();
    let same = [1.7, 1.4, 1.7, 1.4];
    assert!(matches!(
        triangulate2(&a, &b, &same),
        Err(GeometryError::Degenerate(_))
    ));
    let o = pair_observations(&same);
    assert!(triangulate(&[a, b], &o).is_err());
    // With only three rows the parallel-ray check does not apply, the SVD still refuses.
    assert!(triangulate(&[a, b], &o[..3]).is_err());

    // A point behind both lighthouses: mirror the angles (rays point away from each
    // other's intersection). Lighthouses facing each other see a point between them.
    let a = look_at(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0), 0.0);
    let b = look_at(Point3::new(0.0, 1.0, 0.0), Point3::new(1.0, 1.0, 0.0), 0.0);
    // A point at x = -1 (behind both) projects through the centres with the same lines.
    let behind = Point3::new(-1.0, 0.5, 0.2);
    let pa = a.to_lighthouse(&behind).0;
    let pb = b.to_lighthouse(&behind).0;
    let ang = [
        image_to_angle(pa.x / pa.z),
        image_to_angle(pa.y / pa.z),
        image_to_angle(pb.x / pb.z),
        image_to_angle(pb.y / pb.z),
    ];
    assert!(matches!(
        triangulate2(&a, &b, &ang),
        Err(GeometryError::BehindLighthouse { .. })
    ));
    let o = pair_observations(&ang);
    assert!(matches!(
        triangulate(&[a, b], &o),
        Err(GeometryError::BehindLighthouse { .. })
    ));
}

#[test]
fn closed_form_matches_svd_on_seeded_noisy_scenes() {
    let mut rng = SmallRng::seed_from_u64(12);
    let mut worst: f64 = 0.0;
    let (mut general, mut small_noise) = (0, 0);
    for trial in 0..3000 {
        let poses = scene(&mut rng, 2);
        let x = random_point(&mut rng);
        let mut obs = observe(&poses, &x);
        // 0.2 deg and 0.5 deg noise, every tenth trial with a 5-15 deg outlier.
        let sigma = if trial % 2 == 0 { 0.2 } else { 0.5 };
        let noise = Normal::new(0.0, f64::to_radians(sigma)).unwrap();
        for o in &mut obs {
            o.angle_rad += noise.sample(&mut rng);
        }
        let outlier = trial % 10 == 3;
        if outlier {
            obs[trial % 4].angle_rad += rng.random_range(5f64..15.0).to_radians();
        }
        let angles: [f64; 4] = core::array::from_fn(|i| obs[i].angle_rad);
        let image = angles.map(angle_to_image);
        if !outlier {
            small_noise += 1;
            let (pa, pb) = (projection_rows(&poses[0]), projection_rows(&poses[1]));
            general += usize::from(closed_form_general(&pa, &pb, &image).is_some());
        }
        let svd = triangulate_svd(&poses, &obs);
        let results = [
            triangulate2_image(&poses[0], &poses[1], &image),
            triangulate2(&poses[0], &poses[1], &angles),
        ];
        match &svd {
            Ok(g) => {
                for f in &results {
                    let f = f.as_ref().unwrap();
                    let d = (g.position - f.position).norm();
                    worst = worst.max(d);
                    assert!(d < EXACT_M, "trial {trial}: {d}");
                    assert!((g.reprojection_rms_deg - f.reprojection_rms_deg).abs() < 1e-6);
                    assert!((g.algebraic_residual - f.algebraic_residual).abs() < 1e-9);
                    let (gd, fd) = (g.ray_distance_m.unwrap(), f.ray_distance_m.unwrap());
                    assert!((gd - fd).abs() < 1e-12);
                }
            }
            Err(g) => {
                for f in &results {
                    assert_eq!(f.as_ref().unwrap_err(), g, "trial {trial}");
                }
            }
        }
    }
    println!(
        "worst closed-form-vs-SVD difference: {worst:e} m; closed form answered {general} of \
         {small_noise} fixes without outliers"
    );
    // The closed form must really be the path answering ordinary fixes.
    assert!(
        general * 100 >= small_noise * 95,
        "{general} of {small_noise}"
    );
}

#[test]
fn closed_form_is_exact_without_noise_and_keeps_the_errors() {
    let mut rng = SmallRng::seed_from_u64(13);
    for _ in 0..500 {
        let poses = scene(&mut rng, 2);
        let x = random_point(&mut rng);
        let obs = observe(&poses, &x);
        let angles: [f64; 4] = core::array::from_fn(|i| obs[i].angle_rad);
        let (pa, pb) = (projection_rows(&poses[0]), projection_rows(&poses[1]));
        assert!(closed_form_general(&pa, &pb, &angles.map(angle_to_image)).is_some());
        let t = triangulate2(&poses[0], &poses[1], &angles).unwrap();
        assert!((t.position - x).norm() < EXACT_M);
        assert!(t.reprojection_rms_deg < 1e-9 && t.algebraic_residual < 1e-9);
        assert!(t.ray_distance_m.unwrap() < EXACT_M);
        let mut bad = angles;
        bad[1] = f64::NAN;
        assert!(matches!(
            triangulate2(&poses[0], &poses[1], &bad),
            Err(GeometryError::InvalidAngle { index: 1, .. })
        ));
        assert_eq!(
            triangulate2_image(&poses[0], &poses[1], &[0.1, f64::INFINITY, 0.0, 0.0]),
            Err(GeometryError::NonFinite)
        );
    }
    // Parallel rays and a point behind both lighthouses, as in degenerate_inputs_are_errors.
    let r = *scene(&mut rng, 1)[0].rotation_world_to_lighthouse();
    let a = LighthousePose::new(r, Point3::new(0.0, 0.0, 2.0)).unwrap();
    let b = LighthousePose::new(r, Point3::new(0.5, 0.0, 2.0)).unwrap();
    let same = [1.7, 1.4, 1.7, 1.4];
    assert!(matches!(
        triangulate2(&a, &b, &same),
        Err(GeometryError::Degenerate(_))
    ));
    assert!(matches!(
        triangulate2_image(&a, &b, &same.map(angle_to_image)),
        Err(GeometryError::Degenerate(_))
    ));
    let a = look_at(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0), 0.0);
    let b = look_at(Point3::new(0.0, 1.0, 0.0), Point3::new(1.0, 1.0, 0.0), 0.0);
    let behind = Point3::new(-1.0, 0.5, 0.2);
    let (pa, pb) = (a.to_lighthouse(&behind).0, b.to_lighthouse(&behind).0);
    let image = [pa.x / pa.z, pa.y / pa.z, pb.x / pb.z, pb.y / pb.z];
    assert!(matches!(
        triangulate2_image(&a, &b, &image),
        Err(GeometryError::BehindLighthouse { .. })
    ));
    assert_eq!(
        triangulate2_image(&a, &b, &image).map(|t| t.position),
        iterative2(&a, &b, &image).map(|t| t.position)
    );
}

#[test]
fn never_nan_on_random_angles() {
    let mut rng = SmallRng::seed_from_u64(6);
    let poses = scene(&mut rng, 2);
    for _ in 0..5000 {
        let angles: [f64; 4] = core::array::from_fn(|_| rng.random_range(-0.5..3.7));
        if let Ok(t) = triangulate2(&poses[0], &poses[1], &angles) {
            assert!(t.position.iter().all(|c| c.is_finite()));
            assert!(t.reprojection_rms_deg.is_finite() && t.algebraic_residual.is_finite());
        }
        let image = angles.map(angle_to_image);
        let closed_form = triangulate2_image(&poses[0], &poses[1], &image);
        assert_eq!(
            closed_form.is_ok(),
            iterative2(&poses[0], &poses[1], &image).is_ok()
        );
        if let Ok(t) = closed_form {
            assert!(t.position.iter().all(|c| c.is_finite()));
        }
    }
}
