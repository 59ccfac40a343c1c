//! The [`Scorer`] trait a learned reward implements, and TOAD's objective
//! J(u) = S(BM(u, v0)) − λa·C_anchor(u) − λc·C_comf(u) with its closed-form regularisers.

mod error;
mod scorer;

pub use error::RewardError;
pub use scorer::{Scorer, TrajectoryBatch, frame_split};
