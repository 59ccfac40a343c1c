//! A synthetic NAVSIM-style driving benchmark: seeded scenes, NAVSIM's LQR + bicycle simulation
//! and PDMS / EPDMS scoring, base planners, an oracle scorer and dataset export.
//!
//! Everything follows NAVSIM's definitions (see `docs/benchmark.md` for each metric and every
//! departure). Scenes are in the ego rear-axle frame at t = 0, and trajectories are NAVSIM's
//! 8 poses at 0.5 s in that frame.
//!
//! # Entry points
//!
//! ```
//! use toad_sim::{Benchmark, MetricKind, PdmClosed, Planner, Split};
//!
//! let bench = Benchmark::new(Split::Navtest, 3, 42);
//! for scene in bench.scenes() {
//!     let scene = scene?;
//!     let plan = PdmClosed { metric: MetricKind::Pdms }.plan(&scene)?;
//!     let m = toad_sim::score(&scene, plan.base_trajectory())?;
//!     assert!((0.0..=1.0).contains(&m.pdms()) && (0.0..=1.0).contains(&m.epdms()));
//! }
//! # Ok::<(), toad_sim::SimError>(())
//! ```
//!
//! * [`Benchmark`]: `n` scenes of a split from a seed (or a fixed train / val / test subset);
//!   [`Benchmark::scene_pair`] adds the previous frame (0.5 s earlier) for EC.
//! * [`score`] (= [`Scene::score`]): the [`Metrics`] of one trajectory, with `.pdms()`,
//!   `.epdms()` and every sub-metric as a field; [`Scene::score_with_simulation`] also returns
//!   the 41 simulated states, and [`two_frame_comfort`] sets EC from two consecutive frames.
//! * [`Planner`]s ([`PdmClosed`], [`VocabularyPlanner`], [`ImitationPlanner`],
//!   [`SingleTrajectoryPlanner`]) return [`Proposals`] (trajectories and the base index); the
//!   [`Ranker`] they pick with is a parameter ([`OracleScorer`], or any [`toad_reward::Scorer`]
//!   through [`SceneRanker`] / [`TokenRanker`]).
//! * Agents replay their future ([`Reaction::Replay`]) or, when marked [`Reaction::Idm`],
//!   are re-simulated by IDM against each scored ego simulation ([`Scene::agent_futures`] shows
//!   the futures scoring uses); NAVSIM's at-fault rules apply to either.
//! * [`Observation`]: perception without the future, as fixed-size tokens (layout version
//!   [`OBSERVATION_LAYOUT_VERSION`] = 2, `[TOKENS, TOKEN_DIM]` = `[199, 16]`: ego status, agents
//!   with a tracker's yaw rate and acceleration, lane-centreline segments, the outline of the
//!   drivable area ([`Map::drivable_boundary`]) and the route; [`token_types`] gives each row's
//!   type); [`export_dataset`] writes (tokens, trajectories, sub-score targets) as safetensors
//!   with the layout in its metadata.
//! * Nine scenario [`Family`]s, urban (10–22.2 m/s) and highway (25–33.3 m/s, [`Family::Highway`],
//!   [`Family::HighwayMerge`]), in both splits.

// Numeric kernels index several arrays with one counter; iterators would obscure them.
#![allow(clippy::needless_range_loop)]

mod boundary;
mod comfort;
mod error;
mod export;
mod generate;
mod geometry;
mod idm;
mod linalg;
mod metrics;
mod observation;
mod planners;
mod reactive;
mod render;
mod scene;
mod sg;
mod sim;

use rayon::prelude::*;

pub use boundary::BOUNDARY_STEP;
pub use comfort::{ComfortChecks, ComfortInput, comfort_checks, extended_comfort, is_comfortable};
pub use error::SimError;
pub use export::{
    DatasetConfig, PerturbationBases, SceneRows, TARGET_COLUMNS, export_dataset, write_dataset,
};
pub use generate::{generate_scene, generate_scene_pair, scene_seed};
pub use geometry::{
    Aabb, MAX_COORD, MAX_HEADING, MAX_RATE, MAX_SPEED, OrientedBox, Polygon, Polyline, Projection,
    Vec2, convex_intersect, point_in_ring, point_segment_distance, rings_intersect,
    segment_intersects_convex, segments_intersect,
};
pub use idm::{IdmParams, Obstacle, idm_rollout};
pub use metrics::{MetricKind, Metrics, two_frame_comfort};
pub use observation::{
    AGENT_ROW, BOUNDARY_ROW, BOUNDARY_TOKENS, LANE_ROW, LANE_TOKENS, MAP_RANGE, MAX_AGENTS,
    OBSERVATION_LAYOUT, OBSERVATION_LAYOUT_VERSION, Observation, PerceivedAgent, PerceptionNoise,
    ROUTE_ROW, ROUTE_TOKENS, TOKEN_DIM, TOKENS, token_types,
};
pub use planners::{
    ImitationFlaws, ImitationPlanner, OracleScorer, PdmClosed, Planner, Proposals, Ranker,
    SceneRanker, SingleTrajectoryPlanner, TokenRanker, VOCABULARY_MAX_SPEED, Vocabulary,
    VocabularyPlanner, imitation_proposals,
};
pub use render::render_svg;
pub use scene::{
    AGENT_PAST_STEPS, AGENT_STEPS, Agent, AgentClass, AgentState, Area, AreaKind, Command,
    EgoHistoryState, EgoState, Family, HISTORY_STEPS, IdmReaction, Lane, LaneKind, Map, Reaction,
    SCENE_DT, SCENE_FORMAT_VERSION, Scene, SceneId, Split, Subset, TRAJ_DT, TRAJ_POSES,
};
pub use sg::SavGol;
pub use sim::{
    EgoSimState, SIM_DT, SIM_STATES, Simulation, VehicleParams, initial_state, simulate,
};

/// A reproducible sequence of scenes of one split.
///
/// Scene i has family `Family::ALL[i % 9]` (so every family is equally represented) and is
/// generated from `scene_seed(seed, i)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Benchmark {
    /// The split.
    pub split: Split,
    /// Number of scenes.
    pub n_scenes: usize,
    /// Base seed.
    pub seed: u64,
}

impl Benchmark {
    /// `n_scenes` scenes of `split` from `seed`.
    pub fn new(split: Split, n_scenes: usize, seed: u64) -> Self {
        Self {
            split,
            n_scenes,
            seed,
        }
    }

    /// The fixed train / val / test subset of `split` (its seed is [`Subset::base_seed`]).
    pub fn subset(split: Split, subset: Subset, n_scenes: usize) -> Self {
        Self::new(split, n_scenes, subset.base_seed(split))
    }

    /// Scene `index` (any index works; the sequence is infinite, `n_scenes` bounds iteration).
    pub fn scene(&self, index: usize) -> Result<Scene, SimError> {
        let family = Family::ALL[index % Family::ALL.len()];
        generate_scene(
            self.split,
            index as u64,
            scene_seed(self.seed, index as u64),
            Some(family),
        )
    }

    /// Scene `index` and its previous frame (0.5 s earlier, in its own ego frame), as
    /// `(previous, current)`, for EC (see [`generate_scene_pair`] and [`two_frame_comfort`]).
    pub fn scene_pair(&self, index: usize) -> Result<(Scene, Scene), SimError> {
        let family = Family::ALL[index % Family::ALL.len()];
        generate_scene_pair(
            self.split,
            index as u64,
            scene_seed(self.seed, index as u64),
            Some(family),
        )
    }

    /// The scenes, one after another.
    pub fn scenes(&self) -> impl Iterator<Item = Result<Scene, SimError>> + '_ {
        (0..self.n_scenes).map(|i| self.scene(i))
    }

    /// All scenes, generated in parallel (rayon), in order.
    pub fn generate_all(&self) -> Result<Vec<Scene>, SimError> {
        (0..self.n_scenes)
            .into_par_iter()
            .map(|i| self.scene(i))
            .collect()
    }
}

/// The metrics of `trajectory` (8 poses at 0.5 s, ego frame) on `scene`; same as
/// [`Scene::score`]. A trajectory of the wrong length or with NaN is an error (the
/// [`OracleScorer`] turns it into a score of 0).
pub fn score(scene: &Scene, trajectory: &toad_kin::Trajectory) -> Result<Metrics, SimError> {
    scene.score(trajectory)
}
