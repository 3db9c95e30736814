//! The error type of tracker construction and configuration.

/// Why a tracker could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// A tracker name that is not a [`crate::TrackerKind`]'s name.
    #[error("unknown tracker {name:?} (known: latest, fresh-dlt, ekf)")]
    UnknownTracker {
        /// The name given.
        name: String,
    },
    /// The tracker needs the poses of 2 to [`crate::MAX_LIGHTHOUSES`] lighthouses.
    #[error("need the poses of 2 to {max} lighthouses, got {got}")]
    BadPoseCount {
        /// Number of poses given.
        got: usize,
        /// The most a tracker handles.
        max: usize,
    },
    /// A configuration value is out of its valid range.
    #[error("invalid tracker config: {field} = {value} ({reason})")]
    InvalidConfig {
        /// The field, as spelled in the config.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },
}
