//! What one frame's search did, iteration by iteration, for pictures and debugging
//! ([`crate::Optimizer::optimize_traced`]). Recording copies every sample, so the traced call
//! allocates per iteration; the plain calls record nothing.

use toad_kin::Trajectory;

/// One CEM iteration of a traced search.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationTrace {
    /// The M samples τ = BM(u) the scorer was asked about, in sampling order.
    pub samples: Vec<Trajectory>,
    /// S(τ) of each sample (NaN where the scorer left it unwritten).
    pub scores: Vec<f64>,
    /// J(u) = S − λa·C_anchor − λc·C_comf of each sample, what the elites were ranked by.
    pub values: Vec<f64>,
    /// The E elites' sample indices, best first.
    pub elites: Vec<usize>,
    /// BM(clamp(μ)) after this iteration's refit: where the mean moved to.
    pub mean: Trajectory,
}

/// A traced frame's iterations, in order (fewer than K when the deadline or the scorer
/// stopped the search early).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SearchTrace {
    /// BM(clamp(μ0)) before the first iteration (μ0 = u_base under the trust-region init).
    pub initial_mean: Option<Trajectory>,
    /// One entry per iteration run.
    pub iterations: Vec<IterationTrace>,
}
