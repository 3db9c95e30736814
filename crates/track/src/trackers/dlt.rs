//! DLT trackers: `latest` (the paper's method: the most recent angle of every stream, however
//! old) and `fresh-dlt` (only angles younger than a maximum age). A fix's covariance is its
//! angles' Cramer-Rao bound plus the displacement the mote's motion between their times makes
//! (its velocity taken from its own fixes).

use super::poses::{Poses, check};
use crate::angles::{AngleStore, LatestAngles, Selection, StoredAngle, is_usable};
use crate::calibration::{self, Calibrations, NO_CALIBRATIONS};
use crate::model::{position_crb, predict_angle};
use crate::{
    Axis, Fix, LighthouseSet, MAX_LIGHTHOUSES, Measurement, Method, Quality, Tracker, TrackerConfig,
};
use lighthouse_geometry::{FactoryCalibration, LighthousePose, triangulate, triangulate2};
use nalgebra::{Matrix3, Point3, Vector3};
use std::sync::Arc;

/// What a DLT tracker needs besides its angles, built once and shared by the trackers of many
/// motes (an `Arc`: a tracker holds 8 bytes of it, not a copy of the config). The factory
/// calibrations live here too: setting one copies the parameters once (copy on write), and
/// the trackers a calibrated `TrackerFactory` builds share them.
#[derive(Debug, Clone)]
pub(crate) struct DltParams {
    poses: Poses,
    max_age_s: f64,
    noise_rad: [[f64; 2]; MAX_LIGHTHOUSES],
    good_position_std_m: f64,
    calibration: Calibrations,
}

impl DltParams {
    /// Checks the poses and the config.
    pub(crate) fn new(
        poses: Poses,
        config: &TrackerConfig,
    ) -> Result<Arc<DltParams>, crate::TrackError> {
        check(&poses, config)?;
        Ok(Arc::new(DltParams {
            poses,
            max_age_s: config.max_age_s,
            noise_rad: noise_rad(config),
            good_position_std_m: config.ekf.good_position_std_m,
            calibration: NO_CALIBRATIONS,
        }))
    }
}

/// Sets one lighthouse's factory calibration in shared parameters, copying them only when the
/// value changes (so setting the same calibration on many trackers keeps them shared).
pub(crate) fn set_params_calibration(
    params: &mut Arc<DltParams>,
    lighthouse: usize,
    calibration: Option<FactoryCalibration>,
) {
    if calibration::changes(&params.calibration, lighthouse, calibration) {
        calibration::set(
            &mut Arc::make_mut(params).calibration,
            lighthouse,
            calibration,
        );
    }
}

/// What decides a fix's [`Quality`]: the `good` class's largest 1-sigma and the age of an
/// angle that still counts as fresh.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ClassLimits {
    pub(crate) good_position_std_m: f64,
    pub(crate) max_age_s: f64,
}

/// Angle noise per lighthouse and axis in radians, from the config's degrees.
pub(crate) fn noise_rad(config: &TrackerConfig) -> [[f64; 2]; MAX_LIGHTHOUSES] {
    config.angle_std_deg().map(|l| l.map(f64::to_radians))
}

/// A DLT fix (geometry's `triangulate`, one row per angle) from a selection of angles at time
/// `now_s`, with the position covariance of the chosen angles' noise (their Cramer-Rao bound,
/// which the DLT reaches to first order). The angles of lighthouses with a factory calibration
/// are corrected first (pairwise; a missing partner is the latest angle in `latest`). `None`
/// when the geometry is degenerate or a correction fails.
pub(crate) fn dlt_fix(
    poses: &[LighthousePose],
    selection: &Selection,
    now_s: f64,
    noise_rad: &[[f64; 2]; MAX_LIGHTHOUSES],
    calibrations: &Calibrations,
    latest: &AngleStore<impl StoredAngle>,
    limits: ClassLimits,
) -> Option<Fix> {
    let ClassLimits {
        good_position_std_m,
        max_age_s,
    } = limits;
    let mut corrected;
    let selection = if calibrations.iter().any(Option::is_some) {
        corrected = *selection;
        if !calibration::correct_selection(&mut corrected, latest, calibrations) {
            return None;
        }
        &corrected
    } else {
        selection
    };
    let observations = selection.observations();
    // The common case (two lighthouses, four angles) takes geometry's allocation-free path.
    let triangulation = if selection.rows == 4 && selection.complete.len() == 2 {
        let (a, b) = (observations[0].lighthouse, observations[2].lighthouse);
        let angles = [0, 1, 2, 3].map(|i| observations[i].angle_rad);
        triangulate2(poses.get(a)?, poses.get(b)?, &angles).ok()?
    } else {
        triangulate(poses, observations).ok()?
    };
    let p = triangulation.position;
    if !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    let covariance = position_crb(
        &p,
        observations.iter().filter_map(|o| {
            let pose = poses.get(o.lighthouse)?;
            Some((pose, o.axis, noise_rad[o.lighthouse][o.axis.index()]))
        }),
    )
    .filter(|c| c.iter().all(|v| v.is_finite()))
    .map(|c| c.into());
    let fresh = fresh_lighthouses(selection.lighthouses, now_s, latest, max_age_s);
    let quality = Quality::classify(fresh, covariance.as_ref(), good_position_std_m);
    Some(Fix {
        time_s: now_s,
        position_m: [p.x, p.y, p.z],
        covariance_m2: covariance,
        method: Method::Dlt,
        reprojection_rms_deg: Some(triangulation.reprojection_rms_deg),
        ray_distance_m: triangulation.ray_distance_m,
        max_age_s: (now_s - selection.oldest_time_s).max(0.0),
        lighthouses: selection.lighthouses,
        quality,
    })
}

/// The shortest span of fixes a DLT tracker takes the mote's velocity over, seconds: over a
/// shorter one the fixes' noise (mm) divided by the span (ms) would swamp it.
const VELOCITY_SPAN_S: f64 = 0.1;
/// The longest: older fixes say little about the velocity now.
const VELOCITY_MAX_SPAN_S: f64 = 1.0;

/// Of `lighthouses`, those with an angle at most `max_age_s` old at `now_s`: the class counts
/// only these (`latest` fixes from stale angles are not well observed, whatever their angles'
/// covariance says).
fn fresh_lighthouses(
    lighthouses: LighthouseSet,
    now_s: f64,
    latest: &AngleStore<impl StoredAngle>,
    max_age_s: f64,
) -> LighthouseSet {
    let mut fresh = LighthouseSet::default();
    for lighthouse in lighthouses.iter() {
        let is_fresh = [Axis::Azimuth, Axis::Elevation].into_iter().any(|axis| {
            latest
                .get(lighthouse, axis)
                .is_some_and(|a| now_s - a.time_s <= max_age_s)
        });
        if is_fresh {
            fresh.insert(lighthouse);
        }
    }
    fresh
}

/// [`fresh_lighthouses`] of a fix's lighthouses at its time.
fn fresh_of(fix: &Fix, latest: &LatestAngles, max_age_s: f64) -> LighthouseSet {
    fresh_lighthouses(fix.lighthouses, fix.time_s, latest, max_age_s)
}

/// The state of a DLT tracker: the shared parameters, the latest angle of every stream, and the
/// mote's velocity from its fixes (for the covariance of fixes from angles of different ages).
#[derive(Debug, Clone)]
struct DltCore {
    params: Arc<DltParams>,
    angles: LatestAngles,
    /// A past fix (time, position) the velocity is taken from.
    anchor: Option<(f64, [f32; 3])>,
    /// The velocity between the last two anchors, m/s.
    velocity: Option<[f32; 3]>,
}

impl DltCore {
    fn new(params: Arc<DltParams>) -> Self {
        DltCore {
            params,
            angles: LatestAngles::new(),
            anchor: None,
            velocity: None,
        }
    }

    fn clear(&mut self) {
        self.angles.clear();
        self.anchor = None;
        self.velocity = None;
    }

    /// Adds to `fix`'s covariance what the motion between its angles' times makes of it. On a
    /// mote moving at `v`, the angle of stream `i` measured `a_i` before the fix is off the
    /// angle at the fix's time by `-g_i . v a_i` (`g_i` its gradient at the fix); through the
    /// least squares the DLT solves (weights `w_i = 1 / sigma_i^2`) that moves the position by
    /// `D v`, `D = -(sum w g g^T)^-1 sum w a g g^T`. The velocity is taken over at least
    /// [`VELOCITY_SPAN_S`] of the mote's fixes, so its direction lags a turning mote: it enters
    /// as `N(v, |v|^2 / 3 I)`, `C += D (v v^T + |v|^2 / 3 I) D^T`. Then moves the velocity's
    /// anchor on.
    fn add_motion(&mut self, fix: &mut Fix, selection: &Selection) {
        let now = fix.time_s;
        let position = fix.position_m.map(|x| x as f32);
        match self.anchor {
            Some((t, p)) if now - t >= VELOCITY_SPAN_S && now - t <= VELOCITY_MAX_SPAN_S => {
                let dt = (now - t) as f32;
                self.velocity = Some(std::array::from_fn(|k| (position[k] - p[k]) / dt));
                self.anchor = Some((now, position));
            }
            Some((t, _)) if now - t <= VELOCITY_MAX_SPAN_S && now >= t => {}
            _ => {
                self.anchor = Some((now, position));
                self.velocity = None;
            }
        }
        let fresh = fresh_of(fix, &self.angles, self.params.max_age_s);
        let (Some(v), Some(covariance)) = (self.velocity, fix.covariance_m2.as_mut()) else {
            return;
        };
        let v = Vector3::from(v.map(f64::from));
        let p = Point3::from(fix.position_m);
        let mut normal = Matrix3::zeros();
        let mut aged = Matrix3::zeros();
        for o in selection.observations() {
            let (Some(pose), Some(angle)) = (
                self.params.poses.get(o.lighthouse),
                self.angles.get(o.lighthouse, o.axis),
            ) else {
                continue;
            };
            let Some(prediction) = predict_angle(pose, &p, o.axis) else {
                continue;
            };
            let sigma = self.params.noise_rad[o.lighthouse][o.axis.index()];
            let w = 1.0 / (sigma * sigma);
            let gg = prediction.gradient * prediction.gradient.transpose();
            normal += gg * w;
            aged += gg * (w * (now - angle.time_s).max(0.0));
        }
        let Some(inverse) = normal.try_inverse() else {
            return;
        };
        let d = -(inverse * aged);
        let velocity = v * v.transpose() + Matrix3::identity() * (v.norm_squared() / 3.0);
        let motion = d * velocity * d.transpose();
        for (i, row) in covariance.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c += motion[(i, j)];
            }
        }
        fix.quality = Quality::classify(fresh, Some(covariance), self.params.good_position_std_m);
    }

    /// Stores `measurement` and, when the angles no older than `max_age_s` (`None`: any age)
    /// give both angles of at least `min_complete` lighthouses, makes a DLT fix from them.
    fn update(
        &mut self,
        measurement: &Measurement,
        max_age_s: Option<f64>,
        min_complete: usize,
    ) -> Option<Fix> {
        let lighthouses = self.params.poses.len();
        if !is_usable(measurement, lighthouses) {
            return None;
        }
        self.angles.insert(measurement);
        let selection = self
            .angles
            .select(lighthouses, measurement.time_s, max_age_s);
        if selection.complete.len() < min_complete {
            return None;
        }
        let mut fix = dlt_fix(
            &self.params.poses,
            &selection,
            measurement.time_s,
            &self.params.noise_rad,
            &self.params.calibration,
            &self.angles,
            ClassLimits {
                good_position_std_m: self.params.good_position_std_m,
                max_age_s: self.params.max_age_s,
            },
        )?;
        self.add_motion(&mut fix, &selection);
        Some(fix)
    }

    fn set_factory_calibration(
        &mut self,
        lighthouse: usize,
        calibration: Option<FactoryCalibration>,
    ) {
        set_params_calibration(&mut self.params, lighthouse, calibration);
    }
}

/// The paper's tracker: keeps the most recent angle of each stream and, once every lighthouse
/// has both angles, computes a DLT fix at each new measurement, however old the other angles
/// are. The fix's time is the new measurement's; `max_age_s` is the age of the oldest angle.
#[derive(Debug, Clone)]
pub struct LatestTracker {
    core: DltCore,
}

impl LatestTracker {
    /// A tracker for one mote. Fails on fewer than 2 or more than [`MAX_LIGHTHOUSES`] poses or
    /// an invalid config (its angle noise gives the fixes' covariance).
    pub fn new(poses: impl Into<Poses>, config: &TrackerConfig) -> Result<Self, crate::TrackError> {
        Ok(Self::with_params(DltParams::new(poses.into(), config)?))
    }

    /// A tracker on already checked, shared parameters.
    pub(crate) fn with_params(params: Arc<DltParams>) -> Self {
        LatestTracker {
            core: DltCore::new(params),
        }
    }

    /// The latest angle of every stream.
    pub fn angles(&self) -> &LatestAngles {
        &self.core.angles
    }
}

impl Tracker for LatestTracker {
    fn name(&self) -> &'static str {
        super::TrackerKind::Latest.name()
    }

    fn update(&mut self, measurement: &Measurement) -> Option<Fix> {
        // Every lighthouse's two angles (no more than the poses can be complete).
        let all = self.core.params.poses.len();
        self.core.update(measurement, None, all)
    }

    fn reset(&mut self) {
        self.core.clear();
    }

    fn set_factory_calibration(
        &mut self,
        lighthouse: usize,
        calibration: Option<FactoryCalibration>,
    ) {
        self.core.set_factory_calibration(lighthouse, calibration);
    }
}

/// DLT from fresh angles only: like [`LatestTracker`], but an angle older than
/// [`TrackerConfig::max_age_s`] (default 100 ms, [`crate::DEFAULT_MAX_AGE_S`]) at the new
/// measurement's time is not used. A fix needs both angles of at least two lighthouses; every
/// other fresh angle (a single angle of a third lighthouse) is used too.
#[derive(Debug, Clone)]
pub struct FreshDltTracker {
    core: DltCore,
}

impl FreshDltTracker {
    /// A tracker for one mote. Fails on fewer than 2 or more than [`MAX_LIGHTHOUSES`] poses or
    /// an invalid config.
    pub fn new(poses: impl Into<Poses>, config: &TrackerConfig) -> Result<Self, crate::TrackError> {
        Ok(Self::with_params(DltParams::new(poses.into(), config)?))
    }

    /// A tracker on already checked, shared parameters.
    pub(crate) fn with_params(params: Arc<DltParams>) -> Self {
        FreshDltTracker {
            core: DltCore::new(params),
        }
    }

    /// The maximum angle age used, seconds.
    pub fn max_age_s(&self) -> f64 {
        self.core.params.max_age_s
    }
}

impl Tracker for FreshDltTracker {
    fn name(&self) -> &'static str {
        super::TrackerKind::FreshDlt.name()
    }

    fn update(&mut self, measurement: &Measurement) -> Option<Fix> {
        let max_age_s = self.core.params.max_age_s;
        self.core.update(measurement, Some(max_age_s), 2)
    }

    fn reset(&mut self) {
        self.core.clear();
    }

    fn set_factory_calibration(
        &mut self,
        lighthouse: usize,
        calibration: Option<FactoryCalibration>,
    ) {
        self.core.set_factory_calibration(lighthouse, calibration);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trackers::scene::{self, Noise, SLOT_S};
    use crate::trackers::tracker_by_name;
    use crate::{Axis, TrackError, TrackerKind};
    use nalgebra::Point3;

    const EXACT_M: f64 = 1e-9;

    fn quiet() -> Noise {
        Noise {
            sigma_rad: 0.0,
            outlier_fraction: 0.0,
            drop_fraction: 0.0,
        }
    }

    #[test]
    fn latest_fixes_once_all_four_angles_are_known_and_is_exact_without_noise() {
        let poses = scene::take5_poses();
        let mut tracker = LatestTracker::new(poses.clone(), &TrackerConfig::default()).unwrap();
        let samples = scene::stream(&poses, |_| scene::centre(), 0.0, 12, quiet(), 1);
        let fixes: Vec<_> = samples
            .iter()
            .map(|s| tracker.update(&s.measurement))
            .collect();
        assert!(fixes[..3].iter().all(Option::is_none));
        for (fix, sample) in fixes[3..].iter().zip(&samples[3..]) {
            let fix = fix.unwrap();
            assert!(scene::error_m(fix.position_m, &sample.truth) < EXACT_M);
            assert_eq!(fix.time_s, sample.measurement.time_s);
            assert!((fix.max_age_s - 3.0 * SLOT_S).abs() < 1e-12);
            assert_eq!(fix.method, Method::Dlt);
            assert_eq!(fix.lighthouses.len(), 2);
            assert!(fix.ray_distance_m.unwrap() < 1e-9);
            assert!(fix.covariance_m2.is_some());
        }
    }

    #[test]
    fn latest_uses_stale_angles_fresh_dlt_refuses_them() {
        let poses = scene::take5_poses();
        let config = TrackerConfig::default();
        let mut latest = LatestTracker::new(poses.clone(), &config).unwrap();
        let mut fresh = FreshDltTracker::new(poses.clone(), &config).unwrap();
        // The mote moves at 0.36 m/s; B's elevation stream dies after 0.2 s.
        let moving = |t: f64| scene::centre() + nalgebra::Vector3::new(0.2, 0.3, 0.0) * t;
        let samples = scene::stream(&poses, moving, 0.0, 240, quiet(), 2);
        let (mut latest_late, mut fresh_late, mut fresh_early) = (Vec::new(), 0, 0);
        for s in &samples {
            let m = s.measurement;
            if m.time_s > 0.2 && m.lighthouse == 1 && m.axis == Axis::Elevation {
                continue;
            }
            let l = latest.update(&m);
            let f = fresh.update(&m);
            if m.time_s > 0.4 {
                latest_late.push(l.unwrap());
                fresh_late += f.is_some() as usize;
            } else if m.time_s < 0.2 && m.time_s > 0.03 {
                let f = f.unwrap();
                // Angles up to 3 slots old: the mote moved at most 9 mm since; the
                // inconsistent rays put the fix within twice that.
                let e = scene::error_m(f.position_m, &s.truth);
                assert!(e < 0.025, "{e}");
                assert!(f.max_age_s <= config.max_age_s);
                fresh_early += 1;
            }
        }
        assert!(fresh_early > 10);
        assert_eq!(fresh_late, 0, "fresh-dlt must refuse a stale angle");
        // The latest tracker keeps fixing, with the stale angle's age and a growing error.
        let last = latest_late.last().unwrap();
        assert!(last.max_age_s > 1.5);
        let truth = moving(last.time_s);
        assert!(scene::error_m(last.position_m, &truth) > 0.05);
    }

    #[test]
    fn invalid_measurements_are_ignored() {
        let poses = scene::take5_poses();
        let mut tracker = FreshDltTracker::new(poses.clone(), &TrackerConfig::default()).unwrap();
        let samples = scene::stream(&poses, |_| scene::centre(), 0.0, 8, quiet(), 3);
        for s in &samples[..3] {
            assert!(tracker.update(&s.measurement).is_none());
        }
        let mut bad = samples[3].measurement;
        for angle in [f64::NAN, 0.0, 195f64.to_radians(), -1.0] {
            bad.angle_rad = angle;
            assert!(tracker.update(&bad).is_none());
        }
        bad = samples[3].measurement;
        bad.lighthouse = 7;
        assert!(tracker.update(&bad).is_none());
        assert!(tracker.update(&samples[3].measurement).is_some());
        tracker.reset();
        assert!(tracker.update(&samples[4].measurement).is_none());
    }

    #[test]
    fn tracker_by_name_builds_every_name_and_rejects_others() {
        let poses = scene::take5_poses();
        for name in TrackerKind::ALL.map(TrackerKind::name) {
            let tracker = tracker_by_name(name, poses.clone(), &TrackerConfig::default()).unwrap();
            assert_eq!(tracker.name(), name);
        }
        assert!(matches!(
            tracker_by_name("kalman", poses.clone(), &TrackerConfig::default()),
            Err(TrackError::UnknownTracker { .. })
        ));
        assert!(matches!(
            tracker_by_name("latest", &poses[..1], &TrackerConfig::default()),
            Err(TrackError::BadPoseCount { got: 1, .. })
        ));
        let bad = TrackerConfig {
            max_age_s: 0.0,
            ..Default::default()
        };
        assert!(tracker_by_name("fresh-dlt", poses, &bad).is_err());
    }

    #[test]
    fn three_lighthouses_use_the_general_dlt() {
        let mut poses = scene::take5_poses();
        let c = scene::centre();
        // A third lighthouse to the side, looking at the centre.
        let centre = Point3::new(-0.6, 1.0, 1.2);
        let z = (c - centre).normalize();
        let x = z.cross(&nalgebra::Vector3::y()).normalize();
        let y = z.cross(&x);
        let r = nalgebra::Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        poses.push(LighthousePose::new(r, centre).unwrap());
        let mut tracker = LatestTracker::new(poses.clone(), &TrackerConfig::default()).unwrap();
        let samples = scene::stream(&poses, |_| c, 0.0, 12, quiet(), 4);
        let fixes: Vec<_> = samples
            .iter()
            .filter_map(|s| tracker.update(&s.measurement))
            .collect();
        assert_eq!(fixes.len(), 7);
        for f in fixes {
            assert!(scene::error_m(f.position_m, &c) < EXACT_M);
            assert_eq!(f.lighthouses.len(), 3);
        }
    }

    /// On a moving mote the angles of a fix were measured at different times: its covariance
    /// carries the displacement that makes (the velocity from the mote's fixes, through the
    /// DLT's least squares), so the truth is inside the claimed 95% ellipsoid for most fixes
    /// even when the angle noise alone would claim a fraction of a millimetre.
    #[test]
    fn a_moving_motes_dlt_covariance_counts_the_motion_between_its_angles() {
        let poses = scene::take5_poses();
        let sigma_deg = 0.01;
        let mut config = TrackerConfig::default();
        config.ekf.angle_std_deg = Some([[sigma_deg; 2]; MAX_LIGHTHOUSES]);
        // 0.5 m/s on a circle of 0.1 m: 3 ms between streams moves the mote 1.5 mm.
        let fast = |t: f64| {
            let w = 5.0;
            scene::centre() + nalgebra::Vector3::new(0.1 * (w * t).cos(), 0.1 * (w * t).sin(), 0.0)
        };
        let noise = Noise {
            sigma_rad: sigma_deg.to_radians(),
            outlier_fraction: 0.0,
            drop_fraction: 0.0,
        };
        let samples = scene::stream(&poses, fast, 0.0, 2000, noise, 7);
        let mut tracker = FreshDltTracker::new(poses.clone(), &config).unwrap();
        let (mut inside, mut total, mut noise_only_inside) = (0, 0, 0);
        for s in &samples {
            let Some(fix) = tracker.update(&s.measurement) else {
                continue;
            };
            if s.measurement.time_s < 0.5 {
                continue;
            }
            let e = nalgebra::Vector3::from(fix.position_m) - s.truth.coords;
            let c = Matrix3::from(fix.covariance_m2.unwrap());
            let nees = (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
            total += 1;
            inside += usize::from(nees <= 7.81);
            // The angle noise's own covariance (the Cramer-Rao bound) for comparison.
            let crb = position_crb(
                &Point3::from(fix.position_m),
                [
                    (0usize, Axis::Azimuth),
                    (0, Axis::Elevation),
                    (1, Axis::Azimuth),
                    (1, Axis::Elevation),
                ]
                .map(|(l, a)| (&poses[l], a, sigma_deg.to_radians())),
            )
            .unwrap();
            let nees_crb = (e.transpose() * crb.try_inverse().unwrap() * e)[(0, 0)];
            noise_only_inside += usize::from(nees_crb <= 7.81);
        }
        let (share, noise_share) = (
            inside as f64 / total as f64,
            noise_only_inside as f64 / total as f64,
        );
        eprintln!("inside the 95% ellipsoid: {share:.3} with the motion, {noise_share:.3} without");
        assert!(total > 1000, "{total}");
        assert!(share > 0.9, "{share}");
        assert!(noise_share < 0.5, "{noise_share}");
    }
}
