//! Per-mote tracking: the crystal-free clock estimate, measurement freshness, and the trackers
//! (`latest`, `fresh-dlt`, `ekf`, `ekf-smooth`) that turn single angle measurements into position
//! fixes. Accuracy on the seed recordings: `docs/accuracy.md`.
//!
//! - [`trackers`]: [`LatestTracker`] (the paper's method), [`FreshDltTracker`], [`EkfTracker`]
//!   and [`SmoothedEkfTracker`] (fixed-lag smoother, for eval), chosen by [`TrackerKind`]
//!   (`"ekf".parse()`, serde) and built with [`TrackerKind::build`] or a [`TrackerFactory`].
//! - [`model`]: the single-angle measurement model with its analytic Jacobian and the
//!   Cramer-Rao bound of a set of angles.
//! - [`clock`]: the crystal-free mote's tick rate from the lighthouse cadence.
//! - [`angles`]: the latest angle of each stream and the fresh-angle selection.
//! - Base-station factory calibration: [`Tracker::set_factory_calibration`] (and
//!   [`TrackerFactory::set_factory_calibration`]) with `lighthouse_geometry`'s
//!   [`FactoryCalibration`].
#![deny(missing_docs)]

pub mod angles;
mod calibration;
pub mod clock;
mod config;
mod error;
pub mod model;
pub mod trackers;

pub use config::{
    DEFAULT_GOOD_POSITION_STD_M, DEFAULT_MAX_AGE_S, EkfConfig, NOISE_BOUNDS_DEG, NoiseSource,
    PRIOR_ANGLE_STD_DEG, TrackerConfig,
};
pub use error::TrackError;
pub use lighthouse_geometry::FactoryCalibration;
pub use lighthouse_proto::Axis;
pub use trackers::{
    EkfTracker, FreshDltTracker, LatestTracker, Poses, SmoothedEkfTracker, TrackerFactory,
    TrackerKind, tracker_by_name,
};

/// The most lighthouses a tracker handles (poses are indexed 0..MAX_LIGHTHOUSES).
pub const MAX_LIGHTHOUSES: usize = 4;

/// One angle measurement of one mote, already converted from ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Index of the lighthouse in the poses (0 = A, 1 = B, ...).
    pub lighthouse: usize,
    /// Which sweep measured it.
    pub axis: Axis,
    /// The sweep angle in radians, seed convention: pi/2 is the lighthouse's boresight
    /// (image-plane coordinate = tan(angle - pi/2)).
    pub angle_rad: f64,
    /// The measurement's time on the mote's clock, in seconds (ticks / estimated tick rate).
    /// Non-decreasing for one mote, except across a clock wrap that the caller unwrapped.
    pub time_s: f64,
}

/// How a fix was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Direct Linear Transform on a set of angles.
    Dlt,
    /// Extended Kalman filter on single angles.
    Ekf,
}

/// A set of lighthouse indices, as a bit mask (bit i = lighthouse i).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct LighthouseSet(pub u8);

impl LighthouseSet {
    /// Adds lighthouse `index`.
    pub fn insert(&mut self, index: usize) {
        if index < 8 {
            self.0 |= 1 << index;
        }
    }
    /// Whether lighthouse `index` is in the set.
    pub fn contains(self, index: usize) -> bool {
        index < 8 && self.0 & (1 << index) != 0
    }
    /// The indices in the set, ascending.
    pub fn iter(self) -> impl Iterator<Item = usize> {
        (0..8).filter(move |i| self.contains(*i))
    }
    /// How many lighthouses are in the set.
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }
    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
}

/// How far a fix can be trusted, from its covariance and which lighthouses it used (see
/// [`Quality::classify`]). Published with every pose; `lighthouse eval` reports per class.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Quality {
    /// Angles of at least two lighthouses are fresh and the position's 1-sigma (sqrt of the
    /// covariance trace) is at most `good_position_std_m` (default 3 cm, the project's goal).
    Good,
    /// Observable (two lighthouses) but the claimed 1-sigma exceeds `good_position_std_m`.
    Coarse,
    /// Only one lighthouse's angles are fresh: the range along its ray comes from the motion
    /// model alone (or there is no covariance to judge by).
    UnobservableRange,
}

impl Quality {
    /// Every class, in order of trust.
    pub const ALL: [Quality; 3] = [Quality::Good, Quality::Coarse, Quality::UnobservableRange];

    /// The class of a fix that used `lighthouses` (fresh ones) and claims `covariance_m2`.
    pub fn classify(
        lighthouses: LighthouseSet,
        covariance_m2: Option<&[[f64; 3]; 3]>,
        good_position_std_m: f64,
    ) -> Quality {
        if lighthouses.len() < 2 {
            return Quality::UnobservableRange;
        }
        match covariance_m2 {
            Some(c) => {
                let std = (c[0][0] + c[1][1] + c[2][2]).sqrt();
                if std <= good_position_std_m {
                    Quality::Good
                } else {
                    Quality::Coarse
                }
            }
            None => Quality::Coarse,
        }
    }

    /// The name as published (`good`, `coarse`, `unobservable-range`).
    pub fn name(self) -> &'static str {
        match self {
            Quality::Good => "good",
            Quality::Coarse => "coarse",
            Quality::UnobservableRange => "unobservable-range",
        }
    }
}

impl std::fmt::Display for Quality {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A position estimate of one mote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Mote time of the fix, seconds (same clock as [`Measurement::time_s`]).
    pub time_s: f64,
    /// Position in the world frame of the lighthouse poses, metres.
    pub position_m: [f64; 3],
    /// Position covariance, m^2, when the method gives one.
    pub covariance_m2: Option<[[f64; 3]; 3]>,
    /// How the fix was computed.
    pub method: Method,
    /// RMS reprojection error of the angles used, degrees (DLT) or of the last innovation (EKF).
    pub reprojection_rms_deg: Option<f64>,
    /// Closest distance between the measurement rays, metres (two-lighthouse DLT only).
    pub ray_distance_m: Option<f64>,
    /// Age of the oldest angle that went into the fix, seconds (0 for the EKF's own update).
    pub max_age_s: f64,
    /// Lighthouses whose angles went into the fix.
    pub lighthouses: LighthouseSet,
    /// How far it can be trusted.
    pub quality: Quality,
}

/// What an adaptive tracker has learned about its mote ([`Tracker::adaptation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adaptation {
    /// The angle noise (1 sigma) in use per lighthouse and axis `[az, el]`, degrees.
    pub angle_std_deg: [[f64; 2]; MAX_LIGHTHOUSES],
    /// The probabilities of the motion models `[steady, agile]`; `None` with one model.
    pub motion_models: Option<[f64; 2]>,
    /// The scale of the steady model's process noise learned from the innovations (1 = its
    /// configured spectral density); `None` where it does not adapt (one model, or
    /// `adapt_noise` off).
    pub steady_process_scale: Option<f64>,
}

/// Turns a time-ordered stream of one mote's angle measurements into fixes.
///
/// One tracker per mote. `eval` and the daemon drive any implementation the same way.
pub trait Tracker: Send {
    /// Short stable name ([`TrackerKind::name`]: `latest`, `fresh-dlt`, `ekf`, `ekf-smooth`), as
    /// given to `--tracker`.
    fn name(&self) -> &'static str;
    /// Takes one measurement; returns a fix when this measurement produced one.
    fn update(&mut self, measurement: &Measurement) -> Option<Fix>;
    /// Forgets all state (the mote was lost or re-acquired).
    fn reset(&mut self);
    /// Sets (or, with `None`, clears) the factory calibration of lighthouse `lighthouse` (the
    /// OOTX phase/tilt/curve/gibbous values of its base station), so the tracker corrects that
    /// lighthouse's angles for it: the DLT trackers correct the measured angles pairwise
    /// (`FactoryCalibration::correct`), the EKF predicts the distorted angle
    /// (`FactoryCalibration::distort` of the ideal one) in its measurement model. An
    /// out-of-range index is ignored; a zero calibration is the same as `None`. The angles
    /// already stored are raw, so they are corrected from the next fix on; a filter restarts
    /// from its next fresh fix when the calibration changes.
    fn set_factory_calibration(
        &mut self,
        lighthouse: usize,
        calibration: Option<FactoryCalibration>,
    );
    /// What the tracker has adapted to (the EKF's noise and motion models); `None` for the
    /// trackers that do not adapt.
    fn adaptation(&self) -> Option<Adaptation> {
        None
    }
}
