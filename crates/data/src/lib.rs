//! Readers and writers for the recorded data: angle logs, OptiTrack Motive CSV, truth angles, lighthouse poses.
#![deny(missing_docs)]
