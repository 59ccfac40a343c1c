//! Encoding observations and scoring trajectories with `forward` (one frame),
//! `forward_frames` (several) and `sub_scores`: staging the poses, checking the outputs and
//! counting non-finite scores; and the [`Scorer`] implementation on top.

use std::sync::atomic::Ordering;

use tch::jit::IValue;
use tch::{Kind, Tensor};
use toad_kin::Pose;
use toad_reward::{RewardError, Scorer, TrajectoryBatch, frame_split};

use super::output::{check_shape, describe, module_error, output_tensor, reward_error};
use super::{NEXT_ID, TorchFeatures, TorchScorer, pack, sig};
use crate::error::{TorchScorerError as Error, brief, is_missing_method};

impl TorchScorer {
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
            .call_scoring("forward", &[features.to_value(), IValue::Tensor(traj)])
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
            .call_scoring("forward_frames", &[value, IValue::Tensor(traj)])
            .map_err(|e| module_error("forward_frames", e))?;
        let t = output_tensor("forward_frames", out)?;
        check_shape("forward_frames", &t, &[b, per_frame as i64], "[B, M]")?;
        self.finish("forward_frames", &t, scores)
    }

    /// The features of `features`' frames stacked along a new leading dimension, reused when the
    /// frames are those of the last multi-frame call (as in each CEM iteration).
    pub(super) fn stacked_value(&mut self, features: &[&TorchFeatures]) -> Result<IValue, Error> {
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
    pub(super) fn check_call(
        &self,
        batch: TrajectoryBatch<'_>,
        slots: usize,
        m: usize,
    ) -> Result<(), Error> {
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
    pub(super) fn stage(
        &mut self,
        batch: TrajectoryBatch<'_>,
        shape: &[i64],
    ) -> Result<Tensor, Error> {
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
pub(super) fn stack_tensors(features: &[&TorchFeatures]) -> Result<Vec<Tensor>, Error> {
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
