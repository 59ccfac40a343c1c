//! A drawn world (map, agents, ego motion over t = −1.0 … 5 s) and its frames: the scene at
//! t = 0 or 0.5 s earlier, with its expert, redrawn while the expert is not clean.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use toad_kin::{Pose, Trajectory, wrap_angle};

use super::highway::{gen_highway, gen_highway_merge};
use super::road::{Ctx, Layout, SCENE_FORWARD, difficulty, follow};
use super::urban::{gen_intersection, gen_straight_family};
use super::{PREV_STEPS, WORLD_T0, scene_seed};
use crate::SimError;
use crate::geometry::{Polygon, Polyline, Vec2};
use crate::reference::Expert;
use crate::scene::{
    AGENT_PAST_STEPS, AGENT_STEPS, Agent, AgentClass, AgentState, Area, EgoHistoryState, EgoState,
    Family, HISTORY_STEPS, IdmReaction, Lane, Map, Reaction, SCENE_DT, Scene, SceneId, Split,
    TRAJ_POSES,
};
use crate::sim::{EgoSimState, VehicleParams};

/// How many times a scene whose expert collides or leaves the road is redrawn.
const MAX_TRIES: u64 = 8;

/// Generates scene `index` of `split` from `seed`, of family `family` (or one drawn from the
/// seed when `None`).
///
/// Like NAVSIM's logs, where the human driver does not crash, a draw whose expert has an
/// at-fault collision or leaves the drivable area is redrawn (from a seed derived from `seed`
/// and the attempt), up to 8 times; the last draw is kept otherwise.
pub fn generate_scene(
    split: Split,
    index: u64,
    seed: u64,
    family: Option<Family>,
) -> Result<Scene, SimError> {
    Ok(accepted_world(split, index, seed, family, Horizon::SCENE)?.1)
}

/// The scene of [`generate_scene`] and its previous frame, 0.5 s earlier, as
/// `(previous, current)`: the same world (map, agents, ego motion) seen from the ego's pose at
/// t = −0.5 s, with its own expert. Plan and score both, then
/// [`crate::metrics::two_frame_comfort`] gives EC for the current frame.
pub fn generate_scene_pair(
    split: Split,
    index: u64,
    seed: u64,
    family: Option<Family>,
) -> Result<(Scene, Scene), SimError> {
    let (world, current) = accepted_world(split, index, seed, family, Horizon::SCENE)?;
    Ok((world.frame(PREV_STEPS)?.scene, current))
}

/// The world of `horizon` drawn for scene `index` and its current frame: redrawn while the
/// frame's expert is not clean, up to [`MAX_TRIES`] times (the last draw is kept otherwise).
pub(super) fn accepted_world(
    split: Split,
    index: u64,
    seed: u64,
    family: Option<Family>,
    horizon: Horizon,
) -> Result<(World, Scene), SimError> {
    let mut last = None;
    for attempt in 0..MAX_TRIES {
        let s = if attempt == 0 {
            seed
        } else {
            scene_seed(seed, 0xA77E_0000 + attempt)
        };
        let world = draw_world(split, index, s, family, horizon)?;
        let frame = world.frame(0)?;
        if frame.expert_clean {
            return Ok((world, frame.scene));
        }
        last = Some((world, frame.scene));
    }
    last.ok_or_else(|| SimError::InvalidArgument("no scene generated".into()))
}

/// Adds, with a probability that grows with traffic, a vehicle following the ego on its route
/// at about the ego's speed, 1–2 s behind. It is drawn from its own generator (seeded from the
/// scene seed) so the rest of the scene is what it was before followers existed.
fn ego_follower(ctx: &mut Ctx, family: Family, layout: &Layout, seed: u64) {
    let mut rng = Pcg64Mcg::seed_from_u64(scene_seed(seed, 0xF011_0000));
    if family == Family::NarrowPassage || rng.random::<f64>() >= 0.4 * ctx.d.traffic {
        return;
    }
    let veh = VehicleParams::PACIFICA;
    let v = layout.ego_speed * rng.random_range(0.9..1.1);
    let gap = 2.0 + v * rng.random_range(1.0..2.0);
    let length = rng.random_range(4.2..5.2);
    let width = rng.random_range(1.8..2.1);
    let s_ego = layout.route.project(Vec2::new(0.0, 0.0)).s;
    let s0 = s_ego - veh.rear_length - gap - 0.5 * length;
    let states = follow(ctx.forward, &layout.route, s0, v, |_, _| 0.0, |_| 0.0);
    ctx.background.push(ctx.next_agent);
    ctx.push(AgentClass::Vehicle, length, width, states);
}

/// The on-route lane the ego's rear axle (the origin) is in at t = 0.
pub(super) fn ego_lane(map: &Map) -> Option<&Lane> {
    map.lanes
        .iter()
        .find(|l| l.on_route && l.polygon.contains(Vec2::new(0.0, 0.0)))
}

/// Marks the background vehicles an ego trajectory can get in front of as IDM-reactive: moving
/// in the route's direction, in the ego lane or a neighbouring one, and behind the ego's front
/// bumper at t = 0 or slow enough for the ego to overtake them within the 4 s horizon.
fn mark_reactive(agents: &mut [Agent], background: &[u32], layout: &Layout) {
    let veh = VehicleParams::PACIFICA;
    let origin = Vec2::new(0.0, 0.0);
    let s_ego = layout.route.project(origin).s;
    let lane_width = ego_lane(&layout.map)
        .or_else(|| layout.map.lanes.first())
        .map_or(3.5, |l| l.width);
    for a in agents.iter_mut() {
        if a.class != AgentClass::Vehicle || !background.contains(&a.id) {
            continue;
        }
        let st = a.states[WORLD_T0];
        let pr = layout.route.project(Vec2::new(st.x, st.y));
        let same_direction = wrap_angle(st.heading - pr.heading).abs() < 45f64.to_radians();
        let near_lane = pr.lateral.abs() < 1.5 * lane_width;
        let overtake = 4.0 * (layout.ego_speed - st.speed).max(0.0);
        let rear = pr.s - s_ego - 0.5 * a.length;
        if st.speed > 0.5 && same_direction && near_lane && rear < veh.front_length + overtake {
            a.reaction = Reaction::Idm(IdmReaction::follower(lane_width));
        }
    }
}

/// How long a drawn world lasts: its agents' states and how far its roads reach.
#[derive(Debug, Clone, Copy)]
pub(super) struct Horizon {
    /// States every agent gets from t = −0.5 s on.
    pub(super) forward: usize,
    /// Straight road added past every road's end (m).
    pub(super) road_extra: f64,
}

impl Horizon {
    /// A scene's world: to t = 5 s, the roads as drawn.
    pub(super) const SCENE: Horizon = Horizon {
        forward: SCENE_FORWARD,
        road_extra: 0.0,
    };
}

/// Everything drawn for a scene (or an episode), in the current frame's coordinates, from
/// t = −1.0 s.
pub(super) struct World {
    pub(super) id: SceneId,
    pub(super) family: Family,
    pub(super) layout: Layout,
    /// Agents with `WORLD_T0 + AGENT_STEPS` states from t = −1.0 s (a scene's world; an
    /// episode's has `AGENT_PAST_STEPS + horizon.forward`).
    pub(super) agents: Vec<Agent>,
    /// Ego states every 0.1 s from t = −2.0 s to 0 (21 states).
    pub(super) ego_track: Vec<EgoHistoryState>,
    pub(super) kappa: f64,
    pub(super) noise: f64,
}

pub(super) fn draw_world(
    split: Split,
    index: u64,
    seed: u64,
    family: Option<Family>,
    horizon: Horizon,
) -> Result<World, SimError> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let family = family.unwrap_or_else(|| Family::ALL[rng.random_range(0..Family::ALL.len())]);
    let d = difficulty(split);
    let mut ctx = Ctx {
        rng: &mut rng,
        d,
        forward: horizon.forward,
        road_extra: horizon.road_extra,
        agents: Vec::new(),
        next_agent: 1,
        background: Vec::new(),
    };
    let layout = match family {
        Family::Intersection => gen_intersection(&mut ctx)?,
        Family::Highway => gen_highway(&mut ctx)?,
        Family::HighwayMerge => gen_highway_merge(&mut ctx)?,
        f => gen_straight_family(f, &mut ctx)?,
    };
    ego_follower(&mut ctx, family, &layout, seed);
    let mut agents = std::mem::take(&mut ctx.agents);
    mark_reactive(&mut agents, &ctx.background, &layout);
    // Drop agents overlapping the ego's start in either frame (generation artefacts).
    let veh = VehicleParams::PACIFICA;
    let v = layout.ego_speed.max(0.0);
    let accel: f64 = ctx.rng.random_range(-0.3..0.3);
    let s_ego = layout.route.project(Vec2::new(0.0, 0.0)).s;
    let kappa = {
        let (_, h1) = layout.route.sample(s_ego + 1.0);
        let (_, h0) = layout.route.sample(s_ego - 1.0);
        wrap_angle(h1 - h0) / 2.0
    };
    // The ego followed the route at the current speed and acceleration.
    let n_track = HISTORY_STEPS + PREV_STEPS;
    let ego_track: Vec<EgoHistoryState> = (0..n_track)
        .map(|i| {
            let t = -((n_track - 1 - i) as f64) * SCENE_DT;
            let vt = (v + accel * t).max(0.0);
            let s = s_ego + v * t + 0.5 * accel * t * t;
            let (p, h) = layout.route.sample(s);
            EgoHistoryState {
                pose: Pose::new(p.x, p.y, h),
                speed: vt,
                accel,
                yaw_rate: vt * kappa,
            }
        })
        .collect();
    let prev = ego_track[n_track - 1 - PREV_STEPS].pose;
    let boxes = [Pose::new(0.0, 0.0, 0.0), prev].map(|p| {
        let f = Vec2::from_angle(p.heading);
        crate::geometry::OrientedBox::new(
            Vec2::new(p.x, p.y) + f * veh.rear_axle_to_center(),
            p.heading,
            veh.length() + 2.0,
            veh.width + 1.0,
        )
        .corners()
    });
    agents.retain(|a| {
        !crate::geometry::convex_intersect(&a.box_at(WORLD_T0).corners(), &boxes[0])
            && !crate::geometry::convex_intersect(
                &a.box_at(WORLD_T0 - PREV_STEPS).corners(),
                &boxes[1],
            )
    });
    Ok(World {
        id: SceneId { split, index, seed },
        family,
        layout,
        agents,
        ego_track,
        kappa,
        noise: d.noise,
    })
}

/// One generated frame of a world: its scene and whether the scene's expert drives clean.
pub(super) struct Frame {
    pub(super) scene: Scene,
    pub(super) expert_clean: bool,
}

/// A rigid transform between a drawn world's (or an episode's) frame and the ego frame of one
/// step.
#[derive(Debug, Clone, Copy)]
pub struct EgoFrame {
    origin: Vec2,
    cos: f64,
    sin: f64,
    heading: f64,
}

impl EgoFrame {
    /// The frame whose origin is the episode-frame pose `p`.
    pub fn at(p: Pose) -> EgoFrame {
        EgoFrame {
            origin: Vec2::new(p.x, p.y),
            cos: p.heading.cos(),
            sin: p.heading.sin(),
            heading: p.heading,
        }
    }
    /// An episode-frame point in this frame.
    pub fn point(&self, q: Vec2) -> Vec2 {
        let d = q - self.origin;
        Vec2::new(
            self.cos * d.x + self.sin * d.y,
            -self.sin * d.x + self.cos * d.y,
        )
    }
    /// A point of this frame in the episode's frame.
    pub fn point_back(&self, q: Vec2) -> Vec2 {
        self.origin
            + Vec2::new(
                self.cos * q.x - self.sin * q.y,
                self.sin * q.x + self.cos * q.y,
            )
    }
    /// An episode-frame pose in this frame.
    pub fn pose(&self, p: Pose) -> Pose {
        let q = self.point(Vec2::new(p.x, p.y));
        Pose::new(q.x, q.y, wrap_angle(p.heading - self.heading))
    }
    /// A pose of this frame in the episode's frame.
    pub fn pose_back(&self, p: Pose) -> Pose {
        let q = self.point_back(Vec2::new(p.x, p.y));
        Pose::new(q.x, q.y, wrap_angle(p.heading + self.heading))
    }
    /// An episode-frame agent state in this frame.
    pub fn agent(&self, s: &AgentState) -> AgentState {
        let q = self.point(Vec2::new(s.x, s.y));
        AgentState {
            x: q.x,
            y: q.y,
            heading: wrap_angle(s.heading - self.heading),
            speed: s.speed,
        }
    }
    /// An agent state of this frame in the episode's frame.
    pub fn agent_back(&self, s: &AgentState) -> AgentState {
        let q = self.point_back(Vec2::new(s.x, s.y));
        AgentState {
            x: q.x,
            y: q.y,
            heading: wrap_angle(s.heading + self.heading),
            speed: s.speed,
        }
    }
    /// An ego simulation state of this frame in the episode's frame.
    pub fn sim_back(&self, s: &EgoSimState) -> EgoSimState {
        let p = self.pose_back(Pose::new(s.x, s.y, s.heading));
        EgoSimState {
            x: p.x,
            y: p.y,
            heading: p.heading,
            ..*s
        }
    }
    pub(super) fn polyline(&self, l: &Polyline) -> Result<Polyline, SimError> {
        Polyline::new(l.points().iter().map(|p| self.point(*p)).collect())
    }
    fn polygon(&self, l: &Polygon) -> Result<Polygon, SimError> {
        Polygon::new(l.vertices().iter().map(|p| self.point(*p)).collect())
    }
    /// A map (lanes and drivable areas) in this frame.
    pub(super) fn map(&self, map: &Map) -> Result<Map, SimError> {
        Ok(Map {
            lanes: map
                .lanes
                .iter()
                .map(|l| -> Result<Lane, SimError> {
                    Ok(Lane {
                        centerline: self.polyline(&l.centerline)?,
                        polygon: self.polygon(&l.polygon)?,
                        ..l.clone()
                    })
                })
                .collect::<Result<_, _>>()?,
            areas: map
                .areas
                .iter()
                .map(|a| -> Result<Area, SimError> {
                    Ok(Area {
                        kind: a.kind,
                        polygon: self.polygon(&a.polygon)?,
                    })
                })
                .collect::<Result<_, _>>()?,
        })
    }
}

impl World {
    /// The scene `back` steps (0.1 s) before the current frame, in the ego frame of that time.
    pub(super) fn frame(&self, back: usize) -> Result<Frame, SimError> {
        let n_track = self.ego_track.len();
        let now = n_track - 1 - back;
        let ego_now = self.ego_track[now];
        let f = EgoFrame::at(ego_now.pose);
        let history: Vec<EgoHistoryState> = self.ego_track[now + 1 - HISTORY_STEPS..=now]
            .iter()
            .map(|h| EgoHistoryState {
                pose: f.pose(h.pose),
                ..*h
            })
            .collect();
        let start = WORLD_T0 - back;
        let to_frame = |s: &AgentState| f.agent(s);
        let agents = self
            .agents
            .iter()
            .map(|a| Agent {
                states: a.states[start..start + AGENT_STEPS]
                    .iter()
                    .map(to_frame)
                    .collect(),
                past: a.states[start - AGENT_PAST_STEPS..start]
                    .iter()
                    .map(to_frame)
                    .collect(),
                ..a.clone()
            })
            .collect();
        let map = if back == 0 {
            self.layout.map.clone()
        } else {
            f.map(&self.layout.map)?
        };
        let route = if back == 0 {
            self.layout.route.clone()
        } else {
            f.polyline(&self.layout.route)?
        };
        let lw = VehicleParams::PACIFICA.wheel_base;
        let mut scene = Scene {
            id: self.id,
            family: self.family,
            ego: EgoState {
                speed: ego_now.speed,
                accel: ego_now.accel,
                yaw_rate: ego_now.yaw_rate,
                steering_angle: (lw * self.kappa).atan(),
                history,
                command: self.layout.command,
            },
            vehicle: VehicleParams::PACIFICA,
            map,
            agents,
            route,
            // A placeholder: the expert is chosen on the scene without it.
            expert: Trajectory::new(vec![Pose::default(); TRAJ_POSES]),
            perception_noise: self.noise,
        };
        // The expert is simulated on this draft, which must be valid for that.
        scene.validate()?;
        let expert = Expert::of(&scene);
        scene.expert = expert.trajectory;
        scene.validate()?;
        Ok(Frame {
            scene,
            expert_clean: expert.clean,
        })
    }
}
