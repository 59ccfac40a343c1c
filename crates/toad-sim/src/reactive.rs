//! IDM-reactive agents: the future of an agent marked [`Reaction::Idm`] is re-simulated for each
//! scored trajectory, at 0.1 s, along the path of its own replayed future.
//!
//! The agent tracks its replayed speed profile (the log's acceleration plus a 1 s correction
//! towards the log's speed) and brakes by IDM's interaction term behind the nearest leader ahead
//! on its path whose box overlaps its lane: the simulated ego box or any other agent. The free
//! road term of IDM is replaced by the tracking term, so an agent that never has to brake
//! reproduces its replay bit for bit, and a reactive agent is never ahead of its replay.
//!
//! Scoring re-simulates for every sample of a search, and most samples never reach most agents:
//! [`ReactiveBaseline`] is the re-simulation without the ego, once per scene, and an agent
//! copies its step from it for as long as neither the ego nor an agent that already deviated
//! could be its leader. The result is the full search's, bit for bit (crate::exactness tests it).

use crate::geometry::Vec2;
use crate::scene::{AGENT_STEPS, Agent, AgentState, IdmReaction, Reaction, SCENE_DT};
use crate::sim::{EgoSimState, VehicleParams};

/// Leaders are searched up to this distance ahead on the path (m), or [`LOOKAHEAD_TIME`] at the
/// agent's speed when that is farther: beyond it IDM's interaction term is negligible (at
/// 30 m/s, 1 s headway and 10 m/s closing speed the desired gap is already about 90 m).
const LOOKAHEAD: f64 = 60.0;
/// See [`LOOKAHEAD`] (s).
const LOOKAHEAD_TIME: f64 = 4.0;
/// What [`Follower::lead_gap`]'s trigonometry-free bound on an angle's cosine and sine adds for
/// the roundings it does not share with the library's `cos` and `sin`.
const ANGLE_SLACK: f64 = 1e-9;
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
    /// Each segment's direction as a unit vector (NaN for a segment of zero length).
    units: Vec<Vec2>,
    /// Where a search for an arc length starts: `bucket_start[b]` is the first point whose arc
    /// length exceeds `b · bucket` (`bucket` = the path's length / [`ARC_BUCKETS`]).
    bucket_start: Vec<u32>,
    /// 1 / `bucket` (0 for a path of zero length).
    inv_bucket: f64,
}

/// Buckets of [`ReactivePath::bucket_start`]: a path has `AGENT_STEPS + 1` points, so a search
/// from its bucket's start walks a point or two.
const ARC_BUCKETS: usize = 64;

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
        let units = points
            .windows(2)
            .map(|w| {
                let d = w[1] - w[0];
                d * (1.0 / d.norm())
            })
            .collect();
        let total = arc[arc.len() - 1];
        let bucket = total / ARC_BUCKETS as f64;
        let bucket_start = (0..ARC_BUCKETS)
            .map(|b| {
                let threshold = b as f64 * bucket;
                arc.partition_point(|&a| a <= threshold) as u32
            })
            .collect();
        Some(ReactivePath {
            agent: index,
            params,
            points,
            arc,
            headings,
            units,
            bucket_start,
            inv_bucket: if bucket > 0.0 { 1.0 / bucket } else { 0.0 },
        })
    }

    /// The paths of every reactive agent of `agents`, in their order.
    pub(crate) fn all(agents: &[Agent]) -> Vec<ReactivePath> {
        agents
            .iter()
            .enumerate()
            .filter_map(|(i, a)| ReactivePath::of(i, a))
            .collect()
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
        self.first_beyond(s)
            .saturating_sub(1)
            .min(self.points.len() - 2)
    }

    /// The first point whose arc length exceeds `s` (`arc.partition_point(|&a| a <= s)`).
    /// The search starts at the bucket below `s`'s own, whose threshold is below `s` by a whole
    /// bucket whatever the roundings, so the walk from there ends where the binary search does.
    fn first_beyond(&self, s: f64) -> usize {
        let b = s * self.inv_bucket;
        if b.is_nan() || b < 2.0 {
            // Before the second bucket, and NaN.
            return self.arc.partition_point(|&a| a <= s);
        }
        let b = (b as usize - 1).min(ARC_BUCKETS - 1);
        let mut i = self.bucket_start[b] as usize;
        while i < self.arc.len() && self.arc[i] <= s {
            i += 1;
        }
        i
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

    /// Arc length, lateral offset and path direction (the segment's `d`, not normalised; its
    /// heading is `d.y.atan2(d.x)`, left to the caller that needs it; and `d`'s unit vector) of
    /// `p` projected on the path, searching forward from where the straight-line distance
    /// `chord` from arc length `from` can reach (an arc is never shorter than its chord, up to
    /// the lateral offset).
    fn project_ahead(&self, from: f64, chord: f64, p: Vec2) -> (f64, f64, Vec2, Vec2) {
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
                    return (
                        self.arc[j] + t * len,
                        d.cross(p - a) / len,
                        d,
                        self.units[j],
                    );
                }
            }
            if j + 1 == n {
                let east = Vec2::new(1.0, 0.0);
                return (self.arc[j], f64::INFINITY, east, east);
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
    /// `heading` as a unit vector.
    forward: Vec2,
    speed: f64,
    half_length: f64,
    half_width: f64,
}

impl Body {
    /// A box no follower ever sees (the ego's slot when the ego is left out).
    const NONE: Body = Body {
        center: Vec2::new(f64::INFINITY, f64::INFINITY),
        heading: 0.0,
        forward: Vec2::new(1.0, 0.0),
        speed: 0.0,
        half_length: 0.0,
        half_width: 0.0,
    };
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
    /// Each agent's step this time step.
    step: Vec<Step>,
    bodies: Vec<Body>,
    /// Per agent: it has left the baseline (its leader changed at some step).
    deviated: Vec<bool>,
    /// The agents whose `deviated` is set, in the order they deviated (few, where the flags
    /// are many).
    deviated_list: Vec<usize>,
    /// [`Follower::nearest_leader`]'s buffer.
    near: Vec<u32>,
    /// Per scene agent: its index among the reactive ones.
    slot: Vec<Option<usize>>,
}

impl ReactiveScratch {
    /// Arc length reactive agent `r` moved along its path in the last re-simulation.
    pub(crate) fn arc(&self, r: usize) -> f64 {
        self.progress[r].s
    }

    /// True when reactive agent `r` left the baseline in the last re-simulation (always false
    /// without one): otherwise its states are the baseline's.
    pub(crate) fn deviated(&self, r: usize) -> bool {
        self.deviated[r]
    }
}

/// `agent`'s box at state `s`; `forward` is `s.heading` as a unit vector.
fn agent_body(agent: &Agent, s: AgentState, forward: Vec2) -> Body {
    Body {
        center: Vec2::new(s.x, s.y),
        heading: s.heading,
        forward,
        speed: s.speed,
        half_length: 0.5 * agent.length,
        half_width: 0.5 * agent.width,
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
        forward: dir,
        speed: s.speed,
        half_length: 0.5 * veh.length(),
        half_width: 0.5 * veh.width,
    }
}

/// The reactive agents' re-simulation with the ego left out, computed once per scene. Most
/// scored trajectories never come near most reactive agents: an agent whose nearest leader no
/// trajectory-dependent box (the ego's, or that of an agent the ego already made deviate)
/// displaces moves exactly as here, so [`resimulate_steps`] copies its step from this instead
/// of searching every box for a leader.
#[derive(Debug, Clone, Default)]
pub(crate) struct ReactiveBaseline {
    /// Per reactive agent, its [`AGENT_STEPS`] states and where it was on its path.
    states: Vec<Vec<AgentState>>,
    progress: Vec<Vec<Progress>>,
    /// Per reactive agent and step: the index (in the step's bodies, the ego's slot 0 unused)
    /// and gap of the nearest leader, `None` and ∞ when there was none.
    leader: Vec<Vec<(Option<usize>, f64)>>,
    /// Per step, every agent's box as the baseline has it (its heading's unit vector
    /// included), after an unused ego slot: a re-simulation copies them and replaces only the
    /// ego's and the deviated agents'.
    bodies: Vec<Vec<Body>>,
}

impl ReactiveBaseline {
    /// The baseline of `paths`' agents in `agents`.
    pub(crate) fn new(agents: &[Agent], paths: &[ReactivePath]) -> ReactiveBaseline {
        let mut scratch = ReactiveScratch::default();
        let mut base = ReactiveBaseline {
            leader: vec![Vec::with_capacity(AGENT_STEPS); paths.len()],
            progress: vec![Vec::with_capacity(AGENT_STEPS); paths.len()],
            ..ReactiveBaseline::default()
        };
        run(
            agents,
            paths,
            None,
            Source::Record(&mut base.leader, &mut base.progress),
            AGENT_STEPS - 1,
            &mut scratch,
            &mut base.states,
        );
        let mut slot = vec![None; agents.len()];
        for (r, p) in paths.iter().enumerate() {
            slot[p.agent] = Some(r);
        }
        base.bodies = (0..AGENT_STEPS - 1)
            .map(|k| {
                let mut bodies = vec![Body::NONE];
                bodies.extend(agents.iter().zip(&slot).map(|(a, slot)| {
                    let s = match slot {
                        Some(r) => base.states[*r][k],
                        None => a.states[k],
                    };
                    agent_body(a, s, Vec2::from_angle(s.heading))
                }));
                bodies
            })
            .collect();
        base
    }

    /// Reactive agent `r`'s states.
    pub(crate) fn states(&self, r: usize) -> &[AgentState] {
        &self.states[r]
    }
}

/// Re-simulates the reactive agents of `agents` against the simulated ego `sim`: writes the
/// [`AGENT_STEPS`] states of reactive agent `paths[r]` into `out[r]`; `vehicle` is the ego's.
/// With `baseline` (built for the same agents and paths) the result is the same, bit for bit,
/// and cheaper.
pub(crate) fn resimulate(
    vehicle: &VehicleParams,
    agents: &[Agent],
    paths: &[ReactivePath],
    sim: &[EgoSimState],
    baseline: Option<&ReactiveBaseline>,
    scratch: &mut ReactiveScratch,
    out: &mut Vec<Vec<AgentState>>,
) {
    resimulate_steps(
        vehicle,
        agents,
        paths,
        sim,
        baseline,
        AGENT_STEPS - 1,
        scratch,
        out,
    );
}

/// [`resimulate`] for the first `steps` steps only (`steps + 1` states per agent, `steps` below
/// [`AGENT_STEPS`]): a closed loop's world steps its reactive agents 0.5 s at a time this way.
/// Afterwards [`ReactiveScratch::arc`] is how far each agent moved along its path.
#[allow(clippy::too_many_arguments)]
pub(crate) fn resimulate_steps(
    vehicle: &VehicleParams,
    agents: &[Agent],
    paths: &[ReactivePath],
    sim: &[EgoSimState],
    baseline: Option<&ReactiveBaseline>,
    steps: usize,
    scratch: &mut ReactiveScratch,
    out: &mut Vec<Vec<AgentState>>,
) {
    let source = match baseline {
        Some(b) => Source::Baseline(b),
        None => Source::Full,
    };
    run(
        agents,
        paths,
        Some((sim, vehicle)),
        source,
        steps,
        scratch,
        out,
    );
}

/// Where [`run`] takes each agent's step from.
enum Source<'a> {
    /// Every step searched among all boxes.
    Full,
    /// Copied from the baseline while nothing trajectory-dependent can change the leader.
    Baseline(&'a ReactiveBaseline),
    /// Every step searched (the ego absent), and the leaders and progress recorded.
    Record(
        &'a mut Vec<Vec<(Option<usize>, f64)>>,
        &'a mut Vec<Vec<Progress>>,
    ),
}

/// The re-simulation loop: `ego` is the simulated ego and its vehicle, `None` for the baseline.
fn run(
    agents: &[Agent],
    paths: &[ReactivePath],
    ego: Option<(&[EgoSimState], &VehicleParams)>,
    mut source: Source,
    steps: usize,
    scratch: &mut ReactiveScratch,
    out: &mut Vec<Vec<AgentState>>,
) {
    let steps = steps.min(AGENT_STEPS - 1);
    out.resize_with(paths.len(), Vec::new);
    out.truncate(paths.len());
    scratch.progress.clear();
    scratch.deviated.clear();
    scratch.deviated.resize(paths.len(), false);
    scratch.deviated_list.clear();
    for (r, p) in paths.iter().enumerate() {
        let first = agents[p.agent].states[0];
        out[r].clear();
        out[r].push(first);
        let start = Progress {
            s: 0.0,
            v: first.speed.max(0.0),
            on_replay: true,
        };
        scratch.progress.push(start);
        if let Source::Record(_, progress) = &mut source {
            progress[r].push(start);
        }
    }
    // Each agent's position in `paths`, if it is reactive.
    scratch.slot.clear();
    scratch.slot.resize(agents.len(), None);
    for (r, p) in paths.iter().enumerate() {
        scratch.slot[p.agent] = Some(r);
    }
    for k in 0..steps {
        // Everything at step k: the ego, then every agent (reactive ones at their simulated
        // state), indexed like `agents` after the ego. Without an ego its slot is never read.
        scratch.bodies.clear();
        let ego_now = match ego {
            Some((sim, vehicle)) => ego_body(sim, k, vehicle),
            None => Body::NONE,
        };
        if let Source::Baseline(base) = &source {
            // An agent that has not deviated is where the baseline has it.
            scratch.bodies.extend_from_slice(&base.bodies[k]);
            scratch.bodies[0] = ego_now;
            for &r in &scratch.deviated_list {
                let (agent, here) = (paths[r].agent, out[r][k]);
                scratch.bodies[agent + 1] =
                    agent_body(&agents[agent], here, Vec2::from_angle(here.heading));
            }
        } else {
            scratch.bodies.push(ego_now);
            for (i, a) in agents.iter().enumerate() {
                let s = match scratch.slot[i] {
                    Some(r) => out[r][k],
                    None => a.states[k],
                };
                scratch
                    .bodies
                    .push(agent_body(a, s, Vec2::from_angle(s.heading)));
            }
        }
        // Simultaneous update: every acceleration from the states at step k.
        scratch.step.clear();
        for (r, p) in paths.iter().enumerate() {
            let pr = scratch.progress[r];
            let here = out[r][k];
            // Its own box carries its heading's unit vector.
            let forward = scratch.bodies[p.agent + 1].forward;
            let follower = Follower::new(p, &agents[p.agent], here, forward, pr);
            if let Source::Baseline(base) = &source
                && !scratch.deviated[r]
            {
                if follower.keeps_baseline_leader(base.leader[r][k], paths, scratch) {
                    scratch.step.push(Step::Baseline);
                    continue;
                }
                scratch.deviated[r] = true;
                scratch.deviated_list.push(r);
            }
            let first = if ego.is_some() { 0 } else { 1 };
            let (leader, gap, v_lead) =
                follower.nearest_leader(&scratch.bodies, first, p.agent + 1, &mut scratch.near);
            if let Source::Record(leaders, _) = &mut source {
                leaders[r].push((leader, gap));
            }
            let a_track = tracking_accel(p, &agents[p.agent].states, k, pr.v);
            let a_brake = p.params.interaction(pr.v, gap, v_lead);
            scratch.step.push(if pr.on_replay && a_brake >= a_track {
                Step::Replay
            } else {
                Step::Accel(a_track.min(a_brake))
            });
        }
        for (r, p) in paths.iter().enumerate() {
            let pr = &mut scratch.progress[r];
            let replay = &agents[p.agent].states;
            match scratch.step[r] {
                Step::Baseline => {
                    let Source::Baseline(base) = &source else {
                        unreachable!("baseline steps come from a baseline source")
                    };
                    *pr = base.progress[r][k + 1];
                    out[r].push(base.states[r][k + 1]);
                }
                Step::Replay => {
                    pr.s = p.arc[k + 1];
                    pr.v = replay[k + 1].speed.max(0.0);
                    out[r].push(replay[k + 1]);
                }
                Step::Accel(a) => {
                    pr.on_replay = false;
                    let v_new = (pr.v + a * SCENE_DT).max(0.0);
                    // Never ahead of its replay: it only ever brakes relative to it.
                    pr.s = (pr.s + 0.5 * (pr.v + v_new) * SCENE_DT).min(p.arc[k + 1]);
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
            if let Source::Record(_, progress) = &mut source {
                progress[r].push(*pr);
            }
        }
    }
}

/// One agent's step in [`run`].
#[derive(Debug, Clone, Copy)]
enum Step {
    /// The baseline's step.
    Baseline,
    /// Exactly on its replay.
    Replay,
    /// This acceleration (m/s²).
    Accel(f64),
}

/// The log's acceleration at step `k` plus the correction towards the log's speed.
fn tracking_accel(p: &ReactivePath, replay: &[AgentState], k: usize, v: f64) -> f64 {
    let a_log = (replay[k + 1].speed - replay[k].speed) / SCENE_DT;
    let idm = &p.params;
    a_log + ((replay[k].speed - v) / TRACKING_TAU).clamp(-idm.decel_max, idm.accel_max)
}

/// A reactive agent at one step, looking for its leader.
struct Follower<'a> {
    path: &'a ReactivePath,
    /// Its half length (m).
    half_length: f64,
    pos: Vec2,
    forward: Vec2,
    lookahead: f64,
    /// A squared distance beyond which the chord is certainly farther than `lookahead`: lead_gap
    /// rejects such boxes without the square root, with the same answer.
    far_squared: f64,
    /// Its arc length on the path (m).
    s: f64,
}

impl<'a> Follower<'a> {
    /// `forward` is `here`'s heading as a unit vector.
    fn new(
        path: &'a ReactivePath,
        me: &Agent,
        here: AgentState,
        forward: Vec2,
        pr: Progress,
    ) -> Follower<'a> {
        let lookahead = LOOKAHEAD.max(LOOKAHEAD_TIME * pr.v);
        Follower {
            path,
            half_length: 0.5 * me.length,
            pos: Vec2::new(here.x, here.y),
            forward,
            lookahead,
            // fl(√d²) > lookahead whenever d² exceeds lookahead² by a relative 1e-12, far above
            // the few roundings of either side.
            far_squared: lookahead * lookahead * (1.0 + 1e-12),
            s: pr.s,
        }
    }

    /// The gap to box `b` and `b`'s speed along the path, when `b` is ahead on the path within
    /// the look-ahead and overlaps the agent's lane.
    /// A box whose gap is certainly above `bound` may be answered `None` early (∞ keeps
    /// every leader).
    fn lead_gap(&self, b: &Body, bound: f64) -> Option<(f64, f64)> {
        if self.is_behind_or_far(b) {
            return None;
        }
        self.lead_gap_near(b, bound)
    }

    /// The cheap rejections of [`Follower::lead_gap`], each one the exact test's answer:
    /// behind, or far by the squared distance.
    fn is_behind_or_far(&self, b: &Body) -> bool {
        let d = b.center - self.pos;
        // Both computed, no branch: `|`, not `||`.
        (d.dot(self.forward) <= 0.0) | (d.norm2() > self.far_squared)
    }

    /// [`Follower::lead_gap`] for a box that [`Follower::is_behind_or_far`] kept.
    fn lead_gap_near(&self, b: &Body, bound: f64) -> Option<(f64, f64)> {
        // Far by the chord itself, then the projection on the path.
        let d = b.center - self.pos;
        let chord = d.norm();
        if chord > self.lookahead {
            return None;
        }
        let (s_b, lat, dir, unit) = self.path.project_ahead(self.s, chord, b.center);
        if s_b <= self.s || s_b - self.s > self.lookahead {
            return None;
        }
        // `across` below is at most the half width plus the half length: a box beyond that
        // from the lane fails the lane test whatever its heading (floating-point addition is
        // monotonic), so the angles are not computed for it.
        let half_lane = 0.5 * self.path.params.lane_width;
        if lat.abs() > half_lane + (b.half_width + b.half_length) * (1.0 + 1e-12) {
            return None;
        }
        // A box in the next lane, about parallel, is within that bound; the angle's cosine and
        // sine from the unit vectors (no trigonometry) bound `across` closely enough to reject
        // it. They are within 1e-14 of the library's cos and sin of `rel` below, whose
        // subtraction is exact to 1.5e-14 for headings up to 64 rad (unwrapped ones beyond
        // get the trivial bounds 1); the slack is far above both, and the relative 1e-12 above the
        // products' and sum's roundings, so this only rejects what the exact test rejects.
        let (cos_max, sin_max) = if b.heading.abs() <= 64.0 {
            (
                (unit.dot(b.forward).abs() + ANGLE_SLACK).min(1.0),
                (unit.cross(b.forward).abs() + ANGLE_SLACK).min(1.0),
            )
        } else {
            (1.0, 1.0)
        };
        let across_max = b.half_width * cos_max + b.half_length * sin_max;
        if lat.abs() > half_lane + across_max * (1.0 + 1e-12) {
            return None;
        }
        // The same bounds make `along` below at most `along_max`, so the gap is at least
        // `gap_min` (subtraction is monotonic): a box that cannot come within `bound` is
        // dropped before the angles.
        let along_max = b.half_length * cos_max + b.half_width * sin_max;
        let gap_min = s_b - self.s - along_max * (1.0 + 1e-12) - self.half_length;
        if gap_min > bound {
            return None;
        }
        let rel = b.heading - dir.y.atan2(dir.x);
        let (c, s) = (rel.cos().abs(), rel.sin().abs());
        let across = b.half_width * c + b.half_length * s;
        if lat.abs() > half_lane + across {
            return None;
        }
        let along = b.half_length * c + b.half_width * s;
        Some((s_b - self.s - along - self.half_length, b.speed * rel.cos()))
    }

    /// The nearest leader among `bodies[first..]`, `me` (this agent's slot) skipped: its
    /// index, the gap and its speed along the path; `None`, ∞ and 0 when there is none.
    /// `near` is a buffer.
    fn nearest_leader(
        &self,
        bodies: &[Body],
        first: usize,
        me: usize,
        near: &mut Vec<u32>,
    ) -> (Option<usize>, f64, f64) {
        // Most boxes are behind or far, a coin toss for the branch predictor: the cheap
        // rejections run first without branches, compacting the kept indices, in order.
        near.clear();
        near.resize(bodies.len(), 0);
        let mut kept = 0;
        for (b_index, b) in bodies.iter().enumerate().skip(first) {
            near[kept] = b_index as u32;
            kept += usize::from(!self.is_behind_or_far(b) & (b_index != me));
        }
        let mut best = (None, f64::INFINITY, 0.0);
        for &b_index in &near[..kept] {
            let b_index = b_index as usize;
            if let Some((g, v_lead)) = self.lead_gap_near(&bodies[b_index], best.1)
                && g < best.1
            {
                best = (Some(b_index), g, v_lead);
            }
        }
        best
    }

    /// True when the baseline's leader `(leader, gap)` (this follower at its baseline state) is
    /// still the leader: it has not deviated, and no box that may differ from the baseline
    /// (the ego's, a deviated agent's) is a leader at that gap or nearer. A tie counts as a
    /// change, so the answer is exact whichever box [`Follower::nearest_leader`] would pick.
    fn keeps_baseline_leader(
        &self,
        (leader, gap): (Option<usize>, f64),
        paths: &[ReactivePath],
        scratch: &ReactiveScratch,
    ) -> bool {
        let nearer = |b: &Body| self.lead_gap(b, gap).is_some_and(|(g, _)| g <= gap);
        if nearer(&scratch.bodies[0]) {
            return false;
        }
        scratch.deviated_list.iter().all(|&q| {
            let agent = paths[q].agent;
            let body = agent + 1;
            agent == self.path.agent || (leader != Some(body) && !nearer(&scratch.bodies[body]))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::AgentClass;
    use proptest::prelude::*;

    /// The test of `lead_gap` before its early rejections, kept as the reference they must
    /// agree with.
    fn lead_gap_reference(f: &Follower, b: &Body) -> Option<(f64, f64)> {
        let d = b.center - f.pos;
        let chord = d.norm();
        if chord > f.lookahead || d.dot(f.forward) <= 0.0 {
            return None;
        }
        let (s_b, lat, dir, _) = f.path.project_ahead(f.s, chord, b.center);
        if s_b <= f.s || s_b - f.s > f.lookahead {
            return None;
        }
        let rel = b.heading - dir.y.atan2(dir.x);
        let (c, s) = (rel.cos().abs(), rel.sin().abs());
        let across = b.half_width * c + b.half_length * s;
        if lat.abs() > 0.5 * f.path.params.lane_width + across {
            return None;
        }
        let along = b.half_length * c + b.half_width * s;
        Some((s_b - f.s - along - f.half_length, b.speed * rel.cos()))
    }

    /// An agent on a gentle left curve at `speed`.
    fn curving_agent(speed: f64, curvature: f64) -> Agent {
        let states = (0..AGENT_STEPS)
            .map(|k| {
                let s = speed * k as f64 * SCENE_DT;
                let heading = curvature * s;
                let (x, y) = if curvature.abs() < 1e-9 {
                    (s, 0.0)
                } else {
                    (heading.sin() / curvature, (1.0 - heading.cos()) / curvature)
                };
                AgentState {
                    x,
                    y,
                    heading,
                    speed,
                }
            })
            .collect();
        Agent {
            id: 1,
            class: AgentClass::Vehicle,
            length: 4.8,
            width: 1.9,
            states,
            reaction: Reaction::Idm(IdmReaction::follower(3.5)),
            past: Vec::new(),
        }
    }

    proptest! {
        /// The bucketed search finds the binary search's point for any arc length: paths with
        /// stops (zero-length segments), slow crawls and fast stretches; lengths drawn at,
        /// one ulp beside and between the points' arc lengths, before the start, past the end,
        /// infinite and NaN.
        #[test]
        fn the_bucketed_search_is_the_binary_search(
            speeds in proptest::collection::vec(
                prop_oneof![Just(0.0f64), 0.0f64..0.5, 0.0f64..40.0], AGENT_STEPS),
            picks in proptest::collection::vec((0usize..AGENT_STEPS + 1, 0u8..6, -1.0f64..1.0), 64),
        ) {
            let mut x = 0.0;
            let states = speeds
                .iter()
                .map(|&v| {
                    x += v * SCENE_DT;
                    AgentState { x, y: 0.1 * x.sin(), heading: 0.0, speed: v }
                })
                .collect();
            let agent = Agent { states, ..curving_agent(1.0, 0.0) };
            let path = ReactivePath::of(0, &agent).unwrap();
            let total = path.arc[path.arc.len() - 1];
            for (i, kind, f) in picks {
                let a = path.arc[i.min(path.arc.len() - 1)];
                let s = match kind {
                    0 => a,
                    1 => f64::from_bits(a.to_bits() + 1),
                    2 => if a > 0.0 { f64::from_bits(a.to_bits() - 1) } else { -1e-300 },
                    3 => (f + 1.0) * 0.5 * total,
                    4 => -5.0 + f * 60.0 + if f > 0.0 { total } else { 0.0 },
                    _ => [f64::INFINITY, f64::NAN, f64::NEG_INFINITY][(f.abs() * 2.99) as usize],
                };
                prop_assert_eq!(path.first_beyond(s), path.arc.partition_point(|&a| a <= s), "s = {}", s);
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        /// The early rejections never change the answer, also for boxes placed right at the
        /// look-ahead distance and right at the lane test's bound.
        #[test]
        fn early_rejections_give_the_reference_answer(
            speed in 0.0f64..35.0,
            curvature in -0.02f64..0.02,
            step in 0usize..40,
            place in 0u8..4,
            bound_pick in 0u8..3,
            bound_offset in -3.0f64..3.0,
            along in -10.0f64..90.0,
            lateral in -8.0f64..8.0,
            hair in -1.0f64..1.0,
            hair_exponent in 9i32..16,
            heading in -3.2f64..3.2,
            half_length in 0.2f64..8.0,
            half_width in 0.2f64..1.5,
        ) {
            // A relative offset from 1e-9 down to below the rounding of a double.
            let tiny = hair * 10f64.powi(-hair_exponent);
            let agent = curving_agent(speed, curvature);
            let path = ReactivePath::of(0, &agent).unwrap();
            let here = agent.states[step];
            let progress = Progress { s: path.arc_at(step), v: speed, on_replay: true };
            let f = Follower::new(&path, &agent, here, Vec2::from_angle(here.heading), progress);
            let forward = Vec2::from_angle(here.heading);
            let left = forward.perp();
            let pos = Vec2::new(here.x, here.y);
            let center = match place {
                // Anywhere around.
                0 => pos + forward * along + left * lateral,
                // At the look-ahead distance, a hair inside or outside.
                1 => pos + Vec2::from_angle(here.heading + lateral * 0.05) * f.lookahead * (1.0 + tiny),
                // Beside the path at the lane test's bound for this heading (the path's
                // direction taken as the follower's), a hair inside or outside.
                3 => {
                    let rel = heading - here.heading;
                    let across = half_width * rel.cos().abs() + half_length * rel.sin().abs();
                    let bound = 0.5 * path.params.lane_width + across;
                    let sign = if lateral < 0.0 { -1.0 } else { 1.0 };
                    pos + forward * along.abs() + left * (sign * bound * (1.0 + tiny))
                }
                // Beside the path at the coarse lane bound, a hair inside or outside.
                _ => {
                    let bound = 0.5 * path.params.lane_width + half_width + half_length;
                    let sign = if lateral < 0.0 { -1.0 } else { 1.0 };
                    pos + forward * along.abs() + left * (sign * bound * (1.0 + tiny))
                }
            };
            let forward_b = Vec2::from_angle(heading);
            let b = Body { center, heading, forward: forward_b, speed: 10.0, half_length, half_width };
            let bits = |r: Option<(f64, f64)>| r.map(|(g, v)| (g.to_bits(), v.to_bits()));
            let reference = lead_gap_reference(&f, &b);
            prop_assert_eq!(bits(f.lead_gap(&b, f64::INFINITY)), bits(reference));
            // With a bound: every answer is the reference's, and a leader within the bound is
            // always answered (bounds at the reference's gap, a hair beside it, and anywhere).
            let bound = match (bound_pick, reference) {
                (0, Some((g, _))) => g,
                (1, Some((g, _))) => g + tiny * g.abs().max(1.0),
                _ => bound_offset * 30.0,
            };
            let pruned = f.lead_gap(&b, bound);
            prop_assert!(pruned.is_none() || bits(pruned) == bits(reference));
            if reference.is_some_and(|(g, _)| g <= bound) {
                prop_assert_eq!(bits(pruned), bits(reference));
            }
        }
    }
}
