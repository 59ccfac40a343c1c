//! TOAD's search for one frame (paper §3.2), top to bottom, in the paper's names:
//!
//! 1. **init**: U = {BM⁻¹(τ⁽ⁱ⁾, v0)}, u_base = BM⁻¹(τ_base, v0); μ0 = u_base,
//!    σ0 = max(β·std(U), ε) (with a warm start, u_prev = BM⁻¹(τ_prev, v0) may join U and/or be
//!    μ0; the anchor stays u_base)
//! 2. **sample**: M samples u ~ N(μ, diag σ²), clamped; τ = BM(u, v0); C_anchor(u), C_comf(u)
//! 3. (the caller scores every τ: S(τ), one scorer call for all frames of the iteration)
//! 4. **refit**: J(u) = S(τ) − λa·C_anchor(u) − λc·C_comf(u); keep the top E; refit μ, σ
//!
//! Steps 2–4 repeat K times; then
//!
//! 5. **select**: τ_mean = BM(clamp(μ_K), v0); return the better of τ_mean and τ_base under
//!    S − λc·C_comf, τ_base unchanged when it wins, so the result is never worse than the base.
//!
//! The space the Gaussian lives in (controls, or poses for the ablation) is a `space::Space`; the
//! driver that runs many frames in lockstep, the deadline and the scorer calls is `lockstep.rs`.

use toad_cem::{Cem, CemConfig, IterationStats};
use toad_kin::{Control, Horizon, Pose, Trajectory};
use toad_reward::ranks_above;

use crate::outcome::finite_or_nan;
use crate::space::{self, Dynamics, Regularisers, Scratch, inverse_speeds};
use crate::{Choice, Init, Outcome, Problem, Stop, ToadConfig, ToadError, WarmStart};

/// One frame's search state; its buffers are reused across calls.
#[derive(Debug, Default)]
pub(crate) struct FrameSearch {
    dynamics: Option<Dynamics>,
    /// u_base = BM⁻¹(τ_base, v0).
    base_controls: Vec<Control>,
    /// ε per dimension.
    floor: Vec<f64>,
    /// μ0 and σ0 while they are being computed (Welford's running mean and sum of squares).
    init_mean: Vec<f64>,
    init_std: Vec<f64>,
    /// u_prev = BM⁻¹(τ_prev, v0) of a warm start, and it as a point of the search space (with
    /// a floor the encoding writes and nothing reads).
    warm_controls: Vec<Control>,
    warm_point: Vec<f64>,
    warm_floor: Vec<f64>,
    /// The Gaussian N(μ, diag σ²) and its sampler.
    cem: Option<Cem>,
    /// The anchor, and C_anchor and C_comf of the current population; J of it.
    costs: Regularisers,
    values: Vec<f64>,
    /// τ_mean's controls and speeds.
    mean_controls: Vec<Control>,
    mean_speeds: Vec<f64>,
    scratch: Scratch,
    stats: Vec<IterationStats>,
    evaluations: usize,
}

impl FrameSearch {
    /// Step 1: validates the problem, inverts the proposals, sets the anchor, ε, μ0 and σ0.
    pub fn init(
        &mut self,
        config: &ToadConfig,
        problem: &Problem<'_>,
        seed: u64,
    ) -> Result<Horizon, ToadError> {
        let horizon = problem.validate()?;
        let n = horizon.steps();
        let dynamics = Dynamics::of(problem, horizon);
        self.dynamics = Some(dynamics);
        self.evaluations = 0;
        self.stats.clear();
        // One entry per iteration; beyond a few thousand iterations the vector grows as it goes.
        self.stats.reserve(config.iterations.min(4096));
        self.base_controls.resize(n, Control::default());
        dynamics.invert(
            config.inverse,
            &mut self.scratch.smoothed,
            problem.base().poses(),
            &mut self.base_controls,
        )?;

        let space = space::of(config.space);
        let (m, d) = (config.samples, space.dims_per_step() * n);
        for buffer in [&mut self.costs.anchor, &mut self.floor, &mut self.init_mean] {
            buffer.resize(d, 0.0);
        }
        self.init_std.resize(d, 0.0);
        let costs = &mut self.costs;
        for buffer in [
            &mut costs.anchor_costs,
            &mut costs.comfort_costs,
            &mut self.values,
        ] {
            buffer.resize(m, 0.0);
        }
        self.mean_controls.resize(n, Control::default());
        self.mean_speeds.resize(n, 0.0);
        self.scratch.controls.resize(n, Control::default());
        self.scratch.speeds.resize(n, 0.0);
        space.anchor_and_floor(
            config,
            &self.base_controls,
            problem.base().poses(),
            &mut self.costs.anchor,
            &mut self.floor,
        );

        // The warm start's u_prev, as a point of the space (only the trust-region init uses it).
        let warm = problem
            .previous
            .filter(|_| config.warm_start != WarmStart::Off && config.init == Init::TrustRegion);
        if let Some(previous) = warm {
            self.warm_controls.resize(n, Control::default());
            dynamics.invert(
                config.inverse,
                &mut self.scratch.smoothed,
                previous.poses(),
                &mut self.warm_controls,
            )?;
            self.warm_point.resize(d, 0.0);
            self.warm_floor.resize(d, 0.0);
            space.anchor_and_floor(
                config,
                &self.warm_controls,
                previous.poses(),
                &mut self.warm_point,
                &mut self.warm_floor,
            );
        }
        let (warm_in_spread, warm_as_mean) = match warm {
            Some(_) => config.warm_start.roles(),
            None => (false, false),
        };

        match config.init {
            Init::TrustRegion => {
                // σ0 = max(β·std(U), ε), std over the N proposals (ddof 0) by Welford's update;
                // μ0 = the anchor.
                self.init_mean.fill(0.0);
                self.init_std.fill(0.0);
                let (means, squares) = (&mut self.init_mean, &mut self.init_std);
                let mut count = 0.0;
                let mut welford = |x: &[f64]| {
                    count += 1.0;
                    for ((mean, square), &x) in means.iter_mut().zip(squares.iter_mut()).zip(x) {
                        let delta = x - *mean;
                        *mean += delta / count;
                        *square += delta * (x - *mean);
                    }
                };
                space.each_proposal(config, &dynamics, problem, &mut self.scratch, &mut welford)?;
                if warm_in_spread {
                    welford(&self.warm_point);
                }
                for (std, &floor) in self.init_std.iter_mut().zip(&self.floor) {
                    let spread = (*std / count).max(0.0).sqrt();
                    *std = (config.init_std_scale * spread).max(floor);
                }
                // μ0 = u_base, or u_prev under a warm start that sets the mean.
                let mean = if warm_as_mean {
                    &self.warm_point
                } else {
                    &self.costs.anchor
                };
                self.init_mean.copy_from_slice(mean);
            }
            Init::Normal { std } => {
                self.init_mean.fill(0.0);
                self.init_std.fill(std);
            }
        }

        // The Gaussian, reusing its buffers when the shape is unchanged.
        let reusable = self.cem.as_ref().is_some_and(|c| {
            c.dim() == d && c.config().population == m && c.layout() == space.layout()
        });
        match self.cem.as_mut() {
            Some(cem) if reusable => cem.reset(&self.init_mean, &self.init_std, seed)?,
            _ => {
                let shape = CemConfig {
                    population: m,
                    elites: config.elites,
                    smoothing: config.smoothing,
                };
                let mut cem = Cem::new(shape, &self.init_mean, &self.init_std, seed)?
                    .with_floor(&self.floor)?
                    .with_layout(space.layout());
                if let Some((lower, upper)) = space.bounds(config, d) {
                    cem = cem.with_bounds(&lower, &upper)?;
                }
                self.cem = Some(cem);
            }
        }
        Ok(horizon)
    }

    /// Step 2: M samples ~ N(μ, diag σ²) (clamped to the box by the CEM), decoded into their
    /// poses (this frame's rows of the scorer batch), with C_anchor and C_comf.
    pub fn sample(&mut self, config: &ToadConfig, poses: &mut [Pose]) {
        let dynamics = self.dynamics.as_ref().expect("initialised");
        let cem = self.cem.as_mut().expect("initialised");
        let samples = cem.sample();
        space::of(config.space).evaluate(
            config,
            dynamics,
            samples,
            poses,
            &mut self.costs,
            &mut self.scratch,
        );
        self.evaluations += config.samples;
    }

    /// Step 4: J = S − λa·C_anchor − λc·C_comf of each sample; the CEM keeps the top E and
    /// refits μ and σ (floored at ε).
    pub fn refit(&mut self, config: &ToadConfig, scores: &[f64]) -> Result<(), ToadError> {
        let costs = &self.costs;
        let parts = scores
            .iter()
            .zip(&costs.anchor_costs)
            .zip(&costs.comfort_costs);
        for (j, ((&s, &c_anchor), &c_comf)) in self.values.iter_mut().zip(parts) {
            *j = config.objective.value(s, c_anchor, c_comf);
        }
        let cem = self.cem.as_mut().expect("initialised");
        self.stats.push(cem.refit(&self.values)?);
        Ok(())
    }

    /// BM(clamp(μ)) of the current mean (for a trace; the buffers it uses are rewritten by
    /// [`Self::candidates`]).
    pub fn mean_trajectory(&mut self, config: &ToadConfig) -> Trajectory {
        let dynamics = self.dynamics.as_ref().expect("initialised");
        let mean = self.cem.as_ref().expect("initialised").mean();
        let mut poses = vec![Pose::default(); self.mean_controls.len()];
        space::of(config.space).decode_mean(
            config,
            dynamics,
            mean,
            &mut poses,
            &mut self.mean_controls,
            &mut self.mean_speeds,
        );
        Trajectory::new(poses)
    }

    /// The last refit's J per sample and its elites, best first (for a trace).
    pub fn last_ranking(&self) -> (&[f64], &[usize]) {
        let cem = self.cem.as_ref().expect("initialised");
        (&self.values, cem.elite_indices())
    }

    /// Step 5's candidates, written into `poses`: row 0 τ_mean = BM(clamp(μ_K), v0), row 1 τ_base.
    pub fn candidates(&mut self, config: &ToadConfig, problem: &Problem<'_>, poses: &mut [Pose]) {
        let dynamics = self.dynamics.as_ref().expect("initialised");
        let mean = self.cem.as_ref().expect("initialised").mean();
        let (mean_poses, base_poses) = poses.split_at_mut(self.mean_controls.len());
        space::of(config.space).decode_mean(
            config,
            dynamics,
            mean,
            mean_poses,
            &mut self.mean_controls,
            &mut self.mean_speeds,
        );
        base_poses.copy_from_slice(problem.base().poses());
    }

    /// Step 5: the better of τ_mean (decoded into `mean_poses` by [`Self::candidates`]) and
    /// τ_base under S − λc·C_comf. τ_base whenever the scorer failed or τ_mean is not finite.
    pub fn select(
        &mut self,
        config: &ToadConfig,
        problem: &Problem<'_>,
        mean_poses: &[Pose],
        [mean_score, base_score]: [f64; 2],
        scorer_failed: bool,
    ) -> Outcome {
        let dynamics = self.dynamics.as_ref().expect("initialised");
        let mean_comfort = dynamics.comfort_cost(config, &self.mean_controls, &self.mean_speeds);
        // C_comf(u_base): the base's own controls and the speeds they roll out to.
        let dt = dynamics.model.horizon().dt();
        let base_speeds = &mut self.scratch.speeds[..self.base_controls.len()];
        inverse_speeds(&self.base_controls, dynamics.speed, dt, base_speeds);
        let base_comfort = dynamics.comfort_cost(config, &self.base_controls, base_speeds);
        let mean_value = config.objective.selection_value(mean_score, mean_comfort);
        let base_value = config.objective.selection_value(base_score, base_comfort);
        // A non-finite candidate never leaves the optimiser (none arises within the accepted
        // input ranges; this keeps the guarantee unconditional).
        let mean_finite = mean_poses.iter().all(Pose::is_finite)
            && self.mean_controls.iter().all(Control::is_finite);
        let mean_wins = !scorer_failed && mean_finite && ranks_above(mean_value, base_value);
        let mut outcome = if mean_wins {
            let trajectory = Trajectory::new(mean_poses.to_vec());
            self.record(Outcome::new(
                trajectory,
                self.mean_controls.clone(),
                Choice::Mean,
            ))
        } else {
            self.base(problem)
        };
        outcome.mean_score = finite_or_nan(mean_score);
        outcome.mean_value = mean_value;
        outcome.base_score = finite_or_nan(base_score);
        outcome.base_value = base_value;
        outcome.evaluations += 2;
        outcome
    }

    /// τ_base as it is, unscored, with the search's record: what a call returns when the
    /// deadline leaves no time for step 5.
    pub fn unscored_base(&mut self, problem: &Problem<'_>) -> Outcome {
        let mut outcome = self.base(problem);
        outcome.stop = Stop::DeadlineBeforeSelection;
        outcome
    }

    fn base(&mut self, problem: &Problem<'_>) -> Outcome {
        let base = problem.base().clone();
        self.record(Outcome::new(base, self.base_controls.clone(), Choice::Base))
    }

    /// `outcome` with the search's iteration statistics and evaluation count.
    fn record(&mut self, mut outcome: Outcome) -> Outcome {
        outcome.iterations = std::mem::take(&mut self.stats);
        outcome.evaluations = self.evaluations;
        outcome
    }
}
