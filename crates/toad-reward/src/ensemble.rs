//! Ensembles as a reward: N members' scores combined into mean − κ·std.
//!
//! A learned reward errs systematically where its training data was thin, and the search seeks
//! those errors out. Averaging independent members cancels part of them; subtracting κ standard
//! deviations also penalises the samples the members disagree on (a pessimistic reward).

use crate::{RewardError, Scorer, TrajectoryBatch, frame_split};

/// A scorer made of N members that can report each member's score, not only one aggregate.
///
/// Layouts: [`MemberScorer::score_members`] writes member-major `N × M` (member n's scores of
/// the M trajectories at `out[n·M .. (n+1)·M]`);
/// [`MemberScorer::score_members_frames`] writes frame-major `B × N × M` (frame b's `N × m`
/// block at `out[b·N·m .. (b+1)·N·m]`), the layout of a `[B, N, M]` tensor.
///
/// The [`Scorer`] side (`score`) is the implementor's own aggregate (for [`Members`]: the mean).
pub trait MemberScorer: Scorer {
    /// Number of members N (0 for a scorer that has none, which [`Ensemble::new`] refuses).
    fn members(&self) -> usize;

    /// Scores each trajectory of `batch` with every member into `out`, member-major `N × M`.
    fn score_members(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), RewardError>;

    /// Scores B frames at once (`batch` as in [`Scorer::score_frames`]) into `out`,
    /// frame-major `B × N × m`. The default scores frame by frame; backends that take a leading
    /// batch dimension override it with one call.
    fn score_members_frames(
        &mut self,
        features: &[&Self::Features],
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), RewardError> {
        let n = self.members();
        let per_frame = member_frame_split(n, features.len(), batch.len(), out.len())?;
        for ((rows, part), frame) in batch.groups(per_frame).zip(features) {
            self.score_members(frame, part, &mut out[rows.start * n..rows.end * n])?;
        }
        Ok(())
    }
}

impl<S: MemberScorer + ?Sized> MemberScorer for &mut S {
    fn members(&self) -> usize {
        (**self).members()
    }

    fn score_members(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), RewardError> {
        (**self).score_members(features, batch, out)
    }

    fn score_members_frames(
        &mut self,
        features: &[&Self::Features],
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), RewardError> {
        (**self).score_members_frames(features, batch, out)
    }
}

/// Checks a multi-frame member call's shapes (`out` must hold `members × trajectories` values)
/// and returns the number of trajectories per frame.
pub fn member_frame_split(
    members: usize,
    frames: usize,
    trajectories: usize,
    out: usize,
) -> Result<usize, RewardError> {
    check_members_len(members, trajectories, out)?;
    frame_split(frames, trajectories, trajectories)
}

fn check_members_len(members: usize, trajectories: usize, out: usize) -> Result<(), RewardError> {
    if members == 0 {
        return Err(RewardError::NoMembers);
    }
    if out != members * trajectories {
        return Err(RewardError::ScoresLength {
            expected: members * trajectories,
            got: out,
        });
    }
    Ok(())
}

/// Combines one frame's member-major `N × m` block into `out` (`m` values): mean − κ·std, with
/// NaN for a sample with any non-finite member score.
fn combine(block: &[f64], members: usize, kappa: f64, out: &mut [f64]) {
    let m = out.len();
    debug_assert_eq!(block.len(), members * m);
    let nf = members as f64;
    for (j, o) in out.iter_mut().enumerate() {
        let column = || block[j..].iter().step_by(m).take(members);
        let first = block[j];
        // Differences from the first member: identical members give exactly that member's
        // score (a plain Σx/N does not round-trip), and large common offsets do not cancel.
        let mut sum = 0.0;
        let mut finite = true;
        for &x in column() {
            finite &= x.is_finite();
            sum += x - first;
        }
        if !finite {
            // A member that cannot judge the sample makes the ensemble unable to: NaN, which
            // the optimiser ranks last (ranks_above), rather than the other members' verdict.
            *o = f64::NAN;
            continue;
        }
        let shift = sum / nf;
        let var = column().map(|&x| (x - first - shift).powi(2)).sum::<f64>() / nf;
        let value = (first + shift) - kappa * var.sqrt();
        // Finite members can still overflow (|x| near f64::MAX); keep the documented promise
        // that the result is finite or NaN.
        *o = if value.is_finite() { value } else { f64::NAN };
    }
}

/// N independent scorers of one type as a [`MemberScorer`]: each member encodes the frame
/// itself (its features are the members' features, one per member) and scores every batch.
///
/// As a [`Scorer`] it returns the members' mean. Members score frame by frame in
/// [`MemberScorer::score_members_frames`]; members that gain from one big call are better
/// exported as one module (see toad-scorer-torch's `member_scores`).
#[derive(Debug, Clone)]
pub struct Members<S> {
    members: Vec<S>,
    /// `N × M` member scores for [`Scorer::score`], reused across calls.
    buffer: Vec<f64>,
}

impl<S: Scorer> Members<S> {
    /// The ensemble of `members`; refuses an empty list ([`RewardError::NoMembers`]).
    pub fn new(members: Vec<S>) -> Result<Self, RewardError> {
        if members.is_empty() {
            return Err(RewardError::NoMembers);
        }
        Ok(Self {
            members,
            buffer: Vec::new(),
        })
    }

    /// The members.
    pub fn as_slice(&self) -> &[S] {
        &self.members
    }

    /// The members, mutable (their number stays fixed).
    pub fn as_mut_slice(&mut self) -> &mut [S] {
        &mut self.members
    }

    /// Unwraps.
    pub fn into_inner(self) -> Vec<S> {
        self.members
    }
}

impl<S: Scorer> Scorer for Members<S> {
    type Observation = S::Observation;
    /// One per member, in member order.
    type Features = Vec<S::Features>;

    fn encode(&mut self, observation: &Self::Observation) -> Result<Self::Features, RewardError> {
        self.members
            .iter_mut()
            .map(|s| s.encode(observation))
            .collect()
    }

    fn score(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        check_scores_len(batch.len(), scores.len())?;
        let mut buffer = std::mem::take(&mut self.buffer);
        buffer.resize(self.members.len() * batch.len(), 0.0);
        let result = self.score_members(features, batch, &mut buffer);
        if result.is_ok() {
            combine(&buffer, self.members.len(), 0.0, scores);
        }
        self.buffer = buffer;
        result
    }
}

impl<S: Scorer> MemberScorer for Members<S> {
    fn members(&self) -> usize {
        self.members.len()
    }

    fn score_members(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        out: &mut [f64],
    ) -> Result<(), RewardError> {
        let (n, m) = (self.members.len(), batch.len());
        check_members_len(n, m, out.len())?;
        if features.len() != n {
            return Err(RewardError::scorer(format!(
                "{} member features for {n} members: encode the frame with this ensemble",
                features.len()
            )));
        }
        if m == 0 {
            return Ok(());
        }
        for ((member, f), row) in self.members.iter_mut().zip(features).zip(out.chunks_mut(m)) {
            member.score(f, batch, row)?;
        }
        Ok(())
    }
}

fn check_scores_len(expected: usize, got: usize) -> Result<(), RewardError> {
    if expected == got {
        Ok(())
    } else {
        Err(RewardError::ScoresLength { expected, got })
    }
}

/// An ensemble as one reward: the score of a trajectory is the mean of its member scores minus
/// κ times their standard deviation (the population one, over the N members).
///
/// κ = 0 is the plain mean; κ > 0 is pessimistic, ranking down the samples the members
/// disagree on. A sample with a non-finite member score (a member that cannot judge it) scores
/// NaN, which the optimiser ranks last; so does a sample whose result overflows.
///
/// The `N × M` member scores go through a buffer the ensemble owns and reuses: once it has seen
/// the largest batch, scoring allocates nothing (the inner scorer permitting).
#[derive(Debug, Clone)]
pub struct Ensemble<S> {
    inner: S,
    kappa: f64,
    buffer: Vec<f64>,
}

impl<S: MemberScorer> Ensemble<S> {
    /// The ensemble of `inner`'s members, scoring mean − `kappa`·std. Refuses a κ that is
    /// negative or not finite ([`RewardError::Kappa`]) and a scorer without members
    /// ([`RewardError::NoMembers`]).
    pub fn new(inner: S, kappa: f64) -> Result<Self, RewardError> {
        check_kappa(kappa)?;
        if inner.members() == 0 {
            return Err(RewardError::NoMembers);
        }
        Ok(Self {
            inner,
            kappa,
            buffer: Vec::new(),
        })
    }

    /// The ensemble mean (κ = 0).
    pub fn mean(inner: S) -> Result<Self, RewardError> {
        Self::new(inner, 0.0)
    }

    /// κ, the weight of the members' standard deviation.
    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    /// Sets κ for later calls (same checks as [`Ensemble::new`]).
    pub fn set_kappa(&mut self, kappa: f64) -> Result<(), RewardError> {
        check_kappa(kappa)?;
        self.kappa = kappa;
        Ok(())
    }

    /// Number of members.
    pub fn members(&self) -> usize {
        self.inner.members()
    }

    /// The member scores of the last successful call, in the inner scorer's layout
    /// (`N × M` after `score`, `B × N × m` after `score_frames`): the members' disagreement, for
    /// diagnostics.
    pub fn last_member_scores(&self) -> &[f64] {
        &self.buffer
    }

    /// The inner scorer.
    pub fn inner(&self) -> &S {
        &self.inner
    }

    /// The inner scorer, mutable.
    pub fn inner_mut(&mut self) -> &mut S {
        &mut self.inner
    }

    /// Unwraps.
    pub fn into_inner(self) -> S {
        self.inner
    }
}

fn check_kappa(kappa: f64) -> Result<(), RewardError> {
    if kappa.is_finite() && kappa >= 0.0 {
        Ok(())
    } else {
        Err(RewardError::Kappa { value: kappa })
    }
}

impl<S: MemberScorer> Scorer for Ensemble<S> {
    type Observation = S::Observation;
    type Features = S::Features;

    fn encode(&mut self, observation: &Self::Observation) -> Result<Self::Features, RewardError> {
        self.inner.encode(observation)
    }

    fn score(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        check_scores_len(batch.len(), scores.len())?;
        let n = self.inner.members();
        self.buffer.resize(n * batch.len(), 0.0);
        if let Err(e) = self.inner.score_members(features, batch, &mut self.buffer) {
            self.buffer.clear(); // keeps its capacity
            return Err(e);
        }
        combine(&self.buffer, n, self.kappa, scores);
        Ok(())
    }

    fn score_frames(
        &mut self,
        features: &[&Self::Features],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        let per_frame = frame_split(features.len(), batch.len(), scores.len())?;
        let n = self.inner.members();
        self.buffer.resize(n * batch.len(), 0.0);
        if let Err(e) = self
            .inner
            .score_members_frames(features, batch, &mut self.buffer)
        {
            self.buffer.clear();
            return Err(e);
        }
        if per_frame > 0 {
            for (block, out) in self
                .buffer
                .chunks_exact(n * per_frame)
                .zip(scores.chunks_exact_mut(per_frame))
            {
                combine(block, n, self.kappa, out);
            }
        }
        Ok(())
    }
}
