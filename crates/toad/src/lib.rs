//! TOAD, test-time trajectory optimisation: improves a driving planner's trajectory by searching
//! control sequences with the Cross-Entropy Method, using a learned scorer as the reward.
//!
//! A base planner gives proposals 𝒯 and its pick τ_base. TOAD maps them to controls with the exact
//! inverse kinematic model, runs K CEM iterations of M samples around u_base (kept in a trust
//! region by the anchor and comfort regularisers), and returns the better of the converged mean
//! and τ_base — so it is never worse than the base under S − λc·C_comf. The algorithm is in one
//! place, the search module (`src/search.rs`), in the paper's order and names; [`Optimizer`]
//! runs it for one frame or many in lockstep, and [`smooth`] and [`rescore`] are Tab. 2's
//! baselines.
//!
//! ```
//! use toad::{FnScorer, Optimizer, Pose, Problem, Scorer, ToadConfig, Trajectory};
//!
//! // Two proposals 8 × 0.5 s at 10 m/s: straight, and drifting left.
//! let straight = (1..=8).map(|k| Pose::new(5.0 * k as f64, 0.0, 0.0)).collect();
//! let drifting = (1..=8).map(|k| Pose::new(5.0 * k as f64, 0.05 * k as f64, 0.01)).collect();
//! let proposals = vec![Trajectory::new(straight), Trajectory::new(drifting)];
//!
//! // A reward that wants to end 1 m to the left (a learned scorer in practice).
//! let mut scorer = FnScorer::new(|poses: &[Pose]| -(poses[7].y - 1.0).powi(2));
//! let features = scorer.encode(&())?;
//!
//! let mut toad = Optimizer::new(ToadConfig::default())?;
//! let outcome = toad.optimize(&mut scorer, &features, &Problem::new(&proposals, 0, 10.0))?;
//! assert!(outcome.mean_value >= outcome.base_value);
//! println!("{:?}: end y = {:.2} m", outcome.choice, outcome.trajectory.poses()[7].y);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeDoctests;

mod baseline;
mod config;
mod deadline;
mod error;
mod lockstep;
mod outcome;
mod population_pass;
mod problem;
mod search;
mod space;
mod trace;

pub use baseline::{rescore, smooth};

/// Internals for toad's own benches (feature `bench-internals`): the population pass on a chosen
/// instruction set. Not a stable API.
#[cfg(feature = "bench-internals")]
#[doc(hidden)]
pub mod bench_internals {
    pub use crate::population_pass::{
        Isa, Pass as PopulationPass, evaluate as evaluate_population,
    };
}
pub use config::{Init, Inverse, SearchSpace, ToadConfig, WarmStart};
pub use deadline::{Clock, Stop, SystemClock};
pub use error::ToadError;
pub use lockstep::{FrameRequest, Optimizer};
pub use outcome::{Choice, Outcome};
pub use problem::Problem;
pub use trace::{IterationTrace, SearchTrace};

pub use toad_cem::IterationStats;
pub use toad_kin::{
    ComfortLimits, ComfortStep, Control, Horizon, KinError, KinematicModel, Pose, Trajectory,
};
pub use toad_reward::{
    BatchFnScorer, ComfortTerms, Counting, Ensemble, FnScorer, MemberScorer, Members, Objective,
    RewardError, Scorer, TrajectoryBatch, ZeroScorer, anchor_cost, comfort_cost,
    mean_squared_deviation,
};
