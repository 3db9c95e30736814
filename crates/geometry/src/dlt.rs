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
//! are the fixed-size entry points for the common case of two lighthouses with all four angles:
//! they solve the 4x4 eigenproblem in closed form (one 3x3 adjugate, a series in the
//! eigenvalue), with the Newton path (then the SVD) as their fallback.

use crate::camera::{
    LighthousePose, angle_to_image, angle_to_image_fast, image_to_angle, is_valid_angle,
};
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
        let ([c00, c01, c02, c11, c12, c22], det) =
            symmetric_adjugate([s00, b01, b02, s11, b12, s22]);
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
/// `a`, 1 is `b`. Converts the angles with a fast `tan` (relative error below 2e-15) and
/// solves as [`triangulate2_image`].
pub fn triangulate2(
    a: &LighthousePose,
    b: &LighthousePose,
    angles: &[f64; 4],
) -> Result<Triangulation> {
    triangulate2_image(a, b, &validated_image(angles)?)
}

/// Fast path on image-plane coordinates `[x_a, y_a, x_b, y_b]` (`tan(angle - pi/2)`): the same
/// answer as [`triangulate`] on the corresponding angles.
///
/// A fix builds the 10 distinct entries of the 4x4 normal matrix `A^T A = [[B, g], [g^T, c]]`
/// and finds its smallest eigenvector `(X, 1)` in closed form: the eigenvalue `l` from the
/// series of the secular equation `c - l + g.X(l) = 0`, `X(l) = -(B - l I)^-1 g`, whose
/// coefficients are dot products of `X0 = -B^-1 g` and `X1 = B^-1 X0` (one adjugate of B),
/// then `X = X(l)` from its series in `l` (`closed_form_solve` in the source has the
/// derivation). For the small `l` of real fixes (`l |B^-1|` below about 1e-3 at sub-degree
/// noise) the error is about `(l |B^-1|)^4 |X|`, and a bound of that is checked on every fix:
/// anything larger (outliers of many degrees), an ill-conditioned `B` (condition > 1e4) or a
/// `B` that is not positive definite goes to Newton's method with a 3x3 solve per step, then
/// the SVD, so the answer and the errors are always those of [`triangulate`], to 1e-9 m
/// (tested).
///
/// The quality figures reuse the reprojected point: the algebraic residual comes from the row
/// residuals `x p_2.X - p_0.X`, the reprojection error from `atan2` of the same residual over
/// `p_2.X + x p_0.X` (a polynomial for small errors), the ray distance from one cross product.
pub fn triangulate2_image(
    a: &LighthousePose,
    b: &LighthousePose,
    image: &[f64; 4],
) -> Result<Triangulation> {
    let (pa, pb) = (projection_rows(a), projection_rows(b));
    let Some(x) = closed_form_general(&pa, &pb, image) else {
        return iterative2(a, b, image);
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

/// The two-lighthouse path without the closed form: Newton's method on the smallest
/// eigenvalue with one 3x3 adjugate solve per iteration, then [`triangulate`] (SVD) if that
/// does not converge. Same answer and errors as [`triangulate2_image`], whose fallback it is.
///
/// With `A^T A = [[B, b], [b^T, c]]` (B 3x3), the DLT's null vector `(X, 1)` for the smallest
/// eigenvalue `l` satisfies `(B - l I) X = -b` and `l = c + b.X`. Newton's method on
/// `f(l) = c + b.X(l) - l` (`f' = -(1 + |X|^2)`, concave below B's smallest eigenvalue) from
/// `l = 0` (the inhomogeneous least-squares point) converges in 2-3 steps of a 3x3 solve.
fn iterative2(a: &LighthousePose, b: &LighthousePose, image: &[f64; 4]) -> Result<Triangulation> {
    match newton2(a, b, image) {
        Some(result) => result,
        None => triangulate(&[*a, *b], &pair_observations(&image.map(image_to_angle))),
    }
}

/// The four angles `[az_a, el_a, az_b, el_b]` of two lighthouses (indices 0 and 1) as
/// observations.
fn pair_observations(angles: &[f64; 4]) -> [AngleObservation; 4] {
    core::array::from_fn(|k| AngleObservation {
        lighthouse: k / 2,
        axis: if k % 2 == 0 {
            Axis::Azimuth
        } else {
            Axis::Elevation
        },
        angle_rad: angles[k],
    })
}

/// The Newton path of [`iterative2`]; `None` when it must fall back to the SVD.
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

/// The adjugate `(c00, c01, c02, c11, c12, c22)` and the determinant of the symmetric 3x3
/// matrix with the distinct entries `(s00, s01, s02, s11, s12, s22)`.
#[inline(always)]
fn symmetric_adjugate(s: [f64; 6]) -> ([f64; 6], f64) {
    let [s00, s01, s02, s11, s12, s22] = s;
    let c00 = s11 * s22 - s12 * s12;
    let c01 = s02 * s12 - s01 * s22;
    let c02 = s01 * s12 - s02 * s11;
    let c11 = s00 * s22 - s02 * s02;
    let c12 = s01 * s02 - s00 * s12;
    let c22 = s00 * s11 - s01 * s01;
    let det = s00 * c00 + s01 * c01 + s02 * c02;
    ([c00, c01, c02, c11, c12, c22], det)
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

/// Largest accepted `l |B^-1|` (`l` the smallest eigenvalue of `A^T A`, `B` its leading 3x3
/// block) of the closed-form path of [`triangulate2_image`]; above it the iterative path
/// answers.
const MAX_FAST_RATIO: f64 = 0.25;
/// Bound on the error (metres) the closed-form path of [`triangulate2_image`] accepts (see
/// [`closed_form_solve`]); 100x below the 1e-9 m the tests demand.
const FAST_ERROR_M: f64 = 1e-11;

#[inline(always)]
fn ray(p: &[[f64; 4]; 3], x: f64, y: f64) -> [f64; 3] {
    core::array::from_fn(|j| x * p[0][j] + y * p[1][j] + p[2][j])
}

/// `P (X, 1)` for one lighthouse's rows.
#[inline(always)]
fn apply_rows(p: &[[f64; 4]; 3], x: &[f64; 3]) -> [f64; 3] {
    core::array::from_fn(|i| p[i][0] * x[0] + p[i][1] * x[1] + p[i][2] * x[2] + p[i][3])
}

/// The quality figures of a two-lighthouse fix: `x` the solution (world frame), `p`,
/// `q` its coordinates in lighthouse a's and b's frame (both in front), `n` the rays' common
/// normal and `baseline` `C_b - C_a` (both in the world frame).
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

/// The normal matrix of the two-lighthouse DLT of rows `pa`, `pb` of two projection matrices
/// and image coordinates `image`, solved by [`closed_form_solve`] (the entry point of
/// [`triangulate2_image`]).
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

/// The closed-form smallest eigenvector `(X, 1)` of the normal matrix of the two-lighthouse
/// DLT; `None` when the bound on its error is not met.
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
fn closed_form_solve(normal: &Normal) -> Option<[f64; 3]> {
    let [b00, _, _, b11, _, b22] = normal.b;
    let (g, c) = (normal.g, normal.c);
    // Adjugate of the symmetric B; Sylvester: B positive definite iff b00, c22, det > 0.
    let ([c00, c01, c02, c11, c12, c22], det) = symmetric_adjugate(normal.b);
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
mod tests;
