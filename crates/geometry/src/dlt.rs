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
//! are the fixed-size entry points for the common case of two lighthouses with all four angles.

use crate::camera::{LighthousePose, angle_to_image, image_to_angle, is_valid_angle};
use crate::{Axis, GeometryError, Result};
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
/// 1e-9 m, typically 1e-13 m) without heap allocation. Lighthouse index 0 is `a`, 1 is `b`.
///
/// Converts the angles with [`angle_to_image`] and calls [`triangulate2_image`]; a tracker that
/// keeps image coordinates per measurement saves the four `sin_cos` per fix.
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
    triangulate2_image(a, b, &angles.map(angle_to_image))
}

/// Fast path on image-plane coordinates `[x_a, y_a, x_b, y_b]` (`tan(angle - pi/2)`): the same
/// answer as [`triangulate`] on the corresponding angles.
///
/// With `A^T A = [[B, b], [b^T, c]]` (B 3x3), the DLT's null vector `(X, 1)` for the smallest
/// eigenvalue `l` satisfies `(B - l I) X = -b` and `l = c + b.X`. Newton's method on
/// `f(l) = c + b.X(l) - l` (`f' = -(1 + |X|^2)`, concave below B's smallest eigenvalue) from
/// `l = 0` (the inhomogeneous least-squares point) converges in 2-3 steps of a 3x3 solve.
/// Anything unusual (no convergence, `B - l I` not positive definite) falls back to
/// [`triangulate`], so the errors are those of [`triangulate`].
pub fn triangulate2_image(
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

/// The Newton path of [`triangulate2_image`]; `None` when it must fall back to the SVD.
///
/// Written on scalars (no nalgebra temporaries): this is the per-fix hot path.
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
    let n = [
        da[1] * db[2] - da[2] * db[1],
        da[2] * db[0] - da[0] * db[2],
        da[0] * db[1] - da[1] * db[0],
    ];
    let n2 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
    let da2 = da[0] * da[0] + da[1] * da[1] + da[2] * da[2];
    let db2 = db[0] * db[0] + db[1] * db[1] + db[2] * db[2];
    if !(n2 > PARALLEL_TOLERANCE * PARALLEL_TOLERANCE * da2 * db2) {
        return Some(Err(GeometryError::Degenerate("the two rays are parallel")));
    }
    let baseline = [cb.x - ca.x, cb.y - ca.y, cb.z - ca.z];
    let ray_distance_m =
        ((baseline[0] * n[0] + baseline[1] * n[1] + baseline[2] * n[2]) / n2.sqrt()).abs();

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

/// `atan(p) - atan(m)`, exactly `atan2(p - m, 1 + p m)`; for the usual small differences an
/// odd polynomial (truncation below 1e-12 rad) instead of the library call.
#[inline]
fn atan_difference(p: f64, m: f64) -> f64 {
    let den = 1.0 + p * m;
    let num = p - m;
    if den > 0.0 && num.abs() < 0.1 * den {
        let t = num / den;
        let t2 = t * t;
        t * (1.0 - t2 * (1.0 / 3.0 - t2 * (1.0 / 5.0 - t2 * (1.0 / 7.0 - t2 * (1.0 / 9.0)))))
    } else {
        num.atan2(den)
    }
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
