//! The ensemble path: the dry run of the member methods (`num_members`, `member_scores`,
//! `member_scores_frames`), scoring every member in one call, and the [`MemberScorer`]
//! implementation.

use tch::Tensor;
use tch::jit::IValue;
use toad_reward::{MemberScorer, RewardError, TrajectoryBatch, member_frame_split};

use super::output::{describe, max_difference, module_error, output_tensor, reward_error};
use super::score::stack_tensors;
use super::{DRY_M, MAX_MEMBERS, TorchFeatures, TorchScorer, pack, sig};
use crate::error::{TorchScorerError as Error, is_missing_method};

impl TorchScorer {
    /// The optional ensemble methods on the dry run's two frames (`all`: DRY_M trajectories
    /// each): `num_members` and `member_scores` together or neither, `[N, M]` with N =
    /// `num_members()`, and `member_scores_frames` equal to `member_scores` frame by frame.
    pub(super) fn dry_run_members(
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
            .call_scoring(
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
            .call_scoring("member_scores_frames", &[value, IValue::Tensor(traj)])
            .map_err(|e| module_error("member_scores_frames", e))?;
        let t = output_tensor("member_scores_frames", value)?;
        check_members_shape("member_scores_frames", &t, n, Some(b), per_frame)?;
        self.finish_members("member_scores_frames", &t, n, per_frame, out)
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
