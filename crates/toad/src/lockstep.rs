//! The optimiser a planner holds: runs B frames' searches (`search.rs`) in lockstep, one scorer
//! call per iteration for all B×M samples, under the deadline, and reports each frame's own
//! result or error.
//!
//! Each frame refits its own Gaussian with its own sampler, so a frame's result does not depend
//! on the others (given a scorer that rates each trajectory independently).

use std::sync::Arc;

use toad_kin::Pose;
use toad_reward::{RewardError, Scorer, TrajectoryBatch};

use crate::deadline::{Budget, Clock, CostMemory, Stop, SystemClock};
use crate::search::FrameSearch;
use crate::{IterationTrace, Outcome, Problem, SearchTrace, ToadConfig, ToadError};

/// One frame of a multi-frame call: its scorer features, its problem and its sampler seed.
#[derive(Debug)]
pub struct FrameRequest<'a, F> {
    /// The features the scorer's `encode` returned for this frame.
    pub features: &'a F,
    /// The frame's planning problem.
    pub problem: Problem<'a>,
    /// The frame's sampler seed (a single-frame call uses `config.seed`).
    pub seed: u64,
}

/// The optimiser a planner holds: configuration plus reusable buffers, so that after the first
/// call the iteration loop allocates nothing.
#[derive(Debug)]
pub struct Optimizer {
    config: ToadConfig,
    frames: Vec<FrameSearch>,
    /// The scorer batch: B×M trajectories of n_p poses, and their scores.
    batch_poses: Vec<Pose>,
    batch_scores: Vec<f64>,
    clock: Arc<dyn Clock>,
    /// The last call's iteration and selection costs, which predict the next call's.
    costs: CostMemory,
}

impl Optimizer {
    /// An optimiser with `config`, checked.
    pub fn new(config: ToadConfig) -> Result<Self, ToadError> {
        Self::with_clock(config, Arc::new(SystemClock::new()))
    }

    /// An optimiser that reads time from `clock` (for the deadline and [`Outcome::elapsed`]); a
    /// deterministic clock makes deadline behaviour testable.
    pub fn with_clock(config: ToadConfig, clock: Arc<dyn Clock>) -> Result<Self, ToadError> {
        config.validate()?;
        Ok(Self {
            config,
            frames: Vec::new(),
            batch_poses: Vec::new(),
            batch_scores: Vec::new(),
            clock,
            costs: CostMemory::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ToadConfig {
        &self.config
    }

    /// Optimises one frame. Bad input is an error; a failing scorer is not (the outcome then
    /// holds τ_base and the scorer's error).
    pub fn optimize<S: Scorer>(
        &mut self,
        scorer: &mut S,
        features: &S::Features,
        problem: &Problem<'_>,
    ) -> Result<Outcome, ToadError> {
        let request = [FrameRequest {
            features,
            problem: *problem,
            seed: self.config.seed,
        }];
        self.optimize_frames(scorer, &request)
            .pop()
            .expect("one result per frame")
    }

    /// [`Self::optimize`], also returning what each iteration did (its samples, their scores
    /// and J, the elites, where μ moved): the same outcome, bit for bit, as the untraced call.
    /// Copies every sample, so it allocates per iteration: for pictures and debugging, not for
    /// the planning loop.
    pub fn optimize_traced<S: Scorer>(
        &mut self,
        scorer: &mut S,
        features: &S::Features,
        problem: &Problem<'_>,
    ) -> Result<(Outcome, SearchTrace), ToadError> {
        let request = [FrameRequest {
            features,
            problem: *problem,
            seed: self.config.seed,
        }];
        let mut trace = SearchTrace::default();
        let outcome = self
            .run(scorer, &request, Some(&mut trace))
            .pop()
            .expect("one result per frame")?;
        Ok((outcome, trace))
    }

    /// Optimises B frames in lockstep, one scorer call per iteration for all B×M samples.
    /// Each frame succeeds or fails on its own; all frames must share n_p.
    pub fn optimize_frames<S: Scorer>(
        &mut self,
        scorer: &mut S,
        requests: &[FrameRequest<'_, S::Features>],
    ) -> Vec<Result<Outcome, ToadError>> {
        self.run(scorer, requests, None)
    }

    /// The lockstep loop; `trace` (single-frame calls only) records frame 0's iterations.
    fn run<S: Scorer>(
        &mut self,
        scorer: &mut S,
        requests: &[FrameRequest<'_, S::Features>],
        mut trace: Option<&mut SearchTrace>,
    ) -> Vec<Result<Outcome, ToadError>> {
        debug_assert!(trace.is_none() || requests.len() == 1);
        let clock = Arc::clone(&self.clock);
        let start = clock.now();
        let config = &self.config;
        let m = config.samples;
        if self.frames.len() < requests.len() {
            self.frames
                .resize_with(requests.len(), FrameSearch::default);
        }

        // Step 1 for every frame; a frame with bad input fails alone.
        let mut errors: Vec<Option<ToadError>> = Vec::with_capacity(requests.len());
        let mut live: Vec<usize> = Vec::with_capacity(requests.len());
        let mut steps = None;
        for (b, request) in requests.iter().enumerate() {
            let error = match (
                self.frames[b].init(config, &request.problem, request.seed),
                steps,
            ) {
                (Err(e), _) => Some(e),
                (Ok(h), Some(n)) if h.steps() != n => Some(ToadError::FrameHorizon {
                    expected: n,
                    got: h.steps(),
                }),
                (Ok(h), _) => {
                    steps = Some(h.steps());
                    live.push(b);
                    None
                }
            };
            errors.push(error);
        }
        let Some(n) = steps else {
            // No frame to search: the scorer is not called.
            return errors
                .into_iter()
                .map(|e| Err(e.expect("failed")))
                .collect();
        };
        let features: Vec<&S::Features> = live.iter().map(|&b| requests[b].features).collect();
        // M rows per frame for the search, two (τ_mean, τ_base) for the selection.
        let rows = live.len() * m.max(2);
        if grow(&mut self.batch_poses, rows.checked_mul(n), Pose::default()).is_err()
            || grow(&mut self.batch_scores, Some(rows), f64::NAN).is_err()
        {
            let out_of_memory = || ToadError::OutOfMemory {
                frames: live.len(),
                samples: m,
                poses: n,
            };
            return requests.iter().map(|_| Err(out_of_memory())).collect();
        }

        let mut budget = Budget::new(
            config.deadline,
            config.iteration_estimate,
            &self.costs,
            start,
            live.len() * m,
            live.len() * 2,
        );
        let mut scorer_error = None;
        let mut stop = Stop::Completed;
        if let Some(trace) = trace.as_deref_mut() {
            trace.initial_mean = Some(self.frames[live[0]].mean_trajectory(config));
        }
        // Steps 2–4, K times (under a deadline, only while an iteration and step 5 fit).
        for _k in 0..config.iterations {
            let began = clock.now();
            if !budget.iteration_fits(began) {
                stop = Stop::Deadline;
                break;
            }
            for (rows, &b) in self.batch_poses.chunks_exact_mut(m * n).zip(&live) {
                self.frames[b].sample(config, rows);
            }
            let poses = &self.batch_poses[..live.len() * m * n];
            let scores = &mut self.batch_scores[..live.len() * m];
            if let Err(e) = score_all(scorer, &features, poses, n, scores) {
                scorer_error = Some(Arc::new(e));
                stop = Stop::ScorerFailed;
                break;
            }
            for (scores, &b) in self.batch_scores.chunks_exact(m).zip(&live) {
                if let Err(e) = self.frames[b].refit(config, scores) {
                    errors[b] = Some(e);
                }
            }
            if let Some(trace) = trace.as_deref_mut() {
                let frame = &mut self.frames[live[0]];
                let (values, elites) = frame.last_ranking();
                let (values, elites) = (values.to_vec(), elites.to_vec());
                trace.iterations.push(IterationTrace {
                    samples: self.batch_poses[..m * n]
                        .chunks_exact(n)
                        .map(|p| toad_kin::Trajectory::new(p.to_vec()))
                        .collect(),
                    scores: self.batch_scores[..m].to_vec(),
                    values,
                    elites,
                    mean: frame.mean_trajectory(config),
                });
            }
            budget.record_iteration(clock.now().saturating_sub(began));
        }

        // Step 5, frame by frame.
        let mut outcomes: Vec<Option<Outcome>> = (0..requests.len()).map(|_| None).collect();
        let mut selection_cost = None;
        let selection_start = clock.now();
        if scorer_error.is_none() && !budget.selection_fits(selection_start) {
            // Not even step 5 fits: τ_base at once, unscored.
            for &b in &live {
                outcomes[b] = Some(self.frames[b].unscored_base(&requests[b].problem));
            }
        } else {
            for (rows, &b) in self.batch_poses.chunks_exact_mut(2 * n).zip(&live) {
                self.frames[b].candidates(config, &requests[b].problem, rows);
            }
            if scorer_error.is_none() {
                let poses = &self.batch_poses[..live.len() * 2 * n];
                let scores = &mut self.batch_scores[..live.len() * 2];
                if let Err(e) = score_all(scorer, &features, poses, n, scores) {
                    scorer_error = Some(Arc::new(e));
                    stop = Stop::ScorerFailed;
                }
            }
            let failed = scorer_error.is_some();
            let finals = self
                .batch_poses
                .chunks_exact(2 * n)
                .zip(self.batch_scores.chunks_exact(2));
            for ((rows, scores), &b) in finals.zip(&live) {
                let scores = if failed {
                    [f64::NAN; 2]
                } else {
                    [scores[0], scores[1]]
                };
                let problem = &requests[b].problem;
                let mut outcome =
                    self.frames[b].select(config, problem, &rows[..n], scores, failed);
                outcome.scorer_error = scorer_error.clone();
                outcome.stop = stop;
                outcomes[b] = Some(outcome);
            }
            if !failed {
                selection_cost = Some(clock.now().saturating_sub(selection_start));
            }
        }
        budget.remember(&mut self.costs, selection_cost);

        let elapsed = clock.now().saturating_sub(start);
        errors
            .into_iter()
            .zip(outcomes)
            .map(|(error, outcome)| match (error, outcome) {
                (Some(e), _) => Err(e),
                (None, Some(mut o)) => {
                    o.elapsed = elapsed;
                    Ok(o)
                }
                (None, None) => unreachable!("every live frame gets an outcome"),
            })
            .collect()
    }
}

/// Resizes `buffer` to `len` (None: the size overflowed) without aborting when memory runs out.
fn grow<T: Clone>(buffer: &mut Vec<T>, len: Option<usize>, fill: T) -> Result<(), ()> {
    let len = len.ok_or(())?;
    if len > buffer.len() {
        buffer.try_reserve(len - buffer.len()).map_err(|_| ())?;
    }
    buffer.resize(len, fill);
    Ok(())
}

/// Scores a (multi-)frame batch of trajectories of `n` poses; unwritten slots stay NaN and lose.
fn score_all<S: Scorer>(
    scorer: &mut S,
    features: &[&S::Features],
    poses: &[Pose],
    n: usize,
    scores: &mut [f64],
) -> Result<(), RewardError> {
    let batch = TrajectoryBatch::new(poses, n).expect("the batch buffer holds whole trajectories");
    scores.fill(f64::NAN);
    if let [single] = features {
        scorer.score(single, batch, scores)
    } else {
        scorer.score_frames(features, batch, scores)
    }
}
