//! The selectable trackers (`latest`, `fresh-dlt`, `ekf`) and [`tracker_by_name`].

mod dlt;
mod ekf;
mod smoother;

pub use dlt::{FreshDltTracker, LatestTracker};
pub use ekf::{EkfState, EkfStats, EkfTracker, ProcessModel};
pub use smoother::SmoothedEkfTracker;

use crate::{MAX_LIGHTHOUSES, TrackError, Tracker, TrackerConfig};
use lighthouse_geometry::LighthousePose;
use std::sync::Arc;

/// The lighthouse poses a tracker uses, shared between the trackers of many motes.
pub type Poses = Arc<[LighthousePose]>;

/// The names [`tracker_by_name`] accepts, the default (best live tracker) first. `ekf-smooth`
/// publishes each fix [`crate::EkfConfig::smoother_lag`] measurements late (eval, recordings).
pub const TRACKER_NAMES: [&str; 4] = ["ekf", "fresh-dlt", "latest", "ekf-smooth"];

/// Builds the tracker called `name` (one of [`TRACKER_NAMES`]) for one mote.
///
/// `poses` (2 to [`MAX_LIGHTHOUSES`] of them) may be a `Vec`, a slice or an already shared
/// [`Poses`] (cheap to clone for many motes). The config is validated first.
pub fn tracker_by_name(
    name: &str,
    poses: impl Into<Poses>,
    config: &TrackerConfig,
) -> Result<Box<dyn Tracker>, TrackError> {
    let poses = poses.into();
    Ok(match name {
        "latest" => Box::new(LatestTracker::new(poses, config)?),
        "fresh-dlt" => Box::new(FreshDltTracker::new(poses, config)?),
        "ekf" => Box::new(EkfTracker::new(poses, config)?),
        "ekf-smooth" => Box::new(SmoothedEkfTracker::new(poses, config)?),
        _ => {
            return Err(TrackError::UnknownTracker {
                name: name.to_owned(),
            });
        }
    })
}

/// Checks the pose count and the config, shared by every constructor.
fn check(poses: &Poses, config: &TrackerConfig) -> Result<(), TrackError> {
    if poses.len() < 2 || poses.len() > MAX_LIGHTHOUSES {
        return Err(TrackError::BadPoseCount {
            got: poses.len(),
            max: MAX_LIGHTHOUSES,
        });
    }
    config.validate()
}

#[cfg(test)]
pub(crate) mod scene;
#[cfg(test)]
pub(crate) mod take5;
