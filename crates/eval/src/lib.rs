//! Runs a tracker over a recording (or a simulation) in time order and scores every fix against ground truth.
#![deny(missing_docs)]
