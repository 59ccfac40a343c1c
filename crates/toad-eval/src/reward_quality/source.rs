//! The rewards placed on the curve: any scene scorer behind one object type
//! ([`DynSceneScorer`]), and the [`RewardSource`]s that make one per split, synthetic or not.

use std::any::Any;

use anyhow::{Context, Result};
use toad::{RewardError, Scorer, TrajectoryBatch};
use toad_sim::{SceneEval, Split};

use crate::ablate::{PLANNER_SEED, metric_of};
use crate::predicted::{Motion, PredictedOracle};
use crate::synthetic::{ErrorKind, SyntheticReward};

/// A scorer over toad-sim scenes behind one object type, so that rewards of different types
/// (a synthetic reward, a TorchScript module, an ensemble of them) go through one procedure.
pub type DynSceneScorer = dyn Scorer<Observation = SceneEval, Features = Box<dyn Any>> + Send;

/// Adapts a scorer to [`DynSceneScorer`]: its features travel boxed and are unboxed on each call.
struct Erased<S>(S);

impl<S> Scorer for Erased<S>
where
    S: Scorer<Observation = SceneEval>,
    S::Features: 'static,
{
    type Observation = SceneEval;
    type Features = Box<dyn Any>;

    fn encode(&mut self, scene: &SceneEval) -> Result<Box<dyn Any>, RewardError> {
        Ok(Box::new(self.0.encode(scene)?))
    }

    fn score(
        &mut self,
        features: &Box<dyn Any>,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        self.0.score(unbox::<S>(features)?, batch, scores)
    }

    fn score_frames(
        &mut self,
        features: &[&Box<dyn Any>],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        let features = features
            .iter()
            .map(|f| unbox::<S>(f))
            .collect::<Result<Vec<_>, _>>()?;
        self.0.score_frames(&features, batch, scores)
    }
}

fn unbox<S: Scorer>(features: &Box<dyn Any>) -> Result<&S::Features, RewardError>
where
    S::Features: 'static,
{
    features
        .downcast_ref::<S::Features>()
        .ok_or_else(|| RewardError::scorer("features encoded by another scorer"))
}

/// Boxes a scorer as a [`DynSceneScorer`].
pub fn boxed<S>(scorer: S) -> Box<DynSceneScorer>
where
    S: Scorer<Observation = SceneEval> + Send + 'static,
    S::Features: 'static,
{
    Box::new(Erased(scorer))
}

/// What a reward is, for the table and the plot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RewardClass {
    /// The true metric plus σ times an error of a known kind.
    Synthetic {
        /// The error's kind.
        kind: ErrorKind,
        /// σ (metric units).
        sigma: f64,
    },
    /// Any other scorer (a learned one): a labelled point.
    Other,
    /// The exact metric in the world perception predicts ([`crate::predicted`]): a labelled
    /// reference point, what the observation allows with the metric computed exactly.
    Predicted,
}

impl RewardClass {
    /// A labelled point on the plot (everything but the synthetic curves).
    pub fn is_labelled(self) -> bool {
        !matches!(self, RewardClass::Synthetic { .. })
    }
}

/// Makes a reward's scorer for a split (called once per worker thread and split).
type MakeScorer = dyn Fn(Split) -> Result<Box<DynSceneScorer>> + Send + Sync;

/// A reward to place on the curve: a name and how to make its scorer for a split.
pub struct RewardSource {
    /// The name in the table and on the plot.
    pub name: String,
    /// Synthetic or not.
    pub class: RewardClass,
    make: Box<MakeScorer>,
}

impl std::fmt::Debug for RewardSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RewardSource")
            .field("name", &self.name)
            .field("class", &self.class)
            .finish_non_exhaustive()
    }
}

impl RewardSource {
    /// A scorer made by `make` for each split (for a learned scorer: loading it with the
    /// split's aggregation weights, see [`metric_of`]).
    pub fn new<S, F>(name: impl Into<String>, make: F) -> Self
    where
        S: Scorer<Observation = SceneEval> + Send + 'static,
        S::Features: 'static,
        F: Fn(Split) -> Result<S> + Send + Sync + 'static,
    {
        Self {
            name: name.into(),
            class: RewardClass::Other,
            make: Box::new(move |split| make(split).map(boxed)),
        }
    }

    /// The synthetic reward truth + σ·`kind` with the split's metric.
    pub fn synthetic(kind: ErrorKind, sigma: f64, seed: u64) -> Self {
        Self {
            name: format!("{} σ = {sigma}", kind.label()),
            class: RewardClass::Synthetic { kind, sigma },
            make: Box::new(move |split| {
                let (metric, _) = metric_of(split);
                Ok(boxed(SyntheticReward::new(metric, kind, sigma, seed)))
            }),
        }
    }

    /// The exact metric of each split in the world perception predicts with `motion`
    /// ([`PredictedOracle`], perceiving with the planners' seed as the learned scorers do).
    pub fn predicted(motion: Motion) -> Self {
        Self {
            name: format!("perceived agents at {}", motion.label()),
            class: RewardClass::Predicted,
            make: Box::new(move |split| {
                let (metric, _) = metric_of(split);
                Ok(boxed(PredictedOracle::new(metric, motion, PLANNER_SEED)))
            }),
        }
    }

    /// This reward's scorer for `split`.
    pub fn make(&self, split: Split) -> Result<Box<DynSceneScorer>> {
        (self.make)(split).with_context(|| format!("making the reward {}", self.name))
    }
}
