//! Tracker configuration: the fresh-angle age limit and the EKF's noise model, gate and
//! recovery rule, with documented, physically motivated defaults.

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

/// Default angle noise (1 sigma) per lighthouse and axis, degrees: `[az, el]` per lighthouse.
///
/// Lighthouses 0 and 1 are fitted to take 5 of the seed data (the only fit to its truth
/// file): the robust standard deviation (1.4826 x median absolute deviation) of measured minus
/// true angle in `shared/data/take5/truth_angles.csv`, outliers over 10 deg excluded:
/// A az 0.36, A el 0.27, B az 0.43, B el 0.93 deg. (The sample-to-sample jitter is much smaller,
/// 0.03-0.06 deg; the rest varies slowly with position: calibration and sweep-model error, which
/// the filter cannot average away, so it is weighted as noise.) Further lighthouses: 0.5 deg.
pub const DEFAULT_ANGLE_STD_DEG: [[f64; 2]; MAX_LIGHTHOUSES] =
    [[0.36, 0.27], [0.43, 0.93], [0.5, 0.5], [0.5, 0.5]];

/// Configuration of the EKF tracker (constant-velocity model on single angles).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EkfConfig {
    /// Power spectral density of the white-noise acceleration driving the constant-velocity
    /// model, m^2/s^3 (per world axis). Over a time step dt the velocity random-walks by
    /// `sqrt(q dt)`. Default 0.3: a hand-moved mote, accelerations of ~0.8 m/s^2 RMS with a
    /// correlation time of ~0.4 s (`q ~ sigma_a^2 tau`); 0.1 m/s of velocity change per 33 ms.
    pub accel_psd_m2_s3: f64,
    /// Velocity correlation time, seconds: between measurements the velocity decays as
    /// `exp(-dt / tau)` (an Ornstein-Uhlenbeck velocity; 0 = pure constant velocity). Default
    /// 0.5: a hand-moved mote reverses within about a second, and when only one lighthouse is
    /// seen (its range unobservable) the estimate then stops instead of coasting away.
    pub velocity_decay_s: f64,
    /// A fix is published only while the position standard deviation (sqrt of the covariance
    /// trace) is at most this, metres. Default 0.03, the project's 3 cm accuracy goal: with a
    /// lighthouse hidden the range becomes unobservable and its uncertainty grows; a guess
    /// whose 1-sigma uncertainty exceeds the goal is not published (the filter keeps running).
    pub max_position_std_m: f64,
    /// Angle measurement noise (1 sigma) per lighthouse and axis `[az, el]`, degrees.
    /// Default [`DEFAULT_ANGLE_STD_DEG`].
    pub angle_std_deg: [[f64; 2]; MAX_LIGHTHOUSES],
    /// Mahalanobis gate on one angle's innovation: a measurement with `nu^2 / S` above this is
    /// rejected. Default 16 (4 sigma; the chi-square(1) tail beyond it is 6e-5, so almost no
    /// good measurement is lost while the seed data's heavy error tail is).
    pub gate_chi2: f64,
    /// Innovations beyond this many sigmas (and inside the gate) update the filter with the
    /// weight of one at this distance (Huber's robust weighting). Default 1.345, Huber's
    /// constant of 95% efficiency at Gaussian noise (Huber, *Robust Statistics*, 1981); the
    /// seed data's angle errors are heavy-tailed (30% of B's elevations are over 1 deg off).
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
            velocity_decay_s: 0.5,
            max_position_std_m: 0.03,
            angle_std_deg: DEFAULT_ANGLE_STD_DEG,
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
        for lighthouse in &self.angle_std_deg {
            for &std in lighthouse {
                positive("ekf.angle_std_deg", std)?;
            }
        }
        positive("ekf.gate_chi2", self.gate_chi2)?;
        positive("ekf.huber_sigma", self.huber_sigma)?;
        positive("ekf.max_position_std_m", self.max_position_std_m)?;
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
        c.ekf.angle_std_deg[1][1] = f64::NAN;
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
        assert_eq!(c.ekf.angle_std_deg[1], [3.0, 4.0]);
        assert_eq!(c.ekf.huber_sigma, EkfConfig::default().huber_sigma);
        c.validate().unwrap();
        // A misspelt setting is an error, not silently the default.
        let e = toml::from_str::<TrackerConfig>("[ekf]\ngate_chi = 9.0\n").unwrap_err();
        assert!(e.to_string().contains("gate_chi"), "{e}");
        assert!(toml::from_str::<TrackerConfig>("max_age = 0.1\n").is_err());
    }
}
