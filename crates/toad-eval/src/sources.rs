//! The learned scorers of `fixtures/learned/` as [`RewardSource`]s for the reward-quality curve
//! and the inverse measurement: each scorer's `forward`, and for an ensemble module the
//! pessimistic mean − κ·std of its members.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use toad::{RewardError, Scorer, TrajectoryBatch};
use toad_reward::Ensemble;
use toad_scorer_torch::{TorchFeatures, TorchScorer};
use toad_sim::{OBSERVATION_LAYOUT, SceneEval, TOKEN_DIM, TOKENS};

use crate::ablate::{PLANNER_SEED, metric_of};
use crate::learned::{Learned, TRAINED_SET_SIZE};
use crate::reward_quality::RewardSource;

/// A learned scorer's `forward` (loaded with the split's aggregation weights, perceiving with
/// the planners' seed).
pub fn learned(root: &Path, which: Learned) -> RewardSource {
    let root = root.to_path_buf();
    RewardSource::new(which.label(), move |split| {
        which.load(&root, metric_of(split).1, PLANNER_SEED)
    })
}

/// An ensemble module's members combined as mean − κ·std ([`Ensemble`]); a module without
/// members is an error when the source is made (so the run lists it as left out).
pub fn pessimistic(root: &Path, which: Learned, kappa: f64) -> RewardSource {
    let root = root.to_path_buf();
    RewardSource::new(
        format!("{}, mean − {kappa}·std", which.label()),
        move |split| EnsembleScene::load(&root, which, metric_of(split).1, kappa),
    )
}

/// Both learned scorers and the generalising one's pessimistic ensemble (κ = 1).
pub fn all_learned(root: &Path) -> Vec<RewardSource> {
    vec![
        learned(root, Learned::Generalising),
        learned(root, Learned::Vocabulary),
        pessimistic(root, Learned::Generalising, 1.0),
    ]
}

/// A TorchScript ensemble over toad-sim scenes scoring mean − κ·std of its members, in sets of
/// the training size (as [`crate::SceneScorer`] does for `forward`).
pub struct EnsembleScene {
    ensemble: Ensemble<TorchScorer>,
    path: PathBuf,
}

impl std::fmt::Debug for EnsembleScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnsembleScene")
            .field("path", &self.path)
            .field("kappa", &self.ensemble.kappa())
            .finish_non_exhaustive()
    }
}

impl EnsembleScene {
    /// Loads `which` (digest checked against the manifest, layout against toad-sim's).
    pub fn load(root: &Path, which: Learned, weights: &[f32; 6], kappa: f64) -> Result<Self> {
        let path = which.path(root);
        let torch = TorchScorer::options()
            .intra_op_threads(1)
            .expect_observation_layout(OBSERVATION_LAYOUT)
            .aggregation_weights(weights)
            .expect_sha256(which.expected_sha256(root)?)
            .load(&path)
            .with_context(|| format!("loading {}", path.display()))?;
        match torch.num_members() {
            Some(n) if n >= 2 => {}
            other => bail!(
                "{} is not an ensemble module (members: {other:?})",
                path.display()
            ),
        }
        Ok(Self {
            ensemble: Ensemble::new(torch, kappa)?,
            path,
        })
    }
}

impl Scorer for EnsembleScene {
    type Observation = SceneEval;
    type Features = TorchFeatures;

    fn encode(&mut self, scene: &SceneEval) -> Result<TorchFeatures, RewardError> {
        let obs = scene.perceive(PLANNER_SEED);
        self.ensemble
            .inner_mut()
            .encode_slices(&[(&obs.tokens, &[TOKENS, TOKEN_DIM])])
            .map_err(|e| RewardError::scorer_source(format!("ensemble scorer: {e}"), e))
    }

    fn score(
        &mut self,
        features: &TorchFeatures,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        batch.check_scores(scores)?;
        for (rows, part) in batch.groups(TRAINED_SET_SIZE) {
            self.ensemble.score(features, part, &mut scores[rows])?;
        }
        Ok(())
    }
}
