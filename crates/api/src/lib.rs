//! lighthouse-api: what `lighthoused` publishes and how to reach it, shared by the daemon, the
//! `lighthouse` CLI and any Rust subscriber.
//!
//! - [`keys`]: the key expressions (built from the prefix, and [`Key::parse`] back);
//! - [`sample`] and [`status`]: the serde types of every published sample, with the JSON
//!   Schemas shipped beside them in `crates/api/schema/` (tested against each other);
//! - [`MoteId`]: a mote's 802.15.4 address as the keys and samples write it;
//! - [`SessionOptions`]: the one builder of a Zenoh session configuration.
//!
//! ```
//! use lighthouse_api::{Key, MoteId, keys};
//! let mote: MoteId = "00124b0000000001".parse().unwrap();
//! let key = keys::pose("lighthouse", mote);
//! assert_eq!(key, "lighthouse/mote/00124b0000000001/pose");
//! assert_eq!(Key::parse("lighthouse", &key), Some(Key::Pose(mote)));
//! ```
#![deny(missing_docs)]

pub mod keys;
mod mote_id;
pub mod sample;
mod session;
pub mod status;

pub use keys::{Key, MoteLeaf};
pub use mote_id::{AbsentAddress, MoteId, ParseMoteIdError};
pub use sample::{
    AnglesSample, AxisName, Method, MoteStatusSample, PoseSample, QualityClass, StationInfoSample,
    StationPoseSample,
};
pub use session::{Mode, SessionConfigError, SessionOptions};
pub use status::{GatewayStats, PipelineCounters, Ros2Stats, StatsSnapshot};

#[cfg(test)]
mod schema_tests;
