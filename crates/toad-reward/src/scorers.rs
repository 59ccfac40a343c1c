use toad_kin::Pose;

use crate::{RewardError, Scorer, TrajectoryBatch};

/// A scorer that rates every trajectory 0: measures the search's own cost, and turns TOAD into
/// pure regularised smoothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct ZeroScorer;

impl Scorer for ZeroScorer {
    type Observation = ();
    type Features = ();

    fn encode(&mut self, _: &()) -> Result<(), RewardError> {
        Ok(())
    }

    fn score(
        &mut self,
        _: &(),
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        batch.check_scores(scores)?;
        scores.fill(0.0);
        Ok(())
    }
}

/// A scorer from a closure rating one trajectory (its poses) at a time; the frame carries no
/// features. Handy for analytic rewards and tests.
pub struct FnScorer<F> {
    rate: F,
}

impl<F> FnScorer<F>
where
    F: FnMut(&[Pose]) -> f64,
{
    /// Wraps `rate`.
    pub fn new(rate: F) -> Self {
        Self { rate }
    }
}

impl<F> Scorer for FnScorer<F>
where
    F: FnMut(&[Pose]) -> f64,
{
    type Observation = ();
    type Features = ();

    fn encode(&mut self, _: &()) -> Result<(), RewardError> {
        Ok(())
    }

    fn score(
        &mut self,
        _: &(),
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        batch.check_scores(scores)?;
        for (s, traj) in scores.iter_mut().zip(batch.iter()) {
            *s = (self.rate)(traj);
        }
        Ok(())
    }
}

/// A scorer from a closure rating a whole batch at once, which may fail: for behaviour that
/// belongs to a call rather than to a trajectory (a cost per call, a failure on a given call, a
/// backend's hole pattern). The frame carries no features; a multi-frame call is one closure call
/// over all frames' trajectories, as a batched network makes it.
pub struct BatchFnScorer<F> {
    rate: F,
}

impl<F> BatchFnScorer<F>
where
    F: FnMut(TrajectoryBatch<'_>, &mut [f64]) -> Result<(), RewardError>,
{
    /// Wraps `rate`, which writes one score per trajectory of the batch.
    pub fn new(rate: F) -> Self {
        Self { rate }
    }
}

impl<F> Scorer for BatchFnScorer<F>
where
    F: FnMut(TrajectoryBatch<'_>, &mut [f64]) -> Result<(), RewardError>,
{
    type Observation = ();
    type Features = ();

    fn encode(&mut self, _: &()) -> Result<(), RewardError> {
        Ok(())
    }

    fn score(
        &mut self,
        _: &(),
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        batch.check_scores(scores)?;
        (self.rate)(batch, scores)
    }

    fn score_frames(
        &mut self,
        features: &[&()],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        crate::frame_split(features.len(), batch.len(), scores.len())?;
        (self.rate)(batch, scores)
    }
}

/// Wraps a scorer and counts what it is asked: frames encoded, scoring calls, trajectories rated.
#[derive(Debug, Clone, Default)]
pub struct Counting<S> {
    inner: S,
    encodes: usize,
    calls: usize,
    trajectories: usize,
}

impl<S> Counting<S> {
    /// Wraps `inner` with all counts at zero.
    pub fn new(inner: S) -> Self {
        Self {
            inner,
            encodes: 0,
            calls: 0,
            trajectories: 0,
        }
    }

    /// Number of `encode` calls.
    pub fn encodes(&self) -> usize {
        self.encodes
    }

    /// Number of scoring calls (`score` or `score_frames`, each counted once).
    pub fn calls(&self) -> usize {
        self.calls
    }

    /// Number of trajectories rated.
    pub fn trajectories(&self) -> usize {
        self.trajectories
    }

    /// The wrapped scorer.
    pub fn inner(&self) -> &S {
        &self.inner
    }

    /// Unwraps.
    pub fn into_inner(self) -> S {
        self.inner
    }
}

impl<S: Scorer> Scorer for Counting<S> {
    type Observation = S::Observation;
    type Features = S::Features;

    fn encode(&mut self, observation: &Self::Observation) -> Result<Self::Features, RewardError> {
        self.encodes += 1;
        self.inner.encode(observation)
    }

    fn score(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        self.calls += 1;
        self.trajectories += batch.len();
        self.inner.score(features, batch, scores)
    }

    fn score_frames(
        &mut self,
        features: &[&Self::Features],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        self.calls += 1;
        self.trajectories += batch.len();
        self.inner.score_frames(features, batch, scores)
    }
}
