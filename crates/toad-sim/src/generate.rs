//! Deterministic scene generation: road builder, scenario families, splits.
//!
//! The entry points and the time axis of a drawn world live here; `road.rs` is the road
//! builder and the draw context every family uses, `urban.rs` and `highway.rs` the scenario
//! families, `world.rs` draws a world and sees it from the current (or the previous) frame, and
//! `benchmark.rs` is [`Benchmark`], a seeded sequence of scenes.

use crate::scene::AGENT_PAST_STEPS;

mod benchmark;
mod episode;
mod highway;
mod road;
mod urban;
mod world;

pub use benchmark::Benchmark;
pub use episode::{EPISODE_SECONDS, EPISODE_T0, Episode, EpisodeState, Episodes, generate_episode};
pub use world::EgoFrame;
pub use world::{generate_scene, generate_scene_pair};

/// Steps between the previous frame and the current one (0.5 s).
const PREV_STEPS: usize = 5;
/// Index of t = 0 (the current frame) in a world agent's states: the world starts 1.0 s
/// earlier, 0.5 s for the previous frame plus the 0.5 s past that frame's agents carry.
const WORLD_T0: usize = AGENT_PAST_STEPS + PREV_STEPS;

/// Scene i of a sequence with base seed `base` is generated from `scene_seed(base, i)`.
pub fn scene_seed(base: u64, index: u64) -> u64 {
    let mut z = base ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
