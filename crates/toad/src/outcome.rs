use std::sync::Arc;
use std::time::Duration;

use toad_cem::IterationStats;
use toad_kin::{Control, Trajectory};
use toad_reward::RewardError;

use crate::Stop;

/// Which trajectory the optimiser returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    /// τ_mean = BM(μ_K): the search improved on the base.
    Mean,
    /// τ_base, unchanged: the search did not beat it (or the scorer failed).
    Base,
    /// The smoothing baseline's BM(clamp(BM⁻¹(τ_base))).
    Smoothed,
    /// The re-scoring baseline's best proposal, with its index.
    Proposal(usize),
}

/// What one call returns: the trajectory, why it was chosen, and how the search went.
#[derive(Debug)]
pub struct Outcome {
    /// τ*, the returned trajectory (τ_base's own poses when the base won).
    pub trajectory: Trajectory,
    /// BM⁻¹ of τ* (for the search's mean: the clamped μ_K that produced it).
    pub controls: Vec<Control>,
    /// Which candidate τ* is.
    pub choice: Choice,
    /// S(τ_mean) (NaN when not computed or not finite).
    pub mean_score: f64,
    /// S(τ_mean) − λc·C_comf(τ_mean), the value the final choice compared.
    pub mean_value: f64,
    /// S(τ_base).
    pub base_score: f64,
    /// S(τ_base) − λc·C_comf(τ_base).
    pub base_value: f64,
    /// One entry per CEM iteration run: best and mean J, elite spread, non-finite count.
    pub iterations: Vec<IterationStats>,
    /// Trajectories the scorer rated for this frame.
    pub evaluations: usize,
    /// Why the search stopped (K reached, the deadline, the scorer failing); the number of
    /// iterations that ran is `iterations.len()`.
    pub stop: Stop,
    /// The scorer's error, when it failed (τ_base is then returned). Every frame of a failed
    /// multi-frame call holds the same typed error.
    pub scorer_error: Option<Arc<RewardError>>,
    /// Wall time of the call (on the optimiser's [`Clock`](crate::Clock)).
    pub elapsed: Duration,
}

impl Outcome {
    /// `trajectory` with its controls, chosen as `choice`, before anything was scored: the
    /// scores NaN, no iterations, no evaluations.
    pub(crate) fn new(trajectory: Trajectory, controls: Vec<Control>, choice: Choice) -> Self {
        Self {
            trajectory,
            controls,
            choice,
            mean_score: f64::NAN,
            mean_value: f64::NAN,
            base_score: f64::NAN,
            base_value: f64::NAN,
            iterations: Vec::new(),
            evaluations: 0,
            stop: Stop::Completed,
            scorer_error: None,
            elapsed: Duration::ZERO,
        }
    }

    /// Whether the deadline cut the search short (or left no time for the final selection).
    pub fn deadline_hit(&self) -> bool {
        matches!(self.stop, Stop::Deadline | Stop::DeadlineBeforeSelection)
    }
}

/// `s` when finite, else NaN (the outcome's scores are NaN when there is no usable score).
pub(crate) fn finite_or_nan(s: f64) -> f64 {
    if s.is_finite() { s } else { f64::NAN }
}
