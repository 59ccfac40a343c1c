//! The TOAD algorithm (paper §3.2), top to bottom:
//!
//! 1. U = {BM⁻¹(τ⁽ⁱ⁾, v0)}, u_base = BM⁻¹(τ_base, v0)                      [`FrameState::prepare`]
//! 2. μ0 = u_base, σ0 = max(β·std(U), ε)                                   [`FrameState::prepare`]
//! 3. for k = 1..K: draw M samples ~ N(μ, diag σ²), clamp, roll out τ = BM(u, v0),
//!    J(u) = S(τ) − λa·C_anchor(u) − λc·C_comf(u), keep the top E, refit μ, σ  [`Optimizer::run`]
//!    (under a deadline, only while this iteration and step 4 are predicted to fit)
//! 4. τ_mean = BM(clamp(μ_K), v0); return argmax of S − λc·C_comf over {τ_mean, τ_base}
//!    (τ_base unchanged when it wins, so the result is never worse than the base)   [`Optimizer::finish`]
//!
//! Several frames run in lockstep: each iteration asks the scorer once for all B×M samples, and
//! each frame refits its own Gaussian with its own sampler, so a frame's result does not depend
//! on the others (given a scorer that rates each trajectory independently).

use std::sync::Arc;
use std::time::Duration;

use toad_cem::{Cem, CemConfig, IterationStats, Layout};
use toad_kin::{ComfortStep, Control, Horizon, KinematicModel, Pose, Trajectory};
use toad_reward::{RewardError, Scorer, TrajectoryBatch, ranks_above};

use crate::deadline::{Budget, Clock, CostMemory, Stop, SystemClock};
use crate::population::{self, Isa};
use crate::{Choice, Init, Inverse, Mode, Outcome, Problem, SearchSpace, ToadConfig, ToadError};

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
    frames: Vec<FrameState>,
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
        self.run(scorer, &request)
            .pop()
            .expect("one result per frame")
    }

    /// Optimises B frames in lockstep, one scorer call per iteration for all B×M samples.
    /// Each frame succeeds or fails on its own; all frames must share n_p.
    pub fn optimize_frames<S: Scorer>(
        &mut self,
        scorer: &mut S,
        frames: &[FrameRequest<'_, S::Features>],
    ) -> Vec<Result<Outcome, ToadError>> {
        self.run(scorer, frames)
    }

    fn run<S: Scorer>(
        &mut self,
        scorer: &mut S,
        requests: &[FrameRequest<'_, S::Features>],
    ) -> Vec<Result<Outcome, ToadError>> {
        let clock = Arc::clone(&self.clock);
        let start = clock.now();
        let config = &self.config;
        let m = config.samples;
        if self.frames.len() < requests.len() {
            self.frames.resize_with(requests.len(), FrameState::default);
        }

        // Steps 1–2 for every frame; a frame with bad input fails alone.
        let mut errors: Vec<Option<ToadError>> = Vec::with_capacity(requests.len());
        let mut live: Vec<usize> = Vec::with_capacity(requests.len());
        let mut steps = None;
        for (b, request) in requests.iter().enumerate() {
            let prepared = self.frames[b].prepare(config, &request.problem, request.seed);
            let error = match (prepared, steps) {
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
        let features: Vec<&S::Features> = live.iter().map(|&b| requests[b].features).collect();
        let n = steps.unwrap_or(1);
        let rows = live.len() * m.max(2);
        if grow(&mut self.batch_poses, rows.checked_mul(n), Pose::default()).is_err()
            || grow(&mut self.batch_scores, Some(rows), f64::NAN).is_err()
        {
            return requests
                .iter()
                .map(|_| {
                    Err(ToadError::OutOfMemory {
                        frames: live.len(),
                        samples: m,
                        poses: n,
                    })
                })
                .collect();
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
        match config.mode {
            Mode::Search => {
                // Step 3: K iterations of sample → clamp → BM → J → top E → refit.
                for _k in 0..config.iterations {
                    let began = clock.now();
                    if !budget.iteration_fits(began) {
                        stop = Stop::Deadline;
                        break;
                    }
                    for (slot, &b) in live.iter().enumerate() {
                        let poses = &mut self.batch_poses[slot * m * n..(slot + 1) * m * n];
                        self.frames[b].sample_population(config, poses);
                    }
                    let scores = &mut self.batch_scores[..live.len() * m];
                    let batch = TrajectoryBatch::new(&self.batch_poses[..live.len() * m * n], n)
                        .expect("the batch buffer holds whole trajectories");
                    if let Err(e) = score_all(scorer, &features, batch, scores) {
                        scorer_error = Some(e);
                        stop = Stop::ScorerFailed;
                        break;
                    }
                    for (slot, &b) in live.iter().enumerate() {
                        let scores = &self.batch_scores[slot * m..(slot + 1) * m];
                        if let Err(e) = self.frames[b].refit(config, scores) {
                            errors[b] = Some(e);
                        }
                    }
                    budget.record_iteration(clock.now().saturating_sub(began));
                }
            }
            Mode::Smoothing | Mode::Rescoring => {}
        }

        // Step 4 (or a baseline's choice), frame by frame.
        let mut outcomes: Vec<Option<Outcome>> = (0..requests.len()).map(|_| None).collect();
        let mut selection_cost = None;
        let selection_start = clock.now();
        if config.mode == Mode::Rescoring {
            for &b in &live {
                outcomes[b] = Some(self.rescore(scorer, &requests[b], b, n));
            }
        } else if scorer_error.is_none() && !budget.selection_fits(selection_start) {
            // Not even step 4 fits: τ_base at once, unscored.
            for &b in &live {
                outcomes[b] = Some(self.frames[b].unscored_base(&requests[b].problem));
            }
        } else {
            let failed = scorer_error.is_some();
            for (slot, &b) in live.iter().enumerate() {
                let poses = &mut self.batch_poses[slot * 2 * n..(slot + 1) * 2 * n];
                self.frames[b].decode_final(config, &requests[b].problem, poses);
            }
            let finals = &mut self.batch_scores[..live.len() * 2];
            if !failed {
                let batch = TrajectoryBatch::new(&self.batch_poses[..live.len() * 2 * n], n)
                    .expect("the batch buffer holds whole trajectories");
                if let Err(e) = score_all(scorer, &features, batch, finals) {
                    scorer_error = Some(e);
                    stop = Stop::ScorerFailed;
                }
            }
            for (slot, &b) in live.iter().enumerate() {
                // The last frame gets the scorer's error itself, the others a copy.
                let mut error = if slot + 1 == live.len() {
                    scorer_error.take()
                } else {
                    scorer_error.as_ref().map(copy_error)
                };
                let scores = if error.is_some() {
                    [f64::NAN; 2]
                } else {
                    [self.batch_scores[2 * slot], self.batch_scores[2 * slot + 1]]
                };
                let mean_poses = &self.batch_poses[slot * 2 * n..slot * 2 * n + n];
                let mut outcome = self.frames[b].finish(
                    config,
                    &requests[b].problem,
                    mean_poses,
                    scores,
                    error.is_some(),
                );
                outcome.scorer_error = error.take();
                outcome.stop = stop;
                outcomes[b] = Some(outcome);
            }
            if stop != Stop::ScorerFailed {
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

    /// The re-scoring baseline: S over all proposals, the best one returned as it is.
    fn rescore<S: Scorer>(
        &mut self,
        scorer: &mut S,
        request: &FrameRequest<'_, S::Features>,
        frame: usize,
        n: usize,
    ) -> Outcome {
        let problem = &request.problem;
        let count = problem.proposals.len();
        self.batch_poses.resize(count * n, Pose::default());
        self.batch_scores.resize(count, f64::NAN);
        for (i, t) in problem.proposals.iter().enumerate() {
            self.batch_poses[i * n..(i + 1) * n].copy_from_slice(t.poses());
        }
        let scores = &mut self.batch_scores[..count];
        scores.fill(f64::NAN);
        let batch = TrajectoryBatch::new(&self.batch_poses[..count * n], n)
            .expect("the batch buffer holds whole trajectories");
        let result = scorer.score(request.features, batch, scores);
        let frame_state = &self.frames[frame];
        let base = problem.base_index;
        let mut best = base;
        if result.is_ok() {
            for (i, &s) in scores.iter().enumerate() {
                if ranks_above(s, scores[best]) {
                    best = i;
                }
            }
        }
        let model = KinematicModel::new(frame_state.horizon);
        let trajectory = problem.proposals[best].clone();
        let controls = model
            .invert(trajectory.poses(), problem.speed)
            .expect("validated proposals invert");
        let finite = |s: f64| if s.is_finite() { s } else { f64::NAN };
        Outcome {
            trajectory,
            controls,
            choice: if best == base {
                Choice::Base
            } else {
                Choice::Proposal(best)
            },
            mean_score: f64::NAN,
            mean_value: f64::NAN,
            base_score: if result.is_ok() {
                finite(scores[base])
            } else {
                f64::NAN
            },
            base_value: f64::NAN,
            iterations: Vec::new(),
            evaluations: count,
            stop: if result.is_ok() {
                Stop::Completed
            } else {
                Stop::ScorerFailed
            },
            scorer_error: result.err(),
            elapsed: Default::default(),
        }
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

/// Scores a (multi-)frame batch; unwritten slots stay NaN and lose.
fn score_all<S: Scorer>(
    scorer: &mut S,
    features: &[&S::Features],
    batch: TrajectoryBatch<'_>,
    scores: &mut [f64],
) -> Result<(), RewardError> {
    scores.fill(f64::NAN);
    if let [single] = features {
        scorer.score(single, batch, scores)
    } else {
        scorer.score_frames(features, batch, scores)
    }
}

/// A scorer error is reported to every frame of the failed call: a copy of its message (the
/// error itself need not be `Clone`).
fn copy_error(e: &RewardError) -> RewardError {
    match e {
        RewardError::Scorer { message, .. } => RewardError::scorer(message.clone()),
        other => RewardError::scorer(other.to_string()),
    }
}

/// Per-frame search state and scratch buffers, reused across calls.
#[derive(Debug)]
struct FrameState {
    horizon: Horizon,
    speed: f64,
    last_control: Control,
    /// u_base = BM⁻¹(τ_base, v0).
    base_controls: Vec<Control>,
    /// The anchor in the search space (u_base, or τ_base's poses for pose-space search).
    anchor: Vec<f64>,
    /// σ0 per dimension (scratch for the init).
    init_std: Vec<f64>,
    /// U = {BM⁻¹(τ⁽ⁱ⁾, v0)}, N × n_p (scratch for the init).
    proposal_controls: Vec<Control>,
    /// μ0 per dimension (scratch for the init).
    init_mean: Vec<f64>,
    floor: Vec<f64>,
    cem: Option<Cem>,
    /// Per-sample controls, speeds, J parts: M × n_p, M × n_p, M.
    controls: Vec<Control>,
    speeds: Vec<f64>,
    anchor_costs: Vec<f64>,
    comfort_costs: Vec<f64>,
    values: Vec<f64>,
    comfort: Vec<ComfortStep>,
    stats: Vec<IterationStats>,
    evaluations: usize,
    /// The instruction set of the population pass.
    isa: Isa,
}

impl Default for FrameState {
    fn default() -> Self {
        Self {
            horizon: Horizon::NAVSIM,
            speed: 0.0,
            last_control: Control::default(),
            base_controls: Vec::new(),
            anchor: Vec::new(),
            init_std: Vec::new(),
            proposal_controls: Vec::new(),
            init_mean: Vec::new(),
            floor: Vec::new(),
            cem: None,
            controls: Vec::new(),
            speeds: Vec::new(),
            anchor_costs: Vec::new(),
            comfort_costs: Vec::new(),
            values: Vec::new(),
            comfort: Vec::new(),
            stats: Vec::new(),
            evaluations: 0,
            isa: Isa::detect(),
        }
    }
}

/// Dimensions per step of the search space.
fn dims_per_step(space: SearchSpace) -> usize {
    match space {
        SearchSpace::Controls => 2,
        SearchSpace::Poses { .. } => 3,
    }
}

impl FrameState {
    /// Steps 1–2: validates the problem, inverts the proposals, sets μ0, σ0 and the anchor.
    fn prepare(
        &mut self,
        config: &ToadConfig,
        problem: &Problem<'_>,
        seed: u64,
    ) -> Result<Horizon, ToadError> {
        let horizon = problem.validate()?;
        let n = horizon.steps();
        let model = KinematicModel::new(horizon);
        self.horizon = horizon;
        self.speed = problem.speed;
        self.last_control = problem.last_control;
        self.evaluations = 0;
        self.stats.clear();
        // One entry per iteration; beyond a few thousand iterations the vector grows as it goes.
        self.stats.reserve(config.iterations.min(4096));
        self.base_controls.resize(n, Control::default());
        invert(
            config,
            &model,
            problem,
            problem.base().poses(),
            &mut self.base_controls,
        )?;
        // Sample buffers: M rows for the search, one row for the final candidates.
        let m = if config.mode == Mode::Search {
            config.samples
        } else {
            1
        };
        self.controls.resize(m * n, Control::default());
        self.speeds.resize(m * n, 0.0);
        self.comfort.resize(n, ComfortStep::default());
        if config.mode != Mode::Search {
            return Ok(horizon);
        }

        let per_step = dims_per_step(config.space);
        let d = per_step * n;
        self.anchor_costs.resize(m, 0.0);
        self.comfort_costs.resize(m, 0.0);
        self.values.resize(m, 0.0);
        self.anchor.resize(d, 0.0);
        self.init_mean.resize(d, 0.0);
        self.init_std.resize(d, 0.0);
        self.floor.resize(d, 0.0);

        // The anchor and floor ε in the search space.
        match config.space {
            SearchSpace::Controls => {
                for (k, u) in self.base_controls.iter().enumerate() {
                    self.anchor[2 * k] = u.accel;
                    self.anchor[2 * k + 1] = u.yaw_rate;
                    self.floor[2 * k] = config.std_floor.accel;
                    self.floor[2 * k + 1] = config.std_floor.yaw_rate;
                }
            }
            SearchSpace::Poses {
                std_floor_xy,
                std_floor_heading,
            } => {
                for (k, p) in problem.base().poses().iter().enumerate() {
                    self.anchor[3 * k..3 * k + 3].copy_from_slice(&[p.x, p.y, p.heading]);
                    self.floor[3 * k..3 * k + 3].copy_from_slice(&[
                        std_floor_xy,
                        std_floor_xy,
                        std_floor_heading,
                    ]);
                }
            }
        }

        // μ0 and σ0.
        match config.init {
            Init::TrustRegion => {
                // μ0 = u_base; σ0 = max(β·std(U), ε), std over the N proposals (ddof 0), by
                // Welford's update (init_mean holds the running mean, init_std the sum of squares).
                self.init_mean.fill(0.0);
                self.init_std.fill(0.0);
                if (config.space, config.inverse) == (SearchSpace::Controls, Inverse::Exact) {
                    // All N inverses at once, lanes in lockstep (bit-identical to one by one),
                    // then the same updates in the same order, over the flat [a, ω, …] vector.
                    let count = problem.proposals.len();
                    self.proposal_controls.resize(count * n, Control::default());
                    population::invert(
                        self.isa,
                        &model,
                        problem.proposals,
                        problem.speed,
                        &mut self.proposal_controls,
                    );
                    for (i, u) in self.proposal_controls.chunks_exact(n).enumerate() {
                        let count = (i + 1) as f64;
                        let means = self.init_mean.chunks_exact_mut(2);
                        let squares = self.init_std.chunks_exact_mut(2);
                        for ((mean, square), u) in means.zip(squares).zip(u) {
                            welford(&mut mean[0], &mut square[0], u.accel, count);
                            welford(&mut mean[1], &mut square[1], u.yaw_rate, count);
                        }
                    }
                } else {
                    let scratch = &mut self.controls[..n];
                    for (i, t) in problem.proposals.iter().enumerate() {
                        let count = (i + 1) as f64;
                        invert(config, &model, problem, t.poses(), scratch)?;
                        for j in 0..d {
                            let x = match config.space {
                                SearchSpace::Controls => {
                                    let u = scratch[j / 2];
                                    if j % 2 == 0 { u.accel } else { u.yaw_rate }
                                }
                                SearchSpace::Poses { .. } => {
                                    let p = t.poses()[j / 3];
                                    [p.x, p.y, p.heading][j % 3]
                                }
                            };
                            welford(&mut self.init_mean[j], &mut self.init_std[j], x, count);
                        }
                    }
                }
                let count = problem.proposals.len() as f64;
                for j in 0..d {
                    let std = (self.init_std[j] / count).max(0.0).sqrt();
                    self.init_std[j] = (config.init_std_scale * std).max(self.floor[j]);
                }
                self.init_mean.copy_from_slice(&self.anchor);
            }
            Init::Normal { std } => {
                self.init_mean.fill(0.0);
                self.init_std.fill(std);
            }
        }

        // The Gaussian, reusing its buffers when the shape is unchanged. Control-space samples
        // are stored column-major for the population pass.
        let layout = match config.space {
            SearchSpace::Controls => Layout::ColumnMajor,
            SearchSpace::Poses { .. } => Layout::RowMajor,
        };
        let reusable = self
            .cem
            .as_ref()
            .is_some_and(|c| c.dim() == d && c.config().population == m && c.layout() == layout);
        if reusable {
            let cem = self.cem.as_mut().expect("checked above");
            cem.reset(&self.init_mean, &self.init_std, seed)?;
        } else {
            let cem_config = CemConfig {
                population: m,
                elites: config.elites,
                smoothing: config.smoothing,
            };
            let mut cem = Cem::new(cem_config, &self.init_mean, &self.init_std, seed)?
                .with_floor(&self.floor)?
                .with_layout(layout);
            if config.space == SearchSpace::Controls {
                let (lo, hi) = config.objective.limits.control_box(config.clamp_margin);
                let lower: Vec<f64> = (0..d)
                    .map(|j| if j % 2 == 0 { lo.accel } else { lo.yaw_rate })
                    .collect();
                let upper: Vec<f64> = (0..d)
                    .map(|j| if j % 2 == 0 { hi.accel } else { hi.yaw_rate })
                    .collect();
                cem = cem.with_bounds(&lower, &upper)?;
            }
            self.cem = Some(cem);
        }
        Ok(horizon)
    }

    /// Draws M samples (clamped to the control box by the CEM's bounds), decodes each into
    /// poses (written into the frame's slot of the scorer batch), and computes the closed-form
    /// terms C_anchor and C_comf.
    fn sample_population(&mut self, config: &ToadConfig, poses: &mut [Pose]) {
        let n = self.horizon.steps();
        let model = KinematicModel::new(self.horizon);
        let cem = self.cem.as_mut().expect("prepared for search");
        let d = cem.dim();
        let samples = cem.sample();
        match config.space {
            SearchSpace::Controls => {
                // Column-major samples: BM, C_comf and C_anchor in one pass over all M, lanes in
                // lockstep (bit-identical to one sample at a time).
                let pass = population::Pass {
                    model,
                    speed: self.speed,
                    last_control: self.last_control,
                    objective: &config.objective,
                    anchor: &self.anchor,
                };
                population::evaluate(
                    self.isa,
                    &pass,
                    samples,
                    poses,
                    &mut self.anchor_costs,
                    &mut self.comfort_costs,
                );
            }
            SearchSpace::Poses { .. } => {
                let inv_dt = 1.0 / self.horizon.dt();
                for (i, x) in samples.chunks_exact(d).enumerate() {
                    let rows = i * n..(i + 1) * n;
                    decode(
                        config.space,
                        &model,
                        self.speed,
                        x,
                        &mut poses[rows.clone()],
                        &mut self.controls[rows.clone()],
                        &mut self.speeds[rows.clone()],
                    );
                    // C_comf in one pass over the steps: the same per-step definitions as
                    // `comfort_profile_into` + `comfort_cost`, without the intermediate buffer.
                    let mut previous = self.last_control;
                    let mut previous_lat =
                        ComfortStep::initial_lat_accel(self.speed, self.last_control);
                    let mut c_comf = 0.0;
                    for (&u, &v) in self.controls[rows.clone()].iter().zip(&self.speeds[rows]) {
                        let q = ComfortStep::between(previous, previous_lat, u, v, inv_dt);
                        c_comf += config.objective.comfort_step_cost(&q);
                        previous = u;
                        previous_lat = q.lat_accel;
                    }
                    self.comfort_costs[i] = c_comf;
                    self.anchor_costs[i] = toad_reward::mean_squared_deviation(x, &self.anchor);
                }
            }
        }
        self.evaluations += config.samples;
    }

    /// J = S − λa·C_anchor − λc·C_comf for each sample, then the CEM keeps the top E and refits.
    fn refit(&mut self, config: &ToadConfig, scores: &[f64]) -> Result<(), ToadError> {
        for (i, v) in self.values.iter_mut().enumerate() {
            *v = config
                .objective
                .value(scores[i], self.anchor_costs[i], self.comfort_costs[i]);
        }
        let cem = self.cem.as_mut().expect("prepared for search");
        let stats = cem.refit(&self.values)?;
        self.stats.push(stats);
        Ok(())
    }

    /// Writes the two final candidates into `poses`: row 0 the search's τ_mean = BM(clamp(μ_K))
    /// (or the smoothing baseline's BM(clamp(u_base))), row 1 τ_base.
    fn decode_final(&mut self, config: &ToadConfig, problem: &Problem<'_>, poses: &mut [Pose]) {
        let n = self.horizon.steps();
        let model = KinematicModel::new(self.horizon);
        let (mean_rows, base_rows) = poses.split_at_mut(n);
        base_rows.copy_from_slice(problem.base().poses());
        let (lo, hi) = config.objective.limits.control_box(config.clamp_margin);
        let clamp = |u: Control| {
            Control::new(
                u.accel.clamp(lo.accel, hi.accel),
                u.yaw_rate.clamp(lo.yaw_rate, hi.yaw_rate),
            )
        };
        match (config.mode, config.space) {
            (Mode::Search, space) => {
                let mean = self.cem.as_ref().expect("prepared for search").mean();
                decode(
                    space,
                    &model,
                    self.speed,
                    mean,
                    mean_rows,
                    &mut self.controls[..n],
                    &mut self.speeds[..n],
                );
                if space == SearchSpace::Controls {
                    for u in &mut self.controls[..n] {
                        *u = clamp(*u);
                    }
                    model.rollout_unchecked(
                        &self.controls[..n],
                        self.speed,
                        mean_rows,
                        &mut self.speeds[..n],
                    );
                }
            }
            _ => {
                for (c, u) in self.controls[..n].iter_mut().zip(&self.base_controls) {
                    *c = clamp(*u);
                }
                model.rollout_unchecked(
                    &self.controls[..n],
                    self.speed,
                    mean_rows,
                    &mut self.speeds[..n],
                );
            }
        }
    }

    /// Step 4: compares τ_mean (already decoded into `mean_poses`) with τ_base on S − λc·C_comf.
    /// When the scorer failed, τ_base is returned whatever the mode and the objective.
    fn finish(
        &mut self,
        config: &ToadConfig,
        problem: &Problem<'_>,
        mean_poses: &[Pose],
        [mean_score, base_score]: [f64; 2],
        scorer_failed: bool,
    ) -> Outcome {
        let n = self.horizon.steps();
        let model = KinematicModel::new(self.horizon);
        let objective = &config.objective;
        model.comfort_profile_into(
            &self.controls[..n],
            &self.speeds[..n],
            self.speed,
            self.last_control,
            &mut self.comfort[..n],
        );
        let mean_comfort = objective.comfort_cost(&self.comfort[..n]);
        // C_comf(BM⁻¹(τ_base)): the base's own controls and the speeds they roll out to.
        inverse_speeds(
            &self.base_controls,
            self.speed,
            self.horizon.dt(),
            &mut self.speeds[..n],
        );
        model.comfort_profile_into(
            &self.base_controls,
            &self.speeds[..n],
            self.speed,
            self.last_control,
            &mut self.comfort[..n],
        );
        let base_comfort = objective.comfort_cost(&self.comfort[..n]);
        let finite = |s: f64| if s.is_finite() { s } else { f64::NAN };
        let mean_value = objective.selection_value(mean_score, mean_comfort);
        let base_value = objective.selection_value(base_score, base_comfort);
        // A candidate with a non-finite pose or control never leaves the optimiser (within the
        // accepted input ranges none arises; this keeps the guarantee unconditional).
        let mean_finite = mean_poses.iter().all(Pose::is_finite)
            && self.controls[..n].iter().all(Control::is_finite);
        let (choice, trajectory, controls) = if scorer_failed || !mean_finite {
            (
                Choice::Base,
                problem.base().clone(),
                self.base_controls.clone(),
            )
        } else if config.mode == Mode::Smoothing {
            (
                Choice::Smoothed,
                Trajectory::new(mean_poses.to_vec()),
                self.controls[..n].to_vec(),
            )
        } else if ranks_above(mean_value, base_value) {
            (
                Choice::Mean,
                Trajectory::new(mean_poses.to_vec()),
                self.controls[..n].to_vec(),
            )
        } else {
            (
                Choice::Base,
                problem.base().clone(),
                self.base_controls.clone(),
            )
        };
        Outcome {
            trajectory,
            controls,
            choice,
            mean_score: finite(mean_score),
            mean_value,
            base_score: finite(base_score),
            base_value,
            iterations: std::mem::take(&mut self.stats),
            evaluations: self.evaluations + 2,
            stop: Stop::Completed,
            scorer_error: None,
            elapsed: Default::default(),
        }
    }

    /// τ_base as it is, unscored: what a call returns when the deadline leaves no time for step 4.
    fn unscored_base(&mut self, problem: &Problem<'_>) -> Outcome {
        Outcome {
            trajectory: problem.base().clone(),
            controls: self.base_controls.clone(),
            choice: Choice::Base,
            mean_score: f64::NAN,
            mean_value: f64::NAN,
            base_score: f64::NAN,
            base_value: f64::NAN,
            iterations: std::mem::take(&mut self.stats),
            evaluations: self.evaluations,
            stop: Stop::DeadlineBeforeSelection,
            scorer_error: None,
            elapsed: Duration::ZERO,
        }
    }
}

/// One step of Welford's update with the `count`-th value `x`: the running mean and sum of squared
/// deviations.
#[inline]
fn welford(mean: &mut f64, squares: &mut f64, x: f64, count: f64) {
    let delta = x - *mean;
    *mean += delta / count;
    *squares += delta * (x - *mean);
}

/// BM⁻¹ of a (validated) proposal with the configured inverse.
fn invert(
    config: &ToadConfig,
    model: &KinematicModel,
    problem: &Problem<'_>,
    poses: &[Pose],
    controls: &mut [Control],
) -> Result<(), ToadError> {
    match config.inverse {
        Inverse::Exact => model.invert_unchecked(poses, problem.speed, controls),
        Inverse::Smoothed { jerk_weight } => model.invert_smoothed_into(
            poses,
            problem.speed,
            problem.last_control.accel,
            jerk_weight,
            controls,
        )?,
    }
    Ok(())
}

/// Decodes one search-space vector into poses, controls and end-of-step speeds.
fn decode(
    space: SearchSpace,
    model: &KinematicModel,
    speed: f64,
    x: &[f64],
    poses: &mut [Pose],
    controls: &mut [Control],
    speeds: &mut [f64],
) {
    match space {
        SearchSpace::Controls => {
            controls_from_flat(x, controls);
            model.rollout_unchecked(controls, speed, poses, speeds);
        }
        SearchSpace::Poses { .. } => {
            for (p, triple) in poses.iter_mut().zip(x.chunks_exact(3)) {
                *p = Pose::new(triple[0], triple[1], triple[2]);
            }
            model.invert_unchecked(poses, speed, controls);
            inverse_speeds(controls, speed, model.horizon().dt(), speeds);
        }
    }
}

/// Controls from a flat `[a_1, ω_1, a_2, ω_2, …]` search vector.
fn controls_from_flat(x: &[f64], controls: &mut [Control]) {
    for (u, pair) in controls.iter_mut().zip(x.chunks_exact(2)) {
        *u = Control::new(pair[0], pair[1]);
    }
}

/// The end-of-step speeds of controls that came from BM⁻¹: the inverse keeps
/// v_k = v_{k−1} + a_k·dt ≥ 0, so they follow by summation (no rollout needed).
fn inverse_speeds(controls: &[Control], speed: f64, dt: f64, speeds: &mut [f64]) {
    let mut v = speed;
    for (s, u) in speeds.iter_mut().zip(controls) {
        v = (v + u.accel * dt).max(0.0);
        *s = v;
    }
}
