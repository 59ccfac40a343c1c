//! What a perception stack gives a learned planner or scorer: current boxes (noisy, with misses on
//! the hard split), map polylines, route and ego status; never the future. Flattened into a
//! fixed-size token layout.
//!
//! # Token layout (`f32`, row-major `[TOKENS, TOKEN_DIM]`, `TOKEN_DIM` = 16)
//!
//! | rows | what | columns (unused columns are 0) |
//! |---|---|---|
//! | 0 | ego status | speed, accel, yaw rate, steering, command one-hot ×4 (left, straight, right, unknown), then the (x, y) of the ego rear axle at −1.0 s and −0.5 s, split noise scale |
//! | 1 ..= 32 | agents, nearest first | present (1/0), x, y, cos h, sin h, length, width, vx, vy (ego frame), class one-hot ×4 (vehicle, cyclist, pedestrian, static) |
//! | 33 ..= 56 | map lanes, nearest first | present, on-route, is-connector, width, speed limit, then 5 points (x, y) of the centreline resampled every 10 m from the point nearest the ego |
//! | 57 ..= 60 | route | present, then 7 points (x, y) of the route centreline every 10 m ahead |
//!
//! Missing agents and lanes are all-zero rows (present = 0).

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::geometry::Vec2;
use crate::scene::{AgentClass, LaneKind, Scene};

/// Columns per token.
pub const TOKEN_DIM: usize = 16;
/// Agent tokens.
pub const MAX_AGENTS: usize = 32;
/// Lane tokens.
pub const MAX_LANES: usize = 24;
/// Route tokens.
pub const ROUTE_TOKENS: usize = 4;
/// All tokens: 1 ego + agents + lanes + route.
pub const TOKENS: usize = 1 + MAX_AGENTS + MAX_LANES + ROUTE_TOKENS;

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
}

impl Default for PerceptionNoise {
    fn default() -> Self {
        Self {
            position: 0.15,
            heading: 0.03,
            speed: 0.3,
            miss_at_50m: 0.05,
        }
    }
}

impl Observation {
    /// Perceives `scene` at t = 0 with the scene's noise scale, deterministically from `seed`.
    pub fn perceive(scene: &Scene, seed: u64) -> Observation {
        Self::perceive_with(scene, seed, &PerceptionNoise::default())
    }

    /// As [`Observation::perceive`] with an explicit noise model.
    pub fn perceive_with(scene: &Scene, seed: u64, noise: &PerceptionNoise) -> Observation {
        let k = scene.perception_noise;
        let mut rng = Pcg64Mcg::seed_from_u64(seed ^ scene.id.seed.rotate_left(17));
        let std = Normal::new(0.0, 1.0).expect("unit normal");
        let mut agents = Vec::new();
        for a in &scene.agents {
            let s = a.states[0];
            let c = Vec2::new(s.x, s.y);
            let dist = c.norm();
            let miss = (noise.miss_at_50m * k * dist / 50.0).min(0.9);
            if rng.random::<f64>() < miss {
                continue;
            }
            let sp = (noise.position * k * dist / 10.0).max(0.05 * k);
            let mut n = || std.sample(&mut rng);
            agents.push(PerceivedAgent {
                class: a.class,
                center: Vec2::new(s.x + sp * n(), s.y + sp * n()),
                heading: s.heading + noise.heading * k * n(),
                speed: (s.speed + noise.speed * k * n()).max(0.0),
                length: (a.length * (1.0 + 0.05 * k * n())).max(0.2),
                width: (a.width * (1.0 + 0.05 * k * n())).max(0.2),
            });
        }
        let tokens = tokens(scene, &agents);
        Observation { agents, tokens }
    }
}

fn tokens(scene: &Scene, agents: &[PerceivedAgent]) -> Vec<f32> {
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
        let r = row(1 + i);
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
    }

    let o = Vec2::new(0.0, 0.0);
    let mut lanes: Vec<(f64, usize)> = scene
        .map
        .lanes
        .iter()
        .enumerate()
        .map(|(i, l)| (l.centerline.project(o).distance, i))
        .collect();
    lanes.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (slot, (_, li)) in lanes.iter().take(MAX_LANES).enumerate() {
        let l = &scene.map.lanes[*li];
        let r = row(1 + MAX_AGENTS + slot);
        t[r] = 1.0;
        t[r + 1] = l.on_route as u8 as f32;
        t[r + 2] = (l.kind == LaneKind::Connector) as u8 as f32;
        t[r + 3] = l.width as f32;
        t[r + 4] = l.speed_limit as f32;
        let s0 = l.centerline.project(o).s;
        for k in 0..5 {
            let s = (s0 + 10.0 * k as f64).min(l.centerline.length());
            let (p, _) = l.centerline.sample(s);
            t[r + 5 + 2 * k] = p.x as f32;
            t[r + 6 + 2 * k] = p.y as f32;
        }
    }

    let s0 = scene.route.project(o).s;
    for slot in 0..ROUTE_TOKENS {
        let r = row(1 + MAX_AGENTS + MAX_LANES + slot);
        t[r] = 1.0;
        for k in 0..7 {
            let s = (s0 + 10.0 * (slot * 7 + k) as f64).min(scene.route.length());
            let (p, _) = scene.route.sample(s);
            t[r + 1 + 2 * k] = p.x as f32;
            t[r + 2 + 2 * k] = p.y as f32;
        }
    }
    t
}
