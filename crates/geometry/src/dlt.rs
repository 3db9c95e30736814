//! DLT triangulation of one point from single sweep angles of N >= 2 lighthouses.
//!
//! Each angle contributes one row to the homogeneous system `A X = 0` (the seed paper's eq. 8;
//! Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., sec. 12.2): an azimuth angle with
//! image coordinate `x` gives `x p3^T - p1^T`, an elevation angle `y` gives `y p3^T - p2^T`,
//! where `p_i^T` are the rows of `P = R [I | -C]`. The point is the right singular vector of
//! the smallest singular value (the homogeneous method, as numpy's SVD reference does), so any
//! >= 3 rows from >= 2 lighthouses determine a point.
//!
//! [`triangulate2`] is the fixed-size path for the common case of two lighthouses with all four
//! angles: it finds the same null vector by inverse iteration on the 4x4 normal matrix
//! `A^T A` (no heap, no SVD) and falls back to [`triangulate`] when that does not converge.

use crate::camera::{LighthousePose, angle_to_image, image_to_angle, is_valid_angle};
use crate::{Axis, GeometryError, Result};
use nalgebra::{DMatrix, Matrix4, Point3, RowVector4, SVD, Vector3, Vector4};

/// Second-smallest over largest singular value below which the rows do not fix a unique point.
const RANK_TOLERANCE: f64 = 1e-10;
/// `|d1 x d2| / (|d1| |d2|)` below which two rays count as parallel.
const PARALLEL_TOLERANCE: f64 = 1e-9;
/// `|w| / |(x, y, z)|` of the homogeneous solution below which the point is at infinity.
const INFINITY_TOLERANCE: f64 = 1e-12;
/// Estimated remaining error (on the unit null vector) at which inverse iteration stops.
const ITERATION_TOLERANCE: f64 = 1e-14;
/// Inverse iterations before [`triangulate2`] gives up and uses the SVD path.
const MAX_ITERATIONS: usize = 40;

/// One sweep angle measured from one lighthouse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleObservation {
    /// Index of the lighthouse in the poses slice (0 = A, 1 = B, ...).
    pub lighthouse: usize,
    /// Which sweep measured it.
    pub axis: Axis,
    /// The angle in radians, seed convention (pi/2 = boresight).
    pub angle_rad: f64,
}

/// A triangulated point and how well the angles agree with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triangulation {
    /// The point in the world frame, metres.
    pub position: Point3<f64>,
    /// Smallest singular value of the DLT matrix `A` (= `|A v|` for the unit null vector `v`).
    pub algebraic_residual: f64,
    /// Closest distance between the two lighthouses' rays, metres: only when exactly two
    /// lighthouses each gave exactly one azimuth and one elevation angle.
    pub ray_distance_m: Option<f64>,
    /// RMS over all observations of (reprojected - measured) angle, degrees.
    pub reprojection_rms_deg: f64,
}

/// The DLT row of one angle of a lighthouse with projection rows `p`.
#[inline]
fn dlt_row(p: &nalgebra::Matrix3x4<f64>, axis: Axis, angle_rad: f64) -> RowVector4<f64> {
    let u = angle_to_image(angle_rad);
    p.row(2) * u - p.row(axis.index())
}

/// Triangulates one point from any >= 3 single angles of >= 2 lighthouses (homogeneous DLT).
///
/// Errors: an unknown lighthouse index, a non-finite angle or one outside (0, pi), too few rows
/// or lighthouses, rank-deficient rows or parallel rays, a solution at infinity or behind a
/// lighthouse that measured it. Never returns a NaN.
pub fn triangulate(poses: &[LighthousePose], obs: &[AngleObservation]) -> Result<Triangulation> {
    let mut lighthouses: Vec<usize> = Vec::with_capacity(obs.len());
    for (index, o) in obs.iter().enumerate() {
        if o.lighthouse >= poses.len() {
            return Err(GeometryError::UnknownLighthouse {
                index,
                lighthouse: o.lighthouse,
                poses: poses.len(),
            });
        }
        if !is_valid_angle(o.angle_rad) {
            return Err(GeometryError::InvalidAngle {
                index,
                angle_rad: o.angle_rad,
            });
        }
        if !lighthouses.contains(&o.lighthouse) {
            lighthouses.push(o.lighthouse);
        }
    }
    if obs.len() < 3 || lighthouses.len() < 2 {
        return Err(GeometryError::TooFewObservations {
            rows: obs.len(),
            lighthouses: lighthouses.len(),
            min_rows: 3,
        });
    }
    let ray_distance_m = two_ray_distance(poses, obs, &lighthouses)?;

    // Pad to 4 rows so the SVD always yields the full 4x4 V.
    let n_rows = obs.len().max(4);
    let mut a = DMatrix::<f64>::zeros(n_rows, 4);
    for (i, o) in obs.iter().enumerate() {
        let p = poses[o.lighthouse].projection_matrix();
        a.set_row(i, &dlt_row(&p, o.axis, o.angle_rad));
    }
    let svd = SVD::new(a, false, true);
    let v_t = svd
        .v_t
        .ok_or(GeometryError::SolverFailed("SVD gave no V"))?;
    let s = &svd.singular_values; // sorted descending, length 4
    if !(s[0] > 0.0) || !(s[2] > RANK_TOLERANCE * s[0]) {
        return Err(GeometryError::Degenerate(
            "the angle rows do not fix a unique point",
        ));
    }
    let v = Vector4::from_iterator(v_t.row(3).iter().copied());
    finish(
        v,
        s[3],
        ray_distance_m,
        obs.iter()
            .map(|o| (&poses[o.lighthouse], o.lighthouse, o.axis, o.angle_rad)),
    )
}

/// Ray distance for the two-lighthouse, one-azimuth-one-elevation-each case; `None` otherwise.
fn two_ray_distance(
    poses: &[LighthousePose],
    obs: &[AngleObservation],
    lighthouses: &[usize],
) -> Result<Option<f64>> {
    if lighthouses.len() != 2 || obs.len() != 4 {
        return Ok(None);
    }
    let mut image = [[f64::NAN; 2]; 2];
    for o in obs {
        let k = usize::from(o.lighthouse == lighthouses[1]);
        if !image[k][o.axis.index()].is_nan() {
            return Ok(None); // the same angle twice: no pair of rays
        }
        image[k][o.axis.index()] = angle_to_image(o.angle_rad);
    }
    let (a, b) = (&poses[lighthouses[0]], &poses[lighthouses[1]]);
    ray_distance(a, b, image[0][0], image[0][1], image[1][0], image[1][1]).map(Some)
}

/// Closest distance between the rays of lighthouse `a` through image point `(xa, ya)` and of
/// `b` through `(xb, yb)`; an error if the rays are parallel.
#[inline]
fn ray_distance(
    a: &LighthousePose,
    b: &LighthousePose,
    xa: f64,
    ya: f64,
    xb: f64,
    yb: f64,
) -> Result<f64> {
    let da = a.direction_to_world(&Vector3::new(xa, ya, 1.0));
    let db = b.direction_to_world(&Vector3::new(xb, yb, 1.0));
    let n = da.cross(&db);
    let n_norm = n.norm();
    if !(n_norm > PARALLEL_TOLERANCE * da.norm() * db.norm()) {
        return Err(GeometryError::Degenerate("the two rays are parallel"));
    }
    Ok(((b.center_world_m() - a.center_world_m()).dot(&n) / n_norm).abs())
}

/// Dehomogenises the null vector, checks it is in front of every lighthouse that measured it,
/// and computes the reprojection RMS.
#[inline]
fn finish<'a>(
    v: Vector4<f64>,
    algebraic_residual: f64,
    ray_distance_m: Option<f64>,
    obs: impl Iterator<Item = (&'a LighthousePose, usize, Axis, f64)>,
) -> Result<Triangulation> {
    let xyz = v.xyz();
    if !(v.w.abs() > INFINITY_TOLERANCE * xyz.norm()) {
        return Err(GeometryError::AtInfinity);
    }
    let position = Point3::from(xyz / v.w);
    if !position.iter().all(|c| c.is_finite()) || !algebraic_residual.is_finite() {
        return Err(GeometryError::NonFinite);
    }
    let mut sum_sq = 0.0;
    let mut n = 0usize;
    for (pose, index, axis, angle) in obs {
        let p = pose.to_lighthouse(&position).0;
        if !(p.z > 0.0) {
            return Err(GeometryError::BehindLighthouse { lighthouse: index });
        }
        let predicted = image_to_angle(p[axis.index()] / p.z);
        let e = predicted - angle;
        sum_sq += e * e;
        n += 1;
    }
    let reprojection_rms_deg = (sum_sq / n.max(1) as f64).sqrt().to_degrees();
    Ok(Triangulation {
        position,
        algebraic_residual,
        ray_distance_m,
        reprojection_rms_deg,
    })
}

/// Fast path: triangulates from two lighthouses with all four angles
/// `[az_a, el_a, az_b, el_b]` (radians), giving the same answer as [`triangulate`] (to about
/// 1e-12 m; tested to 1e-9 m) without heap allocation.
///
/// The null vector of the 4x4 DLT matrix is found by inverse iteration on `A^T A + d I`
/// (`d` = 1e-14 of its trace, so it is invertible when the angles are exact); the iteration stops
/// when its estimated remaining error is below 1e-14. Rare slow convergence (near-degenerate
/// geometry) falls back to [`triangulate`], so the errors are those of [`triangulate`].
pub fn triangulate2(
    a: &LighthousePose,
    b: &LighthousePose,
    angles: &[f64; 4],
) -> Result<Triangulation> {
    for (index, &angle_rad) in angles.iter().enumerate() {
        if !is_valid_angle(angle_rad) {
            return Err(GeometryError::InvalidAngle { index, angle_rad });
        }
    }
    let u = angles.map(angle_to_image);
    let ray_distance_m = ray_distance(a, b, u[0], u[1], u[2], u[3])?;
    let pa = a.projection_matrix();
    let pb = b.projection_matrix();
    let rows = [
        pa.row(2) * u[0] - pa.row(0),
        pa.row(2) * u[1] - pa.row(1),
        pb.row(2) * u[2] - pb.row(0),
        pb.row(2) * u[3] - pb.row(1),
    ];
    let mut m = Matrix4::<f64>::zeros();
    for r in &rows {
        m += r.transpose() * r;
    }
    let fallback = || {
        let obs = [
            AngleObservation {
                lighthouse: 0,
                axis: Axis::Azimuth,
                angle_rad: angles[0],
            },
            AngleObservation {
                lighthouse: 0,
                axis: Axis::Elevation,
                angle_rad: angles[1],
            },
            AngleObservation {
                lighthouse: 1,
                axis: Axis::Azimuth,
                angle_rad: angles[2],
            },
            AngleObservation {
                lighthouse: 1,
                axis: Axis::Elevation,
                angle_rad: angles[3],
            },
        ];
        triangulate(&[*a, *b], &obs)
    };
    let shift = m.trace() * 1e-14;
    let Some(m_inv) = (m + Matrix4::identity() * shift).try_inverse() else {
        return fallback();
    };
    // Start from m_inv * e4 (one iteration already done).
    let mut v: Vector4<f64> = m_inv.column(3).into_owned();
    let norm = v.norm();
    if !(norm > 0.0) || !norm.is_finite() {
        return fallback();
    }
    v /= norm;
    let mut previous_change = f64::INFINITY;
    let mut converged = false;
    for _ in 0..MAX_ITERATIONS {
        let mut w = m_inv * v;
        w /= w.norm();
        let change = (w - v).amax();
        v = w;
        // Geometric convergence at ratio rho: remaining error ~ change * rho / (1 - rho).
        let rho = change / previous_change;
        if change < ITERATION_TOLERANCE * 0.01
            || (previous_change.is_finite()
                && rho < 0.5
                && change * rho / (1.0 - rho) < ITERATION_TOLERANCE)
        {
            converged = true;
            break;
        }
        previous_change = change;
    }
    if !converged || !v.iter().all(|c| c.is_finite()) {
        return fallback();
    }
    // |A v| from the rows themselves: sqrt(v^T M v) loses half the digits near zero.
    let residual = rows.iter().map(|r| (r * v)[0].powi(2)).sum::<f64>().sqrt();
    let obs = [
        (a, 0, Axis::Azimuth, angles[0]),
        (a, 0, Axis::Elevation, angles[1]),
        (b, 1, Axis::Azimuth, angles[2]),
        (b, 1, Axis::Elevation, angles[3]),
    ];
    finish(v, residual, Some(ray_distance_m), obs.into_iter())
}

#[cfg(test)]
mod tests {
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
            let general = triangulate(&poses, &obs);
            let fast = triangulate2(&poses[0], &poses[1], &angles);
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
        println!("worst fast-vs-general difference: {worst:e} m");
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
        let o: Vec<_> = [
            (0, Axis::Azimuth),
            (0, Axis::Elevation),
            (1, Axis::Azimuth),
            (1, Axis::Elevation),
        ]
        .iter()
        .zip(same)
        .map(|(&(lighthouse, axis), angle_rad)| AngleObservation {
            lighthouse,
            axis,
            angle_rad,
        })
        .collect();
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
        let o: Vec<_> = [
            (0, Axis::Azimuth),
            (0, Axis::Elevation),
            (1, Axis::Azimuth),
            (1, Axis::Elevation),
        ]
        .iter()
        .zip(ang)
        .map(|(&(lighthouse, axis), angle_rad)| AngleObservation {
            lighthouse,
            axis,
            angle_rad,
        })
        .collect();
        assert!(matches!(
            triangulate(&[a, b], &o),
            Err(GeometryError::BehindLighthouse { .. })
        ));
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
        }
    }
}
