//! What a perception stack gives a learned planner or scorer: current boxes (noisy, with misses on
//! the hard split) with a tracker's yaw rate and acceleration, map polylines, the outline of the
//! drivable area, route and ego status; never the future. Flattened into a fixed-size token
//! layout, version [`OBSERVATION_LAYOUT_VERSION`] = 2.
//!
//! # Token layout v2 (`f32`, row-major `[TOKENS, TOKEN_DIM]` = `[199, 16]`)
//!
//! | rows | type ([`token_types`]) | columns (unused columns are 0) |
//! |---|---|---|
//! | 0 | 0 ego | speed, accel, yaw rate, steering, command one-hot ×4 (cols 4..=7: left, straight, right, unknown), (x, y) of the rear axle at −1.0 s (8, 9) and −0.5 s (10, 11), split noise scale (12) |
//! | 1 ..= 32 | 1 agent | nearest first ([`MAX_AGENTS`]): present, x, y, cos h, sin h, length, width, vx, vy (ego frame), class one-hot ×4 (9..=12: vehicle, cyclist, pedestrian, static), yaw rate (13, rad/s), longitudinal acceleration (14, m/s²) |
//! | 33 ..= 128 | 2 lane segment | nearest first ([`LANE_TOKENS`]): present, on-route, is-connector, width, speed limit, 5 points (x, y) every 5 m along the centreline (cols 5..=14), arc length of the first point relative to the lane point nearest the ego (15, m) |
//! | 129 ..= 192 | 3 boundary segment | nearest first ([`BOUNDARY_TOKENS`]): present, 7 points (x, y) along the outline of the drivable area (cols 1..=14), ≤ 3 m apart, the drivable area on the **left** of the direction of travel; number of valid points (15, 2..=7); unused point slots repeat the last valid point |
//! | 193 ..= 198 | 4 route | [`ROUTE_TOKENS`]: present, 7 points (x, y) every 5 m along the route; token j starts at s_ego − 10 m + 30 m·j, consecutive tokens share their end point (−10 … +170 m) |
//!
//! Absent rows are all zero (present = 0).
//!
//! * **Lane segments**: every lane's centreline is cut into consecutive 20 m segments (5 points,
//!   consecutive segments share end points) from max(0, s_ego − 20 m) until they cover
//!   min(length, s_ego + 160 m), s_ego being the projection of the ego origin on that lane; a
//!   point past the lane's end repeats the end. Segments whose nearest point is within
//!   [`MAP_RANGE`] are sorted by that distance and the nearest [`LANE_TOKENS`] kept: on the ego's
//!   road they reach 160 m ahead, a 4 s trajectory at 35 m/s plus the car.
//! * **Boundary**: [`crate::scene::Map::drivable_boundary`] (the outline of the union of
//!   `map.areas`, shared edges left out), cut into pieces of 7 points that share end points;
//!   pieces within [`MAP_RANGE`] sorted by distance, the nearest [`BOUNDARY_TOKENS`] kept.
//! * **Agent yaw rate and acceleration** come from a tracker over [`crate::scene::Agent::past`] (never
//!   the future): the mean of the backward differences from the oldest past state to t = 0, i.e.
//!   (x(0) − x(t_oldest)) / |t_oldest|, exact for a constant yaw rate or acceleration and lagging
//!   a change by half the window; plus perception noise ([`PerceptionNoise::yaw_rate`],
//!   [`PerceptionNoise::accel`], × the scene's noise scale). 0 when the past is empty.
//! * **Route**: sampled along [`crate::Scene::route`], clamped to its ends; a token that lies
//!   wholly beyond an end is absent.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use toad_kin::wrap_angle;

use crate::geometry::{Vec2, point_segment_distance};
use crate::scene::{
    AGENT_STEPS, Agent, AgentClass, AgentState, LaneKind, Reaction, SCENE_DT, Scene,
};

// The spacing of the outline points the boundary tokens hold.
pub use crate::boundary::BOUNDARY_STEP;

/// The version of the token layout described in this module (1: 61 rows, no boundary).
pub const OBSERVATION_LAYOUT_VERSION: u32 = 2;
/// The layout's name as a scorer module declares it (its `observation_layout()` method, see
/// docs/scorer-contract.md): `toad-sim/<version>`. toad-eval refuses a module that declares
/// another one, so no scorer ever runs on tokens it was not trained on.
pub const OBSERVATION_LAYOUT: &str = "toad-sim/2";
/// Columns per token.
pub const TOKEN_DIM: usize = 16;
/// Agent tokens.
pub const MAX_AGENTS: usize = 32;
/// Lane-centreline segment tokens.
pub const LANE_TOKENS: usize = 96;
/// Drivable-area boundary segment tokens.
pub const BOUNDARY_TOKENS: usize = 64;
/// Route tokens.
pub const ROUTE_TOKENS: usize = 6;
/// All tokens: 1 ego + agents + lane segments + boundary segments + route.
pub const TOKENS: usize = 1 + MAX_AGENTS + LANE_TOKENS + BOUNDARY_TOKENS + ROUTE_TOKENS;
/// First agent row.
pub const AGENT_ROW: usize = 1;
/// First lane-segment row.
pub const LANE_ROW: usize = AGENT_ROW + MAX_AGENTS;
/// First boundary-segment row.
pub const BOUNDARY_ROW: usize = LANE_ROW + LANE_TOKENS;
/// First route row.
pub const ROUTE_ROW: usize = BOUNDARY_ROW + BOUNDARY_TOKENS;
/// Lane and boundary segments farther than this from the ego are left out (m).
pub const MAP_RANGE: f64 = 200.0;

/// Lane segments: length (m), points, and how far behind / ahead of the ego they reach (m).
const LANE_SEGMENT: f64 = 20.0;
const LANE_POINTS: usize = 5;
const LANE_BEHIND: f64 = 20.0;
const LANE_AHEAD: f64 = 160.0;
/// Route tokens: points, their spacing (m), and where token 0 starts relative to the ego (m).
const ROUTE_POINTS: usize = 7;
const ROUTE_STEP: f64 = 5.0;
const ROUTE_START: f64 = -10.0;
/// Points per boundary token.
const BOUNDARY_POINTS: usize = 7;

/// The type of each row: 0 ego, 1 agent, 2 lane segment, 3 boundary segment, 4 route.
pub fn token_types() -> [u8; TOKENS] {
    let mut t = [0u8; TOKENS];
    t[AGENT_ROW..LANE_ROW].fill(1);
    t[LANE_ROW..BOUNDARY_ROW].fill(2);
    t[BOUNDARY_ROW..ROUTE_ROW].fill(3);
    t[ROUTE_ROW..].fill(4);
    t
}

/// One perceived agent at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PerceivedAgent {
    /// Estimated class.
    pub class: AgentClass,
    /// Estimated box centre.
    pub center: Vec2,
    /// Estimated heading.
    pub heading: f64,
    /// Estimated speed.
    pub speed: f64,
    /// Estimated length.
    pub length: f64,
    /// Estimated width.
    pub width: f64,
    /// Tracked yaw rate (rad/s; 0 without a past).
    #[serde(default)]
    pub yaw_rate: f64,
    /// Tracked longitudinal acceleration (m/s²; 0 without a past).
    #[serde(default)]
    pub accel: f64,
}

/// How a perceived agent is predicted to move from its state at t = 0
/// ([`PerceivedAgent::predicted`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentMotion {
    /// Straight on at the perceived speed (what the learned scorers' clearance features assume).
    ConstantVelocity,
    /// The perceived yaw rate and acceleration held (CTRA), the speed never below 0.
    ConstantTurnAccel,
}

impl AgentMotion {
    /// Both, in table order.
    pub const ALL: [AgentMotion; 2] = [
        AgentMotion::ConstantVelocity,
        AgentMotion::ConstantTurnAccel,
    ];

    /// A short name for tables.
    pub fn label(self) -> &'static str {
        match self {
            AgentMotion::ConstantVelocity => "constant velocity",
            AgentMotion::ConstantTurnAccel => "constant turn rate and acceleration",
        }
    }
}

impl PerceivedAgent {
    /// This agent as a scene agent with id `id` whose [`AGENT_STEPS`] states follow `motion`
    /// from the perceived state (midpoint integration at [`SCENE_DT`]), replayed whatever the
    /// ego does: a reaction to the ego is what a scorer would have to learn.
    pub fn predicted(&self, id: u32, motion: AgentMotion) -> Agent {
        let mut heading = wrap_angle(self.heading);
        let mut speed = self.speed.max(0.0);
        let (mut x, mut y) = (self.center.x, self.center.y);
        let (yaw_rate, accel) = match motion {
            AgentMotion::ConstantVelocity => (0.0, 0.0),
            AgentMotion::ConstantTurnAccel => (self.yaw_rate, self.accel),
        };
        let mut states = Vec::with_capacity(AGENT_STEPS);
        states.push(AgentState {
            x,
            y,
            heading,
            speed,
        });
        for _ in 1..AGENT_STEPS {
            let next_speed = (speed + accel * SCENE_DT).max(0.0);
            let mean_speed = 0.5 * (speed + next_speed);
            let mid = heading + 0.5 * yaw_rate * SCENE_DT;
            x += mean_speed * SCENE_DT * mid.cos();
            y += mean_speed * SCENE_DT * mid.sin();
            heading = wrap_angle(heading + yaw_rate * SCENE_DT);
            speed = next_speed;
            states.push(AgentState {
                x,
                y,
                heading,
                speed,
            });
        }
        Agent {
            id,
            class: self.class,
            length: self.length,
            width: self.width,
            states,
            reaction: Reaction::Replay,
            past: Vec::new(),
        }
    }
}

/// The perception output of one scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Detected agents (noisy; some missed).
    pub agents: Vec<PerceivedAgent>,
    /// Fixed-size tokens, `[TOKENS × TOKEN_DIM]`.
    pub tokens: Vec<f32>,
}

/// Noise of the perception model at scale 1 (navtest); navhard scenes scale it up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerceptionNoise {
    /// Position noise std (m) at 10 m distance (grows linearly with distance, floor 0.05 m).
    pub position: f64,
    /// Heading noise std (rad).
    pub heading: f64,
    /// Speed noise std (m/s).
    pub speed: f64,
    /// Miss probability at 50 m (grows linearly with distance).
    pub miss_at_50m: f64,
    /// Std of the tracked yaw rate's error (rad/s).
    pub yaw_rate: f64,
    /// Std of the tracked acceleration's error (m/s²).
    pub accel: f64,
}

impl Default for PerceptionNoise {
    fn default() -> Self {
        Self {
            position: 0.15,
            heading: 0.03,
            speed: 0.3,
            miss_at_50m: 0.05,
            yaw_rate: 0.02,
            accel: 0.3,
        }
    }
}

impl PerceptionNoise {
    /// No noise and no misses (the box sizes still get the scene's 5 % × noise scale; set
    /// [`crate::Scene::perception_noise`] to 0 for exact perception).
    pub const NONE: PerceptionNoise = PerceptionNoise {
        position: 0.0,
        heading: 0.0,
        speed: 0.0,
        miss_at_50m: 0.0,
        yaw_rate: 0.0,
        accel: 0.0,
    };
}

/// Yaw rate and longitudinal acceleration at t = 0 from `a`'s past (see the module
/// documentation); (0, 0) without a past or a current state.
fn track(a: &Agent) -> (f64, f64) {
    let (Some(oldest), Some(now)) = (a.past.first(), a.states.first()) else {
        return (0.0, 0.0);
    };
    let span = a.past.len() as f64 * SCENE_DT;
    // Wrapped step by step, so a heading crossing ±π adds no 2π.
    let mut turn = 0.0;
    let mut prev = oldest.heading;
    for s in a.past.iter().skip(1).chain(std::iter::once(now)) {
        turn += wrap_angle(s.heading - prev);
        prev = s.heading;
    }
    (turn / span, (now.speed - oldest.speed) / span)
}

impl Observation {
    /// Perceives `scene` at t = 0 with the scene's noise scale, deterministically from `seed`.
    /// It computes the drivable area's outline each time; [`crate::SceneEval::perceive`] keeps
    /// it per scene.
    pub fn perceive(scene: &Scene, seed: u64) -> Observation {
        Self::perceive_with(scene, seed, &PerceptionNoise::default())
    }

    /// As [`Observation::perceive`] with an explicit noise model. An agent without states (an
    /// invalid scene) is not perceived.
    pub fn perceive_with(scene: &Scene, seed: u64, noise: &PerceptionNoise) -> Observation {
        let outline = scene.map.drivable_boundary(MAP_RANGE);
        Self::perceive_outlined(scene, &outline, seed, noise)
    }

    /// As [`Observation::perceive_with`], with `outline` the scene's
    /// `map.drivable_boundary(MAP_RANGE)`.
    pub(crate) fn perceive_outlined(
        scene: &Scene,
        outline: &[Vec<Vec2>],
        seed: u64,
        noise: &PerceptionNoise,
    ) -> Observation {
        let k = scene.perception_noise;
        let mut rng = Pcg64Mcg::seed_from_u64(seed ^ scene.id.seed.rotate_left(17));
        // The tracker's noise has its own stream, so the draws of layout 1 are unchanged.
        let mut track_rng =
            Pcg64Mcg::seed_from_u64(seed ^ scene.id.seed.rotate_left(41) ^ 0x7EAC_0002);
        let mut agents = Vec::new();
        for a in &scene.agents {
            let yaw_noise: f64 = StandardNormal.sample(&mut track_rng);
            let accel_noise: f64 = StandardNormal.sample(&mut track_rng);
            let Some(s) = a.states.first().copied() else {
                continue;
            };
            let c = Vec2::new(s.x, s.y);
            let dist = c.norm();
            let miss = (noise.miss_at_50m * k * dist / 50.0).min(0.9);
            if rng.random::<f64>() < miss {
                continue;
            }
            let sp = (noise.position * k * dist / 10.0).max(0.05 * k);
            let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
            let (yaw_rate, accel) = track(a);
            agents.push(PerceivedAgent {
                class: a.class,
                center: Vec2::new(s.x + sp * n(), s.y + sp * n()),
                heading: s.heading + noise.heading * k * n(),
                speed: (s.speed + noise.speed * k * n()).max(0.0),
                length: (a.length * (1.0 + 0.05 * k * n())).max(0.2),
                width: (a.width * (1.0 + 0.05 * k * n())).max(0.2),
                yaw_rate: yaw_rate + noise.yaw_rate * k * yaw_noise,
                accel: accel + noise.accel * k * accel_noise,
            });
        }
        let tokens = tokens(scene, outline, &agents);
        Observation { agents, tokens }
    }
}

/// Distance from the origin to the polyline through `pts`.
fn polyline_distance(pts: &[Vec2]) -> f64 {
    let o = Vec2::new(0.0, 0.0);
    match pts {
        [] => f64::INFINITY,
        [p] => p.norm(),
        _ => pts
            .windows(2)
            .map(|w| point_segment_distance(o, w[0], w[1]))
            .fold(f64::INFINITY, f64::min),
    }
}

fn tokens(scene: &Scene, outline: &[Vec<Vec2>], agents: &[PerceivedAgent]) -> Vec<f32> {
    let mut t = vec![0.0f32; TOKENS * TOKEN_DIM];
    let e = &scene.ego;
    let row = |i: usize| i * TOKEN_DIM;
    let r = row(0);
    t[r] = e.speed as f32;
    t[r + 1] = e.accel as f32;
    t[r + 2] = e.yaw_rate as f32;
    t[r + 3] = e.steering_angle as f32;
    t[r + 4 + e.command.index()] = 1.0;
    let h = &e.history;
    if h.len() >= 11 {
        let p1 = h[h.len() - 11].pose;
        let p2 = h[h.len() - 6].pose;
        t[r + 8] = p1.x as f32;
        t[r + 9] = p1.y as f32;
        t[r + 10] = p2.x as f32;
        t[r + 11] = p2.y as f32;
    }
    t[r + 12] = scene.perception_noise as f32;

    let mut order: Vec<&PerceivedAgent> = agents.iter().collect();
    order.sort_by(|a, b| a.center.norm().total_cmp(&b.center.norm()));
    for (i, a) in order.iter().take(MAX_AGENTS).enumerate() {
        let r = row(AGENT_ROW + i);
        let (s, c) = a.heading.sin_cos();
        let vals = [
            1.0,
            a.center.x,
            a.center.y,
            c,
            s,
            a.length,
            a.width,
            a.speed * c,
            a.speed * s,
        ];
        for (j, v) in vals.iter().enumerate() {
            t[r + j] = *v as f32;
        }
        let ci = AgentClass::ALL
            .iter()
            .position(|k| *k == a.class)
            .unwrap_or(0);
        t[r + 9 + ci] = 1.0;
        t[r + 13] = a.yaw_rate as f32;
        t[r + 14] = a.accel as f32;
    }

    lane_tokens(scene, &mut t[row(LANE_ROW)..row(BOUNDARY_ROW)]);
    boundary_tokens(outline, &mut t[row(BOUNDARY_ROW)..row(ROUTE_ROW)]);
    route_tokens(scene, &mut t[row(ROUTE_ROW)..]);
    t
}

/// A lane segment before sorting.
struct LaneSegment {
    distance: f64,
    lane: usize,
    /// Arc length of the first point relative to the ego's projection (m).
    start: f64,
    points: [Vec2; LANE_POINTS],
}

fn lane_tokens(scene: &Scene, out: &mut [f32]) {
    let o = Vec2::new(0.0, 0.0);
    let mut segments = Vec::new();
    for (li, l) in scene.map.lanes.iter().enumerate() {
        let c = &l.centerline;
        let len = c.length();
        let s_ego = c.project(o).s;
        let (a, b) = (
            (s_ego - LANE_BEHIND).max(0.0),
            (s_ego + LANE_AHEAD).min(len),
        );
        // At least one segment, however short the covered stretch.
        let n = ((b - a) / LANE_SEGMENT - 1e-9).ceil().max(1.0) as usize;
        for j in 0..n {
            let start = a + LANE_SEGMENT * j as f64;
            let points = std::array::from_fn(|k| {
                let step = LANE_SEGMENT / (LANE_POINTS - 1) as f64;
                c.sample((start + step * k as f64).min(len)).0
            });
            let distance = polyline_distance(&points);
            if distance <= MAP_RANGE {
                segments.push(LaneSegment {
                    distance,
                    lane: li,
                    start: start - s_ego,
                    points,
                });
            }
        }
    }
    // Stable: equal distances keep the map's order.
    segments.sort_by(|x, y| x.distance.total_cmp(&y.distance));
    for (seg, r) in segments.iter().zip(out.chunks_exact_mut(TOKEN_DIM)) {
        let l = &scene.map.lanes[seg.lane];
        r[0] = 1.0;
        r[1] = l.on_route as u8 as f32;
        r[2] = (l.kind == LaneKind::Connector) as u8 as f32;
        r[3] = l.width as f32;
        r[4] = l.speed_limit as f32;
        for (k, p) in seg.points.iter().enumerate() {
            r[5 + 2 * k] = p.x as f32;
            r[6 + 2 * k] = p.y as f32;
        }
        r[15] = seg.start as f32;
    }
}

fn boundary_tokens(runs: &[Vec<Vec2>], out: &mut [f32]) {
    let step = BOUNDARY_POINTS - 1;
    let mut pieces: Vec<(f64, &[Vec2])> = Vec::new();
    for run in runs.iter() {
        let mut i = 0;
        while i + 1 < run.len() {
            let piece = &run[i..(i + BOUNDARY_POINTS).min(run.len())];
            let d = polyline_distance(piece);
            if d <= MAP_RANGE {
                pieces.push((d, piece));
            }
            i += step;
        }
    }
    pieces.sort_by(|x, y| x.0.total_cmp(&y.0));
    for ((_, piece), r) in pieces.iter().zip(out.chunks_exact_mut(TOKEN_DIM)) {
        r[0] = 1.0;
        for k in 0..BOUNDARY_POINTS {
            let p = piece[k.min(piece.len() - 1)];
            r[1 + 2 * k] = p.x as f32;
            r[2 + 2 * k] = p.y as f32;
        }
        r[15] = piece.len() as f32;
    }
}

fn route_tokens(scene: &Scene, out: &mut [f32]) {
    let route = &scene.route;
    let len = route.length();
    let s0 = route.project(Vec2::new(0.0, 0.0)).s;
    let span = ROUTE_STEP * (ROUTE_POINTS - 1) as f64;
    for (j, r) in out.chunks_exact_mut(TOKEN_DIM).enumerate() {
        let a = s0 + ROUTE_START + span * j as f64;
        if a + span <= 0.0 || a >= len {
            continue;
        }
        r[0] = 1.0;
        for k in 0..ROUTE_POINTS {
            let (p, _) = route.sample((a + ROUTE_STEP * k as f64).clamp(0.0, len));
            r[1 + 2 * k] = p.x as f32;
            r[2 + 2 * k] = p.y as f32;
        }
    }
}
