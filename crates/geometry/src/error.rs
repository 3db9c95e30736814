//! The error type of every fallible geometry function.

/// Why a geometric computation has no valid answer.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// Not enough independent angle rows (DLT needs >= 3 rows from >= 2 lighthouses).
    #[error(
        "too few observations: {rows} angle rows from {lighthouses} lighthouses (need >= {min_rows} rows from >= 2 lighthouses)"
    )]
    TooFewObservations {
        /// Rows given.
        rows: usize,
        /// Distinct lighthouses among them.
        lighthouses: usize,
        /// Rows needed.
        min_rows: usize,
    },
    /// An angle is NaN, infinite, or outside the open sweep range (0, pi).
    #[error("observation {index}: angle {angle_rad} rad is not finite or outside (0, pi)")]
    InvalidAngle {
        /// Index of the observation.
        index: usize,
        /// The offending value.
        angle_rad: f64,
    },
    /// An observation names a lighthouse for which no pose was given.
    #[error("observation {index} names lighthouse {lighthouse}, but only {poses} poses are given")]
    UnknownLighthouse {
        /// Index of the observation.
        index: usize,
        /// The lighthouse it names.
        lighthouse: usize,
        /// Number of poses.
        poses: usize,
    },
    /// A world point or pose component is NaN or infinite.
    #[error("non-finite input")]
    NonFinite,
    /// The system has no unique solution (parallel rays, rank-deficient rows).
    #[error("degenerate geometry: {0}")]
    Degenerate(&'static str),
    /// The solution lies behind (or in the plane of) a lighthouse.
    #[error("the solution lies behind lighthouse {lighthouse}")]
    BehindLighthouse {
        /// Index of the lighthouse.
        lighthouse: usize,
    },
    /// The homogeneous solution is a point at infinity.
    #[error("the solution is at infinity")]
    AtInfinity,
    /// A rotation matrix is not orthonormal with determinant +1.
    #[error("rotation is not a proper rotation (|R R^T - I| = {deviation:e}, det = {determinant})")]
    NotARotation {
        /// Largest absolute entry of `R R^T - I`.
        deviation: f64,
        /// Determinant of R.
        determinant: f64,
    },
    /// Inverting a base station's factory calibration did not converge (or left (0, pi)).
    #[error("factory calibration correction did not converge (last step {residual_rad:e} rad)")]
    CalibrationNotConverged {
        /// Size of the last Newton step, radians (may be non-finite).
        residual_rad: f64,
    },
    /// An iterative solver did not converge or found no consensus.
    #[error("solver failed: {0}")]
    SolverFailed(&'static str),
}
