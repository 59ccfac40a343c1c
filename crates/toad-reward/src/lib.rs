//! The [`Scorer`] trait a learned reward implements, and TOAD's objective
//! J(u) = S(BM(u, v0)) − λa·C_anchor(u) − λc·C_comf(u) with its closed-form regularisers.
//!
//! ```
//! use toad_kin::{ComfortStep, Pose};
//! use toad_reward::{FnScorer, Objective, Scorer, TrajectoryBatch};
//!
//! // A scorer rates a batch of trajectories for one frame; higher is better.
//! let mut scorer = FnScorer::new(|poses: &[Pose]| poses[poses.len() - 1].x);
//! let features = scorer.encode(&())?;
//! let poses = [Pose::new(1.0, 0.0, 0.0), Pose::new(2.0, 0.0, 0.0), Pose::new(3.0, 0.5, 0.1)];
//! let mut scores = [0.0; 3];
//! scorer.score(&features, TrajectoryBatch::new(&poses, 1)?, &mut scores)?;
//! assert_eq!(scores, [1.0, 2.0, 3.0]);
//!
//! // J = S − λa·C_anchor − λc·C_comf with the paper's λa = 0.5, λc = 0.05.
//! let j = Objective::default();
//! let harsh_brake = ComfortStep { lon_accel: -5.05, ..ComfortStep::default() };
//! let c_comf = j.comfort_cost(&[harsh_brake]); // 1 m/s² beyond −4.05: (1.0)²
//! assert!((j.value(3.0, 0.2, c_comf) - (3.0 - 0.1 - 0.05)).abs() < 1e-12);
//! # Ok::<(), toad_reward::RewardError>(())
//! ```
//!
//! A learned reward errs systematically, and the search finds those errors. An [`Ensemble`]
//! of N members scores mean − κ·std over the members ([`Members`] makes N scorers one; a
//! backend with its own batched members implements [`MemberScorer`]):
//!
//! ```
//! use toad_kin::Pose;
//! use toad_reward::{Ensemble, FnScorer, Members, Scorer, TrajectoryBatch};
//!
//! // Three reward models that disagree on how much a lateral offset costs.
//! let members = [0.5, 1.0, 1.5].map(|w| FnScorer::new(move |t: &[Pose]| t[0].x - w * t[0].y.abs()));
//! let mut reward = Ensemble::new(Members::new(members.into())?, 1.0)?; // κ = 1
//! let features = reward.encode(&())?;
//! // Two one-pose trajectories: straight ahead (members agree: 10, 10, 10) and 2 m to the side
//! // (members say 9, 8, 7: mean 8, population std √(2/3)).
//! let poses = [Pose::new(10.0, 0.0, 0.0), Pose::new(10.0, 2.0, 0.0)];
//! let mut scores = [0.0; 2];
//! reward.score(&features, TrajectoryBatch::new(&poses, 1)?, &mut scores)?;
//! assert_eq!(scores[0], 10.0);
//! assert!((scores[1] - (8.0 - (2.0f64 / 3.0).sqrt())).abs() < 1e-12);
//! # Ok::<(), toad_reward::RewardError>(())
//! ```

mod agreement;
mod ensemble;
mod error;
mod objective;
mod scorer;
mod scorers;

pub use agreement::{ranks, spearman};
pub use ensemble::{Ensemble, MemberScorer, Members, member_frame_split};
pub use error::RewardError;
pub use objective::{
    ComfortTerms, Objective, anchor_cost, comfort_cost, comfort_step_cost, mean_squared_deviation,
    ranks_above,
};
pub use scorer::{Scorer, TrajectoryBatch, frame_split};
pub use scorers::{BatchFnScorer, Counting, FnScorer, ZeroScorer};
