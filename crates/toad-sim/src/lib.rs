//! A synthetic NAVSIM-style driving benchmark: seeded scenes, NAVSIM's LQR + bicycle simulation
//! and PDMS / EPDMS scoring, base planners, an oracle scorer, dataset export, and closed-loop
//! episodes scored like HUGSIM.
//!
//! Everything follows NAVSIM's definitions (see `docs/benchmark.md` for each metric and every
//! departure). Scenes are in the ego rear-axle frame at t = 0, and trajectories are NAVSIM's
//! 8 poses at 0.5 s in that frame.
//!
//! # Entry points
//!
//! ```
//! use toad_sim::{Benchmark, MetricKind, PdmClosed, Planner, SceneEval, Split};
//!
//! let bench = Benchmark::new(Split::Navtest, 3, 42);
//! for scene in bench.scenes() {
//!     let scene = SceneEval::new(scene?)?;
//!     let plan = PdmClosed { metric: MetricKind::Pdms }.plan(&scene)?;
//!     let m = scene.score(plan.base_trajectory())?;
//!     assert!((0.0..=1.0).contains(&m.pdms()) && (0.0..=1.0).contains(&m.epdms()));
//! }
//! # Ok::<(), toad_sim::SimError>(())
//! ```
//!
//! # Modules
//!
//! Data flows one way: [`generate`] draws [`scene::Scene`]s (plain, validated data); a
//! [`SceneEval`] holds one scene with its per-scene caches, scores trajectories ([`metrics`])
//! and perceives the scene ([`observation`]); [`planners`] plan on it; [`export`] writes
//! datasets and pictures.
//!
//! * [`generate`]: [`Benchmark`] (`n` scenes of a split from a seed, or a fixed train / val /
//!   test subset; [`Benchmark::scene_pair`] adds the previous frame, 0.5 s earlier, for EC).
//! * [`scene`]: the scene model (ego, map, agents with their futures, route, expert), its
//!   validation and binary format. Agents replay their future ([`scene::Reaction::Replay`]) or,
//!   when marked [`scene::Reaction::Idm`], are re-simulated by IDM against each scored ego
//!   simulation ([`SceneEval::agent_futures`] shows the futures scoring uses). Nine scenario
//!   [`scene::Family`]s, urban (10–22.2 m/s) and highway (25–33.3 m/s), in both splits.
//! * [`metrics`]: [`SceneEval::score`] gives the [`Metrics`] of one trajectory, with `.pdms()`,
//!   `.epdms()` and every sub-metric as a field; [`SceneEval::score_with_simulation`] also
//!   returns the 41 simulated states ([`sim`]), and [`metrics::two_frame_comfort`] sets EC from
//!   two consecutive frames.
//! * [`planners`]: [`Planner`]s ([`PdmClosed`], [`VocabularyPlanner`], [`ImitationPlanner`],
//!   [`planners::SingleTrajectoryPlanner`]) return [`Proposals`] (trajectories and the base
//!   index); the [`Ranker`] they pick with is a parameter ([`OracleScorer`], or any
//!   [`toad_reward::Scorer`] through [`planners::SceneRanker`] / [`planners::TokenRanker`]).
//! * [`observation`]: perception without the future, as fixed-size tokens (layout version
//!   [`observation::OBSERVATION_LAYOUT_VERSION`] = 2, `[TOKENS, TOKEN_DIM]` = `[199, 16]`: ego
//!   status, agents with a tracker's yaw rate and acceleration, lane-centreline segments, the
//!   outline of the drivable area ([`scene::Map::drivable_boundary`]) and the route;
//!   [`observation::token_types`] gives each row's type).
//! * [`closed_loop`]: [`closed_loop::run_episode`] drives an [`Episode`] (a scene's world run
//!   for 15–30 s, [`Episodes`] like [`Benchmark`]) with a [`closed_loop::Driver`]: every 0.5 s
//!   the driver plans on the scene the ego is in, the ego executes 0.5 s through the tracker and
//!   bicycle model, the reactive agents answer; [`closed_loop::hugsim`] gives HUGSIM's NC, DAC,
//!   TTC, COM, route completion and HD-Score.
//!
//! ```
//! use toad_sim::closed_loop::{PlannerDriver, run_episode};
//! use toad_sim::{Episodes, MetricKind, PdmClosed, Split, Subset};
//!
//! let episode = Episodes::subset(Split::Navtest, Subset::Val, 1, 15.0).episode(0)?;
//! let run = run_episode(&episode, &mut PlannerDriver(PdmClosed { metric: MetricKind::Pdms }))?;
//! assert_eq!(run.frames.len(), 30); // a plan every 0.5 s
//! assert!((0.0..=1.0).contains(&run.metrics.hd_score()));
//! # Ok::<(), toad_sim::SimError>(())
//! ```
//! * [`export`]: [`export::export_dataset`] writes (tokens, trajectories, sub-score targets) as
//!   safetensors with the layout in its metadata; [`export::render_svg`] draws a scene.
//! * [`geometry`]: points, boxes, polygons and polylines, and the coordinate bounds scenes obey.

// Numeric kernels index several arrays with one counter; iterators would obscure them.
#![allow(clippy::needless_range_loop)]

// Layering, lowest first (each module imports only those before it; xtask's tidy test checks it):
// error, geometry (ring, polygon, index, polyline), linalg, savgol, comfort_checks, sim, scene, boundary, idm,
// reactive, evaluation, reference, observation, scene_eval, planners, generate (road, urban,
// highway, world, benchmark, episode), closed_loop (hugsim), render, export. A parenthesised list is the module's submodules,
// in their own order; they reach their parent and siblings through `super::`.
mod boundary;
pub mod closed_loop;
mod comfort_checks;
mod error;
mod evaluation;
#[cfg(test)]
mod exactness;
pub mod export;
pub mod generate;
pub mod geometry;
mod idm;
mod linalg;
pub mod observation;
pub mod planners;
mod reactive;
mod reference;
mod render;
mod savgol;
pub mod scene;
mod scene_eval;
pub mod sim;

/// Scoring: [`SceneEval`] (a scene with its per-scene caches), the [`Metrics`] it gives, and the
/// comfort checks behind C, HC and EC.
pub mod metrics {
    pub use crate::comfort_checks::{
        ComfortChecks, ComfortInput, comfort_checks, extended_comfort, is_comfortable,
    };
    pub use crate::evaluation::{MetricKind, Metrics, two_frame_comfort};
    pub use crate::savgol::SavGol;
    pub use crate::scene_eval::SceneEval;
}

pub use error::SimError;
pub use generate::{Benchmark, Episode, Episodes};
pub use metrics::{MetricKind, Metrics, SceneEval};
pub use observation::{AgentMotion, OBSERVATION_LAYOUT, Observation, TOKEN_DIM, TOKENS};
pub use planners::{
    ImitationFlaws, ImitationPlanner, OracleScorer, PdmClosed, Planner, Proposals, Ranker,
    Vocabulary, VocabularyPlanner,
};
pub use scene::{Family, Scene, Split, Subset};
