use thiserror::Error;

/// Everything that can go wrong in the benchmark: bad geometry, a bad scene, a bad trajectory, a
/// corrupt file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SimError {
    /// A polygon or polyline has too few vertices.
    #[error("{what} needs at least {min} vertices, got {got}")]
    TooFewVertices {
        /// What was being built ("polygon", "polyline").
        what: &'static str,
        /// The minimum.
        min: usize,
        /// What was passed.
        got: usize,
    },
    /// A coordinate or parameter is NaN or infinite.
    #[error("{what} is not finite (index {index})")]
    NonFinite {
        /// What was being read.
        what: &'static str,
        /// Position in its sequence (0 for scalars).
        index: usize,
    },
    /// A polygon has (numerically) zero area, or a polyline has zero length.
    #[error("{what} is degenerate: {reason}")]
    Degenerate {
        /// What was being built.
        what: &'static str,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A scene violates an invariant (wrong number of agent states, unknown lane id, …).
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    /// A trajectory does not have the 8 poses of NAVSIM's horizon.
    #[error("a trajectory needs {expected} poses, got {got}")]
    TrajectoryLength {
        /// Poses required.
        expected: usize,
        /// Poses passed.
        got: usize,
    },
    /// A trajectory contains NaN or infinity.
    #[error("trajectory pose {index} is not finite")]
    NonFiniteTrajectory {
        /// Index of the first bad pose.
        index: usize,
    },
    /// A trajectory pose lies beyond [`crate::geometry::MAX_COORD`] of the ego.
    #[error(
        "trajectory pose {index} has a coordinate beyond 1e7 m ({value}); poses are in metres in the ego frame"
    )]
    TrajectoryOutOfRange {
        /// Index of the first bad pose.
        index: usize,
        /// The bad coordinate.
        value: f64,
    },
    /// A scene file could not be decoded.
    #[error("corrupt scene data: {0}")]
    Decode(String),
    /// A scene could not be encoded.
    #[error("could not encode a scene: {0}")]
    Encode(String),
    /// Reading or writing a file failed.
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    /// A request the API cannot serve (zero scenes, an empty vocabulary, …).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}
