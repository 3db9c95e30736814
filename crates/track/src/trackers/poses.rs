//! The lighthouse poses the trackers share, and the check every tracker constructor makes.
use std::sync::Arc;

use lighthouse_geometry::LighthousePose;

use crate::{MAX_LIGHTHOUSES, TrackError, TrackerConfig};

/// The lighthouse poses a tracker uses, shared between the trackers of many motes.
pub type Poses = Arc<[LighthousePose]>;

/// Checks the pose count and the config, shared by every constructor.
pub(super) fn check(poses: &Poses, config: &TrackerConfig) -> Result<(), TrackError> {
    if poses.len() < 2 || poses.len() > MAX_LIGHTHOUSES {
        return Err(TrackError::BadPoseCount {
            got: poses.len(),
            max: MAX_LIGHTHOUSES,
        });
    }
    config.validate()
}
