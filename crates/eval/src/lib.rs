//! Runs a tracker over a recording (or a simulation) in time order and scores every fix against ground truth.
//!
//! - [`input`]: angle-log rows -> time-ordered [`EvalMeasurement`]s (`time_s = ticks / tick rate`).
//! - [`truth`]: the [`TruthSource`] trait and its sources: take 5's truth angles
//!   ([`TruthAngleSource`]: each truth angle stream interpolated at the fix's time, then
//!   triangulated), an OptiTrack take ([`MotiveTruth`]), or any closure ([`TruthFn`], for the
//!   simulator).
//! - [`engine`]: [`evaluate`] and the paper's table ([`EvalReport`]).
//!
//! Time: the tracker sees the mote clock (`mote_ticks / 10.82e6` for the seed logs). Truth
//! sources answer in truth time `= mote time - EvalConfig::truth_offset_s` (take 5's truth
//! angles: 32.0492 s; take 3's OptiTrack: 52.409 s). Windows and exclusions are in truth time.
#![deny(missing_docs)]

pub mod engine;
mod error;
pub mod input;
pub mod stats;
pub mod truth;

pub use engine::{
    AngleRecord, EvalConfig, EvalReport, Evaluation, FixRecord, StreamStats, evaluate,
};
pub use error::{EvalError, Result};
pub use input::{EvalMeasurement, measurements_from_log};
pub use truth::{MotiveTruth, TruthAngleSource, TruthFn, TruthSource};

use lighthouse_data::NamedPose;
use lighthouse_geometry::LighthousePose;

/// Offset of take 3's OptiTrack time: `optitrack time = mote_ticks / 10.82e6 - 52.409` s.
pub const TAKE3_OPTITRACK_OFFSET_S: f64 = 52.409;

/// Converts poses read from a pose file into geometry poses (same order, index 0 = A).
pub fn to_geometry_poses(poses: &[NamedPose]) -> Result<Vec<LighthousePose>> {
    poses
        .iter()
        .map(|p| {
            p.to_geometry().map_err(|source| EvalError::Pose {
                name: p.name.clone(),
                source,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests;
