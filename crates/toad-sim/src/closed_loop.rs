//! The closed loop (a HUGSIM analogue): every 0.5 s a [`Driver`] plans on the scene the ego
//! is in, the ego executes the plan for 0.5 s through NAVSIM's LQR tracker and bicycle model
//! at 10 Hz, the reactive agents answer what the ego actually did, and the episode goes on
//! until its end, an at-fault collision or leaving the drivable area. [`hugsim`] scores it.
//!
//! Deterministic: a run is a function of the episode and the driver alone.

use rayon::prelude::*;
use toad_kin::{Pose, Trajectory};

use crate::SimError;
use crate::comfort_checks::extended_comfort;
use crate::evaluation::{comfort_inputs, executed_collision};
use crate::generate::{EgoFrame, Episode, EpisodeState};
use crate::geometry::Vec2;
use crate::planners::Planner;
use crate::reactive::{ReactivePath, ReactiveScratch, resimulate_steps};
use crate::scene::{AgentState, EgoHistoryState, TRAJ_DT, TRAJ_POSES};
use crate::scene_eval::SceneEval;
use crate::sim::{EgoSimState, Simulation, simulate};

pub mod hugsim;

pub use hugsim::{ClosedLoopMetrics, FrameScore};

/// Steps (0.1 s) between two plans: the ego replans every 0.5 s, NAVSIM's pose spacing.
pub const REPLAN_STEPS: usize = 5;

/// What a driver sees at one key frame.
#[derive(Debug)]
pub struct FrameInput<'a> {
    /// The scene the ego is in (its frame: the ego's rear axle now).
    pub scene: &'a SceneEval,
    /// Index of the key frame (0, 1, … every 0.5 s).
    pub frame: usize,
    /// The plan this driver returned at the previous key frame, in that frame's coordinates,
    /// and the ego's pose now in those coordinates (`toad::Problem::shift_previous` takes
    /// both).
    pub previous: Option<(&'a Trajectory, Pose)>,
}

/// Plans the trajectory the ego executes next: a base planner, or a planner refined by TOAD.
pub trait Driver {
    /// A short name for tables.
    fn name(&self) -> String;
    /// The plan (8 poses at 0.5 s in the frame's ego coordinates).
    fn drive(&mut self, input: &FrameInput) -> Result<Trajectory, SimError>;
}

/// A [`Planner`] driving its own pick, τ_base.
#[derive(Debug)]
pub struct PlannerDriver<P>(pub P);

impl<P: Planner> Driver for PlannerDriver<P> {
    fn name(&self) -> String {
        self.0.name().to_string()
    }
    fn drive(&mut self, input: &FrameInput) -> Result<Trajectory, SimError> {
        Ok(self.0.plan(input.scene)?.base_trajectory().clone())
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// It ran its whole duration.
    Completed,
    /// An at-fault collision (NAVSIM's rules) with agent `agent` (its id) at `step`.
    Collision {
        /// Step (0.1 s from t = 0).
        step: usize,
        /// The agent's id.
        agent: u32,
    },
    /// The ego left the drivable area (fewer than [`hugsim::DAC_ZERO`] of its footprint's
    /// cells drivable) at `step`.
    OffRoad {
        /// Step (0.1 s from t = 0).
        step: usize,
    },
}

/// One key frame of a run.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    /// Step of the frame (0.1 s from t = 0).
    pub step: usize,
    /// The ego's rear-axle pose then (episode frame).
    pub ego: Pose,
    /// The plan, in the episode's frame (8 poses at 0.5 s after `step`).
    pub plan: Vec<Pose>,
    /// NAVSIM v2's extended comfort between this plan and the previous frame's, both as the
    /// tracker simulates them from the ego's actual state (`None` at the first frame).
    pub ec: Option<f64>,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct EpisodeRun {
    /// The driver's name.
    pub driver: String,
    /// One record per key frame.
    pub frames: Vec<FrameRecord>,
    /// The ego every 0.1 s from t = 0 (episode frame).
    pub ego: Vec<EgoSimState>,
    /// Each agent every 0.1 s from t = −0.5 s ([`EPISODE_T0`](crate::generate::EPISODE_T0) is t = 0), as
    /// it happened.
    pub agents: Vec<Vec<AgentState>>,
    /// How it ended.
    pub end: EpisodeEnd,
    /// HUGSIM's scores of the run.
    pub metrics: ClosedLoopMetrics,
}

/// Runs every episode with a driver of its own (`make` is called once per episode), in
/// parallel on rayon's pool, the runs in the episodes' order. A run depends on its episode and
/// its driver only, so the result is the same on any number of threads (tested).
pub fn run_episodes<D: Driver>(
    episodes: &[Episode],
    make: impl Fn() -> D + Sync,
) -> Result<Vec<EpisodeRun>, SimError> {
    episodes
        .par_iter()
        .map(|episode| run_episode(episode, &mut make()))
        .collect()
}

/// Drives `episode` with `driver` from t = 0 until the episode's end, an at-fault collision or
/// leaving the drivable area.
pub fn run_episode(episode: &Episode, driver: &mut dyn Driver) -> Result<EpisodeRun, SimError> {
    let mut state = episode.start();
    let mut ego = vec![state.ego];
    let mut frames: Vec<FrameRecord> = Vec::new();
    let mut previous: Option<(Trajectory, EgoFrame)> = None;
    let mut previous_sim: Option<Simulation> = None;
    let mut scratch = ReactiveScratch::default();
    let mut reactive_out: Vec<Vec<AgentState>> = Vec::new();
    let mut end = EpisodeEnd::Completed;
    while state.step < episode.steps {
        let now = state.ego_track[state.ego_track.len() - 1].pose;
        let frame = EgoFrame::at(now);
        let scene = episode.frame_eval(&state)?;
        let plan = {
            let input = FrameInput {
                scene: &scene,
                frame: frames.len(),
                previous: previous.as_ref().map(|(plan, then)| (plan, then.pose(now))),
            };
            driver.drive(&input)?
        };
        if plan.len() != TRAJ_POSES {
            return Err(SimError::TrajectoryLength {
                expected: TRAJ_POSES,
                got: plan.len(),
            });
        }
        if plan.first_non_finite().is_some() {
            return Err(SimError::InvalidArgument(format!(
                "driver {} returned a plan with a non-finite pose at frame {}",
                driver.name(),
                frames.len()
            )));
        }
        // Execute 0.5 s of the plan from the ego's actual state (in the frame, at the origin).
        let start = EgoSimState {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            ..state.ego
        };
        let sim = simulate(&start, plan.poses(), TRAJ_DT, &episode.vehicle);
        let executed = &sim.states[..=REPLAN_STEPS];
        // The reactive agents answer the executed motion; the others replay.
        let paths = ReactivePath::all(&scene.agents);
        resimulate_steps(
            &episode.vehicle,
            &scene.agents,
            &paths,
            executed,
            None,
            REPLAN_STEPS,
            &mut scratch,
            &mut reactive_out,
        );
        let mut actual: Vec<&[AgentState]> = scene
            .agents
            .iter()
            .map(|a| &a.states[..=REPLAN_STEPS])
            .collect();
        for (r, p) in paths.iter().enumerate() {
            actual[p.agent] = &reactive_out[r][..];
        }
        let collision = executed_collision(&scene, executed, &actual);
        let off_road = (1..=REPLAN_STEPS).find(|&k| {
            let s = executed[k];
            hugsim::drivable_fraction(
                &scene.map.areas,
                Pose::new(s.x, s.y, s.heading),
                &episode.vehicle,
            ) < hugsim::DAC_ZERO
        });
        let ec = previous_sim
            .as_ref()
            .map(|p| extended_comfort(&comfort_inputs(&p.states), &comfort_inputs(&sim.states)));
        frames.push(FrameRecord {
            step: state.step,
            ego: now,
            plan: plan.poses().iter().map(|p| frame.pose_back(*p)).collect(),
            ec,
        });
        // Advance the world by the executed steps (up to the event, if one happened).
        let last = match (collision, off_road) {
            (Some((k, _)), Some(o)) => k.min(o),
            (Some((k, _)), None) => k,
            (None, Some(o)) => o,
            (None, None) => REPLAN_STEPS,
        };
        for k in 1..=last {
            let s = frame.sim_back(&executed[k]);
            state.ego_track.push(EgoHistoryState {
                pose: Pose::new(s.x, s.y, s.heading),
                speed: s.speed,
                accel: s.accel,
                yaw_rate: s.yaw_rate,
            });
            ego.push(s);
            for (i, states) in actual.iter().enumerate() {
                state.agents[i].push(frame.agent_back(&states[k]));
            }
        }
        advance_progress(&mut state, &paths, &scratch, &reactive_out, last);
        state.ego = frame.sim_back(&executed[last]);
        state.step += last;
        match (collision, off_road) {
            (Some((k, i)), o) if o.is_none_or(|o| k <= o) => {
                end = EpisodeEnd::Collision {
                    step: state.step,
                    agent: scene.agents[i].id,
                };
                break;
            }
            (_, Some(_)) => {
                end = EpisodeEnd::OffRoad { step: state.step };
                break;
            }
            _ => {}
        }
        previous = Some((plan, frame));
        previous_sim = Some(sim);
    }
    // Plans reaching past the run's last step are checked against the agents' last boxes, as
    // HUGSIM does (its record ends with the episode).
    let metrics = hugsim::score_run(episode, &frames, &ego, &state.agents);
    Ok(EpisodeRun {
        driver: driver.name(),
        frames,
        ego,
        agents: state.agents,
        end,
        metrics,
    })
}

/// Moves each reactive agent's arc length and speed on by what the re-simulation did in its
/// first `steps` steps (all of it when `steps` is [`REPLAN_STEPS`]).
fn advance_progress(
    state: &mut EpisodeState,
    paths: &[ReactivePath],
    scratch: &ReactiveScratch,
    out: &[Vec<AgentState>],
    steps: usize,
) {
    for (r, p) in paths.iter().enumerate() {
        if let Some((s, v)) = state.progress[p.agent].as_mut() {
            let moved = if steps == REPLAN_STEPS {
                scratch.arc(r)
            } else {
                // An event cut the step short: the arc up to it, along the states.
                out[r][..=steps]
                    .windows(2)
                    .map(|w| (Vec2::new(w[1].x, w[1].y) - Vec2::new(w[0].x, w[0].y)).norm())
                    .sum()
            };
            *s += moved;
            *v = out[r][steps].speed;
        }
    }
}
