//! DLT triangulation of one point from single sweep angles of N >= 2 lighthouses.
//!
//! Each angle contributes one row to the homogeneous system `A X = 0` (the seed paper's eq. 8;
//! Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., sec. 12.2): an azimuth angle with
//! image coordinate `x` gives `x p3^T - p1^T`, an elevation angle `y` gives `y p3^T - p2^T`,
//! where `p_i^T` are the rows of `P = R [I | -C]`. The point is the right singular vector of
//! the smallest singular value (the homogeneous method, as numpy's SVD reference does), so any
//! >= 3 rows from >= 2 lighthouses determine a point.
//!
//! The same null vector is found without an SVD from the 4x4 normal matrix `A^T A` by Newton's
//! method on its smallest eigenvalue (3x3 adjugate solves on the stack); the SVD is the fallback
//! whenever that system is ill-conditioned (condition > 1e4) or Newton does not converge, and
//! the tests check both against the SVD to 1e-9 m. [`triangulate2`] / [`triangulate2_image`]
//! are the fixed-size entry points for the common case of two lighthouses with all four angles;
//! [`PreparedPair`] keeps the per-pair constants for repeated fixes and solves the 4x4
//! eigenproblem in closed form (one 3x3 inverse, a series in the eigenvalue, one scalar Newton
//! step), with the iterative path as its fallback.

use crate::camera::{LighthousePose, angle_to_image, image_to_angle, is_valid_angle};
use crate::{Axis, GeometryError, Result};
use core::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use nalgebra::{DMatrix, Point3, RowVector4, SVD, Vector3, Vector4};

/// Second-smallest over largest singular value below which the rows do not fix a unique point.
const RANK_TOLERANCE: f64 = 1e-10;
/// `|d1 x d2| / (|d1| |d2|)` below which two rays count as parallel.
const PARALLEL_TOLERANCE: f64 = 1e-9;
/// `|w| / |(x, y, z)|` of the homogeneous solution below which the point is at infinity.
const INFINITY_TOLERANCE: f64 = 1e-12;
/// Largest condition number of `B - l I` the Newton path accepts (errors ~ 1e-16 times it).
const MAX_NORMAL_CONDITION: f64 = 1e4;
/// Newton iterations before [`triangulate2_image`] gives up and uses the SVD path.
const MAX_ITERATIONS: usize = 12;
/// Bound on the error (metres) left when the iteration stops and applies its last step
/// linearly (see [`newton_null_vector`]).
const NEWTON_ERROR_M: f64 = 1e-13;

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
/// lighthouse that measured it. Never returns a NaN. Up to 16 rows are solved without heap
/// allocation (Newton, see the module doc), more by the SVD.
pub fn triangulate(poses: &[LighthousePose], obs: &[AngleObservation]) -> Result<Triangulation> {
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
    }
    let several_lighthouses = obs.iter().any(|o| o.lighthouse != obs[0].lighthouse);
    if obs.len() < 3 || !several_lighthouses {
        return Err(GeometryError::TooFewObservations {
            rows: obs.len(),
            lighthouses: usize::from(!obs.is_empty()),
            min_rows: 3,
        });
    }
    let ray_distance_m = two_ray_distance(poses, obs)?;
    if obs.len() <= MAX_NEWTON_ROWS {
        // Rows (v, w) of A on the stack; the Newton solve of the normal equations.
        let mut rows = [([0.0; 3], 0.0); MAX_NEWTON_ROWS];
        for (row, o) in rows.iter_mut().zip(obs) {
            let pose = &poses[o.lighthouse];
            *row = split_row(
                pose.rotation_world_to_lighthouse(),
                pose.center_world_m(),
                angle_to_image(o.angle_rad),
                o.axis.index(),
            );
        }
        let rows = &rows[..obs.len()];
        if let Some(x) = newton_null_vector(&normal_equations(rows)) {
            let v = Vector4::new(x[0], x[1], x[2], 1.0);
            return finish(
                v / v.norm(),
                row_residual(rows, &x),
                ray_distance_m,
                obs.iter()
                    .map(|o| (&poses[o.lighthouse], o.lighthouse, o.axis, o.angle_rad)),
            );
        }
    }
    svd_solve(poses, obs, ray_distance_m)
}

/// Rows above which [`triangulate`] goes straight to the SVD.
const MAX_NEWTON_ROWS: usize = 16;

/// The reference solve: right singular vector of the smallest singular value of `A`.
fn svd_solve(
    poses: &[LighthousePose],
    obs: &[AngleObservation],
    ray_distance_m: Option<f64>,
) -> Result<Triangulation> {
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

/// [`triangulate`] by the SVD only (the reference the Newton paths are tested against).
#[cfg(test)]
pub(crate) fn triangulate_svd(
    poses: &[LighthousePose],
    obs: &[AngleObservation],
) -> Result<Triangulation> {
    let ray_distance_m = two_ray_distance(poses, obs)?;
    svd_solve(poses, obs, ray_distance_m)
}

/// One DLT row split as `(v, w)`: `v . X + w = 0`, `v = u R_2 - R_k`, `w = -v . C`.
#[inline]
fn split_row(r: &nalgebra::Matrix3<f64>, c: &Point3<f64>, u: f64, k: usize) -> ([f64; 3], f64) {
    let v = [
        u * r[(2, 0)] - r[(k, 0)],
        u * r[(2, 1)] - r[(k, 1)],
        u * r[(2, 2)] - r[(k, 2)],
    ];
    let w = -(v[0] * c.x + v[1] * c.y + v[2] * c.z);
    (v, w)
}

/// `A^T A = [[B, g], [g^T, c]]` of split rows: B's six distinct entries
/// `(b00, b01, b02, b11, b12, b22)`, `g` and `c`.
#[derive(Clone, Copy)]
struct Normal {
    b: [f64; 6],
    g: [f64; 3],
    c: f64,
}

#[inline]
fn normal_equations(rows: &[([f64; 3], f64)]) -> Normal {
    let mut n = Normal {
        b: [0.0; 6],
        g: [0.0; 3],
        c: 0.0,
    };
    for (v, w) in rows {
        n.b[0] += v[0] * v[0];
        n.b[1] += v[0] * v[1];
        n.b[2] += v[0] * v[2];
        n.b[3] += v[1] * v[1];
        n.b[4] += v[1] * v[2];
        n.b[5] += v[2] * v[2];
        n.g[0] += v[0] * w;
        n.g[1] += v[1] * w;
        n.g[2] += v[2] * w;
        n.c += w * w;
    }
    n
}

/// `|A v|` for the unit `v` along `(x, 1)`, from the rows (not from `v^T A^T A v`, which loses
/// half the digits near zero).
#[inline]
fn row_residual(rows: &[([f64; 3], f64)], x: &[f64; 3]) -> f64 {
    let x2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    let r2: f64 = rows
        .iter()
        .map(|(v, w)| {
            let r = v[0] * x[0] + v[1] * x[1] + v[2] * x[2] + w;
            r * r
        })
        .sum();
    (r2 / (1.0 + x2)).sqrt()
}

/// The point `X` whose `(X, 1)` is the eigenvector of the smallest eigenvalue of `A^T A`.
///
/// That eigenvector satisfies `(B - l I) X = -g` and `l = c + g . X`. Newton's method on
/// `f(l) = c + g . X(l) - l` (`f' = -(1 + |X|^2)`, concave below B's smallest eigenvalue) from
/// `l = 0` (the inhomogeneous least-squares point) converges in 1-3 steps of a 3x3 adjugate
/// solve. `None` (use the SVD) if `B - l I` stops being positive definite or it does not
/// converge.
#[inline]
fn newton_null_vector(n: &Normal) -> Option<[f64; 3]> {
    let [b00, b01, b02, b11, b12, b22] = n.b;
    let [g0, g1, g2] = n.g;
    let c = n.c;
    let mut lambda = 0.0;
    for _ in 0..MAX_ITERATIONS {
        // Adjugate of the symmetric S = B - l I; its leading minors s00, c22, det must be > 0.
        let (s00, s11, s22) = (b00 - lambda, b11 - lambda, b22 - lambda);
        let c00 = s11 * s22 - b12 * b12;
        let c01 = b02 * b12 - b01 * s22;
        let c02 = b01 * b12 - b02 * s11;
        let c11 = s00 * s22 - b02 * b02;
        let c12 = b01 * b02 - s00 * b12;
        let c22 = s00 * s11 - b01 * b01;
        let det = s00 * c00 + b01 * c01 + b02 * c02;
        if !(s00 > 0.0 && c22 > 0.0 && det > 0.0) {
            return None;
        }
        // Normal equations square the condition number: leave ill-conditioned systems to the
        // SVD. Frobenius condition |S| |adj S| / det.
        let s_f2 = s00 * s00 + s11 * s11 + s22 * s22 + 2.0 * (b01 * b01 + b02 * b02 + b12 * b12);
        let adj_f2 = c00 * c00 + c11 * c11 + c22 * c22 + 2.0 * (c01 * c01 + c02 * c02 + c12 * c12);
        if !(s_f2 * adj_f2 < MAX_NORMAL_CONDITION * MAX_NORMAL_CONDITION * det * det) {
            return None;
        }
        let inv_det = 1.0 / det;
        let solve = |v: [f64; 3]| {
            [
                (c00 * v[0] + c01 * v[1] + c02 * v[2]) * inv_det,
                (c01 * v[0] + c11 * v[1] + c12 * v[2]) * inv_det,
                (c02 * v[0] + c12 * v[1] + c22 * v[2]) * inv_det,
            ]
        };
        let s = solve([g0, g1, g2]);
        let x = [-s[0], -s[1], -s[2]];
        let x2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        let f = c + g0 * x[0] + g1 * x[1] + g2 * x[2] - lambda;
        let step = f / (1.0 + x2);
        // dX/dl = S^-1 X: the first-order move of X with this step. Once it is small the
        // remaining (second-order) error is negligible and the step is applied linearly.
        let d = solve(x);
        let corr = [d[0] * step, d[1] * step, d[2] * step];
        lambda += step;
        let corr2 = corr[0] * corr[0] + corr[1] * corr[1] + corr[2] * corr[2];
        if !(corr2.is_finite() && lambda.is_finite()) {
            return None;
        }
        // Applying the step linearly leaves |X''| step^2 / 2 = |S^-2 X| step^2
        // <= |S^-1| |step| |corr| (plus Newton's own O(step^2) error in l, of the same size);
        // |S^-1| <= |adj S|_F / det. Compared squared.
        if adj_f2 * step * step * corr2 < NEWTON_ERROR_M * NEWTON_ERROR_M * det * det {
            return Some([x[0] + corr[0], x[1] + corr[1], x[2] + corr[2]]);
        }
    }
    None
}

/// Ray distance for the two-lighthouse, one-azimuth-one-elevation-each case; `None` otherwise.
fn two_ray_distance(poses: &[LighthousePose], obs: &[AngleObservation]) -> Result<Option<f64>> {
    if obs.len() != 4 {
        return Ok(None);
    }
    let first = obs[0].lighthouse;
    let Some(second) = obs.iter().map(|o| o.lighthouse).find(|&l| l != first) else {
        return Ok(None);
    };
    let lighthouses = [first, second];
    let mut image = [[f64::NAN; 2]; 2];
    for o in obs {
        if o.lighthouse != first && o.lighthouse != second {
            return Ok(None); // three lighthouses
        }
        let k = usize::from(o.lighthouse == second);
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
    let n2 = n.norm_squared();
    // Squared comparison: one square root instead of three.
    if !(n2 > PARALLEL_TOLERANCE * PARALLEL_TOLERANCE * da.norm_squared() * db.norm_squared()) {
        return Err(GeometryError::Degenerate("the two rays are parallel"));
    }
    Ok(((b.center_world_m() - a.center_world_m()).dot(&n) / n2.sqrt()).abs())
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
/// `[az_a, el_a, az_b, el_b]` (radians), giving the same answer as [`triangulate`] (tested to
/// 1e-9 m against the SVD, typically 1e-13 m) without heap allocation. Lighthouse index 0 is
/// `a`, 1 is `b`.
///
/// The closed form of [`PreparedPair`] in the world frame (no preparation, a few more
/// operations per fix); a caller with fixed poses is faster keeping a [`PreparedPair`] and
/// calling [`PreparedPair::triangulate`] (or [`PreparedPair::position`] without the quality
/// figures). Converts the angles with [`angle_to_image_fast`].
pub fn triangulate2(
    a: &LighthousePose,
    b: &LighthousePose,
    angles: &[f64; 4],
) -> Result<Triangulation> {
    triangulate2_image(a, b, &validated_image(angles)?)
}

/// Fast path on image-plane coordinates `[x_a, y_a, x_b, y_b]` (`tan(angle - pi/2)`): the same
/// answer as [`triangulate`] on the corresponding angles (see [`PreparedPair`]).
pub fn triangulate2_image(
    a: &LighthousePose,
    b: &LighthousePose,
    image: &[f64; 4],
) -> Result<Triangulation> {
    // The closed form of PreparedPair in the world frame (no rotation to prepare).
    let (pa, pb) = (projection_rows(a), projection_rows(b));
    let Some(x) = closed_form_general(&pa, &pb, image) else {
        return triangulate2_image_iterative(a, b, image);
    };
    let [xa, ya, xb, yb] = *image;
    let n = cross(&ray(&pa, xa, ya), &ray(&pb, xb, yb));
    let (p, q) = (apply_rows(&pa, &x), apply_rows(&pb, &x));
    for (lighthouse, depth) in [p[2], q[2]].into_iter().enumerate() {
        if !(depth > 0.0) {
            return Err(GeometryError::BehindLighthouse { lighthouse });
        }
    }
    let (ca, cb) = (a.center_world_m(), b.center_world_m());
    let baseline = [cb.x - ca.x, cb.y - ca.y, cb.z - ca.z];
    let position = Point3::new(x[0], x[1], x[2]);
    Ok(figures(image, &x, &p, &q, &n, &baseline, position))
}

/// The previous two-lighthouse path (before [`PreparedPair`]): Newton's method on the smallest
/// eigenvalue with one 3x3 adjugate solve per iteration, then [`triangulate`] (SVD) if that
/// does not converge. Same answer and errors as [`triangulate2_image`]; kept as the fallback of
/// the closed-form path, as a cross-check and as the benchmark baseline.
///
/// With `A^T A = [[B, b], [b^T, c]]` (B 3x3), the DLT's null vector `(X, 1)` for the smallest
/// eigenvalue `l` satisfies `(B - l I) X = -b` and `l = c + b.X`. Newton's method on
/// `f(l) = c + b.X(l) - l` (`f' = -(1 + |X|^2)`, concave below B's smallest eigenvalue) from
/// `l = 0` (the inhomogeneous least-squares point) converges in 2-3 steps of a 3x3 solve.
pub fn triangulate2_image_iterative(
    a: &LighthousePose,
    b: &LighthousePose,
    image: &[f64; 4],
) -> Result<Triangulation> {
    match newton2(a, b, image) {
        Some(result) => result,
        None => {
            let angles = image.map(image_to_angle);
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
        }
    }
}

/// The Newton path of [`triangulate2_image_iterative`]; `None` when it must fall back to the
/// SVD.
#[inline]
fn newton2(
    a: &LighthousePose,
    b: &LighthousePose,
    image: &[f64; 4],
) -> Option<Result<Triangulation>> {
    let [xa, ya, xb, yb] = *image;
    if !(xa.is_finite() && ya.is_finite() && xb.is_finite() && yb.is_finite()) {
        return Some(Err(GeometryError::NonFinite));
    }
    let ra = a.rotation_world_to_lighthouse();
    let rb = b.rotation_world_to_lighthouse();
    let ca = a.center_world_m();
    let cb = b.center_world_m();

    // Rays (world): d = R^T (x, y, 1). Closest distance |(Cb - Ca) . n| / |n|, n = da x db.
    let ray = |r: &nalgebra::Matrix3<f64>, x: f64, y: f64| {
        [
            x * r[(0, 0)] + y * r[(1, 0)] + r[(2, 0)],
            x * r[(0, 1)] + y * r[(1, 1)] + r[(2, 1)],
            x * r[(0, 2)] + y * r[(1, 2)] + r[(2, 2)],
        ]
    };
    let da = ray(ra, xa, ya);
    let db = ray(rb, xb, yb);
    let n = cross(&da, &db);
    let n2 = dot3(&n, &n);
    if !(n2 > PARALLEL_TOLERANCE * PARALLEL_TOLERANCE * dot3(&da, &da) * dot3(&db, &db)) {
        return Some(Err(GeometryError::Degenerate("the two rays are parallel")));
    }
    let baseline = [cb.x - ca.x, cb.y - ca.y, cb.z - ca.z];
    let ray_distance_m = (dot3(&baseline, &n) / n2.sqrt()).abs();

    let rows = [
        split_row(ra, ca, xa, 0),
        split_row(ra, ca, ya, 1),
        split_row(rb, cb, xb, 0),
        split_row(rb, cb, yb, 1),
    ];
    let x = newton_null_vector(&normal_equations(&rows))?;
    let algebraic_residual = row_residual(&rows, &x);
    // Reprojection: p = R (X - C) per lighthouse.
    let mut sum_sq = 0.0;
    for (k, (r, cen)) in [(ra, ca), (rb, cb)].into_iter().enumerate() {
        let q = [x[0] - cen.x, x[1] - cen.y, x[2] - cen.z];
        let p = |i: usize| r[(i, 0)] * q[0] + r[(i, 1)] * q[1] + r[(i, 2)] * q[2];
        let pz = p(2);
        if !(pz > 0.0) {
            return Some(Err(GeometryError::BehindLighthouse { lighthouse: k }));
        }
        let inv_z = 1.0 / pz;
        let e_az = atan_difference(p(0) * inv_z, image[2 * k]);
        let e_el = atan_difference(p(1) * inv_z, image[2 * k + 1]);
        sum_sq += e_az * e_az + e_el * e_el;
    }
    Some(Ok(Triangulation {
        position: Point3::new(x[0], x[1], x[2]),
        algebraic_residual,
        ray_distance_m: Some(ray_distance_m),
        reprojection_rms_deg: (sum_sq * 0.25).sqrt().to_degrees(),
    }))
}

#[inline(always)]
fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `atan(p) - atan(m)`, exactly `atan2(p - m, 1 + p m)`.
#[inline]
fn atan_difference(p: f64, m: f64) -> f64 {
    atan_ratio(p - m, 1.0 + p * m)
}

/// `atan2(num, den)`; for the usual small ratios (`den > 0`, `|num| < 0.1 den`) an odd
/// polynomial of `num / den` (truncation below 1e-12 rad) instead of the library call.
#[inline(always)]
fn atan_ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 && num.abs() < 0.1 * den {
        let t = num / den;
        let t2 = t * t;
        t * (1.0 - t2 * (1.0 / 3.0 - t2 * (1.0 / 5.0 - t2 * (1.0 / 7.0 - t2 * (1.0 / 9.0)))))
    } else {
        num.atan2(den)
    }
}

/// `atan2(num, den)^2`; for the usual small ratios (`den > 0`, `|num| < 0.1 den`) the series
/// `atan(t)^2 = t^2 (1 - 2/3 t^2 + 23/45 t^4 - 44/105 t^6 + ...)` in `t^2 = num^2 / den^2`
/// (relative truncation below 4e-9 there) instead of the library call.
#[inline(always)]
fn atan_ratio_squared(num: f64, den: f64) -> f64 {
    if den > 0.0 && num.abs() < 0.1 * den {
        let t2 = (num * num) / (den * den);
        let t4 = t2 * t2;
        t2 * ((1.0 - (2.0 / 3.0) * t2) + t4 * (23.0 / 45.0 - (44.0 / 105.0) * t2))
    } else {
        let e = num.atan2(den);
        e * e
    }
}

/// [`angle_to_image`] (`tan(angle - pi/2)`) without the library `tan`, for angles in (0, pi):
/// relative error below 2e-15 (tested against `tan`), branch-free, one division.
///
/// `|u| <= pi/4` uses the [7/8] convergent of Lambert's continued fraction
/// `tan z = z / (1 - z^2 / (3 - z^2 / (5 - ...)))` (truncation error below 5e-16 relative on
/// that interval, integer coefficients computed exactly); larger `|u|` uses
/// `tan u = 1 / tan(pi/2 - |u|)` with `pi/2` to two doubles. Outside (0, pi) the result is
/// meaningless (callers validate with [`is_valid_angle`] first).
#[inline]
pub fn angle_to_image_fast(angle_rad: f64) -> f64 {
    /// `pi/2 - FRAC_PI_2`.
    const PI_2_LO: f64 = 6.123_233_995_736_766e-17;
    let u = angle_rad - FRAC_PI_2;
    let a = u.abs();
    let reflect = a > FRAC_PI_4;
    // Exact subtraction (Sterbenz) for a in [pi/4, pi/2], then the low part of pi/2.
    let z = if reflect {
        (FRAC_PI_2 - a) + PI_2_LO
    } else {
        a
    };
    let w = z * z;
    // Estrin's scheme: a shorter dependency chain than Horner's.
    let w2 = w * w;
    let num = z * ((2_027_025.0 - 270_270.0 * w) + w2 * (6_930.0 - 36.0 * w));
    let den = (2_027_025.0 - 945_945.0 * w) + w2 * ((51_975.0 - 630.0 * w) + w2);
    let (n, d) = if reflect { (den, num) } else { (num, den) };
    (n / d).copysign(u)
}

/// Largest accepted `l |B^-1|` (`l` the smallest eigenvalue of `A^T A`, `B` its leading 3x3
/// block) of the closed-form path of [`PreparedPair`]; above it the iterative path answers.
const MAX_FAST_RATIO: f64 = 0.25;
/// Bound on the error (metres) the closed-form path of [`PreparedPair`] accepts (see
/// [`closed_form_point`]); 100x below the 1e-9 m the tests demand.
const FAST_ERROR_M: f64 = 1e-11;

/// Two lighthouses prepared for repeated fixes from all four angles: both projection matrices
/// expressed in lighthouse a's orientation, computed once from the poses.
///
/// The DLT is solved in the frame `X' = R_a X` (a rotation about the world origin: the DLT
/// matrix becomes `A diag(R_a^T, 1)`, an orthogonal change of variables, so its singular
/// vectors and the answer are exactly those of the world-frame SVD). There `P_a = [I | t_a]`,
/// so lighthouse a's two rows are `(-1, 0, x_a, x_a t_a2 - t_a0)` and
/// `(0, -1, y_a, y_a t_a2 - t_a1)`, and only b's rows are dense.
///
/// A fix builds the 10 distinct entries of the 4x4 normal matrix `A^T A = [[B, g], [g^T, c]]`
/// and finds its smallest eigenvector `(X, 1)` in closed form: the eigenvalue `l` from the
/// series of the secular equation `c - l + g.X(l) = 0`, `X(l) = -(B - l I)^-1 g`, whose
/// coefficients are dot products of `X0 = -B^-1 g` and `X1 = B^-1 X0` (one adjugate of B),
/// then `X = X(l)` from its series in `l` (`closed_form_point` in the source has the
/// derivation). For the small `l` of real fixes (`l |B^-1|` below about 1e-3 at sub-degree
/// noise) the error is about `(l |B^-1|)^4 |X|`, and a bound of that is checked on every fix: anything larger (outliers of many degrees), an
/// ill-conditioned `B` (condition > 1e4) or a `B` that is not positive definite goes to
/// [`triangulate2_image_iterative`] (Newton with a 3x3 solve per step, then the SVD), so the
/// answer and the errors are always those of [`triangulate`], to 1e-9 m (tested).
///
/// The quality figures reuse the reprojected point: the algebraic residual comes from the row
/// residuals `x p_2.X - p_0.X`, the reprojection error from `atan2` of the same residual over
/// `p_2.X + x p_0.X` (a polynomial for small errors), the ray distance from one cross product.
/// [`PreparedPair::position`] skips all three (the error checks stay).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreparedPair {
    a: LighthousePose,
    b: LighthousePose,
    /// Rows of `R_a`: `X = R_a^T X'`.
    ra: [[f64; 3]; 3],
    /// `t_a = -R_a C_a` (`P_a = [I | t_a]` in the solve frame).
    ta: [f64; 3],
    /// Rows of `P_b = [R_b R_a^T | -R_b C_b]` in the solve frame.
    pb: [[f64; 4]; 3],
    /// `R_a (C_b - C_a)`, metres.
    baseline: [f64; 3],
}

impl PreparedPair {
    /// Precomputes the pair `(a, b)`: lighthouse index 0 is `a`, 1 is `b`.
    pub fn new(a: &LighthousePose, b: &LighthousePose) -> PreparedPair {
        let rows = |pose: &LighthousePose| -> [[f64; 3]; 3] {
            let r = pose.rotation_world_to_lighthouse();
            core::array::from_fn(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]])
        };
        let c = |pose: &LighthousePose| {
            let c = pose.center_world_m();
            [c.x, c.y, c.z]
        };
        let (ra, rb, ca, cb) = (rows(a), rows(b), c(a), c(b));
        let rot = |v: &[f64; 3]| [dot3(&ra[0], v), dot3(&ra[1], v), dot3(&ra[2], v)];
        let ta = rot(&ca).map(|v| -v);
        // R_b R_a^T: entry (i, j) = rb_i . ra_j.
        let pb = core::array::from_fn(|i| {
            [
                dot3(&rb[i], &ra[0]),
                dot3(&rb[i], &ra[1]),
                dot3(&rb[i], &ra[2]),
                -dot3(&rb[i], &cb),
            ]
        });
        PreparedPair {
            a: *a,
            b: *b,
            ra,
            ta,
            pb,
            baseline: rot(&[cb[0] - ca[0], cb[1] - ca[1], cb[2] - ca[2]]),
        }
    }

    /// The two poses `(a, b)`.
    pub fn poses(&self) -> (&LighthousePose, &LighthousePose) {
        (&self.a, &self.b)
    }

    /// The fix and its quality figures from the angles `[az_a, el_a, az_b, el_b]` (radians):
    /// the same answer and errors as [`triangulate2`] (an invalid angle is
    /// [`GeometryError::InvalidAngle`] with its index). Converts with [`angle_to_image_fast`].
    #[inline]
    pub fn triangulate(&self, angles: &[f64; 4]) -> Result<Triangulation> {
        self.triangulate_image(&validated_image(angles)?)
    }

    /// The fix and its quality figures from image-plane coordinates `[x_a, y_a, x_b, y_b]`.
    #[inline]
    pub fn triangulate_image(&self, image: &[f64; 4]) -> Result<Triangulation> {
        let Some(x) = closed_form_point(self, image) else {
            return triangulate2_image_iterative(&self.a, &self.b, image);
        };
        let [xa, ya, xb, yb] = *image;
        // Rays d_a = (x_a, y_a, 1), d_b = (R_b R_a^T)^T (x_b, y_b, 1) in the solve frame; no
        // parallel check needed (see closed_form_point).
        let n = cross(&[xa, ya, 1.0], &ray(&self.pb, xb, yb));
        let (p, q) = self.reproject(&x)?;
        Ok(figures(
            image,
            &x,
            &p,
            &q,
            &n,
            &self.baseline,
            self.world_point(&x),
        ))
    }

    /// The fix only, from the angles `[az_a, el_a, az_b, el_b]`: the position of
    /// [`PreparedPair::triangulate`] and the same errors, without the quality figures.
    #[inline]
    pub fn position(&self, angles: &[f64; 4]) -> Result<Point3<f64>> {
        self.position_image(&validated_image(angles)?)
    }

    /// The fix only, from image-plane coordinates `[x_a, y_a, x_b, y_b]`.
    #[inline]
    pub fn position_image(&self, image: &[f64; 4]) -> Result<Point3<f64>> {
        // No parallel-ray check needed: the closed form refuses such input (see
        // closed_form_point) and the fallback makes the check.
        let Some(x) = closed_form_point(self, image) else {
            return triangulate2_image_iterative(&self.a, &self.b, image).map(|t| t.position);
        };
        // Only the depths are needed for the in-front checks.
        let pb2 = &self.pb[2];
        if !(x[2] + self.ta[2] > 0.0) {
            return Err(GeometryError::BehindLighthouse { lighthouse: 0 });
        }
        if !(pb2[0] * x[0] + pb2[1] * x[1] + pb2[2] * x[2] + pb2[3] > 0.0) {
            return Err(GeometryError::BehindLighthouse { lighthouse: 1 });
        }
        Ok(self.world_point(&x))
    }

    /// A solve-frame point in the world frame: `R_a^T X'`.
    #[inline(always)]
    fn world_point(&self, x: &[f64; 3]) -> Point3<f64> {
        let r = &self.ra;
        let w = |j: usize| r[0][j] * x[0] + r[1][j] * x[1] + r[2][j] * x[2];
        Point3::new(w(0), w(1), w(2))
    }

    /// A solve-frame point in the frames of lighthouse a and b; an error if it is not in
    /// front of one of them.
    #[inline(always)]
    fn reproject(&self, x: &[f64; 3]) -> Result<([f64; 3], [f64; 3])> {
        let p = [x[0] + self.ta[0], x[1] + self.ta[1], x[2] + self.ta[2]];
        let q = apply_rows(&self.pb, x);
        if !(p[2] > 0.0) {
            return Err(GeometryError::BehindLighthouse { lighthouse: 0 });
        }
        if !(q[2] > 0.0) {
            return Err(GeometryError::BehindLighthouse { lighthouse: 1 });
        }
        Ok((p, q))
    }
}

/// The world direction `R^T (x, y, 1) = x r_0 + y r_1 + r_2` of a ray, from P's rows.
#[inline(always)]
fn ray(p: &[[f64; 4]; 3], x: f64, y: f64) -> [f64; 3] {
    core::array::from_fn(|j| x * p[0][j] + y * p[1][j] + p[2][j])
}

/// `P (X, 1)` for one lighthouse's rows.
#[inline(always)]
fn apply_rows(p: &[[f64; 4]; 3], x: &[f64; 3]) -> [f64; 3] {
    core::array::from_fn(|i| p[i][0] * x[0] + p[i][1] * x[1] + p[i][2] * x[2] + p[i][3])
}

/// The quality figures of a two-lighthouse fix: `x` the solution in the solve frame, `p`,
/// `q` its coordinates in lighthouse a's and b's frame (both in front), `n` the rays' common
/// normal and `baseline` `C_b - C_a` (both in the solve frame).
#[inline(always)]
fn figures(
    image: &[f64; 4],
    x: &[f64; 3],
    p: &[f64; 3],
    q: &[f64; 3],
    n: &[f64; 3],
    baseline: &[f64; 3],
    position: Point3<f64>,
) -> Triangulation {
    let [xa, ya, xb, yb] = *image;
    let ray_distance_m = (dot3(baseline, n) / dot3(n, n).sqrt()).abs();
    // Row residuals x p_2 - p_0 (= the DLT rows times (X, 1)).
    let r = [
        xa * p[2] - p[0],
        ya * p[2] - p[1],
        xb * q[2] - q[0],
        yb * q[2] - q[1],
    ];
    let algebraic_residual =
        ((r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]) / (1.0 + dot3(x, x))).sqrt();
    // atan(p_k / p_2) - atan(m) = atan2(p_k - m p_2, p_2 + m p_k) for p_2 > 0; only squares.
    let sum_sq = atan_ratio_squared(-r[0], p[2] + xa * p[0])
        + atan_ratio_squared(-r[1], p[2] + ya * p[1])
        + atan_ratio_squared(-r[2], q[2] + xb * q[0])
        + atan_ratio_squared(-r[3], q[2] + yb * q[1]);
    Triangulation {
        position,
        algebraic_residual,
        ray_distance_m: Some(ray_distance_m),
        reprojection_rms_deg: (sum_sq * 0.25).sqrt().to_degrees(),
    }
}

/// Rows of `P = R [I | -C]`.
#[inline(always)]
fn projection_rows(pose: &LighthousePose) -> [[f64; 4]; 3] {
    let r = pose.rotation_world_to_lighthouse();
    let c = pose.center_world_m();
    core::array::from_fn(|i| {
        let ri = [r[(i, 0)], r[(i, 1)], r[(i, 2)]];
        [ri[0], ri[1], ri[2], -dot3(&ri, &[c.x, c.y, c.z])]
    })
}

/// The image coordinates of four validated angles.
#[inline(always)]
fn validated_image(angles: &[f64; 4]) -> Result<[f64; 4]> {
    for (index, &angle_rad) in angles.iter().enumerate() {
        if !is_valid_angle(angle_rad) {
            return Err(GeometryError::InvalidAngle { index, angle_rad });
        }
    }
    Ok(angles.map(angle_to_image_fast))
}

/// The closed-form smallest eigenvector `(X', 1)` (solve frame, see [`PreparedPair`]) of the
/// normal matrix of the two-lighthouse DLT; `None` when the bound on its error is not met.
///
/// The eigenvalue `l` is the root below B's smallest eigenvalue `mu` of the secular equation
/// `s = (1 + m1) l + m2 l^2 + m3 l^3 + m4 l^4 + ...` with `s = c - g^T B^-1 g` and
/// `m_k = g^T B^-(k+1) g` (`m1 = |X0|^2`, `m2 = X0.X1`, `m3 = |X1|^2` for `X0 = -B^-1 g`,
/// `X_(k+1) = B^-1 X_k`); its series reversion to third order in `t = s / (1 + m1)` gives `l`,
/// and `X = -(B - l I)^-1 g = X0 + l X1 + l^2 X2 + l^3 X3 + ...` (all from one adjugate of B).
/// Error bound, with `r = l |B^-1|` (`|B^-1| <= |adj B|_F / det B`, so `r >= l / mu`):
/// since `m_(k+1) <= m_k / mu` and `|X_(k+1)| <= |X_k| / mu`, the series of `X` cut after
/// `X3` leaves at most `r^4 |X0| / (1 - r)`; the dropped `m4` term and the reversion's
/// remainder each leave a few `l r^3` in `l`, which moves `X` by
/// `|dX/dl| dl <= |X| dl / (mu - l)`; together below `16 r^4 |X0|` for the accepted `r`
/// (below 1e-3), checked against [`FAST_ERROR_M`].
///
/// The conditioning limit is `tr B |B^-1|_F < 1e4` (`tr B >= |B|_F` for B positive definite:
/// at least as strict as the iterative path's Frobenius condition). Parallel rays cannot
/// pass: every row is orthogonal to its own ray, so for rays at angle `theta` B's smallest
/// eigenvalue is at most `sin^2(theta) tr B`, and the limit implies `sin(theta) > 1e-2`, far
/// above [`PARALLEL_TOLERANCE`]. NaN input fails the comparisons and returns `None`.
#[inline(always)]
fn closed_form_point(pair: &PreparedPair, image: &[f64; 4]) -> Option<[f64; 3]> {
    let [xa, ya, xb, yb] = *image;
    let (ta, pb) = (&pair.ta, &pair.pb);
    // Lighthouse a's rows (-1, 0, xa, wa0) and (0, -1, ya, wa1); b's rows u and v.
    let wa0 = xa * ta[2] - ta[0];
    let wa1 = ya * ta[2] - ta[1];
    let u: [f64; 4] = core::array::from_fn(|j| xb * pb[2][j] - pb[0][j]);
    let v: [f64; 4] = core::array::from_fn(|j| yb * pb[2][j] - pb[1][j]);
    let n = |i: usize, j: usize| u[i] * u[j] + v[i] * v[j];
    let b00 = 1.0 + n(0, 0);
    let b01 = n(0, 1);
    let b02 = n(0, 2) - xa;
    let b11 = 1.0 + n(1, 1);
    let b12 = n(1, 2) - ya;
    let b22 = n(2, 2) + (xa * xa + ya * ya);
    let g = [
        n(0, 3) - wa0,
        n(1, 3) - wa1,
        n(2, 3) + (xa * wa0 + ya * wa1),
    ];
    let c = n(3, 3) + (wa0 * wa0 + wa1 * wa1);
    closed_form_solve(&Normal {
        b: [b00, b01, b02, b11, b12, b22],
        g,
        c,
    })
}

/// [`closed_form_point`] in the world frame, for rows `pa`, `pb` of two general projection
/// matrices (no preparation: the entry point of [`triangulate2_image`]).
#[inline(always)]
fn closed_form_general(
    pa: &[[f64; 4]; 3],
    pb: &[[f64; 4]; 3],
    image: &[f64; 4],
) -> Option<[f64; 3]> {
    let [xa, ya, xb, yb] = *image;
    let row = |p: &[[f64; 4]; 3], k: usize, x: f64| -> [f64; 4] {
        core::array::from_fn(|j| x * p[2][j] - p[k][j])
    };
    let rows = [
        row(pa, 0, xa),
        row(pa, 1, ya),
        row(pb, 0, xb),
        row(pb, 1, yb),
    ];
    let n = |i: usize, j: usize| {
        rows[0][i] * rows[0][j]
            + rows[1][i] * rows[1][j]
            + rows[2][i] * rows[2][j]
            + rows[3][i] * rows[3][j]
    };
    closed_form_solve(&Normal {
        b: [n(0, 0), n(0, 1), n(0, 2), n(1, 1), n(1, 2), n(2, 2)],
        g: [n(0, 3), n(1, 3), n(2, 3)],
        c: n(3, 3),
    })
}

/// The closed-form solve of [`closed_form_point`] from the normal matrix.
#[inline(always)]
fn closed_form_solve(normal: &Normal) -> Option<[f64; 3]> {
    let [b00, b01, b02, b11, b12, b22] = normal.b;
    let (g, c) = (normal.g, normal.c);
    // Adjugate of the symmetric B; Sylvester: B positive definite iff b00, c22, det > 0.
    let c00 = b11 * b22 - b12 * b12;
    let c01 = b02 * b12 - b01 * b22;
    let c02 = b01 * b12 - b02 * b11;
    let c11 = b00 * b22 - b02 * b02;
    let c12 = b01 * b02 - b00 * b12;
    let c22 = b00 * b11 - b01 * b01;
    let det = b00 * c00 + b01 * c01 + b02 * c02;
    let tr = b00 + b11 + b22;
    let adj_f2 = c00 * c00 + c11 * c11 + c22 * c22 + 2.0 * (c01 * c01 + c02 * c02 + c12 * c12);
    if !(b00 > 0.0
        && c22 > 0.0
        && det > 0.0
        && tr * tr * adj_f2 < MAX_NORMAL_CONDITION * MAX_NORMAL_CONDITION * det * det)
    {
        return None;
    }
    let adj = |v: &[f64; 3]| {
        [
            c00 * v[0] + c01 * v[1] + c02 * v[2],
            c01 * v[0] + c11 * v[1] + c12 * v[2],
            c02 * v[0] + c12 * v[1] + c22 * v[2],
        ]
    };
    // a_(k+1) = adj(B) a_k from a_1 = adj(B) g: X_k = -a_(k+1) / det^(k+1).
    let a1 = adj(&g);
    let a2 = adj(&a1);
    let a3 = adj(&a2);
    let a4 = adj(&a3);
    // With D = det^2 + |a1|^2 = det^2 (1 + m1), the reversion's inputs t = s / (1 + m1),
    // k2 = m2 / (1 + m1), k3 = m3 / (1 + m1) need 1/det and 1/D, two independent divisions.
    let a1a1 = dot3(&a1, &a1);
    let inv_det = 1.0 / det;
    let inv_d = 1.0 / (det * det + a1a1);
    let t = (c * det - dot3(&g, &a1)) * det * inv_d;
    let k2 = dot3(&a1, &a2) * inv_det * inv_d;
    let k3 = dot3(&a2, &a2) * (inv_det * inv_det) * inv_d;
    // Reversion of s = (1 + m1) l + m2 l^2 + m3 l^3: l = t - k2 t^2 + (2 k2^2 - k3) t^3
    // (Estrin's scheme here and below: shorter dependency chains than Horner's).
    let t2 = t * t;
    let l = t + t2 * (t * (2.0 * k2 * k2 - k3) - k2);
    // X = X0 + l X1 + l^2 X2 + l^3 X3, X_k = -a_(k+1) / det^(k+1) (scaled off the l chain).
    let (p1, p2) = (inv_det, inv_det * inv_det);
    let (p3, p4) = (p1 * p2, p2 * p2);
    let l_2 = l * l;
    let x: [f64; 3] = core::array::from_fn(|i| {
        -((a1[i] * p1 + l * (a2[i] * p2)) + l_2 * (a3[i] * p3 + l * (a4[i] * p4)))
    });
    let e = l * inv_det;
    // r^2 = (l |adj B|_F / det)^2 >= (l / mu)^2; accept when r <= 1/4 and
    // 16 r^4 |X0| < FAST_ERROR_M (squared), |X0|^2 = |a1|^2 / det^2.
    let r2 = e * e * adj_f2;
    let r8 = (r2 * r2) * (r2 * r2);
    if !(r2 < MAX_FAST_RATIO * MAX_FAST_RATIO
        && 256.0 * r8 * a1a1 * (inv_det * inv_det) < FAST_ERROR_M * FAST_ERROR_M
        && (x[0] + x[1] + x[2]).is_finite())
    {
        return None;
    }
    Some(x)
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
    fn angle_to_image_fast_matches_tan() {
        let mut rng = SmallRng::seed_from_u64(11);
        let mut worst: f64 = 0.0;
        let edges = [
            f64::MIN_POSITIVE,
            1e-9,
            FRAC_PI_2 - FRAC_PI_4,
            FRAC_PI_2,
            FRAC_PI_2 + FRAC_PI_4,
            FRAC_PI_2 + 1e-12,
            core::f64::consts::PI - 1e-9,
        ];
        let random = (0..200_000).map(|_| rng.random_range(1e-6..core::f64::consts::PI - 1e-6));
        for a in edges.into_iter().chain(random) {
            let (fast, libm) = (angle_to_image_fast(a), angle_to_image(a));
            let rel = (fast - libm).abs() / libm.abs().max(1e-300);
            assert!(
                rel < 2e-15 || (fast - libm).abs() < 1e-300,
                "{a}: {fast} vs {libm}"
            );
            worst = worst.max(rel);
        }
        println!("angle_to_image_fast: worst relative error {worst:e}");
    }

    #[test]
    fn prepared_pair_matches_svd_on_seeded_noisy_scenes() {
        let mut rng = SmallRng::seed_from_u64(12);
        let mut worst: f64 = 0.0;
        let (mut closed_form, mut general, mut small_noise) = (0, 0, 0);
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
            let pair = PreparedPair::new(&poses[0], &poses[1]);
            if !outlier {
                small_noise += 1;
                closed_form += usize::from(closed_form_point(&pair, &image).is_some());
                let (pa, pb) = (projection_rows(&poses[0]), projection_rows(&poses[1]));
                general += usize::from(closed_form_general(&pa, &pb, &image).is_some());
            }
            let svd = triangulate_svd(&poses, &obs);
            let results = [
                pair.triangulate(&angles),
                pair.triangulate_image(&image),
                triangulate2(&poses[0], &poses[1], &angles),
            ];
            let positions = [pair.position(&angles), pair.position_image(&image)];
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
                    for p in &positions {
                        let d = (g.position - p.as_ref().unwrap()).norm();
                        worst = worst.max(d);
                        assert!(d < EXACT_M, "trial {trial}: {d}");
                    }
                }
                Err(g) => {
                    for f in &results {
                        assert_eq!(f.as_ref().unwrap_err(), g, "trial {trial}");
                    }
                    for p in &positions {
                        assert_eq!(p.as_ref().unwrap_err(), g, "trial {trial}");
                    }
                }
            }
        }
        println!(
            "worst PreparedPair-vs-SVD difference: {worst:e} m; closed form answered \
             {closed_form} (world frame: {general}) of {small_noise} fixes without outliers"
        );
        assert!(
            general * 100 >= small_noise * 95,
            "{general} of {small_noise}"
        );
        // The closed form must really be the path answering ordinary fixes.
        assert!(
            closed_form * 100 >= small_noise * 95,
            "{closed_form} of {small_noise}"
        );
    }

    #[test]
    fn prepared_pair_is_exact_without_noise_and_keeps_the_errors() {
        let mut rng = SmallRng::seed_from_u64(13);
        for _ in 0..500 {
            let poses = scene(&mut rng, 2);
            let x = random_point(&mut rng);
            let obs = observe(&poses, &x);
            let angles: [f64; 4] = core::array::from_fn(|i| obs[i].angle_rad);
            let pair = PreparedPair::new(&poses[0], &poses[1]);
            assert!(closed_form_point(&pair, &angles.map(angle_to_image)).is_some());
            let t = pair.triangulate(&angles).unwrap();
            assert!((t.position - x).norm() < EXACT_M);
            assert!((pair.position(&angles).unwrap() - x).norm() < EXACT_M);
            assert!(t.reprojection_rms_deg < 1e-9 && t.algebraic_residual < 1e-9);
            assert!(t.ray_distance_m.unwrap() < EXACT_M);
            let mut bad = angles;
            bad[1] = f64::NAN;
            assert!(matches!(
                pair.position(&bad),
                Err(GeometryError::InvalidAngle { index: 1, .. })
            ));
            assert_eq!(
                pair.position_image(&[0.1, f64::INFINITY, 0.0, 0.0]),
                Err(GeometryError::NonFinite)
            );
        }
        // Parallel rays and a point behind both lighthouses, as in degenerate_inputs_are_errors.
        let r = *scene(&mut rng, 1)[0].rotation_world_to_lighthouse();
        let a = LighthousePose::new(r, Point3::new(0.0, 0.0, 2.0)).unwrap();
        let b = LighthousePose::new(r, Point3::new(0.5, 0.0, 2.0)).unwrap();
        let pair = PreparedPair::new(&a, &b);
        let same = [1.7, 1.4, 1.7, 1.4];
        assert!(matches!(
            pair.triangulate(&same),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            pair.position(&same),
            Err(GeometryError::Degenerate(_))
        ));
        let a = look_at(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0), 0.0);
        let b = look_at(Point3::new(0.0, 1.0, 0.0), Point3::new(1.0, 1.0, 0.0), 0.0);
        let behind = Point3::new(-1.0, 0.5, 0.2);
        let (pa, pb) = (a.to_lighthouse(&behind).0, b.to_lighthouse(&behind).0);
        let image = [pa.x / pa.z, pa.y / pa.z, pb.x / pb.z, pb.y / pb.z];
        let pair = PreparedPair::new(&a, &b);
        assert!(matches!(
            pair.triangulate_image(&image),
            Err(GeometryError::BehindLighthouse { .. })
        ));
        assert_eq!(
            pair.position_image(&image),
            triangulate2_image_iterative(&a, &b, &image).map(|t| t.position)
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
            let pair = PreparedPair::new(&poses[0], &poses[1]);
            let image = angles.map(angle_to_image);
            assert_eq!(
                pair.triangulate_image(&image).is_ok(),
                triangulate2_image_iterative(&poses[0], &poses[1], &image).is_ok()
            );
            if let Ok(p) = pair.position(&angles) {
                assert!(p.iter().all(|c| c.is_finite()));
            }
        }
    }
}
