//! The TorchScript scorer and its features: the types, their accessors, and the method
//! signatures of the contract; loading, scoring, the ensemble path and the output checks live in
//! the submodules.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::time::{Duration, Instant};

use tch::Tensor;
use tch::jit::{CModule, IValue};

use crate::error::{TorchScorerError as Error, is_missing_method};

mod load;
mod members;
mod output;
mod score;

pub use load::LoadOptions;
use output::module_error;

/// What the contract asks of each method, quoted in errors.
mod sig {
    pub const ENCODE: &str =
        "encode(*observation: Tensor) -> Tensor | Tuple[Tensor, ...] (float32)";
    pub const FORWARD: &str =
        "forward(features, trajectories: Tensor[M, n_p, 3] float32) -> Tensor[M] float32";
    pub const NUM_POSES: &str = "num_poses() -> int";
    pub const EXAMPLE: &str = "example_observation() -> List[Tensor] (a valid observation, used for the load-time dry run)";
    pub const SET_WEIGHTS: &str =
        "set_weights(weights: Tensor) -> None (optional; needed for aggregation weights)";
    pub const NUM_MEMBERS: &str =
        "num_members() -> int (the N of member_scores; an ensemble module exports both)";
    pub const MEMBER_SCORES: &str = "member_scores(features, trajectories: Tensor[M, n_p, 3]) -> Tensor[N, M] float32 (an ensemble module exports it with num_members)";
}

/// Trajectories per frame in the load-time dry run.
const DRY_M: usize = 2;

/// The most poses per trajectory a module may declare (toad's `Problem::MAX_POSES`): a larger
/// `num_poses()` is refused before anything is allocated for it.
pub const MAX_POSES: usize = 1000;

/// The most ensemble members a module may declare in `num_members()`.
pub const MAX_MEMBERS: usize = 1024;

/// The features of one frame, as `encode` returned them (one tensor or a tuple of tensors).
///
/// Made by [`TorchScorer::encode_observation`] (or [`Scorer::encode`]); valid only with the
/// scorer that made it. `Send`, so frames can be encoded on one thread and scored on another.
///
/// [`Scorer::encode`]: toad_reward::Scorer::encode
#[derive(Debug)]
pub struct TorchFeatures {
    /// Unique in the process: lets a multi-frame call reuse its stacked features.
    id: u64,
    tensors: Vec<Tensor>,
    tuple: bool,
}

/// Source of [`TorchFeatures`] ids.
static NEXT_ID: AtomicU64 = AtomicU64::new(1);

impl TorchFeatures {
    /// The feature tensors: one, or the elements of the tuple `encode` returned.
    pub fn tensors(&self) -> &[Tensor] {
        &self.tensors
    }

    /// The features as the value the module's `forward` takes first (tensors shared, not copied).
    pub fn to_value(&self) -> IValue {
        pack(&self.tensors, self.tuple)
    }

    /// True when `encode` returned a tuple.
    pub fn is_tuple(&self) -> bool {
        self.tuple
    }
}

/// Tensors as one value: the tensor itself, or a tuple of them.
fn pack(tensors: &[Tensor], tuple: bool) -> IValue {
    if tuple {
        IValue::Tuple(
            tensors
                .iter()
                .map(|t| IValue::Tensor(t.shallow_clone()))
                .collect(),
        )
    } else {
        IValue::Tensor(tensors[0].shallow_clone())
    }
}

/// Counters of a scorer's calls, for a user watching for bad outputs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScoreStats {
    /// Calls of the module's scoring methods made (`forward`, `forward_frames`, `member_scores`,
    /// `member_scores_frames`).
    pub calls: u64,
    /// Trajectories scored.
    pub trajectories: u64,
    /// Scores that came out NaN or ±∞ (including those of non-finite input poses); for member
    /// calls, trajectories with at least one such member score.
    pub non_finite: u64,
    /// Trajectories whose input poses were not finite (scored NaN without reaching the module).
    pub non_finite_inputs: u64,
    /// Wall time spent inside the module's scoring methods, from the call into libtorch to its
    /// return, summed over those calls: a caller's time in [`TorchScorer`] beyond this is the
    /// wrapper's (staging the poses, stacking features, checking and reading back the scores).
    pub module_time: Duration,
}

/// A TorchScript scorer head run on CPU through libtorch: the reward of TOAD's search.
///
/// Loading checks the module against the contract of `docs/scorer-contract.md` with a dry run;
/// afterwards every call runs without autograd, and trajectory poses go to the module as a
/// float32 `[M, n_p, 3]` tensor (a `[B, M, n_p, 3]` one for several frames) staged in a buffer
/// reused from call to call.
///
/// Scores the module returns as NaN or ±∞ are passed on as they are (the optimiser ranks them
/// last) and counted in [`TorchScorer::stats`]. A trajectory with a non-finite pose is not sent
/// to the module as it is (in a head with attention among trajectories one NaN would spoil every
/// score): its poses are replaced by zeros and its score is set to NaN.
#[derive(Debug)]
pub struct TorchScorer {
    module: CModule,
    path: PathBuf,
    steps: usize,
    frames: bool,
    sub_scores: Option<Vec<String>>,
    /// `num_members()` of an ensemble module.
    members: Option<usize>,
    /// True when the module has a checked `member_scores_frames`.
    member_frames: bool,
    layout: Option<String>,
    /// f32 copy of the poses of the current call, reused.
    staging: Vec<f32>,
    /// Rows whose poses are not finite, reused.
    bad_rows: Vec<usize>,
    /// f32 copy of the module's output, reused.
    out: Vec<f32>,
    /// The stacked features of the last multi-frame call, with the ids of its frames.
    stacked: Option<(Vec<u64>, Vec<Tensor>)>,
    stats: ScoreStats,
    last_non_finite: usize,
}

impl TorchScorer {
    /// Calls scoring method `method` of the module, adding its time to `stats.module_time`.
    fn call_scoring(&mut self, method: &str, args: &[IValue]) -> Result<IValue, tch::TchError> {
        let start = Instant::now();
        let out = self.module.method_is(method, args);
        self.stats.module_time += start.elapsed();
        out
    }

    fn call_required(
        &self,
        method: &'static str,
        signature: &'static str,
        args: &[&IValue],
    ) -> Result<IValue, Error> {
        self.module.method_is(method, args).map_err(|e| {
            if is_missing_method(&e, method) {
                Error::MissingMethod { method, signature }
            } else {
                module_error(method, e)
            }
        })
    }

    /// The module file this scorer was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Poses per trajectory the module scores (its `num_poses()`).
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// True when the module has `forward_frames`, so that [`Scorer::score_frames`] makes one call.
    ///
    /// [`Scorer::score_frames`]: toad_reward::Scorer::score_frames
    pub fn supports_frames(&self) -> bool {
        self.frames
    }

    /// N, the number of members, when the module is an ensemble (has `num_members` and
    /// `member_scores`).
    pub fn num_members(&self) -> Option<usize> {
        self.members
    }

    /// True when the module has `member_scores_frames`, so that
    /// [`MemberScorer::score_members_frames`] makes one call.
    ///
    /// [`MemberScorer::score_members_frames`]: toad_reward::MemberScorer::score_members_frames
    pub fn supports_member_frames(&self) -> bool {
        self.member_frames
    }

    /// The observation layout the module declares (its `observation_layout()`), if any.
    pub fn observation_layout(&self) -> Option<&str> {
        self.layout.as_deref()
    }

    /// The names of the sub-score columns, when the module has `sub_scores`.
    pub fn sub_score_names(&self) -> Option<&[String]> {
        self.sub_scores.as_deref()
    }

    /// The counters since loading (or the last [`TorchScorer::reset_stats`]).
    pub fn stats(&self) -> ScoreStats {
        self.stats
    }

    /// Non-finite scores in the last scoring call.
    pub fn last_non_finite(&self) -> usize {
        self.last_non_finite
    }

    /// Sets the counters back to zero.
    pub fn reset_stats(&mut self) {
        self.stats = ScoreStats::default();
        self.last_non_finite = 0;
    }

    /// Replaces the module's aggregation weights through its `set_weights(weights: Tensor)`
    /// method (see [`LoadOptions::aggregation_weights`]); later calls score with them. Features
    /// already encoded stay valid.
    pub fn set_aggregation_weights(&mut self, weights: &[f32]) -> Result<(), Error> {
        if weights.iter().any(|w| !w.is_finite()) {
            return Err(Error::Setting(format!(
                "aggregation weights must be finite, got {weights:?}"
            )));
        }
        let _guard = tch::no_grad_guard();
        let w = Tensor::from_slice(weights);
        self.call_required("set_weights", sig::SET_WEIGHTS, &[&IValue::Tensor(w)])?;
        // Stacked multi-frame features do not depend on the weights; nothing else is cached.
        Ok(())
    }

    /// The underlying module, for calls outside the contract.
    pub fn module(&self) -> &CModule {
        &self.module
    }
}

/// Sets libtorch's intra-op thread count (process-wide).
pub fn set_intra_op_threads(threads: usize) -> Result<(), Error> {
    if threads == 0 || threads > i32::MAX as usize {
        return Err(Error::Setting(format!(
            "intra-op threads must be at least 1, got {threads}"
        )));
    }
    tch::set_num_threads(threads as i32);
    Ok(())
}

/// Turns libtorch's profiling TorchScript executor on (libtorch's default) or off
/// (process-wide).
///
/// With profiling, each loaded module profiles its first calls for every new input shape and
/// re-optimises its graph for them: a fixed cost per module and shape, which buys nothing on
/// CPU and, where modules are loaded often (one per worker and batch of scenes), costs more than
/// the scoring calls. Without it, a module runs the graph it was loaded with.
/// On CPU libtorch fuses no kernels by default, so both run the same operators and the scores
/// are the same to the bit (tests/executor.rs checks this on the learned scorer).
pub fn set_jit_profiling(enabled: bool) -> Result<(), Error> {
    tch::jit::f_set_profiling_mode(enabled)
        .map_err(|e| Error::Setting(format!("setting the TorchScript profiling mode: {e}")))
}
