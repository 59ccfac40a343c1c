//! Episodes for the closed loop: a world drawn like a scene's but lasting 15–30 s, and the
//! scene it shows the ego at any 0.1 s step of a run.
//!
//! An episode is the world of the benchmark scene with the same seed (the same map, traffic
//! and scripts, t = 0 is that scene), with every road extended and every agent's script run for
//! the episode's duration plus the 5 s a frame's scoring looks ahead. Moving vehicles and
//! cyclists are IDM-reactive (they follow the path of their script, lane changes included, and
//! brake behind the ego and each other); pedestrians, static objects and parked cars replay.

use toad_kin::{Pose, Trajectory};

use super::road::SCENE_FORWARD;
use super::world::{EgoFrame, Horizon, World, accepted_world, ego_lane};
use super::{WORLD_T0, scene_seed};
use crate::SimError;
use crate::evaluation::ScoringCache;
use crate::geometry::{Polyline, Vec2};
use crate::reactive::ReactivePath;
use crate::reference::Expert;
use crate::scene::{
    AGENT_PAST_STEPS, AGENT_STEPS, Agent, AgentClass, AgentState, Command, EgoHistoryState,
    EgoState, Family, HISTORY_STEPS, IdmReaction, Map, Reaction, SCENE_DT, Scene, SceneId, Split,
    Subset, TRAJ_POSES,
};
use crate::scene_eval::SceneEval;
use crate::sim::{EgoSimState, VehicleParams};

/// Index of t = 0 in an episode agent's states (they start 0.5 s earlier, the past a frame's
/// agents carry).
pub const EPISODE_T0: usize = AGENT_PAST_STEPS;
/// The shortest and the longest episode (s).
pub const EPISODE_SECONDS: (f64, f64) = (15.0, 30.0);
/// Fastest an episode's ego or traffic is expected to drive (m/s): the roads are extended by
/// this × the duration (the top highway limit, 33.3 m/s, plus 5 %).
const TOP_SPEED: f64 = 35.0;
/// Route completion is measured against this fraction of the start lane's speed limit held for
/// the whole episode (a careful human's pace; see docs/benchmark.md).
const GOAL_SPEED_FRACTION: f64 = 0.7;

/// A closed-loop episode: map, route and agents for its whole duration, in the frame of the
/// ego at t = 0.
#[derive(Debug, Clone)]
pub struct Episode {
    /// Split, index and seed (the seed of the benchmark scene it extends).
    pub id: SceneId,
    /// Scenario family.
    pub family: Family,
    /// The ego vehicle.
    pub vehicle: VehicleParams,
    /// The map (every road extended past its end by the duration at 35 m/s).
    pub map: Map,
    /// The route centreline.
    pub route: Polyline,
    /// The driving command.
    pub command: Command,
    /// Agents: `states` every 0.1 s from t = −0.5 s ([`EPISODE_T0`] is t = 0) to the
    /// duration plus 5 s; `past` empty. Reactive ones ([`Reaction::Idm`]) hold their script,
    /// which the run follows until something makes them brake.
    pub agents: Vec<Agent>,
    /// The ego every 0.1 s up to t = 0 ([`HISTORY_STEPS`] states).
    pub ego_history: Vec<EgoHistoryState>,
    /// Front-wheel steering angle at t = 0 (rad).
    pub steering: f64,
    /// Perception-noise scale of the split.
    pub perception_noise: f64,
    /// Duration in 0.1 s steps.
    pub steps: usize,
    /// Arc length along the route, from the ego's start, that counts as a complete route.
    pub route_goal: f64,
}

/// A reproducible sequence of episodes of one split, like [`super::Benchmark`]'s scenes:
/// episode i has family `Family::ALL[i % 9]`, seed `scene_seed(seed, i)`, and extends the
/// benchmark's scene i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episodes {
    /// The split.
    pub split: Split,
    /// Number of episodes.
    pub n_episodes: usize,
    /// Base seed.
    pub seed: u64,
    /// Duration of each episode (s), within [`EPISODE_SECONDS`].
    pub seconds: f64,
}

impl Episodes {
    /// The fixed train / val / test subset of `split`, episodes of `seconds`.
    pub fn subset(split: Split, subset: Subset, n_episodes: usize, seconds: f64) -> Self {
        Self {
            split,
            n_episodes,
            seed: subset.base_seed(split),
            seconds,
        }
    }

    /// Episode `index`.
    pub fn episode(&self, index: usize) -> Result<Episode, SimError> {
        generate_episode(
            self.split,
            index as u64,
            scene_seed(self.seed, index as u64),
            Some(Family::ALL[index % Family::ALL.len()]),
            self.seconds,
        )
    }
}

/// Generates an episode of `seconds` (15–30) of `split` from `seed`: the world of
/// [`super::generate_scene`] with the same arguments, run for longer. Redrawn like a scene while
/// its first frame's expert is not clean.
pub fn generate_episode(
    split: Split,
    index: u64,
    seed: u64,
    family: Option<Family>,
    seconds: f64,
) -> Result<Episode, SimError> {
    let (lo, hi) = EPISODE_SECONDS;
    if !(lo..=hi).contains(&seconds) {
        return Err(SimError::InvalidArgument(format!(
            "an episode lasts {lo}–{hi} s, got {seconds}"
        )));
    }
    let steps = (seconds / SCENE_DT).round() as usize;
    let horizon = Horizon {
        forward: SCENE_FORWARD + steps,
        road_extra: TOP_SPEED * seconds,
    };
    let (world, _) = accepted_world(split, index, seed, family, horizon)?;
    episode_of(world, steps)
}

fn episode_of(world: World, steps: usize) -> Result<Episode, SimError> {
    let start_lane = ego_lane(&world.layout.map);
    let lane_width = start_lane
        .or_else(|| world.layout.map.lanes.first())
        .map_or(3.5, |l| l.width);
    let start_limit = start_lane.map_or(10.0, |l| l.speed_limit);
    let agents = world
        .agents
        .iter()
        .map(|a| {
            let states = a.states[WORLD_T0 - AGENT_PAST_STEPS..].to_vec();
            let moving = states.iter().any(|s| s.speed > 0.5);
            let reactive = moving && matches!(a.class, AgentClass::Vehicle | AgentClass::Cyclist);
            Agent {
                states,
                past: Vec::new(),
                reaction: if reactive {
                    Reaction::Idm(IdmReaction::follower(lane_width))
                } else {
                    Reaction::Replay
                },
                ..a.clone()
            }
        })
        .collect();
    let n_track = world.ego_track.len();
    let s0 = world.layout.route.project(Vec2::new(0.0, 0.0)).s;
    let room = world.layout.route.length() - s0 - 10.0;
    let route_goal = (GOAL_SPEED_FRACTION * start_limit * steps as f64 * SCENE_DT)
        .min(room)
        .max(1.0);
    let lw = VehicleParams::PACIFICA.wheel_base;
    Ok(Episode {
        id: world.id,
        family: world.family,
        vehicle: VehicleParams::PACIFICA,
        map: world.layout.map,
        route: world.layout.route,
        command: world.layout.command,
        agents,
        ego_history: world.ego_track[n_track - HISTORY_STEPS..].to_vec(),
        steering: (lw * world.kappa).atan(),
        perception_noise: world.noise,
        steps,
        route_goal,
    })
}

/// Distance (m) within which an agent always counts as one the ego can interact with.
const INTERACTION_RADIUS: f64 = 50.0;
/// The horizon over which the relative speed can close a gap (s): the 4 s of a plan plus the
/// 1 s that TTC looks past it.
const INTERACTION_TIME: f64 = 5.0;

/// Whether an agent at `s` (ego frame) can come near an ego at `ego_speed` within a plan:
/// closer than [`INTERACTION_RADIUS`] plus what their speeds along the ego's heading can close
/// in [`INTERACTION_TIME`].
fn can_interact(s: &AgentState, ego_speed: f64) -> bool {
    let closing = (ego_speed - s.speed * s.heading.cos()).abs();
    Vec2::new(s.x, s.y).norm() < INTERACTION_RADIUS + closing * INTERACTION_TIME
}

/// Where a run stands: what the ego and the agents did up to now (episode frame).
#[derive(Debug, Clone)]
pub struct EpisodeState {
    /// Steps (0.1 s) since t = 0.
    pub step: usize,
    /// The ego every 0.1 s, its history first; the last is now.
    pub ego_track: Vec<EgoHistoryState>,
    /// The ego's full simulation state now.
    pub ego: EgoSimState,
    /// Each agent's states as they happened, every 0.1 s from t = −0.5 s.
    pub agents: Vec<Vec<AgentState>>,
    /// Each reactive agent's arc length along its script's path and its speed now.
    pub(crate) progress: Vec<Option<(f64, f64)>>,
    /// Each reactive agent's path (its script's centres).
    pub(crate) paths: Vec<Option<ReactivePath>>,
}

impl Episode {
    /// The state at t = 0: the history as drawn, the agents at their scripts' start.
    pub fn start(&self) -> EpisodeState {
        let now = self.ego_history[HISTORY_STEPS - 1];
        let paths: Vec<Option<ReactivePath>> = self
            .agents
            .iter()
            .enumerate()
            .map(|(i, a)| ReactivePath::of(i, a))
            .collect();
        let progress = paths
            .iter()
            .zip(&self.agents)
            .map(|(p, a)| {
                p.as_ref()
                    .map(|p| (p.arc_at(EPISODE_T0), a.states[EPISODE_T0].speed))
            })
            .collect();
        EpisodeState {
            step: 0,
            ego_track: self.ego_history.clone(),
            ego: EgoSimState {
                x: now.pose.x,
                y: now.pose.y,
                heading: now.pose.heading,
                speed: now.speed,
                accel: now.accel,
                steering: self.steering,
                yaw_rate: now.yaw_rate,
                ..EgoSimState::default()
            },
            agents: self
                .agents
                .iter()
                .map(|a| a.states[..=EPISODE_T0].to_vec())
                .collect(),
            progress,
            paths,
        }
    }

    /// The scene the ego is in at `state`: everything in its frame now, each agent's past as it
    /// happened, replayed agents' scripted futures, reactive agents' unhindered futures (scoring
    /// re-simulates them against each candidate plan), and an expert drawn on it. Its seed is
    /// the episode's mixed with the step, so noisy planners draw afresh each frame.
    pub fn frame(&self, state: &EpisodeState) -> Result<Scene, SimError> {
        Ok(self.frame_with_cache(state)?.0)
    }

    /// [`Episode::frame`] ready to score: the scoring cache the expert was drawn with serves the
    /// frame's scoring too (it does not depend on the expert), so it is built once per frame.
    pub fn frame_eval(&self, state: &EpisodeState) -> Result<SceneEval, SimError> {
        let (scene, cache) = self.frame_with_cache(state)?;
        SceneEval::with_cache(scene, cache)
    }

    /// The frame and the scoring cache of its agents, ego and map.
    fn frame_with_cache(&self, state: &EpisodeState) -> Result<(Scene, ScoringCache), SimError> {
        let now = *state
            .ego_track
            .last()
            .ok_or_else(|| SimError::InvalidArgument("empty ego track".into()))?;
        let f = EgoFrame::at(now.pose);
        let n = state.ego_track.len();
        let history = state.ego_track[n - HISTORY_STEPS..]
            .iter()
            .map(|h| EgoHistoryState {
                pose: f.pose(h.pose),
                ..*h
            })
            .collect();
        let j = EPISODE_T0 + state.step;
        let mut future = Vec::with_capacity(AGENT_STEPS);
        let agents = self
            .agents
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let actual = &state.agents[i];
                let past = actual[j - AGENT_PAST_STEPS..j]
                    .iter()
                    .map(|s| f.agent(s))
                    .collect();
                match (&state.paths[i], state.progress[i]) {
                    (Some(path), Some((s, v))) => {
                        path.unhindered(&a.states, j, s, v, AGENT_STEPS - 1, &mut future)
                    }
                    _ => {
                        future.clear();
                        let last = a.states.len() - 1;
                        future.extend((j..j + AGENT_STEPS).map(|k| a.states[k.min(last)]));
                    }
                }
                let states: Vec<AgentState> = future.iter().map(|s| f.agent(s)).collect();
                // Only an agent the ego can reach within the horizon is re-simulated against
                // each scored plan; the others replay their unhindered future (as cheap as a
                // scene's replayed agents, and the same futures).
                let reaction = match a.reaction {
                    Reaction::Idm(p) if can_interact(&states[0], state.ego.speed) => {
                        Reaction::Idm(p)
                    }
                    _ => Reaction::Replay,
                };
                Agent {
                    states,
                    past,
                    reaction,
                    ..a.clone()
                }
            })
            .collect();
        let map = f.map(&self.map)?;
        let mut scene = Scene {
            id: SceneId {
                seed: scene_seed(self.id.seed, 0xE915_0000 + state.step as u64),
                ..self.id
            },
            family: self.family,
            ego: EgoState {
                speed: state.ego.speed,
                accel: state.ego.accel,
                yaw_rate: state.ego.yaw_rate,
                steering_angle: state.ego.steering,
                history,
                command: self.command,
            },
            vehicle: self.vehicle,
            map,
            agents,
            route: f.polyline(&self.route)?,
            expert: Trajectory::new(vec![Pose::default(); TRAJ_POSES]),
            perception_noise: self.perception_noise,
        };
        scene.validate()?;
        let cache = ScoringCache::build(&scene);
        scene.expert = Expert::with_cache(&cache, &scene).trajectory;
        Ok((scene, cache))
    }

    /// Arc length of `p` (episode frame) along the route, from the ego's start.
    pub fn route_progress(&self, p: Vec2) -> f64 {
        let start = self.ego_history[HISTORY_STEPS - 1].pose;
        self.route.project(p).s - self.route.project(Vec2::new(start.x, start.y)).s
    }
}
