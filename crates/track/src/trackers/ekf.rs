//! The EKF tracker: a constant-velocity Kalman filter per mote, updated by each single sweep
//! angle at its own time, with a Mahalanobis gate, Huber weighting and re-acquisition rules.
//!
//! State `x = [p; v]` (world position, m; velocity, m/s). Prediction over `dt` with white-noise
//! acceleration of power spectral density `q` (Bar-Shalom, Li & Kirubarajan, *Estimation with
//! Applications to Tracking and Navigation*, sec. 6.2.2): `F = [I, dt I; 0, I]`,
//! `Q = q [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I]`; optionally (default 0.5 s) the velocity decays
//! with a correlation time `tau` (an Ornstein-Uhlenbeck velocity, the exact discrete `F` and `Q`
//! in [`EkfState::predict`]), so a direction no lighthouse observes stops instead of coasting.
//! An accelerometer, when one is fused later, enters the same prediction as a control input
//! ([`EkfState::predict`] takes it).
//!
//! Measurement: one angle of one lighthouse, `z = h(p) + n` with `h` the lighthouse camera model
//! ([`crate::model::predict_angle`], analytic Jacobian) and `n ~ N(0, sigma^2)` per lighthouse
//! axis. The innovation is gated by its Mahalanobis distance `nu^2 / S`; inside the gate,
//! innovations beyond `huber_sigma` get Huber's bounded influence. The filter starts from the
//! first DLT fix of fresh angles, and restarts from one after `max_consecutive_rejections`
//! rejected measurements in a row, half of the last 16 rejected, `max_coast_s` without an
//! accepted one, or (the wrong-basin check) one stream rejected 4 times in a row while a
//! self-consistent fresh DLT fix lies outside the filter's uncertainty: a mote that really jumped
//! is re-acquired rather than lost.
//!
//! Issue 14 made it adapt to its receiver and motion:
//! - **Angle noise**: each stream starts from the config's `angle_std_deg`, else the poses file's
//!   `angle_noise` (calibration residuals), else [`crate::PRIOR_ANGLE_STD_DEG`], and adapts online
//!   by covariance matching (Mohamed & Schwarz, *J. Geodesy* 73, 1999) in the log domain
//!   (normalised innovations clipped to [1e-4, 9]), bounded by `noise_bounds_deg`, memory
//!   `noise_memory` measurements.
//! - **Motion**: with `interacting_models` (default) two constant-velocity models
//!   (`imm_accel_psd_m2_s3`, default steady [`STEADY_ACCEL_PSD_M2_S3`] and agile
//!   [`AGILE_ACCEL_PSD_M2_S3`]), run as an interacting
//!   multiple model (Blom & Bar-Shalom, *IEEE TAC* 33(8), 1988): mixing with switching
//!   probability `dt / model_dwell_s`, per-model updates, model probabilities from Huber-tailed
//!   likelihoods, the published state their moment-matched mixture.
//!   Where the calibration says a stream's errors are mostly white (`noise_jitter_deg`, the
//!   poses file's `angle_noise.jitter_std_deg`, against its residuals), that stream's
//!   innovations also scale the steady model's process noise (1/30 to 1x, log domain, same fixed
//!   point as the angle noise), so a mote that moves more smoothly than the steady model assumes
//!   gets an honest covariance; on the other streams the same scale follows the innovations'
//!   whiteness (Mehra 1970: consecutive innovations of a stream correlate negatively when the
//!   gain is too high), so that without a calibration the noise estimate does not sink below
//!   the receiver's over a long run.
//! - **Every fix, with its quality**: once initialised, every measurement gives a fix with its
//!   covariance and [`crate::Quality`]; `max_position_std_m` is an optional filter.

use super::dlt::{ClassLimits, dlt_fix, noise_rad};
use super::poses::{Poses, check};
use crate::angles::{CompactAngles, is_usable};
use crate::calibration::{self, Calibrations, NO_CALIBRATIONS};
use crate::model::{predict_angle, predict_distorted_angle};
use crate::{
    EkfConfig, Fix, LighthouseSet, MAX_LIGHTHOUSES, Measurement, Method, Quality, TrackError,
    Tracker, TrackerConfig,
};
use lighthouse_geometry::FactoryCalibration;
use nalgebra::{Matrix3, Matrix6, Point3, Vector3, Vector6};
use std::sync::Arc;

/// Rejections among the last 16 gate decisions at which the filter counts as lost and tries to
/// re-initialise (half: far above any outlier rate the gate should see on a tracked mote).
const RECENT_REJECTIONS_LOST: u32 = 8;

/// Consecutive rejections of one stream that trigger the wrong-basin cross-check (four rounds
/// of the streams, ~0.13 s: random outliers almost never hit one stream four times in a row).
const STREAM_REJECTIONS_CHECK: u8 = 4;
/// Gate of the cross-check: chi-square, 3 degrees of freedom, p = 0.001.
const CROSS_CHECK_CHI2: f64 = 16.27;

/// The filter's state at one time: mean and covariance of `[p; v]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfState {
    /// Mean `[px, py, pz, vx, vy, vz]`, metres and m/s, world frame.
    pub mean: Vector6<f64>,
    /// Covariance of the mean.
    pub covariance: Matrix6<f64>,
    /// Mote time the state refers to, seconds.
    pub time_s: f64,
}

impl EkfState {
    /// A state at rest at `position` with position covariance `position_cov` and an isotropic
    /// velocity standard deviation.
    pub fn at_rest(
        position: Point3<f64>,
        position_cov: Matrix3<f64>,
        velocity_std_m_s: f64,
        time_s: f64,
    ) -> Self {
        let mut covariance = Matrix6::zeros();
        covariance
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&position_cov);
        covariance
            .fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * velocity_std_m_s * velocity_std_m_s));
        let mut mean = Vector6::zeros();
        mean.fixed_rows_mut::<3>(0).copy_from(&position.coords);
        EkfState {
            mean,
            covariance,
            time_s,
        }
    }

    /// The position mean.
    pub fn position(&self) -> Point3<f64> {
        Point3::new(self.mean[0], self.mean[1], self.mean[2])
    }

    /// The velocity mean.
    pub fn velocity(&self) -> Vector3<f64> {
        Vector3::new(self.mean[3], self.mean[4], self.mean[5])
    }

    /// The position block of the covariance.
    pub fn position_covariance(&self) -> Matrix3<f64> {
        self.covariance.fixed_view::<3, 3>(0, 0).into_owned()
    }

    /// Propagates the state to `time_s` with the motion model `process`. `accel_m_s2`, when
    /// given, is a known world-frame acceleration over the step (gravity removed: the IMU input
    /// of a later fusion; then the process noise should be the accelerometer's). A time at or
    /// before the state's leaves it unchanged. Returns the transition's coefficients `(f, a)`
    /// of `F = [I f I; 0 a I]` (`(0, 1)` when nothing changed), for a smoother.
    #[inline]
    pub fn predict(
        &mut self,
        time_s: f64,
        process: &ProcessModel,
        accel_m_s2: Option<Vector3<f64>>,
    ) -> (f64, f64) {
        let dt = time_s - self.time_s;
        if dt.is_nan() || dt <= 0.0 {
            return (0.0, 1.0);
        }
        self.time_s = time_s;
        let q = process.accel_psd_m2_s3;
        let tau = process.velocity_decay_s;
        // F = [I f I; 0 a I] and the exact discrete Q of white acceleration (tau = 0) or of an
        // Ornstein-Uhlenbeck velocity with correlation time tau (Bar-Shalom et al., sec. 8.2).
        let (f, a, q_pp, q_pv, q_vv) = if tau > 0.0 {
            let a = (-dt / tau).exp();
            let one_minus_a = -(-dt / tau).exp_m1();
            (
                tau * one_minus_a,
                a,
                q * tau
                    * tau
                    * (dt - 2.0 * tau * one_minus_a + 0.5 * tau * one_minus_a * (1.0 + a)),
                0.5 * q * tau * tau * one_minus_a * one_minus_a,
                0.5 * q * tau * one_minus_a * (1.0 + a),
            )
        } else {
            (dt, 1.0, q * dt * dt * dt / 3.0, q * dt * dt / 2.0, q * dt)
        };
        for k in 0..3 {
            self.mean[k] += self.mean[k + 3] * f;
            self.mean[k + 3] *= a;
        }
        if let Some(acc) = accel_m_s2 {
            for k in 0..3 {
                self.mean[k] += 0.5 * acc[k] * dt * dt;
                self.mean[k + 3] += acc[k] * dt;
            }
        }
        // P = F P F^T + Q by blocks, P = [A B; B^T C].
        let p = &mut self.covariance;
        let pa = p.fixed_view::<3, 3>(0, 0).into_owned();
        let pb = p.fixed_view::<3, 3>(0, 3).into_owned();
        let pc = p.fixed_view::<3, 3>(3, 3).into_owned();
        let mut a_new = pa + (pb + pb.transpose()) * f + pc * (f * f);
        let mut b_new = (pb + pc * f) * a;
        let mut c_new = pc * (a * a);
        for k in 0..3 {
            a_new[(k, k)] += q_pp;
            b_new[(k, k)] += q_pv;
            c_new[(k, k)] += q_vv;
        }
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&a_new);
        p.fixed_view_mut::<3, 3>(0, 3).copy_from(&b_new);
        p.fixed_view_mut::<3, 3>(3, 0).copy_from(&b_new.transpose());
        p.fixed_view_mut::<3, 3>(3, 3).copy_from(&c_new);
        (f, a)
    }

    /// The scalar innovation of a measurement with prediction `predicted`, position gradient
    /// `gradient` and noise variance `variance`: `(nu, S)`.
    #[inline]
    fn innovation(
        &self,
        measured: f64,
        predicted: f64,
        gradient: &Vector3<f64>,
        variance: f64,
    ) -> (f64, f64, Vector6<f64>) {
        // P H^T with H = [g^T, 0]: the first three columns of P times g.
        let pht: Vector6<f64> = self.covariance.fixed_columns::<3>(0) * gradient;
        let s = gradient.dot(&pht.fixed_rows::<3>(0)) + variance;
        (measured - predicted, s, pht)
    }

    /// The Kalman update with a scalar innovation `nu`, its variance `s` and `P H^T`.
    #[inline]
    fn correct(&mut self, nu: f64, s: f64, pht: &Vector6<f64>) {
        let gain = pht / s;
        self.mean += gain * nu;
        // P - K S K^T = P - (P H^T)(P H^T)^T / S, kept symmetric.
        self.covariance -= pht * pht.transpose() / s;
        self.covariance = (self.covariance + self.covariance.transpose()) * 0.5;
    }
}

/// The motion model of the prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessModel {
    /// Power spectral density of the white acceleration, m^2/s^3 (per world axis).
    pub accel_psd_m2_s3: f64,
    /// Velocity correlation time, seconds: the velocity decays as `exp(-dt / tau)` between
    /// measurements (an Ornstein-Uhlenbeck velocity); 0 = constant velocity.
    pub velocity_decay_s: f64,
}

/// Counters of one EKF tracker (wrapping).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EkfStats {
    /// Measurements that updated the filter.
    pub accepted: u32,
    /// Measurements the gate rejected.
    pub rejected: u32,
    /// Times the filter was (re-)initialised from a DLT fix.
    pub initialisations: u32,
    /// Of those, restarts by the wrong-basin cross-check.
    pub cross_check_restarts: u32,
}

/// The EKF's configuration in the form the update uses, built once and shared by the trackers
/// of many motes (an `Arc`: a tracker holds 8 bytes of it, not a copy of the config). The
/// factory calibrations live here too (copied on write when one is set).
#[derive(Debug, Clone)]
pub(crate) struct EkfParams {
    poses: Poses,
    max_age_s: f64,
    /// The motion models: one, or the IMM's steady and agile ones.
    models: [ProcessModel; MAX_MODELS],
    model_count: usize,
    model_dwell_s: f64,
    max_position_std_m: Option<f64>,
    good_position_std_m: f64,
    /// Starting angle variance per stream, rad^2.
    variance_rad2: [[f64; 2]; MAX_LIGHTHOUSES],
    adapt_noise: bool,
    variance_bounds_rad2: [f64; 2],
    /// Per stream, the lower bound of the adapted variance, rad^2.
    variance_floor_rad2: [[f64; 2]; MAX_LIGHTHOUSES],
    /// Per stream, its weight in adapting the steady model (from the white share of its noise,
    /// `noise_jitter_deg`), 0 where unknown or mostly slow.
    white_share: [[f64; 2]; MAX_LIGHTHOUSES],
    /// Whether the steady model's process noise adapts (the IMM and adaptation on): from the
    /// size of the innovations of streams with a known white share, from their whiteness
    /// (lag-1 correlation) on the others.
    adapt_steady: bool,
    noise_memory: f64,
    gate_chi2: f64,
    huber_sigma: f64,
    max_consecutive_rejections: u32,
    max_coast_s: f64,
    initial_velocity_std: f64,
    init_max_reprojection_deg: f64,
    calibration: Calibrations,
}

/// The most motion models the filter mixes.
pub(crate) const MAX_MODELS: usize = 2;

/// Steady model of the IMM: white acceleration of this spectral density, m^2/s^3 (a mote at
/// rest, or carried slowly and smoothly: `sqrt(q x 1 s)` = 0.3 m/s of velocity change per
/// second, with the velocity decaying over `velocity_decay_s`).
pub const STEADY_ACCEL_PSD_M2_S3: f64 = 0.1;
/// Agile model of the IMM, m^2/s^3: ~3 m/s^2 for ~0.1 s at a time (a flick of the hand, a
/// drone's turn at the end of a pass), `sigma_a^2 tau` ~ 1. (3, for 5 m/s^2 turns, measured
/// marginally worse on all three simulated scenarios of docs/accuracy.md; no recording was
/// scored to choose it.)
pub const AGILE_ACCEL_PSD_M2_S3: f64 = 1.0;

/// Bounds of the steady model's process-noise scale (`adapt_steady`): down to 1/30 of
/// [`STEADY_ACCEL_PSD_M2_S3`] (a mote at rest or on a slow smooth path), never above it (faster
/// motion is the agile model's).
const STEADY_SCALE_BOUNDS: [f64; 2] = [1.0 / 30.0, 1.0];

/// Normalised innovations enter the whiteness test clipped to this many sigmas (an outlier
/// that passed the gate moves the steady scale by at most `4^2 / noise_memory` in log).
const WHITENESS_CLIP: f64 = 4.0;

/// Quantum of the stored normalised innovations: 1/31 sigma, so +-4 sigma fits an `i8`
/// (the mote's memory; the test's products need no finer resolution).
const INNOVATION_QUANTUM: f64 = 31.0;

/// Marks a stream without a stored innovation.
const NO_INNOVATION: i8 = i8::MIN;

/// Smallest model probability kept (so a model can take over again within a few updates).
const MIN_MODEL_PROBABILITY: f64 = 1e-3;

/// The normalised innovation `nu^2 / S` is clipped to this range before it enters the noise
/// estimate: above, 3 sigma (an outlier moves the estimate by at most `alpha ln 9`); below, so
/// its log stays finite.
const NIS_CLIP: [f64; 2] = [1e-4, 9.0];

/// `E[ln clip(chi2_1, 1e-4, 9)]`: the log of a unit normal's square clipped as [`NIS_CLIP`]
/// (unclipped `psi(1/2) + ln 2 = -1.2704`); the noise estimate's fixed point, so Gaussian
/// noise of the right variance leaves it where it is (checked by quadrature in the tests).
pub(crate) const MEAN_LN_CLIPPED_CHI2_1: f64 = -1.2553;

/// Prior weight of the starting noise in the online estimate, in measurements of the stream.
const NOISE_PRIOR_WEIGHT: f64 = 8.0;

impl EkfParams {
    /// Checks the poses and the config.
    pub(crate) fn new(poses: Poses, config: &TrackerConfig) -> Result<Arc<EkfParams>, TrackError> {
        check(&poses, config)?;
        let EkfConfig {
            accel_psd_m2_s3,
            interacting_models,
            imm_accel_psd_m2_s3,
            model_dwell_s,
            velocity_decay_s,
            max_position_std_m,
            good_position_std_m,
            adapt_noise,
            noise_bounds_deg,
            noise_floor_deg,
            noise_jitter_deg,
            noise_memory,
            gate_chi2,
            huber_sigma,
            max_consecutive_rejections,
            max_coast_s,
            initial_velocity_std_m_s,
            init_max_reprojection_deg,
            ..
        } = config.ekf;
        // Each stream's weight in adapting the steady model: from the white share of its
        // noise, (jitter / floor)^2, when the calibration gave both parts, ramping from 0 at a
        // half (where the slowly varying errors are as large as the white ones, the innovations
        // no longer tell motion from sensor) to 1 for white noise; 0 without a calibration.
        let white_share: [[f64; 2]; MAX_LIGHTHOUSES] = std::array::from_fn(|l| {
            std::array::from_fn(|a| match (noise_floor_deg, noise_jitter_deg) {
                (Some(floor), Some(jitter)) if floor[l][a] > 0.0 => {
                    let share = (jitter[l][a] / floor[l][a]).powi(2).min(1.0);
                    (2.0 * share - 1.0).max(0.0)
                }
                _ => 0.0,
            })
        });
        let noise = noise_rad(config);
        let model = |q| ProcessModel {
            accel_psd_m2_s3: q,
            velocity_decay_s,
        };
        let (models, model_count) = if interacting_models {
            (
                [model(imm_accel_psd_m2_s3[0]), model(imm_accel_psd_m2_s3[1])],
                2,
            )
        } else {
            ([model(accel_psd_m2_s3); MAX_MODELS], 1)
        };
        let bounds = noise_bounds_deg.map(|d: f64| d.to_radians().powi(2));
        Ok(Arc::new(EkfParams {
            poses,
            max_age_s: config.max_age_s,
            models,
            model_count,
            model_dwell_s,
            max_position_std_m,
            good_position_std_m,
            variance_rad2: noise.map(|l| l.map(|s| (s * s).clamp(bounds[0], bounds[1]))),
            adapt_noise,
            variance_bounds_rad2: bounds,
            variance_floor_rad2: noise_floor_deg
                .unwrap_or([[0.0; 2]; MAX_LIGHTHOUSES])
                .map(|l| l.map(|d: f64| d.to_radians().powi(2).clamp(bounds[0], bounds[1]))),
            white_share,
            adapt_steady: adapt_noise && model_count > 1,
            noise_memory,
            gate_chi2,
            huber_sigma,
            max_consecutive_rejections,
            max_coast_s,
            initial_velocity_std: initial_velocity_std_m_s,
            init_max_reprojection_deg,
            calibration: NO_CALIBRATIONS,
        }))
    }
}

/// One motion model's state as stored between updates: mean and the covariance's upper
/// triangle (it is symmetric; 21 numbers instead of 36), as f32: 108 bytes instead of the 336 of
/// the f64 matrices. f32 keeps 7 significant digits of every entry (a position to 0.1 um, a
/// variance to 1e-7 of itself); the update itself runs in f64. The time is the tracker's
/// (shared by its models).
#[derive(Debug, Clone, Copy, PartialEq)]
struct PackedModel {
    mean: [f32; 6],
    covariance_upper: [f32; 21],
}

impl PackedModel {
    const ZERO: PackedModel = PackedModel {
        mean: [0.0; 6],
        covariance_upper: [0.0; 21],
    };

    fn pack(state: &EkfState) -> Self {
        let mut covariance_upper = [0.0; 21];
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                covariance_upper[k] = state.covariance[(i, j)] as f32;
                k += 1;
            }
        }
        PackedModel {
            mean: std::array::from_fn(|i| state.mean[i] as f32),
            covariance_upper,
        }
    }

    fn unpack(&self, time_s: f64) -> EkfState {
        let mut covariance = Matrix6::zeros();
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                let v = f64::from(self.covariance_upper[k]);
                covariance[(i, j)] = v;
                covariance[(j, i)] = v;
                k += 1;
            }
        }
        EkfState {
            mean: Vector6::from_fn(|i, _| f64::from(self.mean[i])),
            covariance,
            time_s,
        }
    }
}

/// The EKF tracker of one mote (see the module docs). Under 1 KiB (the configuration is
/// shared, each model's covariance stored as its upper triangle), no heap per update.
#[derive(Debug, Clone)]
pub struct EkfTracker {
    params: Arc<EkfParams>,
    angles: CompactAngles,
    /// One state per motion model.
    models: [PackedModel; MAX_MODELS],
    /// The models' time, seconds; NaN before initialisation (no state).
    time_s: f64,
    /// The steady model's probability (the agile one's is its complement; 1 with one model).
    steady_probability: f32,
    /// The online angle noise variance per stream, rad^2.
    variance_rad2: [[f32; 2]; MAX_LIGHTHOUSES],
    /// Measurements of each stream in the noise estimate (saturating).
    noise_samples: [[u8; 2]; MAX_LIGHTHOUSES],
    /// Scale of the steady model's process noise ([`STEADY_SCALE_BOUNDS`]; 1 unless
    /// `adapt_steady`).
    steady_scale: f32,
    /// Per stream, the steady model's normalised innovation `nu / sqrt(S)` of its last accepted
    /// measurement, x [`INNOVATION_QUANTUM`] (clipped to +-127; [`NO_INNOVATION`]: none since
    /// the filter started or since a rejection), for the whiteness test.
    last_innovation: [[i8; 2]; MAX_LIGHTHOUSES],
    consecutive_rejections: u32,
    /// The last 16 gate decisions, bit set = rejected (newest in bit 0).
    recent_rejections: u16,
    /// Consecutive rejections per stream.
    stream_rejections: [[u8; 2]; MAX_LIGHTHOUSES],
    /// Per lighthouse, how long before the state's time its last measurement was accepted,
    /// seconds (infinite: none since the filter started).
    accepted_age_s: [f32; MAX_LIGHTHOUSES],
    stats: EkfStats,
}

/// The weight of innovation `d` sigmas away under Huber's density (Gaussian core, Laplace tails
/// beyond `k`), for the model likelihoods: one outlier cannot flip the models.
fn huber_log_likelihood(d2: f64, s: f64, k: f64) -> f64 {
    let d = d2.sqrt();
    let rho = if d <= k {
        0.5 * d2
    } else {
        k * d - 0.5 * k * k
    };
    -rho - 0.5 * s.ln()
}

impl EkfTracker {
    /// A tracker for one mote. Fails on fewer than 2 or more than [`MAX_LIGHTHOUSES`] poses or
    /// an invalid config.
    pub fn new(poses: impl Into<Poses>, config: &TrackerConfig) -> Result<Self, TrackError> {
        Ok(Self::with_params(EkfParams::new(poses.into(), config)?))
    }

    /// A tracker on already checked, shared parameters.
    pub(crate) fn with_params(params: Arc<EkfParams>) -> Self {
        let variance_rad2 = params.variance_rad2.map(|l| l.map(|v| v as f32));
        let n = params.model_count;
        EkfTracker {
            params,
            angles: CompactAngles::new(),
            models: [PackedModel::ZERO; MAX_MODELS],
            time_s: f64::NAN,
            steady_probability: 1.0 / n as f32,
            variance_rad2,
            noise_samples: [[0; 2]; MAX_LIGHTHOUSES],
            steady_scale: 1.0,
            last_innovation: [[NO_INNOVATION; 2]; MAX_LIGHTHOUSES],
            consecutive_rejections: 0,
            recent_rejections: 0,
            stream_rejections: [[0; 2]; MAX_LIGHTHOUSES],
            accepted_age_s: [f32::INFINITY; MAX_LIGHTHOUSES],
            stats: EkfStats::default(),
        }
    }

    /// The filter state (the models' mixture), once initialised.
    pub fn state(&self) -> Option<EkfState> {
        let states = self.model_states()?;
        if self.params.model_count == 1 {
            return Some(states[0]);
        }
        Some(combine(&states, &self.probabilities()))
    }

    /// Each model's state (a model not run repeats the first), once initialised.
    fn model_states(&self) -> Option<[EkfState; MAX_MODELS]> {
        if self.time_s.is_nan() {
            return None;
        }
        let n = self.params.model_count;
        Some(std::array::from_fn(|i| {
            self.models[if i < n { i } else { 0 }].unpack(self.time_s)
        }))
    }

    /// The published state of the models' current `states` (no round trip through storage).
    fn combined(&self, states: &[EkfState; MAX_MODELS]) -> EkfState {
        if self.params.model_count == 1 {
            states[0]
        } else {
            combine(states, &self.probabilities())
        }
    }

    /// Stores each model's state (their common time is the first's).
    fn store(&mut self, states: &[EkfState; MAX_MODELS]) {
        let n = self.params.model_count;
        for (stored, state) in self.models.iter_mut().zip(states.iter()).take(n) {
            *stored = PackedModel::pack(state);
        }
        self.time_s = states[0].time_s;
    }

    /// The model probabilities as f64.
    fn probabilities(&self) -> [f64; MAX_MODELS] {
        let p = f64::from(self.steady_probability);
        if self.params.model_count > 1 {
            [p, 1.0 - p]
        } else {
            [1.0, 0.0]
        }
    }

    /// Forgets the state (the next measurement re-initialises).
    fn clear_state(&mut self) {
        self.time_s = f64::NAN;
    }

    /// The probability of each motion model (`[steady, agile]` with `interacting_models`, else
    /// `[1, 0]`).
    pub fn model_probabilities(&self) -> [f64; MAX_MODELS] {
        self.probabilities()
    }

    /// The current angle noise (1 sigma) per lighthouse and axis, degrees: the starting value,
    /// adapted online from the innovations when `adapt_noise` is on.
    pub fn angle_std_deg(&self) -> [[f64; 2]; MAX_LIGHTHOUSES] {
        self.variance_rad2
            .map(|l| l.map(|v| f64::from(v).sqrt().to_degrees()))
    }

    /// The tracker's counters.
    pub fn stats(&self) -> EkfStats {
        self.stats
    }

    /// The motion model of the prediction: the model-probability-weighted spectral density
    /// (for the smoother, which runs one model).
    pub fn process(&self) -> ProcessModel {
        let models = &self.params.models[..self.params.model_count];
        let q = models
            .iter()
            .zip(self.probabilities())
            .map(|(m, p)| m.accel_psd_m2_s3 * p)
            .sum();
        ProcessModel {
            accel_psd_m2_s3: q,
            velocity_decay_s: models[0].velocity_decay_s,
        }
    }

    /// The optional publication limit on the position standard deviation, m.
    pub fn max_position_std_m(&self) -> Option<f64> {
        self.params.max_position_std_m
    }

    /// The limit of the `good` class on the position standard deviation, m.
    pub fn good_position_std_m(&self) -> f64 {
        self.params.good_position_std_m
    }

    /// The current noise of every stream, radians (for DLT fixes).
    fn noise_rad(&self) -> [[f64; 2]; MAX_LIGHTHOUSES] {
        self.variance_rad2.map(|l| l.map(|v| f64::from(v).sqrt()))
    }

    /// A DLT fix of fresh angles at `now_s` whose angles agree with each other, with its
    /// position covariance (the angles' CRB plus how far the mote may have moved since the
    /// oldest of them).
    fn fresh_fix(&self, now_s: f64) -> Option<(Fix, Matrix3<f64>)> {
        let selection =
            self.angles
                .select(self.params.poses.len(), now_s, Some(self.params.max_age_s));
        if selection.complete.len() < 2 {
            return None;
        }
        let mut fix = dlt_fix(
            &self.params.poses,
            &selection,
            now_s,
            &self.noise_rad(),
            &self.params.calibration,
            &self.angles,
            ClassLimits {
                good_position_std_m: self.params.good_position_std_m,
                max_age_s: self.params.max_age_s,
            },
        )?;
        if fix
            .reprojection_rms_deg
            .is_some_and(|r| r.is_nan() || r > self.params.init_max_reprojection_deg)
        {
            return None;
        }
        let moved = self.params.initial_velocity_std * fix.max_age_s;
        let cov = Matrix3::from(fix.covariance_m2?) + Matrix3::identity() * (moved * moved);
        fix.covariance_m2 = Some(cov.into());
        fix.quality = Quality::classify(
            fix.lighthouses,
            fix.covariance_m2.as_ref(),
            self.params.good_position_std_m,
        );
        Some((fix, cov))
    }

    /// Restarts the filter at rest at a DLT fix; returns the fix.
    fn initialise_from(&mut self, fix: Fix, position_cov: Matrix3<f64>) -> Fix {
        let state = EkfState::at_rest(
            Point3::from(fix.position_m),
            position_cov,
            self.params.initial_velocity_std,
            fix.time_s,
        );
        self.store(&[state; MAX_MODELS]);
        let n = self.params.model_count;
        self.steady_probability = 1.0 / n as f32;
        self.stats.initialisations = self.stats.initialisations.wrapping_add(1);
        self.consecutive_rejections = 0;
        self.recent_rejections = 0;
        self.stream_rejections = [[0; 2]; MAX_LIGHTHOUSES];
        self.last_innovation = [[NO_INNOVATION; 2]; MAX_LIGHTHOUSES];
        self.accepted_age_s = [f32::INFINITY; MAX_LIGHTHOUSES];
        for lighthouse in fix.lighthouses.iter() {
            if let Some(age) = self.accepted_age_s.get_mut(lighthouse) {
                *age = 0.0;
            }
        }
        fix
    }

    /// (Re-)initialises from a DLT fix of fresh angles at `now_s`; returns that fix.
    fn initialise(&mut self, now_s: f64) -> Option<Fix> {
        let (fix, cov) = self.fresh_fix(now_s)?;
        Some(self.initialise_from(fix, cov))
    }

    /// The wrong-basin check: when one stream keeps being rejected while the others are
    /// accepted, the filter may have settled on a position that explains three streams but not
    /// the fourth. A consistent fresh DLT fix far outside the filter's uncertainty (Mahalanobis
    /// distance over the 3-dof gate) restarts it there.
    fn cross_check(&mut self, state: &EkfState) -> Option<Fix> {
        let (fix, cov) = self.fresh_fix(state.time_s)?;
        let d = Point3::from(fix.position_m) - state.position();
        let combined = (state.position_covariance() + cov).try_inverse()?;
        let d2 = (d.transpose() * combined * d)[(0, 0)];
        if d2 > CROSS_CHECK_CHI2 {
            self.stats.cross_check_restarts = self.stats.cross_check_restarts.wrapping_add(1);
            Some(self.initialise_from(fix, cov))
        } else {
            None
        }
    }

    /// The fix of a (combined) state, `None` while its position is beyond the optional
    /// publication limit.
    fn fix(&self, state: &EkfState, innovation_rad: Option<f64>) -> Option<Fix> {
        let position_cov = state.position_covariance();
        let std = position_cov.trace().sqrt();
        if std.is_nan() || self.params.max_position_std_m.is_some_and(|max| std > max) {
            return None;
        }
        // Fresh (within max_age_s) lighthouses decide whether the range is observed; the fix
        // reports every lighthouse still informing it (accepted within the coast limit).
        let mut fresh = LighthouseSet::default();
        let mut lighthouses = LighthouseSet::default();
        for (index, &age) in self.accepted_age_s.iter().enumerate() {
            let age = f64::from(age);
            if age <= self.params.max_age_s {
                fresh.insert(index);
            }
            if age <= self.params.max_coast_s {
                lighthouses.insert(index);
            }
        }
        let covariance_m2: [[f64; 3]; 3] = position_cov.into();
        Some(Fix {
            time_s: state.time_s,
            position_m: [state.mean[0], state.mean[1], state.mean[2]],
            covariance_m2: Some(covariance_m2),
            method: Method::Ekf,
            reprojection_rms_deg: innovation_rad.map(|r| r.abs().to_degrees()),
            ray_distance_m: None,
            max_age_s: 0.0,
            lighthouses,
            quality: Quality::classify(
                fresh,
                Some(&covariance_m2),
                self.params.good_position_std_m,
            ),
        })
    }

    /// The IMM's mixing step before a prediction over `dt`: each model starts from the mixture
    /// of all, weighted by the probability that the motion switched (Blom & Bar-Shalom 1988).
    /// Returns the predicted model probabilities `c_j`.
    fn mix(&self, states: &mut [EkfState; MAX_MODELS], dt: f64) -> [f64; MAX_MODELS] {
        let n = self.params.model_count;
        if n == 1 {
            return [1.0, 0.0];
        }
        let switch = (dt.max(0.0) / self.params.model_dwell_s).min(0.5);
        let mu = self.probabilities();
        // c_j = sum_i pi_ij mu_i, with pi_ii = 1 - switch, pi_ij = switch (two models).
        let c = [
            (1.0 - switch) * mu[0] + switch * mu[1],
            switch * mu[0] + (1.0 - switch) * mu[1],
        ];
        let originals = *states;
        for j in 0..n {
            let weights: [f64; MAX_MODELS] = std::array::from_fn(|i| {
                let pi = if i == j { 1.0 - switch } else { switch };
                pi * mu[i] / c[j]
            });
            states[j] = combine(&originals, &weights);
        }
        c
    }

    /// Feeds one innovation into the stream's noise estimate: covariance matching, whose fixed
    /// point is an innovation variance `S = H P H^T + R` equal to the innovations' (Mohamed &
    /// Schwarz 1999), reached in the log domain. Each innovation moves `ln R` by
    /// `alpha (R / S) (ln(nu^2 / S) - E[ln chi2_1])`, exponentially averaged over `noise_memory`
    /// measurements and bounded:
    /// - the log makes it fast from far away (a prior 17x too large is learned in seconds; the
    ///   residual-based form `R += alpha (R^2 / S)(nu^2 / S - 1)` can shrink `R` by at most
    ///   `alpha` per measurement and took minutes) and robust (an outlier moves `ln R` by at
    ///   most `alpha ln 9`; `nu^2 / S` is clipped to [1e-4, 9]);
    /// - the factor `R / S` keeps it still while the state is uncertain (`H P H^T >> R`): an
    ///   innovation then says little about the sensor (`nu^2 - H P H^T` as the estimate went
    ///   negative there and collapsed to the lower bound).
    ///
    /// The estimate stays above the calibration's residuals when the poses file gave them
    /// (`noise_floor_deg`): the slowly varying part of the error never shows in the innovations.
    fn adapt_noise(&mut self, lighthouse: usize, axis: usize, nu: f64, s: f64) {
        if !self.params.adapt_noise || s.is_nan() || s <= 0.0 {
            return;
        }
        let variance = &mut self.variance_rad2[lighthouse][axis];
        let r = f64::from(*variance);
        let nis = (nu * nu / s).clamp(NIS_CLIP[0], NIS_CLIP[1]);
        let samples = &mut self.noise_samples[lighthouse][axis];
        *samples = samples.saturating_add(1);
        let alpha = 1.0 / (NOISE_PRIOR_WEIGHT + f64::from(*samples)).min(self.params.noise_memory);
        let step = alpha * (r / s).min(1.0) * (nis.ln() - MEAN_LN_CLIPPED_CHI2_1);
        let [low, high] = self.params.variance_bounds_rad2;
        let low = low.max(self.params.variance_floor_rad2[lighthouse][axis]);
        *variance = (r * step.exp()).clamp(low, high) as f32;
    }
}

impl EkfTracker {
    /// Feeds the steady model's innovation into the scale of its process noise, while it is
    /// the likelier model: `ln scale` moves by `w (H P H^T / S)(ln clip(nu^2 / S) - E[ln chi2_1])
    /// / noise_memory`, the same fixed point as the angle noise's (a normalised innovation of
    /// one) with the prediction's share of `S` in place of the sensor's, weighted by the
    /// stream's white share `w` (the calibration's jitter over its residuals, squared): only
    /// innovations of a receiver whose errors are white say something about the motion.
    ///
    /// On the other streams (no calibration, or errors mostly slow) the size of an innovation
    /// cannot tell motion from sensor: the angle noise's estimate takes whatever the prediction
    /// does not claim, so a steady model noisier than the motion drives it below the sensor's
    /// noise (the covariance then overconfident, worse by the minute). What does tell them apart
    /// is the innovations' whiteness (Mehra, *IEEE TAC* 15(2), 1970): those of a filter with the
    /// right gain are uncorrelated; a gain too high (motion noise too large for the sensor's)
    /// carries each angle's error into the next prediction of its stream, whose innovation then
    /// correlates negatively with it; a gain too low lags the motion and they correlate
    /// positively. So `ln scale` moves by the product of the stream's last two normalised
    /// innovations (each clipped to 4 sigma) over `noise_memory`, while the steady model is the
    /// likelier one: its fixed point is uncorrelated innovations.
    ///
    /// `likelier`: the steady model has at least half the probability; `gated`: the gate
    /// rejects the measurement (the whiteness test skips it and starts the stream afresh).
    #[allow(clippy::too_many_arguments)]
    fn adapt_steady(
        &mut self,
        lighthouse: usize,
        axis: usize,
        nu: f64,
        s: f64,
        r: f64,
        likelier: bool,
        gated: bool,
    ) {
        let w = self.params.white_share[lighthouse][axis];
        if s.is_nan() || s <= 0.0 || (gated && w <= 0.0) {
            self.last_innovation[lighthouse][axis] = NO_INNOVATION;
            return;
        }
        let normalised = (nu / s.sqrt()).clamp(-WHITENESS_CLIP, WHITENESS_CLIP);
        let previous = std::mem::replace(
            &mut self.last_innovation[lighthouse][axis],
            (normalised * INNOVATION_QUANTUM).round() as i8,
        );
        if !likelier {
            return;
        }
        let step = if w > 0.0 {
            let nis = (nu * nu / s).clamp(NIS_CLIP[0], NIS_CLIP[1]);
            let share = ((s - r) / s).clamp(0.0, 1.0);
            w * share * (nis.ln() - MEAN_LN_CLIPPED_CHI2_1)
        } else if previous != NO_INNOVATION {
            normalised * f64::from(previous) / INNOVATION_QUANTUM
        } else {
            return;
        };
        self.steady_scale = (f64::from(self.steady_scale) * (step / self.params.noise_memory).exp())
            .clamp(STEADY_SCALE_BOUNDS[0], STEADY_SCALE_BOUNDS[1])
            as f32;
    }

    /// The scale of the steady model's process noise in use (1 unless it adapts).
    pub fn steady_process_scale(&self) -> f64 {
        f64::from(self.steady_scale)
    }
}

/// The Gaussian mixture of `states` with `weights` collapsed to one: the weighted mean and the
/// weighted covariances plus the spread of the means.
fn combine(states: &[EkfState; MAX_MODELS], weights: &[f64; MAX_MODELS]) -> EkfState {
    let mut mean = Vector6::zeros();
    for (s, w) in states.iter().zip(weights) {
        mean += s.mean * *w;
    }
    let mut covariance = Matrix6::zeros();
    for (s, w) in states.iter().zip(weights) {
        let d = s.mean - mean;
        covariance += (s.covariance + d * d.transpose()) * *w;
    }
    EkfState {
        mean,
        covariance,
        time_s: states[0].time_s,
    }
}

impl Tracker for EkfTracker {
    fn name(&self) -> &'static str {
        super::TrackerKind::Ekf.name()
    }

    fn update(&mut self, measurement: &Measurement) -> Option<Fix> {
        if !is_usable(measurement, self.params.poses.len()) {
            return None;
        }
        self.angles.insert(measurement);
        let now = measurement.time_s;
        let Some(mut states) = self.model_states() else {
            return self.initialise(now);
        };
        let dt = now - self.time_s;
        let since_accepted = self
            .accepted_age_s
            .iter()
            .copied()
            .fold(f32::INFINITY, f32::min);
        if dt + f64::from(since_accepted) > self.params.max_coast_s {
            // Too long without an accepted angle: the prediction is no longer trusted.
            self.clear_state();
            return self.initialise(now);
        }
        if dt > 0.0 {
            for age in &mut self.accepted_age_s {
                *age += dt as f32;
            }
        }
        let n = self.params.model_count;
        let c = self.mix(&mut states, dt);
        for (j, (state, model)) in states
            .iter_mut()
            .zip(&self.params.models)
            .take(n)
            .enumerate()
        {
            if j == 0 && self.params.adapt_steady {
                let scaled = ProcessModel {
                    accel_psd_m2_s3: model.accel_psd_m2_s3 * f64::from(self.steady_scale),
                    ..*model
                };
                state.predict(now, &scaled, None);
            } else {
                state.predict(now, model, None);
            }
        }
        let lighthouse = measurement.lighthouse;
        let axis = measurement.axis;
        let variance = f64::from(self.variance_rad2[lighthouse][axis.index()]);
        let pose = &self.params.poses[lighthouse];
        let calibration = &self.params.calibration[lighthouse];
        // Per model: h(x), the ideal angle, distorted by the lighthouse's factory calibration if
        // it has one (the Jacobian chained through the distortion's), and the innovation.
        let mut innovations = [(0.0, 0.0, Vector6::zeros()); MAX_MODELS];
        for j in 0..n {
            let prediction = match calibration {
                None => predict_angle(pose, &states[j].position(), axis),
                Some(cal) => predict_distorted_angle(pose, &states[j].position(), axis, cal),
            };
            let Some(prediction) = prediction else {
                // Behind the lighthouse: no usable prediction; keep the predicted states.
                return self.reject(&states, c, None, lighthouse, axis.index());
            };
            innovations[j] = states[j].innovation(
                measurement.angle_rad,
                prediction.angle_rad,
                &prediction.gradient,
                variance,
            );
        }
        // The mixture's innovation and its variance, for the gate and the noise estimate.
        let nu_bar: f64 = (0..n).map(|j| c[j] * innovations[j].0).sum();
        let s_bar: f64 = (0..n)
            .map(|j| c[j] * (innovations[j].1 + (innovations[j].0 - nu_bar).powi(2)))
            .sum();
        self.adapt_noise(lighthouse, axis.index(), nu_bar, s_bar);
        let gated = nu_bar * nu_bar > self.params.gate_chi2 * s_bar;
        if self.params.adapt_steady {
            let (nu, s, _) = innovations[0];
            self.adapt_steady(
                lighthouse,
                axis.index(),
                nu,
                s,
                variance,
                c[0] >= 0.5,
                gated,
            );
        }
        if gated {
            return self.reject(&states, c, Some(nu_bar), lighthouse, axis.index());
        }
        // Huber weighting: beyond `huber_sigma` the innovation's influence stays that of a
        // `huber_sigma` one (the seed data's errors are heavy-tailed), so one bad angle that
        // passes the gate cannot throw the filter into a wrong basin.
        let mut log_likelihood = [0.0; MAX_MODELS];
        for j in 0..n {
            let (nu, s, pht) = innovations[j];
            let d2 = nu * nu / s;
            let d = d2.sqrt();
            let s_eff = if d > self.params.huber_sigma {
                s * d / self.params.huber_sigma
            } else {
                s
            };
            states[j].correct(nu, s_eff, &pht);
            log_likelihood[j] = huber_log_likelihood(d2, s, self.params.huber_sigma);
        }
        if n > 1 {
            let best = log_likelihood[..n].iter().copied().fold(f64::MIN, f64::max);
            let mut total = 0.0;
            let mut mu = [0.0; MAX_MODELS];
            for j in 0..n {
                mu[j] = c[j] * (log_likelihood[j] - best).exp();
                total += mu[j];
            }
            for m in &mut mu[..n] {
                *m = (*m / total).max(MIN_MODEL_PROBABILITY);
            }
            let total: f64 = mu[..n].iter().sum();
            self.steady_probability = (mu[0] / total) as f32;
        }
        self.store(&states);
        self.stats.accepted = self.stats.accepted.wrapping_add(1);
        self.consecutive_rejections = 0;
        self.recent_rejections <<= 1;
        self.stream_rejections[lighthouse][axis.index()] = 0;
        self.accepted_age_s[lighthouse] = 0.0;
        let combined = self.combined(&states);
        self.fix(&combined, Some(nu_bar))
    }

    fn reset(&mut self) {
        self.angles.clear();
        self.clear_state();
        self.consecutive_rejections = 0;
        self.recent_rejections = 0;
        self.stream_rejections = [[0; 2]; MAX_LIGHTHOUSES];
        self.accepted_age_s = [f32::INFINITY; MAX_LIGHTHOUSES];
    }

    fn adaptation(&self) -> Option<crate::Adaptation> {
        Some(crate::Adaptation {
            angle_std_deg: self.angle_std_deg(),
            motion_models: (self.params.model_count > 1).then(|| self.probabilities()),
            steady_process_scale: self
                .params
                .adapt_steady
                .then(|| f64::from(self.steady_scale)),
        })
    }

    fn set_factory_calibration(
        &mut self,
        lighthouse: usize,
        calibration: Option<FactoryCalibration>,
    ) {
        if calibration::changes(&self.params.calibration, lighthouse, calibration) {
            calibration::set(
                &mut Arc::make_mut(&mut self.params).calibration,
                lighthouse,
                calibration,
            );
            // The state was estimated under the old measurement model (a change moves the
            // predicted angles by up to a few degrees): restart from the next fresh DLT fix,
            // which uses the new calibration. The stored angles are raw, so they stay valid.
            self.clear_state();
        }
    }
}

impl EkfTracker {
    /// A measurement the gate rejected (or that had no prediction): the predicted states are
    /// kept, the recovery rules run, and the predicted fix is returned.
    fn reject(
        &mut self,
        states: &[EkfState; MAX_MODELS],
        c: [f64; MAX_MODELS],
        innovation_rad: Option<f64>,
        lighthouse: usize,
        axis: usize,
    ) -> Option<Fix> {
        self.store(states);
        self.steady_probability = c[0] as f32;
        self.stats.rejected = self.stats.rejected.wrapping_add(1);
        self.last_innovation[lighthouse][axis] = NO_INNOVATION;
        self.consecutive_rejections += 1;
        self.recent_rejections = (self.recent_rejections << 1) | 1;
        let stream = &mut self.stream_rejections[lighthouse][axis];
        *stream = stream.saturating_add(1);
        let stream_rejections = *stream;
        let combined = self.combined(states);
        if self.consecutive_rejections >= self.params.max_consecutive_rejections
            || self.recent_rejections.count_ones() >= RECENT_REJECTIONS_LOST
        {
            // Many rejections in a row, or most of the recent ones: the mote has likely jumped
            // or the filter is lost; restart from the fresh angles if they agree with each
            // other, else keep coasting.
            if let Some(fix) = self.initialise(combined.time_s) {
                return Some(fix);
            }
        } else if stream_rejections >= STREAM_REJECTIONS_CHECK
            && let Some(fix) = self.cross_check(&combined)
        {
            return Some(fix);
        }
        self.fix(&combined, innovation_rad)
    }
}

#[cfg(test)]
mod tests;
