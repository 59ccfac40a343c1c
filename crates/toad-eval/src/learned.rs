//! The two learned scorers of `fixtures/learned/` as rewards and rankers on toad-sim scenes.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result, bail};
use toad::{RewardError, Scorer, Trajectory, TrajectoryBatch};
use toad_reward::{MemberScorer, frame_split};
use toad_scorer_torch::{TorchFeatures, TorchScorer};
use toad_sim::{Ranker, SceneEval, SimError, TOKEN_DIM, TOKENS, planners::SceneRanker};

/// Aggregation weights (noc, dac, ddc, ttc, ep, comfort): NAVSIM v1 / DrivoR's yaml defaults.
pub const WEIGHTS_V1: [f32; 6] = [1.0, 1.0, 0.0, 5.0, 5.0, 2.0];
/// Aggregation weights of DrivoR's NAVSIM-v2 evaluation.
pub const WEIGHTS_V2: [f32; 6] = [10.0, 13.0, 6.0, 14.0, 15.0, 2.0];

/// Trajectories per scene the scorers were trained on: their self-attention among trajectories
/// saw sets of this size, so long lists are ranked in chunks of it.
pub const TRAINED_SET_SIZE: usize = 64;

/// Which learned scorer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Learned {
    /// Trained on the imitation planner's proposals and free perturbations around them
    /// (DrivoR's recipe).
    Generalising = 0,
    /// Trained on fixed-vocabulary trajectories only (GTRS / Hydra-MDP's recipe).
    Vocabulary = 1,
    /// The generalising scorer's first member alone (the N = 1 row next to the ensemble).
    GeneralisingSingle = 2,
}

impl Learned {
    /// The two scorers the paper contrasts, in table order.
    pub const ALL: [Learned; 2] = [Learned::Generalising, Learned::Vocabulary];

    /// The file stem under `fixtures/learned/`.
    pub fn stem(self) -> &'static str {
        match self {
            Learned::Generalising => "generalising",
            Learned::Vocabulary => "vocabulary",
            Learned::GeneralisingSingle => "generalising.single",
        }
    }

    /// A name for tables.
    pub fn label(self) -> &'static str {
        match self {
            Learned::Generalising => "generalising scorer",
            Learned::Vocabulary => "fixed-vocabulary scorer",
            Learned::GeneralisingSingle => "generalising scorer, one member",
        }
    }

    /// The module file under `root`.
    pub fn path(self, root: &Path) -> PathBuf {
        root.join("fixtures/learned")
            .join(format!("{}.pt", self.stem()))
    }

    /// The SHA-256 the manifest records for the module.
    pub fn expected_sha256(self, root: &Path) -> Result<String> {
        let path = root.join("fixtures/learned/manifest.json");
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "reading {} (run `cargo xtask train-scorers`)",
                path.display()
            )
        })?;
        let manifest: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let file = format!("{}.pt", self.stem());
        match manifest["files"][&file].as_str() {
            Some(h) => Ok(h.to_string()),
            None => bail!("{} lists no sha256 for {file}", path.display()),
        }
    }

    /// Loads the module (checked against the manifest's digest) with `weights` and one
    /// intra-op thread (the experiments parallelise over scenes instead).
    pub fn load(
        self,
        root: &Path,
        weights: &[f32; 6],
        perception_seed: u64,
    ) -> Result<SceneScorer> {
        SceneScorer::load(
            &self.path(root),
            Some(self.expected_sha256(root)?),
            weights,
            perception_seed,
        )
        .with_context(|| format!("loading the {}", self.label()))
    }
}

/// A [`TorchScorer`] over toad-sim scenes: `encode` perceives the scene (noisy, never the
/// future) and passes its tokens `[TOKENS, TOKEN_DIM]` to the module's `encode`; `score` sends
/// the trajectories in sets of at most [`TRAINED_SET_SIZE`], in order (a search's batches of
/// M = 64 go through whole; a 4 096-entry vocabulary in 64 calls).
#[derive(Debug)]
pub struct SceneScorer {
    torch: TorchScorer,
    /// Seed of the perception noise (a planner and its scorer share one perception).
    pub perception_seed: u64,
}

impl SceneScorer {
    /// Loads a scorer module for toad-sim scenes with `weights` and one intra-op thread (the
    /// experiments parallelise over scenes instead). The module must declare toad-sim's
    /// observation layout ([`toad_sim::OBSERVATION_LAYOUT`]): one exported for other tokens is
    /// refused, never run. With `sha256`, a file with another digest is refused too.
    pub fn load(
        path: &Path,
        sha256: Option<String>,
        weights: &[f32; 6],
        perception_seed: u64,
    ) -> Result<SceneScorer> {
        let mut options = TorchScorer::options()
            .intra_op_threads(1)
            .expect_observation_layout(toad_sim::OBSERVATION_LAYOUT)
            .aggregation_weights(weights);
        if let Some(hex) = sha256 {
            options = options.expect_sha256(hex);
        }
        let torch = options
            .load(path)
            .with_context(|| format!("loading {}", path.display()))?;
        Ok(SceneScorer {
            torch,
            perception_seed,
        })
    }

    /// The underlying TorchScript scorer.
    pub fn torch(&mut self) -> &mut TorchScorer {
        &mut self.torch
    }
}

impl Scorer for SceneScorer {
    type Observation = SceneEval;
    type Features = TorchFeatures;

    fn encode(&mut self, scene: &SceneEval) -> Result<TorchFeatures, RewardError> {
        let obs = scene.perceive(self.perception_seed);
        self.torch
            .encode_slices(&[(&obs.tokens, &[TOKENS, TOKEN_DIM])])
            .map_err(|e| RewardError::scorer_source(format!("learned scorer: {e}"), e))
    }

    fn score(
        &mut self,
        features: &TorchFeatures,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        for (rows, part) in batch.groups(TRAINED_SET_SIZE) {
            self.torch.score(features, part, &mut scores[rows])?;
        }
        Ok(())
    }

    fn score_frames(
        &mut self,
        features: &[&TorchFeatures],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        let per_frame = frame_split(features.len(), batch.len(), scores.len())?;
        if per_frame <= TRAINED_SET_SIZE {
            return self.torch.score_frames(features, batch, scores);
        }
        // Frame by frame, so that each frame's trajectories are chunked.
        for ((rows, part), frame) in batch.groups(per_frame).zip(features) {
            self.score(frame, part, &mut scores[rows])?;
        }
        Ok(())
    }
}

impl MemberScorer for SceneScorer {
    fn members(&self) -> usize {
        MemberScorer::members(&self.torch)
    }

    /// Member-major `N × M`, the trajectories sent in sets of [`TRAINED_SET_SIZE`] like
    /// [`Scorer::score`].
    fn score_members(
        &mut self,
        features: &TorchFeatures,
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), RewardError> {
        let n = MemberScorer::members(&self.torch);
        let m = batch.len();
        if out.len() != n * m {
            return Err(RewardError::ScoresLength {
                expected: n * m,
                got: out.len(),
            });
        }
        if m <= TRAINED_SET_SIZE {
            return self.torch.score_members(features, batch, out);
        }
        let mut part_out = vec![0.0; n * TRAINED_SET_SIZE];
        for (rows, part) in batch.groups(TRAINED_SET_SIZE) {
            let k = rows.len();
            self.torch
                .score_members(features, part, &mut part_out[..n * k])?;
            for member in 0..n {
                out[member * m + rows.start..member * m + rows.end]
                    .copy_from_slice(&part_out[member * k..(member + 1) * k]);
            }
        }
        Ok(())
    }
}

/// A planner's ranker from a learned scorer: one encode per scene, then
/// [`SceneScorer::score`] (in sets of [`TRAINED_SET_SIZE`]).
pub type LearnedRanker = SceneRanker<SceneScorer>;

/// Wraps a scorer and keeps a copy of every trajectory it is asked to score (the samples a
/// search visits) with the score it got.
#[derive(Debug)]
pub struct Recording<S> {
    /// The wrapped scorer.
    pub inner: S,
    /// Every scored pose, in call order.
    pub poses: Vec<toad::Pose>,
    /// The score of every recorded trajectory.
    pub scores: Vec<f64>,
}

impl<S> Recording<S> {
    /// Starts recording around `inner`.
    pub fn new(inner: S) -> Self {
        Self {
            inner,
            poses: Vec::new(),
            scores: Vec::new(),
        }
    }
}

impl<S: Scorer> Scorer for Recording<S> {
    type Observation = S::Observation;
    type Features = S::Features;

    fn encode(&mut self, observation: &S::Observation) -> Result<S::Features, RewardError> {
        self.inner.encode(observation)
    }

    fn score(
        &mut self,
        features: &S::Features,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        self.inner.score(features, batch, scores)?;
        self.poses.extend_from_slice(batch.poses());
        self.scores.extend_from_slice(scores);
        Ok(())
    }
}

/// One value per rayon worker, made on that worker's first use and kept for the run: what a
/// scorer needs when loading it costs more than the work it does per item.
#[derive(Debug)]
pub struct PerWorker<T> {
    slots: Vec<Mutex<Option<T>>>,
}

impl<T> Default for PerWorker<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> PerWorker<T> {
    /// One empty slot per worker of the current rayon pool.
    pub fn new() -> Self {
        Self {
            slots: (0..rayon::current_num_threads().max(1))
                .map(|_| Mutex::new(None))
                .collect(),
        }
    }

    /// Runs `f` with the calling worker's value, made by `make` if this worker has none yet (a
    /// failed `make` leaves the slot empty and is returned). `f` must not wait on other rayon
    /// work: a worker that waits may be handed another item, which would need the slot it holds.
    pub fn with<R>(
        &self,
        make: impl FnOnce() -> Result<T>,
        f: impl FnOnce(&mut T) -> Result<R>,
    ) -> Result<R> {
        let slot = rayon::current_thread_index().unwrap_or(0) % self.slots.len();
        // A worker only ever takes its own slot, so the lock is never contended; a poisoned one
        // (a panic mid-call) still holds a valid value.
        let mut guard = self.slots[slot]
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if guard.is_none() {
            *guard = Some(make()?);
        }
        f(guard.as_mut().expect("made above"))
    }
}

/// The learned scorers for every worker thread, each loaded on its first use (loading a module and its
/// dry run cost far more than a scoring call, so an experiment loads each once per thread).
#[derive(Debug)]
pub struct ScorerPool {
    root: PathBuf,
    weights: [f32; 6],
    perception_seed: u64,
    /// One pool of workers' scorers per [`Learned`] scorer.
    slots: [PerWorker<SceneScorer>; 3],
}

impl ScorerPool {
    /// A pool with one slot per rayon worker.
    pub fn new(root: &Path, weights: &[f32; 6], perception_seed: u64) -> Arc<Self> {
        Arc::new(Self {
            root: root.to_path_buf(),
            weights: *weights,
            perception_seed,
            slots: [PerWorker::new(), PerWorker::new(), PerWorker::new()],
        })
    }

    /// Runs `f` with the calling worker's scorer `which`.
    pub fn with<T>(&self, which: Learned, f: impl FnOnce(&mut SceneScorer) -> T) -> Result<T> {
        self.slots[which as usize].with(
            || which.load(&self.root, &self.weights, self.perception_seed),
            |scorer| Ok(f(scorer)),
        )
    }
}

/// A planner's ranker that scores with a pooled learned scorer.
#[derive(Debug, Clone)]
pub struct PooledRanker {
    /// The pool.
    pub pool: Arc<ScorerPool>,
    /// Which scorer ranks.
    pub which: Learned,
}

impl Ranker for PooledRanker {
    fn rank(
        &mut self,
        scene: &SceneEval,
        proposals: &[Trajectory],
        scores: &mut [f64],
    ) -> Result<(), SimError> {
        self.pool
            .with(self.which, |scorer| {
                rank_with(scorer, scene, proposals, scores)
            })
            .map_err(|e| SimError::InvalidArgument(format!("learned ranker: {e:#}")))?
    }
}

fn rank_with(
    scorer: &mut SceneScorer,
    scene: &SceneEval,
    proposals: &[Trajectory],
    scores: &mut [f64],
) -> Result<(), SimError> {
    SceneRanker(scorer).rank(scene, proposals, scores)
}
