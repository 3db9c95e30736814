//! Tracker configuration: the fresh-angle age limit and the EKF's noise model (where its angle
//! noise starts and how it adapts), motion models, gate, recovery rule and quality classes, with
//! documented defaults: none of them is fitted to a truth file.

use crate::{MAX_LIGHTHOUSES, TrackError};
use serde::{Deserialize, Serialize};

/// Default maximum age of an angle used in a DLT fix (`fresh-dlt`, EKF initialisation), seconds.
///
/// Each angle stream is measured every 33.3 ms when both lighthouses are seen (4 slots of
/// 8.33 ms, FACTS.md section 2), so 100 ms tolerates two missed reports of a stream while a
/// mote moving at 0.3 m/s moves at most 3 cm in that time (the paper's stale-angle errors come
/// from angles held for seconds).
pub const DEFAULT_MAX_AGE_S: f64 = 0.1;

/// Configuration shared by all trackers (each uses the part it needs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Maximum age of an angle used in a DLT fix, seconds (`fresh-dlt`, EKF initialisation and
    /// re-acquisition). Default [`DEFAULT_MAX_AGE_S`].
    pub max_age_s: f64,
    /// The EKF's model.
    pub ekf: EkfConfig,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            max_age_s: DEFAULT_MAX_AGE_S,
            ekf: EkfConfig::default(),
        }
    }
}

/// The prior angle noise (1 sigma) of every stream, degrees, used where neither the config nor
/// the poses file (`angle_noise`, written by `lighthouse calibrate`) gives one; the EKF adapts
/// from it online (`adapt_noise`).
///
/// Chosen before looking at any evaluation truth: the order of magnitude of calibration
/// residuals of a v1 station with the seed mote's receiver (take 3's calibration window, 0-25 s,
/// 0.37-0.47 deg per stream, from `lighthouse calibrate`; the window no evaluation scores),
/// rounded up to 0.5 deg, so a better receiver is first under-trusted rather than over-trusted.
pub const PRIOR_ANGLE_STD_DEG: f64 = 0.5;

/// Bounds of the EKF's online angle noise estimate, degrees (1 sigma): 0.01 deg is about 0.5 us
/// of sweep timing (the photodiode front end's edge jitter; the mote's 10 MHz tick is 0.002 deg),
/// 3 deg is beyond any receiver that still tracks (the gate of a fix's reprojection is 2 deg).
pub const NOISE_BOUNDS_DEG: [f64; 2] = [0.01, 3.0];

/// Default upper bound of the 1-sigma of a fix of class [`crate::Quality::Good`], metres: the
/// project's 3 cm accuracy goal (the paper's sub-centimetre median with its tail).
pub const DEFAULT_GOOD_POSITION_STD_M: f64 = 0.03;

/// Where a tracker's starting angle noise came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseSource {
    /// `[tracking.ekf] angle_std_deg` in the config.
    Config,
    /// The poses file's `angle_noise` (calibration residuals) for every lighthouse.
    PosesFile,
    /// The file for some lighthouses, the prior for the others.
    PosesFileAndPrior,
    /// [`PRIOR_ANGLE_STD_DEG`] for every stream.
    Prior,
}

/// Configuration of the EKF tracker (constant-velocity model on single angles).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EkfConfig {
    /// Power spectral density of the white-noise acceleration driving the constant-velocity
    /// model, m^2/s^3 (per world axis), of the filter's *agile* motion model. Over a time step
    /// dt the velocity random-walks by `sqrt(q dt)`. Default 0.3: a hand-moved mote,
    /// accelerations of ~0.8 m/s^2 RMS with a correlation time of ~0.4 s (`q ~ sigma_a^2 tau`).
    /// With `interacting_models` (the default) this value is not used: the filter runs the two
    /// models of `imm_accel_psd_m2_s3` and mixes them by how well each explains the angles.
    pub accel_psd_m2_s3: f64,
    /// Run the two motion models as an interacting multiple model (Blom & Bar-Shalom 1988):
    /// the process noise adapts to the motion (static, hand-held, drone) without a config change.
    /// Default true; false = one constant-velocity model at `accel_psd_m2_s3`.
    pub interacting_models: bool,
    /// The IMM's two models, white acceleration spectral densities `[steady, agile]`, m^2/s^3.
    /// Default [`crate::trackers::STEADY_ACCEL_PSD_M2_S3`] and
    /// [`crate::trackers::AGILE_ACCEL_PSD_M2_S3`].
    pub imm_accel_psd_m2_s3: [f64; 2],
    /// Mean time the motion stays in one model, seconds (sets the IMM's switching
    /// probabilities per update: `dt / dwell`). Default 1 s: a hand starts or stops moving
    /// about once a second.
    pub model_dwell_s: f64,
    /// Velocity correlation time, seconds: between measurements the velocity decays as
    /// `exp(-dt / tau)` (an Ornstein-Uhlenbeck velocity; 0 = pure constant velocity). Default
    /// 0.5: a hand-moved mote reverses within about a second, and when only one lighthouse is
    /// seen (its range unobservable) the estimate then stops instead of coasting away.
    pub velocity_decay_s: f64,
    /// Optional filter: when set, a fix is published only while the position standard deviation
    /// (sqrt of the covariance trace) is at most this, metres. Default none: every fix is
    /// published with its covariance and [`crate::Quality`], and subscribers choose.
    pub max_position_std_m: Option<f64>,
    /// Largest 1-sigma (sqrt of the covariance trace) of a [`crate::Quality::Good`] fix, metres.
    /// Default [`DEFAULT_GOOD_POSITION_STD_M`].
    pub good_position_std_m: f64,
    /// Angle measurement noise (1 sigma) per lighthouse and axis `[az, el]`, degrees, at the
    /// start. Default none: the poses file's `angle_noise` (calibration residuals) where it has
    /// one, else [`PRIOR_ANGLE_STD_DEG`].
    pub angle_std_deg: Option<[[f64; 2]; MAX_LIGHTHOUSES]>,
    /// Adapt each stream's angle noise online from its innovations (robust covariance
    /// matching, bounded by `noise_bounds_deg`). Default true.
    pub adapt_noise: bool,
    /// Bounds of the adapted angle noise, degrees. Default [`NOISE_BOUNDS_DEG`].
    pub noise_bounds_deg: [f64; 2],
    /// Per lighthouse and axis, a floor under the adapted noise, degrees. Default none; set by
    /// [`TrackerConfig::apply_file_noise`] to the calibration residuals: they include the slowly
    /// varying part of the error (calibration and reference error), which the filter absorbs into
    /// its state and so cannot see in its innovations, and which does not average away.
    pub noise_floor_deg: Option<[[f64; 2]; MAX_LIGHTHOUSES]>,
    /// Per lighthouse and axis, the calibration's sample-to-sample part of the angle noise,
    /// degrees (the poses file's `angle_noise.jitter_std_deg`). Default none; set by
    /// [`TrackerConfig::apply_file_jitter`]. With `noise_floor_deg`, `(jitter / floor)^2` is the
    /// white share of each stream's noise: how much its innovations say about the motion rather
    /// than about slowly varying sensor errors. It weights each stream's part in adapting the
    /// steady motion model's process noise to the mote (none without: a receiver whose errors vary
    /// slowly shows them in its innovations like motion).
    pub noise_jitter_deg: Option<[[f64; 2]; MAX_LIGHTHOUSES]>,
    /// Memory of the adapted noise, in measurements of one stream (the exponential average's
    /// time constant). Default 64: ~2 s at a stream's 30 Hz; long enough that the noise estimate
    /// of one stream varies by ~18% (1/sqrt(32)), short enough to follow a change of receiver
    /// distance or occlusion.
    pub noise_memory: f64,
    /// Mahalanobis gate on one angle's innovation: a measurement with `nu^2 / S` above this is
    /// rejected. Default 16 (4 sigma; the chi-square(1) tail beyond it is 6e-5, so almost no
    /// good measurement is lost while the seed data's heavy error tail is).
    pub gate_chi2: f64,
    /// Innovations beyond this many sigmas (and inside the gate) update the filter with the
    /// weight of one at this distance (Huber's robust weighting). Default 1.345, Huber's
    /// constant of 95% efficiency at Gaussian noise (Huber, *Robust Statistics*, 1981).
    pub huber_sigma: f64,
    /// Recovery rule: after this many consecutive rejected measurements the filter is
    /// re-initialised from a fresh DLT fix (default 8, two rounds of the four streams: a mote
    /// that really jumped is re-acquired within ~0.3 s).
    pub max_consecutive_rejections: u32,
    /// Recovery rule: with no accepted measurement for this long (seconds) the filter is
    /// re-initialised from a fresh DLT fix, and it publishes no fix until then. Default 0.5.
    pub max_coast_s: f64,
    /// Initial velocity standard deviation per axis, m/s (the DLT fix gives no velocity).
    /// Default 0.5.
    pub initial_velocity_std_m_s: f64,
    /// Lag of the `ekf-smooth` tracker's fixed-lag smoother, in measurements. Default 8
    /// (67 ms at the full 120 Hz report rate).
    pub smoother_lag: usize,
    /// A DLT fix whose reprojection RMS exceeds this is not used to (re-)initialise, degrees.
    /// Default 2 (an outlier angle makes the fix inconsistent).
    pub init_max_reprojection_deg: f64,
}

impl Default for EkfConfig {
    fn default() -> Self {
        EkfConfig {
            accel_psd_m2_s3: 0.3,
            interacting_models: true,
            imm_accel_psd_m2_s3: [
                crate::trackers::STEADY_ACCEL_PSD_M2_S3,
                crate::trackers::AGILE_ACCEL_PSD_M2_S3,
            ],
            model_dwell_s: 1.0,
            velocity_decay_s: 0.5,
            max_position_std_m: None,
            good_position_std_m: DEFAULT_GOOD_POSITION_STD_M,
            angle_std_deg: None,
            adapt_noise: true,
            noise_bounds_deg: NOISE_BOUNDS_DEG,
            noise_floor_deg: None,
            noise_jitter_deg: None,
            noise_memory: 64.0,
            gate_chi2: 16.0,
            huber_sigma: 1.345,
            max_consecutive_rejections: 8,
            max_coast_s: 0.5,
            initial_velocity_std_m_s: 0.5,
            init_max_reprojection_deg: 2.0,
            smoother_lag: 8,
        }
    }
}

impl EkfConfig {
    /// The starting angle noise per lighthouse and axis, degrees: `angle_std_deg`, else
    /// [`PRIOR_ANGLE_STD_DEG`].
    pub fn starting_angle_std_deg(&self) -> [[f64; 2]; MAX_LIGHTHOUSES] {
        self.angle_std_deg
            .unwrap_or([[PRIOR_ANGLE_STD_DEG; 2]; MAX_LIGHTHOUSES])
    }

    /// Takes the starting angle noise, and the floor under the adapted one, from a poses file's
    /// per-lighthouse `angle_noise` (`file[i]` = `[az, el]` degrees of lighthouse i) unless
    /// `angle_std_deg` is set; returns where the noise now comes from.
    pub fn apply_file_noise(&mut self, file: &[Option<[f64; 2]>]) -> NoiseSource {
        if self.angle_std_deg.is_some() {
            return NoiseSource::Config;
        }
        let known = file
            .iter()
            .take(MAX_LIGHTHOUSES)
            .filter(|n| n.is_some())
            .count();
        if known == 0 {
            return NoiseSource::Prior;
        }
        let mut noise = [[PRIOR_ANGLE_STD_DEG; 2]; MAX_LIGHTHOUSES];
        let mut floor = [[0.0; 2]; MAX_LIGHTHOUSES];
        for ((slot, low), n) in noise.iter_mut().zip(floor.iter_mut()).zip(file) {
            if let Some(n) = n {
                *slot = *n;
                *low = *n;
            }
        }
        self.angle_std_deg = Some(noise);
        if self.noise_floor_deg.is_none() {
            self.noise_floor_deg = Some(floor);
        }
        if known >= file.len().min(MAX_LIGHTHOUSES) {
            NoiseSource::PosesFile
        } else {
            NoiseSource::PosesFileAndPrior
        }
    }
}

impl EkfConfig {
    /// Takes the calibration's sample-to-sample noise (`file[i]` = `[az, el]` degrees of
    /// lighthouse i, the poses file's `angle_noise.jitter_std_deg`) unless `noise_jitter_deg`
    /// is set; lighthouses without one get 0 (no white share known).
    pub fn apply_file_jitter(&mut self, file: &[Option<[f64; 2]>]) {
        if self.noise_jitter_deg.is_some() || file.iter().all(Option::is_none) {
            return;
        }
        let mut jitter = [[0.0; 2]; MAX_LIGHTHOUSES];
        for (slot, n) in jitter.iter_mut().zip(file) {
            if let Some(n) = n {
                *slot = *n;
            }
        }
        self.noise_jitter_deg = Some(jitter);
    }
}

impl TrackerConfig {
    /// [`EkfConfig::apply_file_jitter`] of the EKF part.
    pub fn apply_file_jitter(&mut self, file: &[Option<[f64; 2]>]) {
        self.ekf.apply_file_jitter(file);
    }

    /// [`EkfConfig::starting_angle_std_deg`] of the EKF part (the DLT trackers' noise too).
    pub fn angle_std_deg(&self) -> [[f64; 2]; MAX_LIGHTHOUSES] {
        self.ekf.starting_angle_std_deg()
    }

    /// [`EkfConfig::apply_file_noise`] of the EKF part.
    pub fn apply_file_noise(&mut self, file: &[Option<[f64; 2]>]) -> NoiseSource {
        self.ekf.apply_file_noise(file)
    }
}

fn positive(field: &'static str, value: f64) -> Result<(), TrackError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(TrackError::InvalidConfig {
            field,
            value,
            reason: "must be finite and > 0",
        })
    }
}

impl TrackerConfig {
    /// Checks every value is in range.
    pub fn validate(&self) -> Result<(), TrackError> {
        positive("max_age_s", self.max_age_s)?;
        self.ekf.validate()
    }
}

impl EkfConfig {
    /// Checks every value is in range.
    pub fn validate(&self) -> Result<(), TrackError> {
        positive("ekf.accel_psd_m2_s3", self.accel_psd_m2_s3)?;
        positive("ekf.model_dwell_s", self.model_dwell_s)?;
        for &q in &self.imm_accel_psd_m2_s3 {
            positive("ekf.imm_accel_psd_m2_s3", q)?;
        }
        for lighthouse in self.angle_std_deg.iter().flatten() {
            for &std in lighthouse {
                positive("ekf.angle_std_deg", std)?;
            }
        }
        for (field, values) in [
            ("ekf.noise_floor_deg", &self.noise_floor_deg),
            ("ekf.noise_jitter_deg", &self.noise_jitter_deg),
        ] {
            for &std in values.iter().flatten().flatten() {
                if !(std.is_finite() && std >= 0.0) {
                    return Err(TrackError::InvalidConfig {
                        field,
                        value: std,
                        reason: "must be finite and >= 0",
                    });
                }
            }
        }
        let [low, high] = self.noise_bounds_deg;
        positive("ekf.noise_bounds_deg", low)?;
        if !(high.is_finite() && high >= low) {
            return Err(TrackError::InvalidConfig {
                field: "ekf.noise_bounds_deg",
                value: high,
                reason: "the upper bound must be finite and >= the lower",
            });
        }
        if !(self.noise_memory.is_finite() && (1.0..=255.0).contains(&self.noise_memory)) {
            return Err(TrackError::InvalidConfig {
                field: "ekf.noise_memory",
                value: self.noise_memory,
                reason: "must be in 1..=255 (measurements of one stream)",
            });
        }
        positive("ekf.gate_chi2", self.gate_chi2)?;
        positive("ekf.huber_sigma", self.huber_sigma)?;
        if let Some(max) = self.max_position_std_m {
            positive("ekf.max_position_std_m", max)?;
        }
        positive("ekf.good_position_std_m", self.good_position_std_m)?;
        if !(self.velocity_decay_s.is_finite() && self.velocity_decay_s >= 0.0) {
            return Err(TrackError::InvalidConfig {
                field: "ekf.velocity_decay_s",
                value: self.velocity_decay_s,
                reason: "must be finite and >= 0",
            });
        }
        positive("ekf.max_coast_s", self.max_coast_s)?;
        positive(
            "ekf.initial_velocity_std_m_s",
            self.initial_velocity_std_m_s,
        )?;
        positive(
            "ekf.init_max_reprojection_deg",
            self.init_max_reprojection_deg,
        )?;
        if self.max_consecutive_rejections == 0 {
            return Err(TrackError::InvalidConfig {
                field: "ekf.max_consecutive_rejections",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        TrackerConfig::default().validate().unwrap();
        let mut c = TrackerConfig {
            max_age_s: -1.0,
            ..Default::default()
        };
        assert!(matches!(
            c.validate(),
            Err(TrackError::InvalidConfig {
                field: "max_age_s",
                ..
            })
        ));
        c.max_age_s = 0.1;
        c.ekf.angle_std_deg = Some([[0.5; 2]; MAX_LIGHTHOUSES]);
        c.ekf.angle_std_deg.as_mut().unwrap()[1][1] = f64::NAN;
        assert!(matches!(
            c.validate(),
            Err(TrackError::InvalidConfig {
                field: "ekf.angle_std_deg",
                ..
            })
        ));
    }

    #[test]
    fn defaults_round_trip_through_toml_and_json() {
        let config = TrackerConfig::default();
        let text = toml::to_string(&config).unwrap();
        assert_eq!(toml::from_str::<TrackerConfig>(&text).unwrap(), config);
        let json = serde_json::to_string(&config).unwrap();
        assert_eq!(
            serde_json::from_str::<TrackerConfig>(&json).unwrap(),
            config
        );
        // Every field has a default: an empty table is the default config.
        assert_eq!(toml::from_str::<TrackerConfig>("").unwrap(), config);
        let clock = crate::clock::ClockConfig::default();
        let text = toml::to_string(&clock).unwrap();
        assert_eq!(
            toml::from_str::<crate::clock::ClockConfig>(&text).unwrap(),
            clock
        );
    }

    #[test]
    fn a_config_file_embeds_the_tracker_settings() {
        // How the daemon embeds them: `[tracking]` with the kind and `[tracking.ekf]`.
        #[derive(Debug, Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Tracking {
            tracker: crate::TrackerKind,
            #[serde(flatten)]
            config: TrackerConfig,
        }
        #[derive(Debug, Deserialize)]
        struct File {
            tracking: Tracking,
        }
        let text = "[tracking]\ntracker = \"fresh-dlt\"\nmax_age_s = 0.05\n\n\
                    [tracking.ekf]\ngate_chi2 = 9.0\nangle_std_deg = [[1.0, 2.0], [3.0, 4.0], \
                    [0.5, 0.5], [0.5, 0.5]]\n";
        let file: File = toml::from_str(text).unwrap();
        assert_eq!(file.tracking.tracker, crate::TrackerKind::FreshDlt);
        let c = file.tracking.config;
        assert_eq!(c.max_age_s, 0.05);
        assert_eq!(c.ekf.gate_chi2, 9.0);
        assert_eq!(c.ekf.angle_std_deg.unwrap()[1], [3.0, 4.0]);
        assert_eq!(c.ekf.huber_sigma, EkfConfig::default().huber_sigma);
        c.validate().unwrap();
        // A misspelt setting is an error, not silently the default.
        let e = toml::from_str::<TrackerConfig>("[ekf]\ngate_chi = 9.0\n").unwrap_err();
        assert!(e.to_string().contains("gate_chi"), "{e}");
        assert!(toml::from_str::<TrackerConfig>("max_age = 0.1\n").is_err());
    }
}
