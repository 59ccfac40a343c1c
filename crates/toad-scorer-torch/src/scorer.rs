use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use sha2::{Digest, Sha256};
use tch::jit::{CModule, IValue};
use tch::{Device, Kind, TchError, Tensor};
use toad_kin::Pose;
use toad_reward::{
    MemberScorer, RewardError, Scorer, TrajectoryBatch, frame_split, member_frame_split,
};

use crate::error::{TorchScorerError as Error, brief, is_missing_method};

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
}

/// How to load a [`TorchScorer`]: thread count, expected checksum, aggregation weights,
/// expected observation layout.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    threads: Option<usize>,
    sha256: Option<String>,
    weights: Option<Vec<f32>>,
    layout: Option<String>,
}

impl LoadOptions {
    /// Default options: libtorch's own thread count, no checksum.
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets libtorch's intra-op thread count (a process-wide libtorch setting) when loading.
    pub fn intra_op_threads(mut self, threads: usize) -> Self {
        self.threads = Some(threads);
        self
    }

    /// Refuses the file unless its SHA-256 is `hex` (64 hex digits).
    pub fn expect_sha256(mut self, hex: impl Into<String>) -> Self {
        self.sha256 = Some(hex.into());
        self
    }

    /// Sets the module's aggregation weights before the dry run, through its optional
    /// `set_weights(weights: Tensor) -> None` method (for DrivoR-style heads: noc, dac, ddc,
    /// ttc, ep, comfort; see docs/scorer-contract.md). Loading fails if the module has no such
    /// method or refuses the weights.
    pub fn aggregation_weights(mut self, weights: &[f32]) -> Self {
        self.weights = Some(weights.to_vec());
        self
    }

    /// Refuses a module unless its `observation_layout()` is `layout` (e.g. `"toad-sim/2"`): a
    /// module that declares another layout, or none, is refused before anything runs
    /// ([`TorchScorerError::ObservationLayout`](crate::TorchScorerError::ObservationLayout)),
    /// so that a scorer never runs on tokens it was not trained on.
    pub fn expect_observation_layout(mut self, layout: impl Into<String>) -> Self {
        self.layout = Some(layout.into());
        self
    }

    /// Loads, checks and dry-runs the module at `path`.
    pub fn load(self, path: impl AsRef<Path>) -> Result<TorchScorer, Error> {
        TorchScorer::load_with(path.as_ref(), self)
    }

    /// Loads, checks and dry-runs a module from the bytes of its file (`name` is used in
    /// messages only).
    pub fn load_bytes(self, bytes: &[u8], name: impl Into<PathBuf>) -> Result<TorchScorer, Error> {
        TorchScorer::from_bytes(bytes, name.into(), self)
    }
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
    /// Loads, checks and dry-runs the module at `path` with default [`LoadOptions`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, Error> {
        Self::load_with(path.as_ref(), LoadOptions::default())
    }

    /// Options for [`LoadOptions::load`].
    pub fn options() -> LoadOptions {
        LoadOptions::default()
    }

    fn load_with(path: &Path, options: LoadOptions) -> Result<Self, Error> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(Error::NotFound {
                    path: path.to_owned(),
                });
            }
            Err(source) => {
                return Err(Error::Io {
                    path: path.to_owned(),
                    source,
                });
            }
        };
        Self::from_bytes(&bytes, path.to_owned(), options)
    }

    fn from_bytes(bytes: &[u8], path: PathBuf, options: LoadOptions) -> Result<Self, Error> {
        if let Some(n) = options.threads {
            set_intra_op_threads(n)?;
        }
        if let Some(expected) = options.sha256 {
            let expected = expected.trim().to_ascii_lowercase();
            if expected.len() != 64 || !expected.bytes().all(|b| b.is_ascii_hexdigit()) {
                return Err(Error::Setting(format!(
                    "expected sha256 {expected:?} is not 64 hex digits"
                )));
            }
            let actual = hex(&Sha256::digest(bytes));
            if actual != expected {
                return Err(Error::Checksum {
                    path,
                    expected,
                    actual,
                });
            }
        }
        let _guard = tch::no_grad_guard();
        let corrupt = |source: TchError| Error::Corrupt {
            path: path.clone(),
            message: brief(&source),
            source,
        };
        let mut module =
            CModule::load_data_on_device(&mut &bytes[..], Device::Cpu).map_err(corrupt)?;
        module.f_set_eval().map_err(corrupt)?;
        let mut scorer = Self {
            module,
            path,
            steps: 0,
            frames: false,
            sub_scores: None,
            members: None,
            member_frames: false,
            layout: None,
            staging: Vec::new(),
            bad_rows: Vec::new(),
            out: Vec::new(),
            stacked: None,
            stats: ScoreStats::default(),
            last_non_finite: 0,
        };
        // Before anything runs: a module for other observations must not see these.
        scorer.layout = scorer.declared_layout()?;
        if let Some(expected) = options.layout {
            if expected.trim().is_empty() {
                return Err(Error::Setting(
                    "the expected observation layout is empty".into(),
                ));
            }
            if scorer.layout.as_deref() != Some(expected.as_str()) {
                return Err(Error::ObservationLayout {
                    expected,
                    found: scorer.layout.take(),
                });
            }
        }
        if let Some(w) = &options.weights {
            scorer.set_aggregation_weights(w)?;
        }
        scorer.dry_run()?;
        Ok(scorer)
    }

    /// Checks every method of the contract on the module's example observation.
    fn dry_run(&mut self) -> Result<(), Error> {
        let steps = match self.call_required("num_poses", sig::NUM_POSES, &[])? {
            IValue::Int(n) if n > 0 && n as u64 <= MAX_POSES as u64 => n as usize,
            other => {
                return Err(Error::OutputType {
                    method: "num_poses",
                    expected: "an int in 1 ..= 1000",
                    got: describe(&other),
                });
            }
        };
        self.steps = steps;
        let observation = match self.call_required("example_observation", sig::EXAMPLE, &[])? {
            IValue::TensorList(ts) => ts,
            IValue::GenericList(items) => items
                .into_iter()
                .map(|v| match v {
                    IValue::Tensor(t) => Ok(t),
                    other => Err(Error::OutputType {
                        method: "example_observation",
                        expected: "List[Tensor]",
                        got: format!("a list holding {}", describe(&other)),
                    }),
                })
                .collect::<Result<_, _>>()?,
            other => {
                return Err(Error::OutputType {
                    method: "example_observation",
                    expected: "List[Tensor]",
                    got: describe(&other),
                });
            }
        };
        let features = self.encode_observation(&observation)?;

        // forward on two small batches of straight trajectories at different speeds.
        let poses: Vec<Pose> = (0..2 * DRY_M)
            .flat_map(|i| (1..=steps).map(move |k| Pose::new((k * (i + 1)) as f64, 0.0, 0.0)))
            .collect();
        let all = TrajectoryBatch::new(&poses, steps).expect("whole trajectories");
        let batch = all.slice(0, DRY_M);
        let mut single = vec![0.0; 2 * DRY_M];
        let (first, second) = single.split_at_mut(DRY_M);
        self.score_batch(&features, batch, first)?;
        self.score_batch(&features, all.slice(DRY_M, DRY_M), second)?;

        // Optional sub-scores with their names.
        let names = match self.module.method_is::<IValue>("sub_score_names", &[]) {
            Ok(IValue::StringList(names)) => Some(names),
            Ok(IValue::GenericList(items)) => Some(
                items
                    .into_iter()
                    .map(|v| match v {
                        IValue::String(s) => Ok(s),
                        other => Err(Error::OutputType {
                            method: "sub_score_names",
                            expected: "List[str]",
                            got: format!("a list holding {}", describe(&other)),
                        }),
                    })
                    .collect::<Result<Vec<_>, _>>()?,
            ),
            Ok(other) => {
                return Err(Error::OutputType {
                    method: "sub_score_names",
                    expected: "List[str]",
                    got: describe(&other),
                });
            }
            Err(e) if is_missing_method(&e, "sub_score_names") => None,
            Err(source) => return Err(module_error("sub_score_names", source)),
        };
        let traj = self.stage(batch, &[DRY_M as i64, steps as i64, 3])?;
        match self
            .module
            .method_is("sub_scores", &[features.to_value(), IValue::Tensor(traj)])
        {
            Ok(value) => {
                let t = output_tensor("sub_scores", value)?;
                let size = t.size();
                if size.len() != 2 || size[0] != DRY_M as i64 {
                    return Err(Error::OutputShape {
                        method: "sub_scores",
                        expected: format!("[M, k] = [{DRY_M}, k]"),
                        got: size,
                    });
                }
                let k = size[1] as usize;
                let names = match names {
                    Some(n) if n.len() != k => {
                        return Err(Error::SubScoreNames {
                            names: n.len(),
                            columns: k,
                        });
                    }
                    Some(n) => n,
                    None => (0..k).map(|i| format!("sub_score_{i}")).collect(),
                };
                self.sub_scores = Some(names);
            }
            Err(e) if is_missing_method(&e, "sub_scores") => {}
            Err(source) => return Err(module_error("sub_scores", source)),
        }

        // Optional multi-frame method: it must agree with forward frame by frame (two frames,
        // each with its own trajectories, so that mixing frames up shows).
        let value = pack(&stack_tensors(&[&features, &features])?, features.tuple);
        let traj = self.stage(all, &[2, DRY_M as i64, steps as i64, 3])?;
        match self
            .module
            .method_is("forward_frames", &[&value, &IValue::Tensor(traj)])
        {
            Ok(out) => {
                let t = output_tensor("forward_frames", out)?;
                check_shape("forward_frames", &t, &[2, DRY_M as i64], "[B, M]")?;
                let mut got = vec![0.0f32; 2 * DRY_M];
                t.f_copy_data(&mut got, 2 * DRY_M)
                    .map_err(|e| module_error("forward_frames", e))?;
                let got: Vec<f64> = got.into_iter().map(f64::from).collect();
                let max_diff = max_difference(&got, &single);
                let scale = single.iter().fold(1.0f64, |m, s| m.max(s.abs()));
                if max_diff.is_nan() || max_diff > 1e-4 * scale {
                    return Err(Error::FramesDisagree { max_diff });
                }
                self.frames = true;
            }
            Err(e) if is_missing_method(&e, "forward_frames") => {}
            Err(source) => return Err(module_error("forward_frames", source)),
        }

        self.dry_run_members(&features, all)?;
        self.stats = ScoreStats::default();
        self.last_non_finite = 0;
        Ok(())
    }

    /// The module's `observation_layout()`, `None` when it has no such method.
    fn declared_layout(&self) -> Result<Option<String>, Error> {
        let _guard = tch::no_grad_guard();
        match self.module.method_is::<IValue>("observation_layout", &[]) {
            Ok(IValue::String(layout)) => Ok(Some(layout)),
            Ok(other) => Err(Error::OutputType {
                method: "observation_layout",
                expected: "a str (e.g. \"toad-sim/2\")",
                got: describe(&other),
            }),
            Err(e) if is_missing_method(&e, "observation_layout") => Ok(None),
            Err(source) => Err(module_error("observation_layout", source)),
        }
    }

    /// The optional ensemble methods on the dry run's two frames (`all`: DRY_M trajectories
    /// each): `num_members` and `member_scores` together or neither, `[N, M]` with N =
    /// `num_members()`, and `member_scores_frames` equal to `member_scores` frame by frame.
    fn dry_run_members(
        &mut self,
        features: &TorchFeatures,
        all: TrajectoryBatch<'_>,
    ) -> Result<(), Error> {
        let declared = match self.module.method_is::<IValue>("num_members", &[]) {
            Ok(IValue::Int(n)) if n > 0 && n as u64 <= MAX_MEMBERS as u64 => Some(n as usize),
            Ok(other) => {
                return Err(Error::OutputType {
                    method: "num_members",
                    expected: "an int in 1 ..= 1024",
                    got: describe(&other),
                });
            }
            Err(e) if is_missing_method(&e, "num_members") => None,
            Err(source) => return Err(module_error("num_members", source)),
        };
        let Some(n) = declared else {
            // Member methods without num_members would be silently unused: refuse them.
            let traj = self.stage(all.slice(0, DRY_M), &[DRY_M as i64, self.steps as i64, 3])?;
            let value = pack(&stack_tensors(&[features, features])?, features.tuple);
            let traj_b = self.stage(all, &[2, DRY_M as i64, self.steps as i64, 3])?;
            let probes = [
                ("member_scores", features.to_value(), traj),
                ("member_scores_frames", value, traj_b),
            ];
            for (method, value, traj) in probes {
                match self
                    .module
                    .method_is(method, &[value, IValue::Tensor(traj)])
                {
                    Err(e) if is_missing_method(&e, method) => {}
                    _ => {
                        return Err(Error::MissingMethod {
                            method: "num_members",
                            signature: sig::NUM_MEMBERS,
                        });
                    }
                }
            }
            return Ok(());
        };
        self.members = Some(n);
        let mut single = vec![0.0; 2 * n * DRY_M];
        let (first, second) = single.split_at_mut(n * DRY_M);
        for (part, out) in [(0, first), (1, second)] {
            match self.score_members_batch(features, all.slice(part * DRY_M, DRY_M), out) {
                Err(Error::Module { source, .. })
                    if is_missing_method(&source, "member_scores") =>
                {
                    return Err(Error::MissingMethod {
                        method: "member_scores",
                        signature: sig::MEMBER_SCORES,
                    });
                }
                other => other?,
            }
        }
        self.member_frames = true;
        let mut got = vec![0.0; 2 * n * DRY_M];
        match self.score_members_frames_batch(&[features, features], all, &mut got) {
            Ok(()) => {
                let max_diff = max_difference(&got, &single);
                let scale = single.iter().fold(1.0f64, |m, s| m.max(s.abs()));
                if max_diff.is_nan() || max_diff > 1e-4 * scale {
                    return Err(Error::MemberFramesDisagree { max_diff });
                }
            }
            Err(Error::Module { source, .. })
                if is_missing_method(&source, "member_scores_frames") =>
            {
                self.member_frames = false;
            }
            Err(e) => return Err(e),
        }
        Ok(())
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

    /// Runs `encode` on an observation given as plain float32 buffers with their shapes (one
    /// `(data, shape)` per input of `encode`, in order), for callers that hold no tensors.
    pub fn encode_slices(
        &mut self,
        observation: &[(&[f32], &[usize])],
    ) -> Result<TorchFeatures, Error> {
        let tensors = observation
            .iter()
            .enumerate()
            .map(|(i, (data, shape))| {
                let n: usize = shape.iter().product();
                if n != data.len() {
                    return Err(Error::Setting(format!(
                        "observation input {i} has {} values but shape {shape:?} needs {n}",
                        data.len()
                    )));
                }
                let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
                Tensor::from_slice(data)
                    .f_reshape(dims.as_slice())
                    .map_err(|e| module_error("encode", e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.encode_observation(&tensors)
    }

    /// Runs `encode` on one frame's observation (the inputs of `encode`, in order) and checks
    /// that the features are float32 and finite.
    pub fn encode_observation(&mut self, observation: &[Tensor]) -> Result<TorchFeatures, Error> {
        let _guard = tch::no_grad_guard();
        let args: Vec<IValue> = observation
            .iter()
            .map(|t| IValue::Tensor(t.shallow_clone()))
            .collect();
        let value = self.call_required("encode", sig::ENCODE, &args.iter().collect::<Vec<_>>())?;
        let (tensors, tuple) = match value {
            IValue::Tensor(t) => (vec![check_feature(t)?], false),
            IValue::Tuple(items) if !items.is_empty() => {
                let items = items
                    .into_iter()
                    .map(|v| match v {
                        IValue::Tensor(t) => check_feature(t),
                        other => Err(Error::OutputType {
                            method: "encode",
                            expected: "a Tensor or a tuple of Tensors",
                            got: format!("a tuple holding {}", describe(&other)),
                        }),
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                (items, true)
            }
            other => {
                return Err(Error::OutputType {
                    method: "encode",
                    expected: "a Tensor or a tuple of Tensors",
                    got: describe(&other),
                });
            }
        };
        Ok(TorchFeatures {
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            tensors,
            tuple,
        })
    }

    /// Scores each trajectory of `batch` into `scores` with the module's `forward`.
    pub fn score_batch(
        &mut self,
        features: &TorchFeatures,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), Error> {
        let m = batch.len();
        self.check_call(batch, scores.len(), m)?;
        if m == 0 {
            self.last_non_finite = 0;
            return Ok(());
        }
        let _guard = tch::no_grad_guard();
        let traj = self.stage(batch, &[m as i64, self.steps as i64, 3])?;
        let out = self
            .module
            .method_is("forward", &[features.to_value(), IValue::Tensor(traj)])
            .map_err(|e| {
                if is_missing_method(&e, "forward") {
                    Error::MissingMethod {
                        method: "forward",
                        signature: sig::FORWARD,
                    }
                } else {
                    module_error("forward", e)
                }
            })?;
        let t = output_tensor("forward", out)?;
        check_shape("forward", &t, &[m as i64], "[M]")?;
        self.finish("forward", &t, scores)
    }

    /// Scores B frames at once (see [`Scorer::score_frames`]): one `forward_frames` call when the
    /// module has it, one `forward` call per frame otherwise.
    pub fn score_frames_batch(
        &mut self,
        features: &[&TorchFeatures],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), Error> {
        if scores.len() != batch.len() {
            return Err(Error::BufferLength {
                expected: batch.len(),
                got: scores.len(),
            });
        }
        if features.is_empty() || !batch.len().is_multiple_of(features.len()) {
            return Err(Error::FrameFeatures(format!(
                "{} trajectories do not split evenly over {} frames",
                batch.len(),
                features.len()
            )));
        }
        let per_frame = batch.len() / features.len();
        if !self.frames || features.len() == 1 {
            let mut total = 0;
            for ((rows, part), f) in batch.groups(per_frame).zip(features) {
                self.score_batch(f, part, &mut scores[rows])?;
                total += self.last_non_finite;
            }
            self.last_non_finite = total;
            return Ok(());
        }
        self.check_call(batch, scores.len(), batch.len())?;
        if per_frame == 0 {
            self.last_non_finite = 0;
            return Ok(());
        }
        let _guard = tch::no_grad_guard();
        let value = self.stacked_value(features)?;
        let b = features.len() as i64;
        let traj = self.stage(batch, &[b, per_frame as i64, self.steps as i64, 3])?;
        let out = self
            .module
            .method_is("forward_frames", &[value, IValue::Tensor(traj)])
            .map_err(|e| module_error("forward_frames", e))?;
        let t = output_tensor("forward_frames", out)?;
        check_shape("forward_frames", &t, &[b, per_frame as i64], "[B, M]")?;
        self.finish("forward_frames", &t, scores)
    }

    /// The features of `features`' frames stacked along a new leading dimension, reused when the
    /// frames are those of the last multi-frame call (as in each CEM iteration).
    fn stacked_value(&mut self, features: &[&TorchFeatures]) -> Result<IValue, Error> {
        let same = matches!(&self.stacked, Some((cached, _))
            if cached.len() == features.len()
                && cached.iter().zip(features).all(|(id, f)| *id == f.id));
        if !same {
            let ids = features.iter().map(|f| f.id).collect();
            self.stacked = Some((ids, stack_tensors(features)?));
        }
        let stacked = &self.stacked.as_ref().expect("just set").1;
        Ok(pack(stacked, features[0].tuple))
    }

    /// Scores each trajectory of `batch` with every member of an ensemble module (its
    /// `member_scores`) into `out`, member-major `N × M`.
    pub fn score_members_batch(
        &mut self,
        features: &TorchFeatures,
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), Error> {
        let n = self.members.ok_or(Error::NoMembers)?;
        let m = batch.len();
        self.check_call(batch, out.len(), n * m)?;
        if m == 0 {
            self.last_non_finite = 0;
            return Ok(());
        }
        let _guard = tch::no_grad_guard();
        let traj = self.stage(batch, &[m as i64, self.steps as i64, 3])?;
        let value = self
            .module
            .method_is(
                "member_scores",
                &[features.to_value(), IValue::Tensor(traj)],
            )
            .map_err(|e| module_error("member_scores", e))?;
        let t = output_tensor("member_scores", value)?;
        check_members_shape("member_scores", &t, n, None, m)?;
        self.finish_members("member_scores", &t, n, m, out)
    }

    /// Scores B frames with every member into `out`, frame-major `B × N × m` (see
    /// [`MemberScorer::score_members_frames`]): one `member_scores_frames` call when the module
    /// has it, one `member_scores` call per frame otherwise.
    pub fn score_members_frames_batch(
        &mut self,
        features: &[&TorchFeatures],
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), Error> {
        let n = self.members.ok_or(Error::NoMembers)?;
        if out.len() != n * batch.len() {
            return Err(Error::BufferLength {
                expected: n * batch.len(),
                got: out.len(),
            });
        }
        if features.is_empty() || !batch.len().is_multiple_of(features.len()) {
            return Err(Error::FrameFeatures(format!(
                "{} trajectories do not split evenly over {} frames",
                batch.len(),
                features.len()
            )));
        }
        let per_frame = batch.len() / features.len();
        if !self.member_frames || features.len() == 1 {
            let mut total = 0;
            for ((rows, part), f) in batch.groups(per_frame).zip(features) {
                self.score_members_batch(f, part, &mut out[rows.start * n..rows.end * n])?;
                total += self.last_non_finite;
            }
            self.last_non_finite = total;
            return Ok(());
        }
        self.check_call(batch, out.len(), n * batch.len())?;
        if per_frame == 0 {
            self.last_non_finite = 0;
            return Ok(());
        }
        let _guard = tch::no_grad_guard();
        let value = self.stacked_value(features)?;
        let b = features.len();
        let traj = self.stage(batch, &[b as i64, per_frame as i64, self.steps as i64, 3])?;
        let value = self
            .module
            .method_is("member_scores_frames", &[value, IValue::Tensor(traj)])
            .map_err(|e| module_error("member_scores_frames", e))?;
        let t = output_tensor("member_scores_frames", value)?;
        check_members_shape("member_scores_frames", &t, n, Some(b), per_frame)?;
        self.finish_members("member_scores_frames", &t, n, per_frame, out)
    }

    /// Writes the `sub_scores` of each trajectory into `out`, row-major `[M, k]` with the columns
    /// of [`TorchScorer::sub_score_names`].
    pub fn sub_scores(
        &mut self,
        features: &TorchFeatures,
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), Error> {
        let k = self.sub_scores.as_ref().ok_or(Error::NoSubScores)?.len();
        let m = batch.len();
        if batch.steps() != self.steps {
            return Err(Error::Steps {
                expected: self.steps,
                got: batch.steps(),
            });
        }
        if out.len() != m * k {
            return Err(Error::BufferLength {
                expected: m * k,
                got: out.len(),
            });
        }
        if m == 0 {
            return Ok(());
        }
        let _guard = tch::no_grad_guard();
        let traj = self.stage(batch, &[m as i64, self.steps as i64, 3])?;
        let value = self
            .module
            .method_is("sub_scores", &[features.to_value(), IValue::Tensor(traj)])
            .map_err(|e| module_error("sub_scores", e))?;
        let t = output_tensor("sub_scores", value)?;
        check_shape("sub_scores", &t, &[m as i64, k as i64], "[M, k]")?;
        self.out.resize(m * k, 0.0);
        t.f_copy_data(&mut self.out, m * k)
            .map_err(|e| module_error("sub_scores", e))?;
        for (o, v) in out.iter_mut().zip(&self.out) {
            *o = f64::from(*v);
        }
        for &row in &self.bad_rows {
            out[row * k..(row + 1) * k].fill(f64::NAN);
        }
        Ok(())
    }

    /// Checks the batch's n_p and that the output buffer has `m` slots.
    fn check_call(&self, batch: TrajectoryBatch<'_>, slots: usize, m: usize) -> Result<(), Error> {
        if batch.steps() != self.steps {
            return Err(Error::Steps {
                expected: self.steps,
                got: batch.steps(),
            });
        }
        if slots != m {
            return Err(Error::BufferLength {
                expected: m,
                got: slots,
            });
        }
        Ok(())
    }

    /// Copies the poses into the reused f32 buffer (zeros for a trajectory with a non-finite
    /// pose, whose row is remembered) and makes the tensor of `shape` the module reads.
    fn stage(&mut self, batch: TrajectoryBatch<'_>, shape: &[i64]) -> Result<Tensor, Error> {
        self.staging.clear();
        self.bad_rows.clear();
        for (i, traj) in batch.iter().enumerate() {
            if traj.iter().all(Pose::is_finite) {
                self.staging.extend(
                    traj.iter()
                        .flat_map(|p| [p.x as f32, p.y as f32, p.heading as f32]),
                );
            } else {
                self.bad_rows.push(i);
                self.staging
                    .extend(std::iter::repeat_n(0.0f32, 3 * traj.len()));
            }
        }
        Tensor::f_from_slice(&self.staging)
            .and_then(|t| t.f_view(shape))
            .map_err(|e| module_error("forward", e))
    }

    /// Copies the module's output into `scores`, NaN for non-finite input rows, and counts.
    fn finish(
        &mut self,
        method: &'static str,
        t: &Tensor,
        scores: &mut [f64],
    ) -> Result<(), Error> {
        let n = scores.len();
        self.out.resize(n, 0.0);
        t.f_copy_data(&mut self.out, n)
            .map_err(|e| module_error(method, e))?;
        for (s, v) in scores.iter_mut().zip(&self.out) {
            *s = f64::from(*v);
        }
        for &row in &self.bad_rows {
            scores[row] = f64::NAN;
        }
        let bad = scores.iter().filter(|s| !s.is_finite()).count();
        self.last_non_finite = bad;
        self.stats.calls += 1;
        self.stats.trajectories += n as u64;
        self.stats.non_finite += bad as u64;
        self.stats.non_finite_inputs += self.bad_rows.len() as u64;
        Ok(())
    }

    /// Copies a member method's `B × N × m` output into `out`, NaN for every member of a
    /// non-finite input row, and counts (a trajectory counts as non-finite when any member's
    /// score is).
    fn finish_members(
        &mut self,
        method: &'static str,
        t: &Tensor,
        n: usize,
        per_frame: usize,
        out: &mut [f64],
    ) -> Result<(), Error> {
        let len = out.len();
        self.out.resize(len, 0.0);
        t.f_copy_data(&mut self.out, len)
            .map_err(|e| module_error(method, e))?;
        for (o, v) in out.iter_mut().zip(&self.out) {
            *o = f64::from(*v);
        }
        // Row r of the batch is trajectory j of frame b; member i's score of it sits at
        // (b·N + i)·m + j.
        let at = |r: usize, i: usize| (r / per_frame * n + i) * per_frame + r % per_frame;
        for &row in &self.bad_rows {
            for i in 0..n {
                out[at(row, i)] = f64::NAN;
            }
        }
        let rows = len / n;
        let bad = (0..rows)
            .filter(|&r| (0..n).any(|i| !out[at(r, i)].is_finite()))
            .count();
        self.last_non_finite = bad;
        self.stats.calls += 1;
        self.stats.trajectories += rows as u64;
        self.stats.non_finite += bad as u64;
        self.stats.non_finite_inputs += self.bad_rows.len() as u64;
        Ok(())
    }
}

impl Scorer for TorchScorer {
    /// The inputs of the module's `encode`, in order (see `docs/scorer-contract.md`).
    type Observation = [Tensor];
    type Features = TorchFeatures;

    fn encode(&mut self, observation: &[Tensor]) -> Result<TorchFeatures, RewardError> {
        self.encode_observation(observation).map_err(reward_error)
    }

    fn score(
        &mut self,
        features: &TorchFeatures,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        self.score_batch(features, batch, scores)
            .map_err(reward_error)
    }

    fn score_frames(
        &mut self,
        features: &[&TorchFeatures],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        // The shape errors keep toad-reward's own variants.
        frame_split(features.len(), batch.len(), scores.len())?;
        self.score_frames_batch(features, batch, scores)
            .map_err(reward_error)
    }
}

/// An ensemble module's members through one batched call per scoring call: `member_scores`
/// (`[N, M]`) for one frame, `member_scores_frames` (`[B, N, M]`) for several when the module has
/// it (otherwise one `member_scores` call per frame). A module without members reports 0 members
/// and refuses member calls with [`TorchScorerError::NoMembers`](crate::TorchScorerError::NoMembers).
impl MemberScorer for TorchScorer {
    fn members(&self) -> usize {
        self.members.unwrap_or(0)
    }

    fn score_members(
        &mut self,
        features: &TorchFeatures,
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), RewardError> {
        self.score_members_batch(features, batch, out)
            .map_err(reward_error)
    }

    fn score_members_frames(
        &mut self,
        features: &[&TorchFeatures],
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), RewardError> {
        if self.members.is_none() {
            return Err(reward_error(Error::NoMembers));
        }
        // The shape errors keep toad-reward's own variants.
        member_frame_split(self.members(), features.len(), batch.len(), out.len())?;
        self.score_members_frames_batch(features, batch, out)
            .map_err(reward_error)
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

fn reward_error(e: Error) -> RewardError {
    RewardError::scorer_source(format!("TorchScript scorer: {e}"), e)
}

fn module_error(method: &'static str, source: TchError) -> Error {
    Error::Module {
        method,
        message: brief(&source),
        source,
    }
}

fn output_tensor(method: &'static str, value: IValue) -> Result<Tensor, Error> {
    match value {
        IValue::Tensor(t) => {
            let kind = t.f_kind().map_err(|e| module_error(method, e))?;
            if kind != Kind::Float {
                return Err(Error::OutputDtype {
                    method,
                    got: format!("{kind:?}"),
                });
            }
            Ok(t)
        }
        other => Err(Error::OutputType {
            method,
            expected: "a float32 Tensor",
            got: describe(&other),
        }),
    }
}

fn check_shape(method: &'static str, t: &Tensor, want: &[i64], words: &str) -> Result<(), Error> {
    let got = t.size();
    if got != want {
        return Err(Error::OutputShape {
            method,
            expected: format!("{words} = {want:?}"),
            got,
        });
    }
    Ok(())
}

/// Checks a member method's output: `[N, M]` (`frames` = None) or `[B, N, M]`, with N the
/// declared member count ([`Error::MemberCount`] when only N is off).
fn check_members_shape(
    method: &'static str,
    t: &Tensor,
    n: usize,
    frames: Option<usize>,
    m: usize,
) -> Result<(), Error> {
    let got = t.size();
    let (want, words): (Vec<i64>, _) = match frames {
        None => (vec![n as i64, m as i64], "[N, M]"),
        Some(b) => (vec![b as i64, n as i64, m as i64], "[B, N, M]"),
    };
    if got == want {
        return Ok(());
    }
    let member_axis = want.len() - 2;
    let only_n_differs =
        got.len() == want.len() && (0..want.len()).all(|k| k == member_axis || got[k] == want[k]);
    if only_n_differs {
        return Err(Error::MemberCount {
            method,
            declared: n,
            got: got[member_axis].max(0) as usize,
        });
    }
    Err(Error::OutputShape {
        method,
        expected: format!("{words} = {want:?} (N = num_members())"),
        got,
    })
}

/// The largest |a − b| (NaN against NaN and equal infinities count 0).
fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&a, &b)| match (a, b) {
            (a, b) if a.is_nan() && b.is_nan() => 0.0,
            // NaN on one side only is a disagreement (f64::max would drop a NaN difference).
            (a, b) if a.is_nan() || b.is_nan() => f64::INFINITY,
            (a, b) if a == b => 0.0,
            (a, b) => (a - b).abs(),
        })
        .fold(0.0, f64::max)
}

/// Checks one feature tensor: float32 and finite. Returns it contiguous.
fn check_feature(t: Tensor) -> Result<Tensor, Error> {
    let kind = t.f_kind().map_err(|e| module_error("encode", e))?;
    if kind != Kind::Float {
        return Err(Error::OutputDtype {
            method: "encode",
            got: format!("{kind:?}"),
        });
    }
    let total = t.numel();
    let finite = t
        .f_isfinite()
        .and_then(|f| f.f_sum(Kind::Int64))
        .and_then(|s| s.f_int64_value(&[]))
        .map_err(|e| module_error("encode", e))?;
    let count = total - finite as usize;
    if count > 0 {
        return Err(Error::NonFiniteFeatures { count, total });
    }
    t.f_contiguous().map_err(|e| module_error("encode", e))
}

/// Stacks frames' features along a new leading dimension, element by element for tuples.
fn stack_tensors(features: &[&TorchFeatures]) -> Result<Vec<Tensor>, Error> {
    let first = features[0];
    let parts = first.tensors.len();
    let mut columns: Vec<Vec<&Tensor>> = vec![Vec::with_capacity(features.len()); parts];
    for f in features {
        if f.tuple != first.tuple || f.tensors.len() != parts {
            return Err(Error::FrameFeatures(
                "the frames' features do not have the same structure".into(),
            ));
        }
        for (col, t) in columns.iter_mut().zip(&f.tensors) {
            col.push(t);
        }
    }
    columns
        .iter()
        .map(|col| Tensor::f_stack(col, 0).map_err(|e| Error::FrameFeatures(brief(&e))))
        .collect()
}

fn describe(v: &IValue) -> String {
    match v {
        IValue::None => "None".into(),
        IValue::Tensor(t) => format!("a Tensor of shape {:?}", t.size()),
        IValue::Double(x) => format!("the float {x}"),
        IValue::Int(x) => format!("the int {x}"),
        IValue::Bool(x) => format!("the bool {x}"),
        IValue::Tuple(items) => format!("a tuple of {} values", items.len()),
        IValue::String(s) => format!("the string {s:?}"),
        IValue::StringList(l) => format!("a list of {} strings", l.len()),
        IValue::TensorList(l) => format!("a list of {} Tensors", l.len()),
        IValue::GenericList(l) => format!("a list of {} values", l.len()),
        IValue::GenericDict(_) => "a dict".into(),
        _ => "another value".into(),
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
