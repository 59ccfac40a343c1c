//! IDM-reactive agents: the future of an agent marked [`Reaction::Idm`] is re-simulated for each
//! scored trajectory, at 0.1 s, along the path of its own replayed future.
//!
//! The agent tracks its replayed speed profile (the log's acceleration plus a 1 s correction
//! towards the log's speed) and brakes by IDM's interaction term behind the nearest leader ahead
//! on its path whose box overlaps its lane: the simulated ego box or any other agent. The free
//! road term of IDM is replaced by the tracking term, so an agent that never has to brake
//! reproduces its replay bit for bit, and a reactive agent is never ahead of its replay.

use crate::geometry::Vec2;
use crate::scene::{AGENT_STEPS, Agent, AgentState, IdmReaction, Reaction, SCENE_DT};
use crate::sim::{EgoSimState, VehicleParams};

/// Leaders are searched up to this distance ahead on the path (m), or [`LOOKAHEAD_TIME`] at the
/// agent's speed when that is farther: beyond it IDM's interaction term is negligible (at
/// 30 m/s, 1 s headway and 10 m/s closing speed the desired gap is already about 90 m).
const LOOKAHEAD: f64 = 60.0;
/// See [`LOOKAHEAD`] (s).
const LOOKAHEAD_TIME: f64 = 4.0;
/// The path is extended straight past the replay's end by this much (m), for leader detection.
const EXTENSION: f64 = 100.0;
/// Time constant of the tracking of the replayed speed (s).
const TRACKING_TAU: f64 = 1.0;

/// The path of one reactive agent: the centres of its replayed states, extended straight.
#[derive(Debug, Clone)]
pub(crate) struct ReactivePath {
    /// Index of the agent in the scene.
    pub(crate) agent: usize,
    params: IdmReaction,
    /// `AGENT_STEPS + 1` points: the replayed centres and the extension's end.
    points: Vec<Vec2>,
    /// Arc length of each point.
    arc: Vec<f64>,
    /// Heading at each point (the replayed headings; the extension keeps the last one).
    headings: Vec<f64>,
}

impl ReactivePath {
    /// The path of agent `index`, or `None` when it is not reactive. The scene is validated
    /// before this is called, so every agent has [`AGENT_STEPS`] finite states.
    pub(crate) fn of(index: usize, agent: &Agent) -> Option<ReactivePath> {
        let Reaction::Idm(params) = agent.reaction else {
            return None;
        };
        let mut points: Vec<Vec2> = agent.states.iter().map(|s| Vec2::new(s.x, s.y)).collect();
        let mut headings: Vec<f64> = agent.states.iter().map(|s| s.heading).collect();
        let last = *agent.states.last()?;
        points.push(Vec2::new(last.x, last.y) + Vec2::from_angle(last.heading) * EXTENSION);
        headings.push(last.heading);
        let mut arc = Vec::with_capacity(points.len());
        let mut s = 0.0;
        arc.push(0.0);
        for w in points.windows(2) {
            s += (w[1] - w[0]).norm();
            arc.push(s);
        }
        Some(ReactivePath {
            agent: index,
            params,
            points,
            arc,
            headings,
        })
    }

    /// Arc length of the path at its point `index` (a replay state, or the extension's end).
    pub(crate) fn arc_at(&self, index: usize) -> f64 {
        self.arc[index.min(self.arc.len() - 1)]
    }

    /// The future of this agent when nothing ahead makes it brake, `steps + 1` states into
    /// `out`: from arc length `s` and speed `v` at replay index `from`, the law of
    /// [`resimulate`] without a leader (the replay's acceleration plus the 1 s correction towards
    /// its speed, never ahead of it; past the replay's end at its last speed). An agent exactly
    /// on its replay gets the replay back. `replay` is the agent's own states.
    pub(crate) fn unhindered(
        &self,
        replay: &[AgentState],
        from: usize,
        s: f64,
        v: f64,
        steps: usize,
        out: &mut Vec<AgentState>,
    ) {
        let dt = SCENE_DT;
        let last = replay.len() - 1;
        let speed_at = |j: usize| replay[j.min(last)].speed;
        let (mut s, mut v) = (s, v.max(0.0));
        let push = |s: f64, v: f64, out: &mut Vec<AgentState>| {
            let (c, h) = self.sample(s);
            out.push(AgentState {
                x: c.x,
                y: c.y,
                heading: toad_kin::wrap_angle(h),
                speed: v,
            });
        };
        out.clear();
        push(s, v, out);
        let idm = &self.params;
        for k in 0..steps {
            let j = from + k;
            let a_log = if j < last {
                (speed_at(j + 1) - speed_at(j)) / dt
            } else {
                0.0
            };
            let a = a_log + ((speed_at(j) - v) / TRACKING_TAU).clamp(-idm.decel_max, idm.accel_max);
            let v_new = (v + a * dt).max(0.0);
            // A replay's speed is along its lane while its centre may also move sideways (a
            // lane change): its path grows faster than its speed integrates, by this ratio.
            let ratio = if j < last {
                let integral = 0.5 * (speed_at(j) + speed_at(j + 1)) * dt;
                let grown = self.arc[j + 1] - self.arc[j];
                if integral > 1e-9 {
                    (grown / integral).clamp(1.0, 2.0)
                } else {
                    1.0
                }
            } else {
                1.0
            };
            let s_new = s + 0.5 * (v + v_new) * dt * ratio;
            // Never ahead of the replay while there is one.
            s = if j < last {
                s_new.min(self.arc[j + 1])
            } else {
                s_new
            };
            v = v_new;
            push(s, v, out);
        }
    }

    /// The segment holding arc length `s` (the extension for anything beyond the replay).
    fn segment(&self, s: f64) -> usize {
        self.arc
            .partition_point(|&a| a <= s)
            .saturating_sub(1)
            .min(self.points.len() - 2)
    }

    /// Centre and heading at arc length `s`.
    fn sample(&self, s: f64) -> (Vec2, f64) {
        let j = self.segment(s);
        let len = self.arc[j + 1] - self.arc[j];
        let f = if len > 1e-9 {
            ((s - self.arc[j]) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (a, b) = (self.points[j], self.points[j + 1]);
        let (ha, hb) = (self.headings[j], self.headings[j + 1]);
        (a + (b - a) * f, ha + f * toad_kin::wrap_angle(hb - ha))
    }

    /// Arc length, lateral offset and path direction (the segment's, not normalised; its
    /// heading is `d.y.atan2(d.x)`, left to the caller that needs it) of `p` projected on the
    /// path, searching forward from where the straight-line distance `chord` from arc length
    /// `from` can reach (an arc is never shorter than its chord, up to the lateral offset).
    fn project_ahead(&self, from: f64, chord: f64, p: Vec2) -> (f64, f64, Vec2) {
        let n = self.points.len() - 1;
        let mut j = self.segment(from + (chord - 4.0).max(0.0));
        loop {
            let (a, b) = (self.points[j], self.points[j + 1]);
            let d = b - a;
            let len = self.arc[j + 1] - self.arc[j];
            if len > 1e-9 {
                let t = (p - a).dot(d) / (len * len);
                if t <= 1.0 || j + 1 == n {
                    let t = t.max(0.0);
                    return (self.arc[j] + t * len, d.cross(p - a) / len, d);
                }
            }
            if j + 1 == n {
                return (self.arc[j], f64::INFINITY, Vec2::new(1.0, 0.0));
            }
            j += 1;
        }
    }
}

/// A box seen by a reactive agent at one step.
#[derive(Debug, Clone, Copy)]
struct Body {
    center: Vec2,
    heading: f64,
    speed: f64,
    half_length: f64,
    half_width: f64,
}

/// Where one reactive agent is during the re-simulation.
#[derive(Debug, Clone, Copy)]
struct Progress {
    s: f64,
    v: f64,
    /// Still exactly on its replay (it has not had to brake yet).
    on_replay: bool,
}

/// Reusable buffers of [`resimulate`].
#[derive(Debug, Default)]
pub(crate) struct ReactiveScratch {
    progress: Vec<Progress>,
    /// This step's acceleration, `None` while the agent stays on its replay.
    accel: Vec<Option<f64>>,
    bodies: Vec<Body>,
}

impl ReactiveScratch {
    /// Arc length reactive agent `r` moved along its path in the last re-simulation.
    pub(crate) fn arc(&self, r: usize) -> f64 {
        self.progress[r].s
    }
}

/// The ego box at step `k` of the agents' horizon; past the simulation's 4 s the last state is
/// extrapolated at constant speed and heading (TTC looks agents up to 0.9 s beyond it).
fn ego_body(sim: &[EgoSimState], k: usize, veh: &VehicleParams) -> Body {
    let last = sim.len() - 1;
    let s = sim[k.min(last)];
    let dir = Vec2::from_angle(s.heading);
    let extra = k.saturating_sub(last) as f64 * SCENE_DT * s.speed.max(0.0);
    Body {
        center: Vec2::new(s.x, s.y) + dir * (veh.rear_axle_to_center() + extra),
        heading: s.heading,
        speed: s.speed,
        half_length: 0.5 * veh.length(),
        half_width: 0.5 * veh.width,
    }
}

/// Re-simulates the reactive agents of `agents` against the simulated ego `sim`: writes the
/// [`AGENT_STEPS`] states of reactive agent `paths[r]` into `out[r]`; `vehicle` is the ego's.
pub(crate) fn resimulate(
    vehicle: &VehicleParams,
    agents: &[Agent],
    paths: &[ReactivePath],
    sim: &[EgoSimState],
    scratch: &mut ReactiveScratch,
    out: &mut Vec<Vec<AgentState>>,
) {
    resimulate_steps(vehicle, agents, paths, sim, AGENT_STEPS - 1, scratch, out);
}

/// [`resimulate`] for the first `steps` steps only (`steps + 1` states per agent, `steps` below
/// [`AGENT_STEPS`]): a closed loop's world steps its reactive agents 0.5 s at a time this way.
/// Afterwards [`ReactiveScratch::arc`] is how far each agent moved along its path.
pub(crate) fn resimulate_steps(
    vehicle: &VehicleParams,
    agents: &[Agent],
    paths: &[ReactivePath],
    sim: &[EgoSimState],
    steps: usize,
    scratch: &mut ReactiveScratch,
    out: &mut Vec<Vec<AgentState>>,
) {
    let steps = steps.min(AGENT_STEPS - 1);
    let dt = SCENE_DT;
    out.resize_with(paths.len(), Vec::new);
    out.truncate(paths.len());
    scratch.progress.clear();
    for (r, p) in paths.iter().enumerate() {
        let first = agents[p.agent].states[0];
        out[r].clear();
        out[r].push(first);
        scratch.progress.push(Progress {
            s: 0.0,
            v: first.speed.max(0.0),
            on_replay: true,
        });
    }
    // Which agent index is reactive, as a position in `paths` (few agents: a linear scan).
    let reactive_slot = |i: usize| paths.iter().position(|p| p.agent == i);
    for k in 0..steps {
        // Everything at step k: the ego, then every agent (reactive ones at their simulated
        // state), indexed like `agents` after the ego.
        scratch.bodies.clear();
        scratch.bodies.push(ego_body(sim, k, vehicle));
        for (i, a) in agents.iter().enumerate() {
            let s = match reactive_slot(i) {
                Some(r) => out[r][k],
                None => a.states[k],
            };
            scratch.bodies.push(Body {
                center: Vec2::new(s.x, s.y),
                heading: s.heading,
                speed: s.speed,
                half_length: 0.5 * a.length,
                half_width: 0.5 * a.width,
            });
        }
        // Simultaneous update: every acceleration from the states at step k.
        scratch.accel.clear();
        for (r, p) in paths.iter().enumerate() {
            let me = &agents[p.agent];
            let here = out[r][k];
            let pr = scratch.progress[r];
            let replay = &me.states;
            let a_log = (replay[k + 1].speed - replay[k].speed) / dt;
            let idm = &p.params;
            let a_track = a_log
                + ((replay[k].speed - pr.v) / TRACKING_TAU).clamp(-idm.decel_max, idm.accel_max);
            let pos = Vec2::new(here.x, here.y);
            let lookahead = LOOKAHEAD.max(LOOKAHEAD_TIME * pr.v);
            let forward = Vec2::from_angle(here.heading);
            let mut gap = f64::INFINITY;
            let mut v_lead = 0.0;
            for (b_index, b) in scratch.bodies.iter().enumerate() {
                if b_index == p.agent + 1 {
                    continue; // itself
                }
                let d = b.center - pos;
                let chord = d.norm();
                if chord > lookahead || d.dot(forward) <= 0.0 {
                    continue;
                }
                let (s_b, lat, dir) = p.project_ahead(pr.s, chord, b.center);
                if s_b <= pr.s || s_b - pr.s > lookahead {
                    continue;
                }
                let rel = b.heading - dir.y.atan2(dir.x);
                let (c, s) = (rel.cos().abs(), rel.sin().abs());
                let across = b.half_width * c + b.half_length * s;
                if lat.abs() > 0.5 * idm.lane_width + across {
                    continue;
                }
                let along = b.half_length * c + b.half_width * s;
                let g = s_b - pr.s - along - 0.5 * me.length;
                if g < gap {
                    gap = g;
                    v_lead = b.speed * rel.cos();
                }
            }
            let a_brake = idm.interaction(pr.v, gap, v_lead);
            scratch.accel.push(if pr.on_replay && a_brake >= a_track {
                None
            } else {
                Some(a_track.min(a_brake))
            });
        }
        for (r, p) in paths.iter().enumerate() {
            let pr = &mut scratch.progress[r];
            let replay = &agents[p.agent].states;
            let Some(a) = scratch.accel[r] else {
                pr.s = p.arc[k + 1];
                pr.v = replay[k + 1].speed.max(0.0);
                out[r].push(replay[k + 1]);
                continue;
            };
            pr.on_replay = false;
            let v_new = (pr.v + a * dt).max(0.0);
            // Never ahead of its replay: it only ever brakes relative to it.
            pr.s = (pr.s + 0.5 * (pr.v + v_new) * dt).min(p.arc[k + 1]);
            pr.v = v_new;
            let (c, h) = p.sample(pr.s);
            out[r].push(AgentState {
                x: c.x,
                y: c.y,
                heading: toad_kin::wrap_angle(h),
                speed: v_new,
            });
        }
    }
}
