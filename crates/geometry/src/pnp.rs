//! PnP calibration of one lighthouse from 3D points and the single sweep angles measured at them.
//!
//! Each [`Correspondence`] is one angle (azimuth or elevation) with the world point the mote was
//! at when it was measured, so the two axes need not be measured at the same instant. The solver
//! is the usual three stages (Hartley & Zisserman ch. 7; Lepetit et al. for the PnP framing):
//! 1. a linear initial pose: the homogeneous DLT of the 3x4 projection with K = I, one row per
//!    angle, on normalised world coordinates, then the nearest rotation (SVD);
//! 2. RANSAC (MSAC scoring) over small samples of 7 azimuth + 7 elevation angles, each
//!    hypothesis polished by a few Levenberg-Marquardt steps, inliers by a threshold in degrees;
//! 3. Levenberg-Marquardt refinement of the 6-dof pose on the inliers' angle residuals
//!    (rotation as a left-multiplied rotation vector, centre in the world frame), re-selecting
//!    the inliers until the set is stable. Optionally a per-axis gain and phase
//!    (`measured = pi/2 + gain (model - pi/2) + phase`) are fitted with the pose.

use crate::camera::{LighthousePose, angle_to_image, image_to_angle, is_valid_angle};
use crate::{Axis, GeometryError, Result};
use core::f64::consts::FRAC_PI_2;
use nalgebra::{DMatrix, Matrix3, Matrix3x4, Point3, Rotation3, SMatrix, SVector, Vector3};

/// One measured angle of the lighthouse being calibrated and the world point it was measured at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Where the receiver was, world frame, metres.
    pub world: Point3<f64>,
    /// Which sweep measured the angle.
    pub axis: Axis,
    /// The angle, radians, seed convention (pi/2 = boresight).
    pub angle_rad: f64,
}

/// A per-axis angle correction: `measured = pi/2 + gain (model - pi/2) + phase_rad`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxisCorrection {
    /// Constant offset, radians.
    pub phase_rad: f64,
    /// Scale of the angle about the boresight.
    pub gain: f64,
}

impl AxisCorrection {
    /// No correction (gain 1, phase 0).
    pub const IDENTITY: AxisCorrection = AxisCorrection {
        phase_rad: 0.0,
        gain: 1.0,
    };

    /// The angle this axis would measure for the model (pinhole) angle `model_rad`.
    #[inline]
    pub fn apply(&self, model_rad: f64) -> f64 {
        FRAC_PI_2 + self.gain * (model_rad - FRAC_PI_2) + self.phase_rad
    }

    /// The model (pinhole) angle of a measured angle: the inverse of [`AxisCorrection::apply`].
    #[inline]
    pub fn correct(&self, measured_rad: f64) -> f64 {
        FRAC_PI_2 + (measured_rad - FRAC_PI_2 - self.phase_rad) / self.gain
    }
}

impl Default for AxisCorrection {
    fn default() -> Self {
        AxisCorrection::IDENTITY
    }
}

/// Which per-axis angle corrections [`calibrate`] / [`refine`] fit along with the pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CorrectionFit {
    /// The pinhole model alone.
    #[default]
    None,
    /// A gain per axis (the phase stays 0).
    Gain,
    /// A gain and a phase per axis. Experimental: over a narrow field of view a phase is nearly
    /// the same as a small rotation of the lighthouse, so the split between the two is poorly
    /// determined (on take 3 it moves the centres by 2-4 cm for < 0.01 deg of RMS).
    GainAndPhase,
}

impl CorrectionFit {
    fn gain(self) -> bool {
        self != CorrectionFit::None
    }
    fn phase(self) -> bool {
        self == CorrectionFit::GainAndPhase
    }
    /// Number of fitted parameters, pose included.
    fn parameters(self) -> usize {
        6 + 2 * usize::from(self.gain()) + 2 * usize::from(self.phase())
    }
}

/// Settings of [`calibrate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PnpConfig {
    /// An angle is an inlier when its reprojection error is below this, degrees.
    pub inlier_threshold_deg: f64,
    /// Upper bound on RANSAC iterations (fewer when the adaptive bound for 99.9 % confidence
    /// is reached).
    pub max_ransac_iterations: usize,
    /// Angles of each axis in one RANSAC sample (>= 6; the linear solve needs >= 11 in total).
    pub sample_per_axis: usize,
    /// Seed of the sample generator (runs are reproducible).
    pub seed: u64,
    /// Iteration limit of the final Levenberg-Marquardt refinement.
    pub max_lm_iterations: usize,
    /// Which per-axis corrections to fit with the pose (none by default).
    pub axis_corrections: CorrectionFit,
    /// Fewer inliers than this is a failure.
    pub min_inliers: usize,
}

impl Default for PnpConfig {
    fn default() -> Self {
        PnpConfig {
            inlier_threshold_deg: 2.0,
            max_ransac_iterations: 2000,
            sample_per_axis: 7,
            seed: 0x5eed,
            max_lm_iterations: 200,
            axis_corrections: CorrectionFit::None,
            min_inliers: 20,
        }
    }
}

/// A calibrated lighthouse.
#[derive(Debug, Clone, PartialEq)]
pub struct PnpResult {
    /// The pose.
    pub pose: LighthousePose,
    /// Per-axis corrections (index [`Axis::index`]); identity unless fitted.
    pub corrections: [AxisCorrection; 2],
    /// Whether each correspondence is an inlier of the final pose.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub inlier_count: usize,
    /// RMS reprojection error over the inliers, degrees.
    pub reprojection_rms_deg: f64,
    /// RMS reprojection error over all correspondences, degrees (points behind count 180 deg).
    pub reprojection_rms_all_deg: f64,
    /// RANSAC iterations run.
    pub ransac_iterations: usize,
    /// Levenberg-Marquardt iterations of the final refinement.
    pub lm_iterations: usize,
}

/// Result of [`refine`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refinement {
    /// The refined pose.
    pub pose: LighthousePose,
    /// The refined (or unchanged, if not fitted) corrections.
    pub corrections: [AxisCorrection; 2],
    /// RMS of the residuals over the correspondences refined on, degrees.
    pub rms_deg: f64,
    /// Iterations run.
    pub iterations: usize,
}

/// Small deterministic generator for RANSAC samples (SplitMix64).
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in 0..n (n > 0), via the high bits (bias is negligible for our n).
    fn below(&mut self, n: usize) -> usize {
        ((self.next() >> 11) as f64 / (1u64 << 53) as f64 * n as f64) as usize % n
    }
}

/// Checks that every correspondence is finite and has a valid angle.
fn validate(corr: &[Correspondence]) -> Result<()> {
    for (index, c) in corr.iter().enumerate() {
        if !c.world.iter().all(|v| v.is_finite()) {
            return Err(GeometryError::NonFinite);
        }
        if !is_valid_angle(c.angle_rad) {
            return Err(GeometryError::InvalidAngle {
                index,
                angle_rad: c.angle_rad,
            });
        }
    }
    Ok(())
}

/// The nearest rotation (Frobenius) to `m`, with determinant +1.
fn nearest_rotation(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Some(u * d * v_t)
}

/// Linear pose from >= 11 angles (with >= 4 of each axis): homogeneous DLT of `P = [M | p4]`
/// with K = I on normalised world points, then `R` = nearest rotation to `M`, `C = -M^-1 p4`.
pub fn linear_pose(corr: &[Correspondence]) -> Result<LighthousePose> {
    validate(corr)?;
    let n_az = corr.iter().filter(|c| c.axis == Axis::Azimuth).count();
    let n_el = corr.len() - n_az;
    if corr.len() < 11 || n_az < 4 || n_el < 4 {
        return Err(GeometryError::TooFewObservations {
            rows: corr.len(),
            lighthouses: 1,
            min_rows: 11,
        });
    }
    // Hartley normalisation of the world points: centroid to 0, mean distance sqrt(3).
    let n = corr.len() as f64;
    let centroid = corr
        .iter()
        .fold(Vector3::zeros(), |a, c| a + c.world.coords)
        / n;
    let mean_dist = corr
        .iter()
        .map(|c| (c.world.coords - centroid).norm())
        .sum::<f64>()
        / n;
    if !(mean_dist > 1e-9) {
        return Err(GeometryError::Degenerate("all world points coincide"));
    }
    let scale = 3f64.sqrt() / mean_dist;

    let mut a = DMatrix::<f64>::zeros(corr.len().max(12), 12);
    for (i, c) in corr.iter().enumerate() {
        let x = (c.world.coords - centroid) * scale;
        let xh = [x.x, x.y, x.z, 1.0];
        let u = angle_to_image(c.angle_rad);
        let k = c.axis.index() * 4; // p1 (az) or p2 (el) block
        for j in 0..4 {
            a[(i, k + j)] = -xh[j];
            a[(i, 8 + j)] = u * xh[j];
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd
        .v_t
        .ok_or(GeometryError::SolverFailed("SVD gave no V"))?;
    let s = &svd.singular_values;
    if !(s[0] > 0.0) || !(s[10] > 1e-12 * s[0]) {
        return Err(GeometryError::Degenerate(
            "the points do not determine a projection",
        ));
    }
    let p_norm = Matrix3x4::from_row_iterator(v_t.row(11).iter().copied());
    // Undo the normalisation: P = P' T, T = [s I, -s c; 0 1].
    let m = p_norm.fixed_view::<3, 3>(0, 0) * scale;
    let p4 = p_norm.column(3) - m * centroid;
    let (m, p4) = if m.determinant() < 0.0 {
        (-m, -p4)
    } else {
        (m, p4.into_owned())
    };
    let rotation = nearest_rotation(&m).ok_or(GeometryError::SolverFailed("SVD gave no U/V"))?;
    let m_inv = m
        .try_inverse()
        .ok_or(GeometryError::Degenerate("singular projection"))?;
    let center = Point3::from(-(m_inv * p4));
    LighthousePose::new(rotation, center)
}

/// The reprojection error (model angle through the corrections minus measured) of one
/// correspondence, radians; `None` if the point is behind the lighthouse.
#[inline]
fn residual(
    pose: &LighthousePose,
    corrections: &[AxisCorrection; 2],
    c: &Correspondence,
) -> Option<f64> {
    let p = pose.to_lighthouse(&c.world).0;
    if !(p.z > 0.0) {
        return None;
    }
    let model = image_to_angle(p[c.axis.index()] / p.z);
    Some(corrections[c.axis.index()].apply(model) - c.angle_rad)
}

/// Reprojection errors of all correspondences, radians (`None` behind the lighthouse).
pub fn reprojection_errors(
    pose: &LighthousePose,
    corrections: &[AxisCorrection; 2],
    corr: &[Correspondence],
) -> Vec<Option<f64>> {
    corr.iter()
        .map(|c| residual(pose, corrections, c))
        .collect()
}

/// RMS reprojection error of the correspondences, degrees (a point behind counts 180 deg).
pub fn reprojection_rms_deg(
    pose: &LighthousePose,
    corrections: &[AxisCorrection; 2],
    corr: &[Correspondence],
) -> f64 {
    if corr.is_empty() {
        return 0.0;
    }
    let sum: f64 = corr
        .iter()
        .map(|c| {
            residual(pose, corrections, c)
                .unwrap_or(core::f64::consts::PI)
                .powi(2)
        })
        .sum();
    (sum / corr.len() as f64).sqrt().to_degrees()
}

/// Number of LM parameters: 6 pose + 4 corrections.
const NP: usize = 10;
type Hessian = SMatrix<f64, NP, NP>;
type Gradient = SVector<f64, NP>;

/// Sum of squared residuals; `None` if any point is behind.
fn cost(
    pose: &LighthousePose,
    corrections: &[AxisCorrection; 2],
    corr: &[Correspondence],
) -> Option<f64> {
    let mut sum = 0.0;
    for c in corr {
        sum += residual(pose, corrections, c)?.powi(2);
    }
    Some(sum)
}

/// Applies an LM step: `R <- exp(w) R`, `C <- C + dc`, corrections += their deltas.
fn apply_step(
    pose: &LighthousePose,
    corrections: &[AxisCorrection; 2],
    step: &Gradient,
) -> Option<(LighthousePose, [AxisCorrection; 2])> {
    let w = Vector3::new(step[0], step[1], step[2]);
    let r =
        Rotation3::new(w) * Rotation3::from_matrix_unchecked(*pose.rotation_world_to_lighthouse());
    // Re-orthonormalise so rounding never accumulates.
    let r = nearest_rotation(r.matrix())?;
    let c = pose.center_world_m() + Vector3::new(step[3], step[4], step[5]);
    let pose = LighthousePose::new(r, c).ok()?;
    let mut k = *corrections;
    for (axis, corr) in k.iter_mut().enumerate() {
        corr.phase_rad += step[6 + 2 * axis];
        corr.gain += step[7 + 2 * axis];
    }
    Some((pose, k))
}

/// Levenberg-Marquardt refinement of a pose (and the per-axis corrections `fit` names)
/// minimising the squared angle residuals of `corr`.
///
/// Fails if the start pose has a point behind it or fewer than 6 correspondences are given.
pub fn refine(
    pose: &LighthousePose,
    corrections: &[AxisCorrection; 2],
    corr: &[Correspondence],
    fit: CorrectionFit,
    max_iterations: usize,
) -> Result<Refinement> {
    validate(corr)?;
    let n_params = fit.parameters();
    if corr.len() < n_params {
        return Err(GeometryError::TooFewObservations {
            rows: corr.len(),
            lighthouses: 1,
            min_rows: n_params,
        });
    }
    let mut pose = *pose;
    let mut k = *corrections;
    let mut current =
        cost(&pose, &k, corr).ok_or(GeometryError::BehindLighthouse { lighthouse: 0 })?;
    let mut lambda = 1e-3;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        // Normal equations J^T J and J^T r.
        let mut h = Hessian::zeros();
        let mut g = Gradient::zeros();
        let r_mat = *pose.rotation_world_to_lighthouse();
        for c in corr {
            let p = pose.to_lighthouse(&c.world).0;
            let a = c.axis.index();
            let u = p[a] / p.z;
            let model = image_to_angle(u);
            let corr_a = k[a];
            let r = corr_a.apply(model) - c.angle_rad;
            // d(angle)/d(p) = gain / (1 + u^2) * (e_a - u e_z) / p_z
            let s = corr_a.gain / (1.0 + u * u) / p.z;
            let mut dp = Vector3::zeros();
            dp[a] = s;
            dp[2] = -s * u;
            // dp/dw = -[p]x  =>  d/dw = -(dp^T [p]x) = (p x dp)^T ... computed explicitly:
            let d_w = p.cross(&dp); // dp^T (-[p]x) = (p x dp)^T
            let d_c = -(r_mat.transpose() * dp);
            let mut j = Gradient::zeros();
            j[0] = d_w.x;
            j[1] = d_w.y;
            j[2] = d_w.z;
            j[3] = d_c.x;
            j[4] = d_c.y;
            j[5] = d_c.z;
            if fit.phase() {
                j[6 + 2 * a] = 1.0;
            }
            if fit.gain() {
                j[7 + 2 * a] = model - FRAC_PI_2;
            }
            h += j * j.transpose();
            g += j * r;
        }
        // Pin the parameters not fitted (their rows and columns of J^T J are zero).
        for axis in 0..2 {
            if !fit.phase() {
                h[(6 + 2 * axis, 6 + 2 * axis)] = 1.0;
            }
            if !fit.gain() {
                h[(7 + 2 * axis, 7 + 2 * axis)] = 1.0;
            }
        }
        let mut accepted = false;
        while lambda < 1e16 {
            let mut damped = h;
            for i in 0..NP {
                damped[(i, i)] += lambda * h[(i, i)].max(1e-12);
            }
            let Some(chol) = damped.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = -chol.solve(&g);
            if !step.iter().all(|v| v.is_finite()) {
                lambda *= 10.0;
                continue;
            }
            let trial = apply_step(&pose, &k, &step)
                .and_then(|(p2, k2)| cost(&p2, &k2, corr).map(|c2| (p2, k2, c2)));
            if let Some((p2, k2, c2)) = trial
                && c2 <= current
            {
                let decrease = current - c2;
                pose = p2;
                k = k2;
                current = c2;
                lambda = (lambda / 10.0).max(1e-12);
                accepted = true;
                if decrease <= 1e-15 * current.max(1e-300) || step.amax() < 1e-13 {
                    return Ok(finish_refinement(pose, k, current, corr.len(), iterations));
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break; // no step decreases the cost: converged to rounding
        }
    }
    Ok(finish_refinement(pose, k, current, corr.len(), iterations))
}

fn finish_refinement(
    pose: LighthousePose,
    corrections: [AxisCorrection; 2],
    cost: f64,
    n: usize,
    iterations: usize,
) -> Refinement {
    Refinement {
        pose,
        corrections,
        rms_deg: (cost / n as f64).sqrt().to_degrees(),
        iterations,
    }
}

/// Inlier mask and MSAC score (sum of truncated squared errors) of a hypothesis.
fn score(
    pose: &LighthousePose,
    k: &[AxisCorrection; 2],
    corr: &[Correspondence],
    thr: f64,
    mask: &mut [bool],
) -> (usize, f64) {
    let thr2 = thr * thr;
    let mut count = 0;
    let mut sum = 0.0;
    for (c, m) in corr.iter().zip(mask.iter_mut()) {
        let e2 = residual(pose, k, c).map_or(f64::INFINITY, |e| e * e);
        *m = e2 < thr2;
        if *m {
            count += 1;
            sum += e2;
        } else {
            sum += thr2;
        }
    }
    (count, sum)
}

/// Calibrates one lighthouse: RANSAC over linear solves, then Levenberg-Marquardt on the inliers.
pub fn calibrate(corr: &[Correspondence], config: &PnpConfig) -> Result<PnpResult> {
    calibrate_with_progress(corr, config, |_, _| {})
}

/// [`calibrate`] reporting `(iterations done, iteration bound)` as RANSAC proceeds.
pub fn calibrate_with_progress(
    corr: &[Correspondence],
    config: &PnpConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<PnpResult> {
    validate(corr)?;
    let k_axis = config.sample_per_axis.max(6);
    let az: Vec<usize> = (0..corr.len())
        .filter(|&i| corr[i].axis == Axis::Azimuth)
        .collect();
    let el: Vec<usize> = (0..corr.len())
        .filter(|&i| corr[i].axis == Axis::Elevation)
        .collect();
    if az.len() < k_axis || el.len() < k_axis {
        return Err(GeometryError::TooFewObservations {
            rows: corr.len(),
            lighthouses: 1,
            min_rows: 2 * k_axis,
        });
    }
    let thr = config.inlier_threshold_deg.to_radians();
    if !(thr > 0.0) {
        return Err(GeometryError::SolverFailed(
            "inlier threshold must be positive",
        ));
    }
    let identity = [AxisCorrection::IDENTITY; 2];
    let mut rng = SplitMix(config.seed);
    let mut mask = vec![false; corr.len()];
    let mut best: Option<(f64, usize, LighthousePose)> = None;
    let mut bound = config.max_ransac_iterations.max(1);
    let mut sample = Vec::with_capacity(2 * k_axis);
    let mut pool_az = az.clone();
    let mut pool_el = el.clone();
    let mut iterations = 0;
    while iterations < bound {
        iterations += 1;
        sample.clear();
        for pool in [&mut pool_az, &mut pool_el] {
            // Partial Fisher-Yates: the first k_axis entries become the sample.
            for i in 0..k_axis {
                let j = i + rng.below(pool.len() - i);
                pool.swap(i, j);
                sample.push(corr[pool[i]]);
            }
        }
        let Ok(mut hyp) = linear_pose(&sample) else {
            continue;
        };
        if let Ok(r) = refine(&hyp, &identity, &sample, CorrectionFit::None, 5) {
            hyp = r.pose;
        }
        let (count, msac) = score(&hyp, &identity, corr, thr, &mut mask);
        if best.as_ref().is_none_or(|b| msac < b.0) {
            best = Some((msac, count, hyp));
            // Adaptive bound for 99.9 % confidence that one sample was all inliers.
            let w = count as f64 / corr.len() as f64;
            let p_good = w.powi(2 * k_axis as i32);
            if p_good > 0.0 && p_good < 1.0 {
                let needed = ((1.0 - 0.999f64).ln() / (1.0 - p_good).ln()).ceil();
                if needed.is_finite() && needed >= 0.0 {
                    bound = bound.min((needed as usize).max(iterations).max(20));
                }
            } else if p_good >= 1.0 {
                bound = bound.min(iterations.max(20));
            }
        }
        if iterations % 16 == 0 {
            progress(iterations, bound);
        }
    }
    progress(iterations, iterations);
    let (_, _, mut pose) =
        best.ok_or(GeometryError::SolverFailed("no RANSAC sample gave a pose"))?;

    // Refine on the inliers; re-select the inliers; repeat until the set is stable.
    let mut corrections = identity;
    let mut lm_iterations = 0;
    let mut inliers = vec![false; corr.len()];
    score(&pose, &corrections, corr, thr, &mut inliers);
    for round in 0..10 {
        let set: Vec<Correspondence> = corr
            .iter()
            .zip(&inliers)
            .filter(|(_, m)| **m)
            .map(|(c, _)| *c)
            .collect();
        if set.len() < config.min_inliers.max(6) {
            return Err(GeometryError::SolverFailed("too few inliers"));
        }
        // The corrections are fitted from the second round on (a pose first).
        let fit_k = if round > 0 {
            config.axis_corrections
        } else {
            CorrectionFit::None
        };
        let r = refine(&pose, &corrections, &set, fit_k, config.max_lm_iterations)?;
        pose = r.pose;
        corrections = r.corrections;
        lm_iterations = r.iterations;
        let mut next = vec![false; corr.len()];
        score(&pose, &corrections, corr, thr, &mut next);
        let stable = next == inliers;
        inliers = next;
        if stable && (config.axis_corrections == CorrectionFit::None || round > 0) {
            break;
        }
    }
    let inlier_set: Vec<Correspondence> = corr
        .iter()
        .zip(&inliers)
        .filter(|(_, m)| **m)
        .map(|(c, _)| *c)
        .collect();
    let inlier_count = inlier_set.len();
    if inlier_count < config.min_inliers.max(6) {
        return Err(GeometryError::SolverFailed("too few inliers"));
    }
    Ok(PnpResult {
        pose,
        corrections,
        reprojection_rms_deg: reprojection_rms_deg(&pose, &corrections, &inlier_set),
        reprojection_rms_all_deg: reprojection_rms_deg(&pose, &corrections, corr),
        inliers,
        inlier_count,
        ransac_iterations: iterations,
        lm_iterations,
    })
}

#[cfg(test)]
mod tests;
