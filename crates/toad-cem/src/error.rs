use thiserror::Error;

/// Everything that can be wrong with a CEM configuration, its inputs or one of its updates.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CemError {
    /// The search space has no dimensions.
    #[error("the search space has dimension 0; pass a mean μ0 with at least one entry")]
    ZeroDimension,
    /// The population size M is 0.
    #[error("the population M must be at least 1 (got 0)")]
    ZeroPopulation,
    /// The elite count E is 0.
    #[error("the elite count E must be at least 1 (got 0)")]
    ZeroElites,
    /// The elite count E exceeds the population size M.
    #[error("the elite count E = {elites} exceeds the population M = {population}; choose E <= M")]
    TooManyElites {
        /// The requested elite count E.
        elites: usize,
        /// The population size M.
        population: usize,
    },
    /// The smoothing factor α is not in (0, 1].
    #[error(
        "the smoothing α = {smoothing} is outside (0, 1]; use 1.0 for the plain CEM update, a \
         smaller value to move the Gaussian only part of the way towards the elites"
    )]
    InvalidSmoothing {
        /// The offending α.
        smoothing: f64,
    },
    /// A slice does not have the length the dimension d or the population M requires.
    #[error("{what} has length {got}, expected {expected} (one entry per {per})")]
    LengthMismatch {
        /// Which input was measured ("mean", "std", "floor", "lower bound", "upper bound",
        /// "values").
        what: &'static str,
        /// The length the CEM needs.
        expected: usize,
        /// The length that was passed.
        got: usize,
        /// What one entry stands for ("dimension" or "sample row").
        per: &'static str,
    },
    /// An entry of the mean μ0 is NaN or infinite.
    #[error("mean[{index}] = {value} is not finite; the initial mean μ0 must be finite")]
    NonFiniteMean {
        /// Dimension of the offending entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// An entry of a standard deviation (σ0 or the floor ε) is negative, NaN or infinite.
    #[error("{what}[{index}] = {value} is invalid; standard deviations must be finite and >= 0")]
    InvalidStd {
        /// Which input ("std" or "floor").
        what: &'static str,
        /// Dimension of the offending entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A box bound is non-finite, or the lower bound exceeds the upper bound.
    #[error(
        "the bounds of dimension {index} are invalid (lower = {lower}, upper = {upper}); both \
         must be finite with lower <= upper"
    )]
    InvalidBounds {
        /// Dimension of the offending pair.
        index: usize,
        /// The lower bound passed.
        lower: f64,
        /// The upper bound passed.
        upper: f64,
    },
    /// `refit` was called without fresh samples.
    #[error(
        "refit needs fresh samples: call sample() (once) before each refit, also after new() and \
         reset()"
    )]
    NotSampled,
    /// An elite row contains a NaN or infinite entry (e.g. after the caller edited the rows).
    #[error(
        "elite sample row {row} has the non-finite entry {value} at dimension {index}; rows \
         edited after sample() must stay finite"
    )]
    NonFiniteSample {
        /// The sample row.
        row: usize,
        /// Dimension of the offending entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// [`Cem::set_config`](crate::Cem::set_config) asked for another population size.
    #[error(
        "this CEM was built for a population of M = {current}, not {requested}; build a new Cem \
         to change M"
    )]
    PopulationChanged {
        /// The CEM's population size M.
        current: usize,
        /// The population size asked for.
        requested: usize,
    },
    /// The refitted mean or standard deviation overflowed.
    #[error(
        "the refit overflowed at dimension {index} (the elites are too far apart to represent \
         their mean or std); rescale the problem or set bounds"
    )]
    NonFiniteUpdate {
        /// Dimension at which the update became non-finite.
        index: usize,
    },
}

/// The failure of [`Cem::run`](crate::Cem::run): either the CEM itself or the objective.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RunError<E> {
    /// The CEM rejected an update (see [`CemError`]).
    #[error("the CEM update failed: {0}")]
    Cem(CemError),
    /// The caller's objective returned an error.
    #[error("the objective failed to evaluate the population: {0}")]
    Objective(E),
}
