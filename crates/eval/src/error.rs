//! The error type of the evaluation engine.

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Reading an input file failed.
    #[error(transparent)]
    Data(#[from] lighthouse_data::DataError),
    /// A pose in the poses file is not usable by the geometry.
    #[error("pose of lighthouse {name:?}: {source}")]
    Pose {
        /// The lighthouse's name in the poses file.
        name: String,
        /// Why geometry refused it.
        #[source]
        source: lighthouse_geometry::GeometryError,
    },
    /// The inputs do not fit together (e.g. a truth file for more lighthouses than poses).
    #[error("{0}")]
    Inconsistent(String),
    /// The simulator refused the scenario.
    #[error("building the simulation")]
    Simulation(#[source] lighthouse_sim::SimError),
    /// A configuration value is invalid.
    #[error("invalid eval config: {0}")]
    Config(String),
}

/// The result type of this crate.
pub type Result<T> = std::result::Result<T, EvalError>;
