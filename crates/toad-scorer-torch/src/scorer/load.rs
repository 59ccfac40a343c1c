//! Loading a module: [`LoadOptions`], reading and checksumming the file, the expected
//! observation layout, and the load-time dry run that checks the module against the contract.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use tch::jit::{CModule, IValue};
use tch::{Device, TchError};
use toad_kin::Pose;
use toad_reward::TrajectoryBatch;

use super::output::{check_shape, describe, max_difference, module_error, output_tensor};
use super::score::stack_tensors;
use super::{DRY_M, MAX_POSES, ScoreStats, TorchScorer, pack, set_intra_op_threads, sig};
use crate::error::{TorchScorerError as Error, brief, is_missing_method};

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
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
