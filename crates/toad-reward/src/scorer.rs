use toad_kin::Pose;

use crate::RewardError;

/// A read-only view of `len()` trajectories of `steps()` poses each, stored row-major
/// (trajectory i is `poses[i·steps .. (i+1)·steps]`): the layout `[M, n_p, 3]` a network expects.
#[derive(Debug, Clone, Copy)]
pub struct TrajectoryBatch<'a> {
    poses: &'a [Pose],
    steps: usize,
}

impl<'a> TrajectoryBatch<'a> {
    /// Checks that `scores` has one slot per trajectory of this batch (what every
    /// [`Scorer::score`] must check before writing).
    pub fn check_scores(&self, scores: &[f64]) -> Result<(), RewardError> {
        if scores.len() == self.len() {
            Ok(())
        } else {
            Err(RewardError::ScoresLength {
                expected: self.len(),
                got: scores.len(),
            })
        }
    }

    /// A batch over `poses`, which must hold a whole number of trajectories of `steps` poses.
    pub fn new(poses: &'a [Pose], steps: usize) -> Result<Self, RewardError> {
        if steps == 0 || !poses.len().is_multiple_of(steps) {
            return Err(RewardError::BatchShape {
                poses: poses.len(),
                steps,
            });
        }
        Ok(Self { poses, steps })
    }

    /// Number of trajectories.
    pub fn len(&self) -> usize {
        self.poses.len() / self.steps
    }

    /// True when the batch holds no trajectory.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Poses per trajectory (n_p).
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// All poses, row-major.
    pub fn poses(&self) -> &'a [Pose] {
        self.poses
    }

    /// Trajectory `i`.
    ///
    /// # Panics
    /// When `i >= self.len()`.
    pub fn trajectory(&self, i: usize) -> &'a [Pose] {
        &self.poses[i * self.steps..(i + 1) * self.steps]
    }

    /// The trajectories one after another.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = &'a [Pose]> + 'a {
        self.poses.chunks_exact(self.steps)
    }

    /// The sub-batch of trajectories `start .. start + count`.
    ///
    /// # Panics
    /// When the range is out of bounds.
    pub fn slice(&self, start: usize, count: usize) -> TrajectoryBatch<'a> {
        TrajectoryBatch {
            poses: &self.poses[start * self.steps..(start + count) * self.steps],
            steps: self.steps,
        }
    }

    /// Consecutive groups of `rows` trajectories (the last one shorter when `rows` does not
    /// divide the batch), each with the range of rows it covers: a multi-frame batch frame by
    /// frame, or a long batch in sets of a network's size. `rows = 0` gives no group.
    pub fn groups(
        &self,
        rows: usize,
    ) -> impl Iterator<Item = (std::ops::Range<usize>, TrajectoryBatch<'a>)> + 'a {
        let (batch, len) = (*self, self.len());
        (0..len)
            .step_by(rows.max(1))
            .take_while(move |_| rows > 0)
            .map(move |start| {
                let n = rows.min(len - start);
                (start..start + n, batch.slice(start, n))
            })
    }
}

/// A learned (or hand-written) scorer S(τ; o, g): higher is better.
///
/// A scorer works frame by frame. [`Scorer::encode`] turns the frame's observation into features
/// once (a network's scene encoder, a map lookup, …); [`Scorer::score`] then rates batches of
/// trajectories against those features, many times per frame. [`Scorer::score_frames`] rates
/// several frames' batches in one call, for backends that gain from bigger shapes.
///
/// Contract for implementors:
/// - write exactly one score per trajectory into `scores` (its length is the batch's);
/// - a sample the scorer cannot judge may get NaN or ±∞: the optimiser treats it as the worst;
/// - return an error only when the whole call failed (the optimiser then falls back to the base
///   trajectory and records the error).
pub trait Scorer {
    /// What the scorer conditions on: the observation o and goal g of one frame.
    type Observation: ?Sized;
    /// Per-frame features computed once by [`Scorer::encode`].
    type Features;

    /// The "new frame" step: computes the features every later call for this frame uses.
    fn encode(&mut self, observation: &Self::Observation) -> Result<Self::Features, RewardError>;

    /// Scores each trajectory of `batch` for the frame `features` describe into `scores`.
    fn score(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError>;

    /// Scores B frames at once: `batch` holds B·m trajectories, the m of frame b at rows
    /// b·m .. (b+1)·m, with m = `batch.len() / features.len()`. The default scores frame by frame;
    /// backends that accept a leading batch dimension override it with one call.
    fn score_frames(
        &mut self,
        features: &[&Self::Features],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        let per_frame = frame_split(features.len(), batch.len(), scores.len())?;
        for ((rows, part), frame) in batch.groups(per_frame).zip(features) {
            self.score(frame, part, &mut scores[rows])?;
        }
        Ok(())
    }
}

/// Checks a multi-frame call's shapes and returns the number of trajectories per frame.
pub fn frame_split(
    frames: usize,
    trajectories: usize,
    scores: usize,
) -> Result<usize, RewardError> {
    if scores != trajectories {
        return Err(RewardError::ScoresLength {
            expected: trajectories,
            got: scores,
        });
    }
    if frames == 0 || !trajectories.is_multiple_of(frames) {
        return Err(RewardError::FrameSplit {
            frames,
            trajectories,
        });
    }
    Ok(trajectories / frames)
}

impl<S: Scorer + ?Sized> Scorer for &mut S {
    type Observation = S::Observation;
    type Features = S::Features;
    fn encode(&mut self, observation: &Self::Observation) -> Result<Self::Features, RewardError> {
        (**self).encode(observation)
    }
    fn score(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        (**self).score(features, batch, scores)
    }
    fn score_frames(
        &mut self,
        features: &[&Self::Features],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        (**self).score_frames(features, batch, scores)
    }
}
