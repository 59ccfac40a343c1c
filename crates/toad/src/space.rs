//! Where the CEM's Gaussian lives: control sequences (the paper's TOAD) or poses (Tab. 3's
//! "traj. space" ablation). The search in `search.rs` is written once against [`Space`]; each
//! space says what its anchor and floor are, how a sample becomes a trajectory, and what the
//! regularisers C_anchor and C_comf are there.

use toad_cem::Layout;
use toad_kin::{Control, Horizon, KinematicModel, Pose, SmoothedInverse};
use toad_reward::mean_squared_deviation;

use crate::population_pass::{self as population, Isa};
use crate::{Inverse, Problem, SearchSpace, ToadConfig, ToadError};

/// A frame's dynamics: BM's horizon, v0 and the control executed just before t = 0.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dynamics {
    pub model: KinematicModel,
    pub speed: f64,
    pub last_control: Control,
}

impl Dynamics {
    /// The dynamics of a validated `problem` on its `horizon`.
    pub fn of(problem: &Problem<'_>, horizon: Horizon) -> Self {
        Self {
            model: KinematicModel::new(horizon),
            speed: problem.speed,
            last_control: problem.last_control,
        }
    }

    /// BM⁻¹(τ, v0) with the configured inverse, into `controls`. The smoothed one's normal
    /// matrix depends on the horizon and ρ only: `smoothed` factorises it on first use and keeps
    /// it across trajectories and calls.
    pub fn invert(
        &self,
        inverse: Inverse,
        smoothed: &mut SmoothedInverse,
        poses: &[Pose],
        controls: &mut [Control],
    ) -> Result<(), ToadError> {
        match inverse {
            Inverse::Exact => self.model.invert_trusted(poses, self.speed, controls),
            Inverse::Smoothed { jerk_weight } => {
                smoothed.prepare(&self.model, jerk_weight)?;
                smoothed.invert_into(
                    &self.model,
                    poses,
                    self.speed,
                    self.last_control.accel,
                    controls,
                )?
            }
        }
        Ok(())
    }

    /// C_comf of `controls` ending each step at `speeds`.
    pub fn comfort_cost(&self, config: &ToadConfig, controls: &[Control], speeds: &[f64]) -> f64 {
        config.objective.comfort_cost_of(
            controls,
            speeds,
            self.speed,
            self.last_control,
            self.model.horizon().dt(),
        )
    }
}

/// Per-frame scratch a space may use; sized by the search, reused across calls.
#[derive(Debug, Default)]
pub(crate) struct Scratch {
    /// One row of controls per sample (M × n_p), or per proposal at the init.
    pub controls: Vec<Control>,
    /// End-of-step speeds, like `controls`.
    pub speeds: Vec<f64>,
    /// One search-space point (d values).
    pub point: Vec<f64>,
    /// The smoothed BM⁻¹ with its normal matrix factorised once per (horizon, ρ).
    pub smoothed: SmoothedInverse,
}

/// The regularisers: the anchor they measure against, and their values for one population.
#[derive(Debug, Default)]
pub(crate) struct Regularisers {
    /// The trust region's centre in the search space (u_base, or τ_base's poses).
    pub anchor: Vec<f64>,
    /// C_anchor per sample (M), the mean squared deviation from the anchor.
    pub anchor_costs: Vec<f64>,
    /// C_comf per sample (M), the comfort-limit violations of the sample's controls.
    pub comfort_costs: Vec<f64>,
}

/// A search space: the parametrisation the Gaussian samples.
pub(crate) trait Space: Sync {
    /// Dimensions per step (d = this × n_p).
    fn dims_per_step(&self) -> usize;

    /// How the CEM stores its samples.
    fn layout(&self) -> Layout;

    /// The anchor of the trust region and the floor ε, per dimension.
    fn anchor_and_floor(
        &self,
        config: &ToadConfig,
        base_controls: &[Control],
        base_poses: &[Pose],
        anchor: &mut [f64],
        floor: &mut [f64],
    );

    /// Calls `push` with every proposal as a point of this space, in proposal order.
    fn each_proposal(
        &self,
        config: &ToadConfig,
        dynamics: &Dynamics,
        problem: &Problem<'_>,
        scratch: &mut Scratch,
        push: &mut dyn FnMut(&[f64]),
    ) -> Result<(), ToadError>;

    /// The box samples are clamped into, if the space has one.
    fn bounds(&self, config: &ToadConfig, d: usize) -> Option<(Vec<f64>, Vec<f64>)>;

    /// Decodes every sample of the population into its trajectory's poses (M × n_p rows of
    /// `poses`) and computes the regularisers.
    fn evaluate(
        &self,
        config: &ToadConfig,
        dynamics: &Dynamics,
        samples: &[f64],
        poses: &mut [Pose],
        costs: &mut Regularisers,
        scratch: &mut Scratch,
    );

    /// τ_mean from μ_K: its poses, controls and end-of-step speeds.
    fn decode_mean(
        &self,
        config: &ToadConfig,
        dynamics: &Dynamics,
        mean: &[f64],
        poses: &mut [Pose],
        controls: &mut [Control],
        speeds: &mut [f64],
    );
}

/// The space a configuration searches.
pub(crate) fn of(space: SearchSpace) -> &'static dyn Space {
    match space {
        SearchSpace::Controls => &ControlSpace,
        SearchSpace::Poses { .. } => &PoseSpace,
    }
}

/// `u` clamped into the control box (the comfort limits × the clamp margin).
pub(crate) fn clamp_control(config: &ToadConfig, u: Control) -> Control {
    let (lo, hi) = config.objective.limits.control_box(config.clamp_margin);
    Control::new(
        u.accel.clamp(lo.accel, hi.accel),
        u.yaw_rate.clamp(lo.yaw_rate, hi.yaw_rate),
    )
}

/// The paper's space: u = (a_1, ω_1, …, a_n, ω_n), τ = BM(u, v0). Every sample is smooth and
/// feasible; the CEM clamps samples into the control box.
struct ControlSpace;

impl Space for ControlSpace {
    fn dims_per_step(&self) -> usize {
        2
    }

    fn layout(&self) -> Layout {
        // Column-major: one contiguous slice per dimension, for the population pass.
        Layout::ColumnMajor
    }

    fn anchor_and_floor(
        &self,
        config: &ToadConfig,
        base_controls: &[Control],
        _: &[Pose],
        anchor: &mut [f64],
        floor: &mut [f64],
    ) {
        for (k, u) in base_controls.iter().enumerate() {
            anchor[2 * k..2 * k + 2].copy_from_slice(&[u.accel, u.yaw_rate]);
            floor[2 * k..2 * k + 2]
                .copy_from_slice(&[config.std_floor.accel, config.std_floor.yaw_rate]);
        }
    }

    fn each_proposal(
        &self,
        config: &ToadConfig,
        dynamics: &Dynamics,
        problem: &Problem<'_>,
        scratch: &mut Scratch,
        push: &mut dyn FnMut(&[f64]),
    ) -> Result<(), ToadError> {
        let n = dynamics.model.horizon().steps();
        let count = problem.proposals.len();
        scratch
            .controls
            .resize(count.max(1) * n, Control::default());
        scratch.point.resize(2 * n, 0.0);
        if config.inverse == Inverse::Exact {
            // All N inverses at once, lanes in lockstep (bit-identical to one by one).
            population::invert(
                Isa::detect(),
                &dynamics.model,
                problem.proposals,
                dynamics.speed,
                &mut scratch.controls[..count * n],
            );
        } else {
            for (t, controls) in problem.proposals.iter().zip(scratch.controls.chunks_mut(n)) {
                dynamics.invert(config.inverse, &mut scratch.smoothed, t.poses(), controls)?;
            }
        }
        for controls in scratch.controls[..count * n].chunks_exact(n) {
            flatten_controls(controls, &mut scratch.point);
            push(&scratch.point);
        }
        Ok(())
    }

    fn bounds(&self, config: &ToadConfig, d: usize) -> Option<(Vec<f64>, Vec<f64>)> {
        let (lo, hi) = config.objective.limits.control_box(config.clamp_margin);
        let per_dim = |a: f64, w: f64| (0..d).map(|j| if j % 2 == 0 { a } else { w }).collect();
        Some((
            per_dim(lo.accel, lo.yaw_rate),
            per_dim(hi.accel, hi.yaw_rate),
        ))
    }

    fn evaluate(
        &self,
        config: &ToadConfig,
        dynamics: &Dynamics,
        samples: &[f64],
        poses: &mut [Pose],
        costs: &mut Regularisers,
        _: &mut Scratch,
    ) {
        // BM, C_comf and C_anchor in one pass over all M samples, lanes in lockstep
        // (bit-identical to one sample at a time).
        let pass = population::Pass {
            model: dynamics.model,
            speed: dynamics.speed,
            last_control: dynamics.last_control,
            objective: &config.objective,
            anchor: &costs.anchor,
        };
        population::evaluate(
            Isa::detect(),
            &pass,
            samples,
            poses,
            &mut costs.anchor_costs,
            &mut costs.comfort_costs,
        );
    }

    fn decode_mean(
        &self,
        config: &ToadConfig,
        dynamics: &Dynamics,
        mean: &[f64],
        poses: &mut [Pose],
        controls: &mut [Control],
        speeds: &mut [f64],
    ) {
        // The refit mean may leave the box; clamp(μ_K) as the samples were clamped.
        for (u, pair) in controls.iter_mut().zip(mean.chunks_exact(2)) {
            *u = clamp_control(config, Control::new(pair[0], pair[1]));
        }
        dynamics
            .model
            .rollout_trusted(controls, dynamics.speed, poses, speeds);
    }
}

/// Tab. 3's "traj. space": the poses (x, y, θ) are sampled directly, with no rollout and no
/// clamp; C_comf is measured on BM⁻¹ of each sample.
struct PoseSpace;

impl Space for PoseSpace {
    fn dims_per_step(&self) -> usize {
        3
    }

    fn layout(&self) -> Layout {
        Layout::RowMajor
    }

    fn anchor_and_floor(
        &self,
        config: &ToadConfig,
        _: &[Control],
        base_poses: &[Pose],
        anchor: &mut [f64],
        floor: &mut [f64],
    ) {
        let SearchSpace::Poses {
            std_floor_xy,
            std_floor_heading,
        } = config.space
        else {
            unreachable!("the pose space serves SearchSpace::Poses only")
        };
        for (k, p) in base_poses.iter().enumerate() {
            anchor[3 * k..3 * k + 3].copy_from_slice(&[p.x, p.y, p.heading]);
            floor[3 * k..3 * k + 3].copy_from_slice(&[
                std_floor_xy,
                std_floor_xy,
                std_floor_heading,
            ]);
        }
    }

    fn each_proposal(
        &self,
        _: &ToadConfig,
        dynamics: &Dynamics,
        problem: &Problem<'_>,
        scratch: &mut Scratch,
        push: &mut dyn FnMut(&[f64]),
    ) -> Result<(), ToadError> {
        scratch
            .point
            .resize(3 * dynamics.model.horizon().steps(), 0.0);
        for t in problem.proposals {
            for (triple, p) in scratch.point.chunks_exact_mut(3).zip(t.poses()) {
                triple.copy_from_slice(&[p.x, p.y, p.heading]);
            }
            push(&scratch.point);
        }
        Ok(())
    }

    fn bounds(&self, _: &ToadConfig, _: usize) -> Option<(Vec<f64>, Vec<f64>)> {
        None
    }

    fn evaluate(
        &self,
        config: &ToadConfig,
        dynamics: &Dynamics,
        samples: &[f64],
        poses: &mut [Pose],
        costs: &mut Regularisers,
        scratch: &mut Scratch,
    ) {
        let n = dynamics.model.horizon().steps();
        let rows = poses.chunks_exact_mut(n).zip(samples.chunks_exact(3 * n));
        let per_sample = costs.anchor_costs.iter_mut().zip(&mut costs.comfort_costs);
        let controls = &mut scratch.controls[..n];
        let speeds = &mut scratch.speeds[..n];
        for ((poses, x), (c_anchor, c_comf)) in rows.zip(per_sample) {
            self.decode_mean(config, dynamics, x, poses, controls, speeds);
            *c_comf = dynamics.comfort_cost(config, controls, speeds);
            *c_anchor = mean_squared_deviation(x, &costs.anchor);
        }
    }

    fn decode_mean(
        &self,
        _: &ToadConfig,
        dynamics: &Dynamics,
        x: &[f64],
        poses: &mut [Pose],
        controls: &mut [Control],
        speeds: &mut [f64],
    ) {
        for (p, triple) in poses.iter_mut().zip(x.chunks_exact(3)) {
            *p = Pose::new(triple[0], triple[1], triple[2]);
        }
        dynamics
            .model
            .invert_trusted(poses, dynamics.speed, controls);
        inverse_speeds(
            controls,
            dynamics.speed,
            dynamics.model.horizon().dt(),
            speeds,
        );
    }
}

/// `[a_1, ω_1, a_2, ω_2, …]` from controls.
fn flatten_controls(controls: &[Control], point: &mut [f64]) {
    for (pair, u) in point.chunks_exact_mut(2).zip(controls) {
        pair.copy_from_slice(&[u.accel, u.yaw_rate]);
    }
}

/// The end-of-step speeds of controls that came from BM⁻¹: the inverse keeps
/// v_k = v_{k−1} + a_k·dt ≥ 0, so they follow by summation (no rollout needed).
pub(crate) fn inverse_speeds(controls: &[Control], speed: f64, dt: f64, speeds: &mut [f64]) {
    let mut v = speed;
    for (s, u) in speeds.iter_mut().zip(controls) {
        v = (v + u.accel * dt).max(0.0);
        *s = v;
    }
}
