//! The simulator's error type.

/// What can go wrong building or running a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario TOML did not parse.
    #[error("scenario TOML: {0}")]
    Toml(#[from] toml::de::Error),
    /// The scenario could not be serialised to TOML.
    #[error("scenario TOML output: {0}")]
    TomlOut(#[from] toml::ser::Error),
    /// A scenario file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The scenario parsed but describes something the simulator cannot run.
    #[error("invalid scenario: {0}")]
    Invalid(String),
    /// A station pose is not a proper rotation or not finite.
    #[error("station {station}: {source}")]
    Pose {
        /// The station's index.
        station: usize,
        /// The geometry crate's complaint.
        source: lighthouse_geometry::GeometryError,
    },
}

/// The crate's result type.
pub type Result<T, E = SimError> = core::result::Result<T, E>;

pub(crate) fn invalid(msg: impl Into<String>) -> SimError {
    SimError::Invalid(msg.into())
}
