//! Readers and writers for the recorded data: angle logs, OptiTrack Motive CSV, truth angles, lighthouse poses.
//!
//! Every reader returns [`DataError`] naming the file, the 1-based line and the field on bad
//! input, and never panics on data. Rows that parse but are unusable (failed packets, angles
//! out of range) are kept and classified, so callers can count them.
#![deny(missing_docs)]

pub mod angles;
mod csv;
pub mod error;
pub mod optitrack;
pub mod poses;
pub mod replay;
pub mod stream;
pub mod truth;

pub use angles::{AngleLogSummary, AngleRow, AngleValue, RowStatus, read_angle_log};
pub use error::{DataError, Result};
pub use optitrack::{MotiveFrame, MotiveTake, read_motive_csv};
pub use poses::{
    AngleNoise, FrameChange, FrameMethod, FramePoints, FrameTransform, NamedPose, PosesFile,
    WorldFrame, read_poses, read_poses_file, write_poses, write_poses_file,
};
pub use replay::{EncodedRow, TickPacer, encode_angle_log, pace_by_ticks};
pub use stream::AngleStream;
pub use truth::{TruthAngle, read_truth_angles};

#[cfg(test)]
mod real_data_tests;
