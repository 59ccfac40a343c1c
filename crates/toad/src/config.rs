use std::time::Duration;

use serde::{Deserialize, Serialize};
use toad_kin::Control;
use toad_reward::Objective;

use crate::ToadError;

/// How the CEM Gaussian starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Init {
    /// TOAD's warm start: μ0 = u_base, σ0 = max(β·std(U), ε), from the planner's proposals.
    TrustRegion,
    /// The ablation's "normal initialisation": μ0 = 0 and σ0 = `std` in every dimension. The
    /// anchor term still measures deviation from u_base.
    Normal {
        /// σ0 in every dimension (the paper uses 1).
        std: f64,
    },
}

/// What the CEM samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SearchSpace {
    /// Control sequences (a_t, ω_t), rolled out by BM: every sample is smooth and feasible.
    Controls,
    /// Poses (x_t, y_t, θ_t) directly, the ablation's "trajectory space": no rollout, no clamp;
    /// comfort is measured on BM⁻¹ of each sample.
    Poses {
        /// Std floor for x and y (metres).
        std_floor_xy: f64,
        /// Std floor for the heading (radians).
        std_floor_heading: f64,
    },
}

impl SearchSpace {
    /// Pose-space search with the public reference's floors (0.1 m, 0.01 rad).
    pub const POSES: SearchSpace = SearchSpace::Poses {
        std_floor_xy: 0.1,
        std_floor_heading: 0.01,
    };
}

/// How the proposals are mapped to controls (BM⁻¹). [`ToadConfig::default`] uses
/// [`Inverse::DEFAULT`], the smoothed inverse with ρ = 1, chosen by measurement on validation
/// scenes (`cargo xtask inverse`, docs/results/inverse.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Inverse {
    /// The exact inverse of BM (see `toad_kin::KinematicModel`): proposals BM can produce are
    /// reproduced exactly.
    Exact,
    /// Least-squares speeds with a jerk penalty of weight `jerk_weight`
    /// (`KinematicModel::invert_smoothed_into`): for noisy or off-model proposals, whose exact
    /// controls are jerky and whose C_comf is then inflated.
    Smoothed {
        /// ρ ≥ 0 (0 is the exact inverse).
        jerk_weight: f64,
    },
}

impl Inverse {
    /// The default BM⁻¹: least-squares speeds with jerk weight ρ = 1. On validation scenes of
    /// both splits it gave TOAD (K = 5) the same or a better true metric than the exact inverse
    /// for the imitation and the single-trajectory planner, with the noisy oracle and with the
    /// learned scorer as reward (none of those differences was significantly negative):
    /// imitation proposals are noisy, and their exact controls are jerky, which inflates
    /// C_comf(u_base) and centres the trust region on an oscillating control sequence.
    pub const DEFAULT: Inverse = Inverse::Smoothed { jerk_weight: 1.0 };
    /// The BM⁻¹ of [`ToadConfig::fixed_vocabulary`]: smoothed with ρ = 0.3. Vocabulary entries
    /// are centroids whose implied speed rarely matches v0, so their exact controls are the
    /// jerkiest of all (docs/results/inverse.md: mean C_comf(u_base) 3·10⁴ to 8·10⁴). On
    /// validation scenes of both splits ρ = 0.3 was the one weight ahead of the exact inverse
    /// in all four cells (noisy oracle and generalising scorer as reward) at K = 100; at the
    /// preset's K = 20 every weight measured is ahead of it in all four, ρ = 0.3 among them.
    pub const VOCABULARY: Inverse = Inverse::Smoothed { jerk_weight: 0.3 };
}

/// Whether and how the previous frame's solution enters this frame's search (a frame-to-frame
/// warm start, an option no reference has). It needs [`crate::Problem::with_previous`]; without
/// a previous solution, or under [`Init::Normal`], it changes nothing. Whatever the mode, the
/// trust region stays anchored to the planner's current pick (C_anchor measures from u_base) and
/// the result is still never worse than τ_base.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarmStart {
    /// The previous solution is ignored: the paper's search (the default).
    #[default]
    Off,
    /// It joins the proposals in σ0's spread: σ0 = max(β·std(U ∪ {u_prev}), ε).
    Proposal,
    /// It is μ0 (instead of u_base).
    Mean,
    /// Both: μ0 = u_prev, and u_prev in σ0's spread.
    Both,
}

impl WarmStart {
    /// (u_prev joins σ0's spread, u_prev is μ0).
    pub(crate) fn roles(self) -> (bool, bool) {
        match self {
            WarmStart::Off => (false, false),
            WarmStart::Proposal => (true, false),
            WarmStart::Mean => (false, true),
            WarmStart::Both => (true, true),
        }
    }
}

/// Every setting of the optimiser. Defaults are the paper's (§4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ToadConfig {
    /// K, CEM iterations (paper: 5 for on-the-fly planners, 100 for fixed vocabularies).
    pub iterations: usize,
    /// M, samples per iteration (64).
    pub samples: usize,
    /// E, elites per iteration (M/8 = 8).
    pub elites: usize,
    /// β, the initial-std scale on the proposals' spread (0.5).
    pub init_std_scale: f64,
    /// ε, the per-step std floor of (a, ω) (0.1 m/s², 0.025 rad/s).
    pub std_floor: Control,
    /// α, refit smoothing (1.0: the refit replaces the Gaussian).
    pub smoothing: f64,
    /// Samples and the final mean are clamped to this multiple of the comfort limits on a and
    /// ω before the rollout (1.5, as the reference).
    pub clamp_margin: f64,
    /// J's weights and switches: λa = 0.5, λc = 0.05, all terms on.
    pub objective: Objective,
    /// How the Gaussian starts.
    pub init: Init,
    /// What is sampled.
    pub space: SearchSpace,
    /// How proposals (and τ_base) become controls.
    pub inverse: Inverse,
    /// Whether the previous frame's solution ([`crate::Problem::with_previous`]) enters the
    /// search (off: the paper's).
    pub warm_start: WarmStart,
    /// Seed of the sampler; one seed gives bit-identical results.
    pub seed: u64,
    /// The budget of the whole call (search and final selection). An iteration starts only when
    /// it and the final selection are predicted to fit in what is left; when not even the
    /// selection fits, τ_base is returned at once. Still never worse than τ_base.
    pub deadline: Option<Duration>,
    /// The predicted cost of one iteration (sampling, one scorer call for all B×M samples, refit)
    /// before this optimiser has measured one. Without it the first call of an optimiser starts
    /// its first iteration whenever time is left, and may overshoot the deadline by one
    /// iteration; later calls predict from the previous call's measurements.
    pub iteration_estimate: Option<Duration>,
}

impl Default for ToadConfig {
    fn default() -> Self {
        Self {
            iterations: 5,
            samples: 64,
            elites: 8,
            init_std_scale: 0.5,
            std_floor: Control::new(0.1, 0.025),
            smoothing: 1.0,
            clamp_margin: 1.5,
            objective: Objective::default(),
            init: Init::TrustRegion,
            space: SearchSpace::Controls,
            inverse: Inverse::DEFAULT,
            warm_start: WarmStart::Off,
            seed: 0,
            deadline: None,
            iteration_estimate: None,
        }
    }
}

impl ToadConfig {
    /// The most CEM iterations K accepted (the paper's largest setting is 100).
    pub const MAX_ITERATIONS: usize = 1_000_000;
    /// The most samples M per iteration accepted (the paper's largest setting is 128).
    pub const MAX_SAMPLES: usize = 1 << 16;

    /// The setting for fixed-vocabulary planners: K = 20 CEM iterations, with
    /// [`Inverse::VOCABULARY`], the other settings the paper's. The paper uses K = 100 there;
    /// with a learned reward each further iteration climbs the reward's errors, and on the
    /// validation scenes of both splits (`cargo xtask vocabulary-settings`,
    /// docs/results/vocabulary_settings.md) K = 20 gave the vocabulary planner a higher true
    /// metric than K = 100 on both splits, while K = 5 and a stronger anchor (λa = 2 or 8) were
    /// about level with it on the navhard-like split and behind it on the navtest-like one; it
    /// also costs a fifth of K = 100's time.
    pub fn fixed_vocabulary() -> Self {
        Self {
            iterations: 20,
            inverse: Inverse::VOCABULARY,
            ..Self::default()
        }
    }

    /// Checks every value; the error names the field and what it must be.
    pub fn validate(&self) -> Result<(), ToadError> {
        let bad = |name: &'static str, value: f64, expected: &'static str| {
            Err(ToadError::BadConfig {
                name,
                value,
                expected,
            })
        };
        if !(1..=Self::MAX_ITERATIONS).contains(&self.iterations) {
            return bad(
                "iterations",
                self.iterations as f64,
                "in 1 ..= 1 000 000 (ToadConfig::MAX_ITERATIONS)",
            );
        }
        if !(1..=Self::MAX_SAMPLES).contains(&self.samples) {
            return bad(
                "samples",
                self.samples as f64,
                "in 1 ..= 65 536 (ToadConfig::MAX_SAMPLES)",
            );
        }
        if self.elites == 0 {
            return bad("elites", 0.0, "at least 1");
        }
        if self.elites > self.samples {
            return Err(ToadError::TooManyElites {
                elites: self.elites,
                samples: self.samples,
            });
        }
        let positive_or_zero = [
            ("init_std_scale", self.init_std_scale),
            ("std_floor.accel", self.std_floor.accel),
            ("std_floor.yaw_rate", self.std_floor.yaw_rate),
        ];
        for (name, v) in positive_or_zero {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v, "finite and >= 0");
            }
        }
        if !(self.smoothing > 0.0 && self.smoothing <= 1.0) {
            return bad("smoothing", self.smoothing, "in (0, 1]");
        }
        if !(self.clamp_margin.is_finite() && self.clamp_margin > 0.0) {
            return bad("clamp_margin", self.clamp_margin, "finite and > 0");
        }
        if let Init::Normal { std } = self.init
            && !(std.is_finite() && std > 0.0)
        {
            return bad("init.normal.std", std, "finite and > 0");
        }
        if let Inverse::Smoothed { jerk_weight } = self.inverse
            && !(jerk_weight.is_finite() && jerk_weight >= 0.0)
        {
            return bad(
                "inverse.smoothed.jerk_weight",
                jerk_weight,
                "finite and >= 0",
            );
        }
        if let SearchSpace::Poses {
            std_floor_xy,
            std_floor_heading,
        } = self.space
        {
            for (name, v) in [
                ("space.poses.std_floor_xy", std_floor_xy),
                ("space.poses.std_floor_heading", std_floor_heading),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return bad(name, v, "finite and >= 0");
                }
            }
        }
        self.objective.validate()?;
        self.objective.limits.validate()?;
        Ok(())
    }
}
