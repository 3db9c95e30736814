//! Runs a tracker over a recording (or a simulation) in time order and scores every fix against ground truth.
//!
//! - [`input`]: angle-log rows -> time-ordered [`EvalMeasurement`]s (`time_s = ticks / tick rate`).
//! - [`truth`]: the [`TruthSource`] trait and its sources: take 5's truth angles
//!   ([`TruthAngleSource`]: each truth angle stream interpolated at the fix's time, then
//!   triangulated), an OptiTrack take ([`MotiveTruth`]), or any closure ([`TruthFn`], for the
//!   simulator).
//! - [`engine`]: [`evaluate`] and the paper's table ([`EvalReport`]).
//! - [`sim`]: a simulated scenario as the source ([`sim::run`]: one mote's decoded reports and
//!   the simulator's truth).
//! - [`swarm`]: a whole simulated swarm, every mote tracked ([`swarm::run`]: fixes per mote,
//!   3D error, what the radio carried).
//! - [`paired`]: two trackers compared over the measurements both fixed.
//! - [`timing`]: the truth's time base (offset fit for a mote clock rate, lag over the take).
//!
//! Time: the tracker sees the mote clock (`mote_ticks / 10.82e6` for the seed logs). Truth
//! sources answer in truth time `= mote time - EvalConfig::truth_offset_s` (take 5's truth
//! angles: 32.0492 s; take 3's OptiTrack: 52.409 s). Windows and exclusions are in truth time.
#![deny(missing_docs)]

pub mod engine;
mod error;
pub mod input;
pub mod paired;
pub mod sim;
pub mod stats;
pub mod swarm;
pub mod timing;
pub mod truth;

pub use engine::{
    AngleRecord, ClassStats, EvalConfig, EvalReport, Evaluation, FixRecord, StreamStats, evaluate,
};
pub use error::{EvalError, Result};
pub use input::{EvalMeasurement, measurements_from_log};
pub use truth::{MotiveTruth, TruthAngleSource, TruthFn, TruthSource};

use lighthouse_data::NamedPose;
use lighthouse_geometry::LighthousePose;

/// Offset of take 3's OptiTrack time: `optitrack time = mote_ticks / 10.82e6 - 52.409` s.
pub const TAKE3_OPTITRACK_OFFSET_S: f64 = 52.409;

/// Checks that a truth-angles file belongs to an angle log: every truth row must name a row of
/// the log that holds the same stream and (to 1e-9 deg) the same measured angle. The error
/// names the first truth line that does not fit.
pub fn check_truth_matches_log(
    truth: &[lighthouse_data::TruthAngle],
    rows: &[lighthouse_data::AngleRow],
) -> Result<()> {
    for t in truth {
        let fits = rows
            .get(t.row)
            .and_then(|r| r.angle)
            .is_some_and(|a| a.stream == t.stream && (a.deg - t.measured_deg).abs() <= 1e-9);
        if !fits {
            let found = rows.get(t.row).map_or("no such row".to_string(), |r| {
                r.angle.map_or("no angle".to_string(), |a| {
                    format!("{} = {} deg", a.stream, a.deg)
                })
            });
            return Err(EvalError::Inconsistent(format!(
                "truth angles line {}: row {} should hold {} = {} deg, the angle log has {found} \
                 (is the truth file for another log?)",
                t.line, t.row, t.stream, t.measured_deg
            )));
        }
    }
    Ok(())
}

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
