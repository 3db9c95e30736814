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
//! is re-acquired rather than lost. A fix is published while the position's standard deviation
//! is at most `max_position_std_m`.

use super::dlt::{dlt_fix, noise_rad};
use super::poses::{Poses, check};
use crate::angles::{LatestAngles, is_usable};
use crate::calibration::{self, Calibrations, NO_CALIBRATIONS};
use crate::model::{predict_angle, predict_distorted_angle};
use crate::{
    EkfConfig, Fix, LighthouseSet, MAX_LIGHTHOUSES, Measurement, Method, TrackError, Tracker,
    TrackerConfig,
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
    process: ProcessModel,
    max_position_std_m: f64,
    variance_rad2: [[f64; 2]; MAX_LIGHTHOUSES],
    noise_rad: [[f64; 2]; MAX_LIGHTHOUSES],
    gate_chi2: f64,
    huber_sigma: f64,
    max_consecutive_rejections: u32,
    max_coast_s: f64,
    initial_velocity_std: f64,
    init_max_reprojection_deg: f64,
    calibration: Calibrations,
}

impl EkfParams {
    /// Checks the poses and the config.
    pub(crate) fn new(poses: Poses, config: &TrackerConfig) -> Result<Arc<EkfParams>, TrackError> {
        check(&poses, config)?;
        let EkfConfig {
            accel_psd_m2_s3,
            velocity_decay_s,
            max_position_std_m,
            gate_chi2,
            huber_sigma,
            max_consecutive_rejections,
            max_coast_s,
            initial_velocity_std_m_s,
            init_max_reprojection_deg,
            ..
        } = config.ekf;
        let noise = noise_rad(config);
        Ok(Arc::new(EkfParams {
            poses,
            max_age_s: config.max_age_s,
            process: ProcessModel {
                accel_psd_m2_s3,
                velocity_decay_s,
            },
            max_position_std_m,
            variance_rad2: noise.map(|l| l.map(|s| s * s)),
            noise_rad: noise,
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

/// An [`EkfState`] as stored between updates: the covariance as its upper triangle (it is
/// symmetric; 21 numbers instead of 36), 224 bytes instead of the 352 of an
/// `Option<EkfState>`. A NaN time marks "no state" (a state's time is a finite measurement
/// time).
#[derive(Debug, Clone, Copy, PartialEq)]
struct PackedState {
    mean: [f64; 6],
    covariance_upper: [f64; 21],
    time_s: f64,
}

impl PackedState {
    const NONE: PackedState = PackedState {
        mean: [0.0; 6],
        covariance_upper: [0.0; 21],
        time_s: f64::NAN,
    };

    fn get(&self) -> Option<EkfState> {
        (!self.time_s.is_nan()).then(|| self.unpack())
    }

    fn pack(state: &EkfState) -> Self {
        let mut covariance_upper = [0.0; 21];
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                covariance_upper[k] = state.covariance[(i, j)];
                k += 1;
            }
        }
        PackedState {
            mean: state.mean.into(),
            covariance_upper,
            time_s: state.time_s,
        }
    }

    fn unpack(&self) -> EkfState {
        let mut covariance = Matrix6::zeros();
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                covariance[(i, j)] = self.covariance_upper[k];
                covariance[(j, i)] = self.covariance_upper[k];
                k += 1;
            }
        }
        EkfState {
            mean: Vector6::from(self.mean),
            covariance,
            time_s: self.time_s,
        }
    }
}

/// The EKF tracker of one mote (see the module docs). About 0.4 KiB (the configuration is
/// shared, the covariance stored as its upper triangle), no heap per update.
#[derive(Debug, Clone)]
pub struct EkfTracker {
    params: Arc<EkfParams>,
    angles: LatestAngles,
    state: PackedState,
    consecutive_rejections: u32,
    /// The last 16 gate decisions, bit set = rejected (newest in bit 0).
    recent_rejections: u16,
    /// Consecutive rejections per stream.
    stream_rejections: [[u8; 2]; MAX_LIGHTHOUSES],
    last_accepted_s: f64,
    last_accepted_by_lighthouse: [f64; MAX_LIGHTHOUSES],
    stats: EkfStats,
}

impl EkfTracker {
    /// A tracker for one mote. Fails on fewer than 2 or more than [`MAX_LIGHTHOUSES`] poses or
    /// an invalid config.
    pub fn new(poses: impl Into<Poses>, config: &TrackerConfig) -> Result<Self, TrackError> {
        Ok(Self::with_params(EkfParams::new(poses.into(), config)?))
    }

    /// A tracker on already checked, shared parameters.
    pub(crate) fn with_params(params: Arc<EkfParams>) -> Self {
        EkfTracker {
            params,
            angles: LatestAngles::new(),
            state: PackedState::NONE,
            consecutive_rejections: 0,
            recent_rejections: 0,
            stream_rejections: [[0; 2]; MAX_LIGHTHOUSES],
            last_accepted_s: f64::NEG_INFINITY,
            last_accepted_by_lighthouse: [f64::NEG_INFINITY; MAX_LIGHTHOUSES],
            stats: EkfStats::default(),
        }
    }

    /// The filter state, once initialised.
    pub fn state(&self) -> Option<EkfState> {
        self.state.get()
    }

    /// The tracker's counters.
    pub fn stats(&self) -> EkfStats {
        self.stats
    }

    /// The motion model of the prediction.
    pub fn process(&self) -> ProcessModel {
        self.params.process
    }

    /// The largest position standard deviation (sqrt of the covariance trace) published, m.
    pub fn max_position_std_m(&self) -> f64 {
        self.params.max_position_std_m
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
        let fix = dlt_fix(
            &self.params.poses,
            &selection,
            now_s,
            &self.params.noise_rad,
            &self.params.calibration,
            &self.angles,
        )?;
        if fix
            .reprojection_rms_deg
            .is_some_and(|r| r.is_nan() || r > self.params.init_max_reprojection_deg)
        {
            return None;
        }
        let moved = self.params.initial_velocity_std * fix.max_age_s;
        let cov = Matrix3::from(fix.covariance_m2?) + Matrix3::identity() * (moved * moved);
        Some((fix, cov))
    }

    /// Restarts the filter at rest at a DLT fix; returns the fix.
    fn initialise_from(&mut self, fix: Fix, position_cov: Matrix3<f64>) -> Fix {
        self.state = PackedState::pack(&EkfState::at_rest(
            Point3::from(fix.position_m),
            position_cov,
            self.params.initial_velocity_std,
            fix.time_s,
        ));
        self.stats.initialisations = self.stats.initialisations.wrapping_add(1);
        self.consecutive_rejections = 0;
        self.recent_rejections = 0;
        self.stream_rejections = [[0; 2]; MAX_LIGHTHOUSES];
        self.last_accepted_s = fix.time_s;
        for lighthouse in fix.lighthouses.iter() {
            self.last_accepted_by_lighthouse[lighthouse] = fix.time_s;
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

    /// The fix of a state, `None` while its position is too uncertain to publish.
    fn fix(&self, state: &EkfState, innovation_rad: Option<f64>) -> Option<Fix> {
        let position_cov = state.position_covariance();
        let std = position_cov.trace().sqrt();
        if std.is_nan() || std > self.params.max_position_std_m {
            return None;
        }
        let mut lighthouses = LighthouseSet::default();
        for (index, &t) in self.last_accepted_by_lighthouse.iter().enumerate() {
            if state.time_s - t <= self.params.max_age_s {
                lighthouses.insert(index);
            }
        }
        Some(Fix {
            time_s: state.time_s,
            position_m: [state.mean[0], state.mean[1], state.mean[2]],
            covariance_m2: Some(position_cov.into()),
            method: Method::Ekf,
            reprojection_rms_deg: innovation_rad.map(|r| r.abs().to_degrees()),
            ray_distance_m: None,
            max_age_s: 0.0,
            lighthouses,
        })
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
        let Some(mut state) = self.state.get() else {
            return self.initialise(now);
        };
        if now - self.last_accepted_s > self.params.max_coast_s {
            // Too long without an accepted angle: the prediction is no longer trusted.
            self.state = PackedState::NONE;
            return self.initialise(now);
        }
        state.predict(now, &self.params.process, None);
        let lighthouse = measurement.lighthouse;
        let axis = measurement.axis;
        // h(x): the ideal angle, distorted by the lighthouse's factory calibration if it has one
        // (the Jacobian chained through the distortion's).
        let pose = &self.params.poses[lighthouse];
        let prediction = match &self.params.calibration[lighthouse] {
            None => predict_angle(pose, &state.position(), axis),
            Some(c) => predict_distorted_angle(pose, &state.position(), axis, c),
        };
        let accepted = prediction.map(|prediction| {
            let variance = self.params.variance_rad2[lighthouse][axis.index()];
            let (nu, s, pht) = state.innovation(
                measurement.angle_rad,
                prediction.angle_rad,
                &prediction.gradient,
                variance,
            );
            (nu, s, pht, nu * nu <= self.params.gate_chi2 * s)
        });
        match accepted {
            Some((nu, s, pht, true)) => {
                // Huber weighting: beyond `huber_sigma` the innovation's influence stays that of
                // a `huber_sigma` one (the seed data's errors are heavy-tailed), so one bad
                // angle that passes the gate cannot throw the filter into a wrong basin.
                let d = nu.abs() / s.sqrt();
                let s_eff = if d > self.params.huber_sigma {
                    s * d / self.params.huber_sigma
                } else {
                    s
                };
                state.correct(nu, s_eff, &pht);
                self.state = PackedState::pack(&state);
                self.stats.accepted = self.stats.accepted.wrapping_add(1);
                self.consecutive_rejections = 0;
                self.recent_rejections <<= 1;
                self.stream_rejections[lighthouse][axis.index()] = 0;
                self.last_accepted_s = now;
                self.last_accepted_by_lighthouse[lighthouse] = now;
                self.fix(&state, Some(nu))
            }
            rejected => {
                self.stats.rejected = self.stats.rejected.wrapping_add(1);
                self.consecutive_rejections += 1;
                self.recent_rejections = (self.recent_rejections << 1) | 1;
                let stream = &mut self.stream_rejections[lighthouse][axis.index()];
                *stream = stream.saturating_add(1);
                let stream_rejections = *stream;
                self.state = PackedState::pack(&state);
                if self.consecutive_rejections >= self.params.max_consecutive_rejections
                    || self.recent_rejections.count_ones() >= RECENT_REJECTIONS_LOST
                {
                    // Many rejections in a row, or most of the recent ones: the mote has
                    // likely jumped or the filter is lost; restart from the fresh angles if
                    // they agree with each other, else keep coasting.
                    if let Some(fix) = self.initialise(now) {
                        return Some(fix);
                    }
                } else if stream_rejections >= STREAM_REJECTIONS_CHECK
                    && let Some(fix) = self.cross_check(&state)
                {
                    return Some(fix);
                }
                self.fix(&state, rejected.map(|r| r.0))
            }
        }
    }

    fn reset(&mut self) {
        self.angles.clear();
        self.state = PackedState::NONE;
        self.consecutive_rejections = 0;
        self.recent_rejections = 0;
        self.stream_rejections = [[0; 2]; MAX_LIGHTHOUSES];
        self.last_accepted_s = f64::NEG_INFINITY;
        self.last_accepted_by_lighthouse = [f64::NEG_INFINITY; MAX_LIGHTHOUSES];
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
            self.state = PackedState::NONE;
        }
    }
}

#[cfg(test)]
mod tests;
