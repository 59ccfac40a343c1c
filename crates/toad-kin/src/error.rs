use thiserror::Error;

/// Everything that can be wrong with the input of a kinematic computation.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum KinError {
    /// The horizon has no steps.
    #[error("a horizon needs at least one step (got 0 steps)")]
    EmptyHorizon,
    /// The step length is not a positive finite number.
    #[error("the time step must be a positive, finite number of seconds (got {dt})")]
    BadTimeStep {
        /// The offending step, in seconds.
        dt: f64,
    },
    /// A sequence does not have one entry per step of the horizon.
    #[error("expected {expected} {what} (one per step of the horizon), got {got}")]
    LengthMismatch {
        /// What was counted ("poses", "controls", "speeds").
        what: &'static str,
        /// The horizon's number of steps.
        expected: usize,
        /// The length that was passed.
        got: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{what} at index {index} is not finite ({value})")]
    NonFinite {
        /// What was being read ("pose", "control", "initial speed").
        what: &'static str,
        /// Position of the value in its sequence (0 for scalars).
        index: usize,
        /// The value itself.
        value: f64,
    },
    /// The smoothed inverse's jerk weight is negative, not finite, or so large (≳ 1e306) that
    /// its normal equations overflow.
    #[error(
        "the jerk weight of the smoothed inverse must be finite and >= 0, and small enough not to \
         overflow its normal equations (got {value})"
    )]
    InvalidJerkWeight {
        /// The offending weight.
        value: f64,
    },
    /// A comfort limit is not finite, or the bounds are on the wrong side of each other.
    #[error("comfort limit {name} = {value} is invalid: it must be {expected}")]
    BadComfortLimit {
        /// The field of `ComfortLimits`.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The model drives forward only.
    #[error(
        "the initial speed {speed} m/s is negative; the model drives forward only, so clamp small \
         negative estimates to 0"
    )]
    NegativeSpeed {
        /// The offending speed in m/s.
        speed: f64,
    },
}
