//! Reward quality → TOAD's gain: where a scorer falls on the curve from "as good as the true
//! metric" to "noise" (`cargo xtask scorers` appends it to docs/scorers.md; `cargo xtask scorers
//! --only-reward-quality` writes it alone to docs/results/reward_quality.md).
//!
//! Each reward is run through one procedure, on a fixed set of scenes per split (the val subsets
//! by default):
//! - the imitation planner draws its [`IMITATION_PROPOSALS`] proposals (seed [`PLANNER_SEED`])
//!   and picks τ_base with the reward itself, like a planner whose scorer is that reward; the
//!   single-trajectory planner's one proposal is τ_base without any ranking;
//! - TOAD with the paper's defaults ([`ToadConfig::default`]) searches from those proposals with
//!   the reward, and every trajectory the search asks about is recorded ([`Recording`]);
//! - ρ is the mean per-scene Spearman correlation between the reward and the true metric on those
//!   own-search samples (scenes where either is constant are left out), and TOAD's gain the mean
//!   paired difference, result − τ_base, of the true metric (×100) with its standard error.
//!
//! The rewards are the synthetic ones of [`crate::synthetic`] on a grid of σ, and any list of
//! other scorers the caller passes as [`RewardSource`]s (the learned scorers, ensembles, …, and
//! the perceived world of [`crate::predicted`], [`RewardSource::predicted`]: the exact metric
//! with the agents predicted from the observation, the reference for what a scorer reading only
//! the observation can rank).
//!
//! [`IMITATION_PROPOSALS`]: crate::ablate::IMITATION_PROPOSALS
//! [`PLANNER_SEED`]: crate::ablate::PLANNER_SEED
//! [`Recording`]: crate::learned::Recording

use anyhow::{Result, bail};
use toad::ToadConfig;
use toad_sim::Subset;

use crate::synthetic::ErrorKind;

mod measure;
mod report;
mod source;
#[cfg(test)]
mod tests;

pub(crate) use measure::{PerThread, argmax, imitation_with, mark, mean_se, search_frame};
pub use measure::{PlannerSummary, Point, RewardQuality, measure};
pub use report::{FONT, PAGE, PLOT_STEM, PlotLinks, Rendered, run};
pub use source::{DynSceneScorer, RewardClass, RewardSource, boxed};

/// Seed of the synthetic rewards' errors: one error field per kind, scaled by σ, so that the
/// points of a curve differ in σ only.
pub const REWARD_SEED: u64 = 7;

/// What a run measures.
#[derive(Debug, Clone, PartialEq)]
pub struct QualityConfig {
    /// Scenes per split.
    pub scenes: usize,
    /// Which fixed subset they come from.
    pub subset: Subset,
    /// σ grid of the i.i.d. error.
    pub iid_sigmas: Vec<f64>,
    /// σ grid of the smooth error.
    pub smooth_sigmas: Vec<f64>,
    /// Seed of the synthetic errors.
    pub seed: u64,
    /// The search.
    pub toad: ToadConfig,
}

impl Default for QualityConfig {
    /// 120 val scenes per split; grids spanning ρ from 1 to about 0.2 on own-search samples.
    fn default() -> Self {
        Self {
            scenes: 120,
            subset: Subset::Val,
            iid_sigmas: vec![0.0, 0.02, 0.05, 0.1, 0.2, 0.4, 0.8],
            smooth_sigmas: vec![0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6],
            seed: REWARD_SEED,
            toad: ToadConfig::default(),
        }
    }
}

impl QualityConfig {
    /// The synthetic rewards of the grids, i.i.d. first.
    pub fn synthetic_sources(&self) -> Vec<RewardSource> {
        let iid = self.iid_sigmas.iter().map(|&s| (ErrorKind::Iid, s));
        let smooth = self.smooth_sigmas.iter().map(|&s| (ErrorKind::Smooth, s));
        iid.chain(smooth)
            .map(|(kind, sigma)| RewardSource::synthetic(kind, sigma, self.seed))
            .collect()
    }

    fn validate(&self) -> Result<()> {
        if self.scenes < 2 {
            bail!("at least 2 scenes per split are needed for a standard error");
        }
        for &s in self.iid_sigmas.iter().chain(&self.smooth_sigmas) {
            if !(s.is_finite() && s >= 0.0) {
                bail!("σ must be finite and ≥ 0, got {s}");
            }
        }
        self.toad.validate()?;
        Ok(())
    }
}

/// The two planners a reward serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerKind {
    /// 16 imitation proposals ranked by the reward.
    Imitation,
    /// One imitation proposal, no ranking.
    Single,
}

impl PlannerKind {
    /// Both, in table order.
    pub const ALL: [PlannerKind; 2] = [PlannerKind::Imitation, PlannerKind::Single];

    /// A name for tables.
    pub fn label(self) -> &'static str {
        match self {
            PlannerKind::Imitation => "imitation",
            PlannerKind::Single => "single",
        }
    }
}
