//! HUGSIM's closed-loop scores of a run (docs/benchmark.md has the definitions, read from
//! HUGSIM's `sim/utils/score_calculator.py`, and where these depart): per key frame the plan,
//! with the ego's pose then put in front, is checked against what the cars then did.

use std::collections::BTreeMap;

use toad_kin::{Pose, wrap_angle};

use super::{FrameRecord, REPLAN_STEPS};
use crate::generate::{EPISODE_T0, Episode};
use crate::geometry::{Aabb, OrientedBox, Vec2, convex_intersect};
use crate::scene::{AgentClass, AgentState, Area, TRAJ_DT};
use crate::sim::{EgoSimState, VehicleParams};

/// A pose whose footprint has fewer than this share of drivable cells scores DAC 0 (and ends
/// the episode when the ego is there).
pub const DAC_ZERO: f64 = 0.3;
/// Below this share DAC is 0.5 (with HUGSIM's 2 × 2 cells a share is 0, ¼, ½, ¾ or 1, so this
/// step is never taken; kept for the definition's sake).
pub const DAC_HALF: f64 = 0.5;
/// The footprint is cut into this many cells along its length and across it.
const CELLS: usize = 2;
/// HUGSIM's comfort limits (nuPlan's): longitudinal acceleration (m/s²), jerk (m/s³), yaw
/// acceleration (rad/s²), yaw rate (rad/s) and lateral acceleration (m/s²).
const MIN_LON_ACCEL: f64 = -4.05;
const MAX_LON_ACCEL: f64 = 2.40;
const MAX_JERK: f64 = 8.37;
const MAX_YAW_ACCEL: f64 = 1.93;
const MAX_YAW_RATE: f64 = 0.95;
const MAX_LAT_ACCEL: f64 = 4.89;
/// TTC shifts the plan by each pose's velocity times these (s).
const TTC_SHIFTS: [f64; 2] = [0.5, 1.0];
/// Weights of TTC and COM in a frame's score.
const W_TTC: f64 = 5.0;
const W_COM: f64 = 2.0;

/// One key frame's HUGSIM scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameScore {
    /// No collision of the plan with a car (any overlap): 1 or 0.
    pub nc: f64,
    /// Drivable area compliance: 1, 0.5 or 0.
    pub dac: f64,
    /// Time to collision: 1 or 0.
    pub ttc: f64,
    /// Comfort of the plan's finite-difference kinematics: 1 or 0.
    pub com: f64,
}

impl FrameScore {
    /// NC · DAC · (5·TTC + 2·COM) / 7.
    pub fn score(&self) -> f64 {
        self.nc * self.dac * (W_TTC * self.ttc + W_COM * self.com) / (W_TTC + W_COM)
    }
}

/// A run's HUGSIM scores.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopMetrics {
    /// Per key frame.
    pub frames: Vec<FrameScore>,
    /// Route completion: the largest share of the episode's route goal reached, at most 1.
    pub rc: f64,
    /// Mean extended comfort (NAVSIM v2's EC) between consecutive plans; `None` for a run of
    /// one frame. Not part of HUGSIM's scores.
    pub ec: Option<f64>,
}

impl ClosedLoopMetrics {
    fn mean(&self, f: impl Fn(&FrameScore) -> f64) -> f64 {
        if self.frames.is_empty() {
            return 0.0;
        }
        self.frames.iter().map(f).sum::<f64>() / self.frames.len() as f64
    }
    /// Mean NC over the key frames.
    pub fn nc(&self) -> f64 {
        self.mean(|f| f.nc)
    }
    /// Mean DAC.
    pub fn dac(&self) -> f64 {
        self.mean(|f| f.dac)
    }
    /// Mean TTC.
    pub fn ttc(&self) -> f64 {
        self.mean(|f| f.ttc)
    }
    /// Mean COM.
    pub fn com(&self) -> f64 {
        self.mean(|f| f.com)
    }
    /// The mean frame score (HUGSIM's "PDMS" of a run).
    pub fn score(&self) -> f64 {
        self.mean(FrameScore::score)
    }
    /// HD-Score: the mean frame score × route completion.
    pub fn hd_score(&self) -> f64 {
        self.score() * self.rc
    }
}

/// Share of the footprint's 2 × 2 cells that are drivable, for the ego at rear-axle pose `rear`:
/// a cell counts when its centre or a corner lies in one of `areas` (HUGSIM: when a ground
/// point lies in it; there are no point clouds here).
pub fn drivable_fraction(areas: &[Area], rear: Pose, vehicle: &VehicleParams) -> f64 {
    let dir = Vec2::from_angle(rear.heading);
    let centre = Vec2::new(rear.x, rear.y) + dir * vehicle.rear_axle_to_center();
    let (length, width) = (vehicle.length(), vehicle.width);
    let inside = |p: Vec2| areas.iter().any(|a| a.polygon.contains(p));
    let local = |u: f64, v: f64| centre + dir * u + dir.perp() * v;
    let mut drivable = 0;
    for i in 0..CELLS {
        for j in 0..CELLS {
            let u0 = -0.5 * length + length * i as f64 / CELLS as f64;
            let v0 = -0.5 * width + width * j as f64 / CELLS as f64;
            let (du, dv) = (length / CELLS as f64, width / CELLS as f64);
            let probes = [
                (u0 + 0.5 * du, v0 + 0.5 * dv),
                (u0, v0),
                (u0 + du, v0),
                (u0, v0 + dv),
                (u0 + du, v0 + dv),
            ];
            if probes.iter().any(|&(u, v)| inside(local(u, v))) {
                drivable += 1;
            }
        }
    }
    drivable as f64 / (CELLS * CELLS) as f64
}

/// Whether the ego (rear-axle `pose`, box centred `rear_axle_to_center` ahead) overlaps any car
/// among `cars` (boxes of vehicle agents at that time).
fn hits_car(pose: Pose, vehicle: &VehicleParams, cars: &[[Vec2; 4]]) -> bool {
    let dir = Vec2::from_angle(pose.heading);
    let centre = Vec2::new(pose.x, pose.y) + dir * vehicle.rear_axle_to_center();
    let ego = OrientedBox::new(centre, pose.heading, vehicle.length(), vehicle.width).corners();
    let ego_box = Aabb::of(&ego);
    cars.iter()
        .any(|c| Aabb::of(c).overlaps(&ego_box) && convex_intersect(c, &ego))
}

/// The boxes of the vehicle agents at episode step `step` (as they happened).
fn cars_at(episode: &Episode, agents: &[Vec<AgentState>], step: usize) -> Vec<[Vec2; 4]> {
    episode
        .agents
        .iter()
        .zip(agents)
        .filter(|(a, _)| a.class == AgentClass::Vehicle)
        .map(|(a, states)| {
            let s = states[(EPISODE_T0 + step).min(states.len() - 1)];
            OrientedBox::new(Vec2::new(s.x, s.y), s.heading, a.length, a.width).corners()
        })
        .collect()
}

/// NC of `poses` (0.5 s apart from `step`) against the cars at the same times.
fn no_collision(poses: &[Pose], boxes: &[&[[Vec2; 4]]], vehicle: &VehicleParams) -> f64 {
    let hit = poses
        .iter()
        .zip(boxes)
        .any(|(p, cars)| hits_car(*p, vehicle, cars));
    if hit { 0.0 } else { 1.0 }
}

/// COM: the plan's finite-difference speed, acceleration, jerk, yaw rate and yaw acceleration
/// within nuPlan's limits; the lateral acceleration is speed × yaw rate (HUGSIM sets it to 0).
fn comfortable(poses: &[Pose]) -> bool {
    if poses.len() < 4 {
        return true;
    }
    let dt = TRAJ_DT;
    let speed: Vec<f64> = poses
        .windows(2)
        .map(|w| (Vec2::new(w[1].x, w[1].y) - Vec2::new(w[0].x, w[0].y)).norm() / dt)
        .collect();
    let yaw_rate: Vec<f64> = poses
        .windows(2)
        .map(|w| wrap_angle(w[1].heading - w[0].heading) / dt)
        .collect();
    let diff = |x: &[f64]| -> Vec<f64> { x.windows(2).map(|w| (w[1] - w[0]) / dt).collect() };
    let accel = diff(&speed);
    let jerk = diff(&accel);
    let yaw_accel = diff(&yaw_rate);
    accel
        .iter()
        .all(|a| (MIN_LON_ACCEL..=MAX_LON_ACCEL).contains(a))
        && jerk.iter().all(|j| j.abs() <= MAX_JERK)
        && yaw_accel.iter().all(|y| y.abs() <= MAX_YAW_ACCEL)
        && yaw_rate.iter().all(|y| y.abs() <= MAX_YAW_RATE)
        && speed
            .iter()
            .zip(&yaw_rate)
            .all(|(v, w)| (v * w).abs() <= MAX_LAT_ACCEL)
}

/// One key frame's scores: `frame`'s plan with its ego pose in front, against the cars in
/// `agents` at the plan's times; past the run's last recorded step, their last boxes (as
/// HUGSIM, whose record ends with the episode).
pub fn score_frame(
    episode: &Episode,
    frame: &FrameRecord,
    agents: &[Vec<AgentState>],
) -> FrameScore {
    let poses = plan_poses(frame);
    let boxes: Vec<Vec<[Vec2; 4]>> = (0..poses.len())
        .map(|i| cars_at(episode, agents, frame.step + i * REPLAN_STEPS))
        .collect();
    let boxes: Vec<&[[Vec2; 4]]> = boxes.iter().map(Vec::as_slice).collect();
    score_poses(episode, poses, &boxes)
}

/// `frame`'s plan with the ego's pose then in front; a (nearly) standing plan's headings are
/// noise, so HUGSIM holds the first.
fn plan_poses(frame: &FrameRecord) -> Vec<Pose> {
    let mut poses = Vec::with_capacity(frame.plan.len() + 1);
    poses.push(frame.ego);
    poses.extend_from_slice(&frame.plan);
    let (first, last) = (poses[0], poses[poses.len() - 1]);
    if (Vec2::new(last.x, last.y) - Vec2::new(first.x, first.y)).norm() < 1.0 {
        for p in &mut poses {
            p.heading = first.heading;
        }
    }
    poses
}

/// [`score_frame`] on the plan's `poses` (the ego's pose first), with the cars' boxes at each
/// pose's time.
fn score_poses(episode: &Episode, poses: Vec<Pose>, boxes: &[&[[Vec2; 4]]]) -> FrameScore {
    let vehicle = &episode.vehicle;
    let nc = no_collision(&poses, boxes, vehicle);
    let mut dac: f64 = 1.0;
    for p in &poses {
        let share = drivable_fraction(&episode.map.areas, *p, vehicle);
        if share < DAC_ZERO {
            dac = 0.0;
            break;
        }
        if share < DAC_HALF {
            dac = 0.5;
        }
    }
    let velocity: Vec<Vec2> = (0..poses.len())
        .map(|i| {
            let j = i.max(1);
            (Vec2::new(poses[j].x, poses[j].y) - Vec2::new(poses[j - 1].x, poses[j - 1].y))
                * (1.0 / TRAJ_DT)
        })
        .collect();
    let ttc_hit = TTC_SHIFTS.iter().any(|&t| {
        let shifted: Vec<Pose> = poses
            .iter()
            .zip(&velocity)
            .map(|(p, v)| Pose::new(p.x + v.x * t, p.y + v.y * t, p.heading))
            .collect();
        no_collision(&shifted, boxes, vehicle) == 0.0
    });
    FrameScore {
        nc,
        dac,
        ttc: if ttc_hit { 0.0 } else { 1.0 },
        com: if comfortable(&poses) { 1.0 } else { 0.0 },
    }
}

/// Every key frame's scores and the route completion of a run.
pub fn score_run(
    episode: &Episode,
    frames: &[FrameRecord],
    ego: &[EgoSimState],
    agents: &[Vec<AgentState>],
) -> ClosedLoopMetrics {
    let reached = ego
        .iter()
        .map(|s| episode.route_progress(Vec2::new(s.x, s.y)))
        .fold(0.0, f64::max);
    let ecs: Vec<f64> = frames.iter().filter_map(|f| f.ec).collect();
    ClosedLoopMetrics {
        ec: (!ecs.is_empty()).then(|| ecs.iter().sum::<f64>() / ecs.len() as f64),
        frames: {
            // Consecutive frames' plans overlap in time: each step's car boxes are built once.
            let mut cars: BTreeMap<usize, Vec<[Vec2; 4]>> = BTreeMap::new();
            frames
                .iter()
                .map(|f| {
                    let poses = plan_poses(f);
                    let steps: Vec<usize> = (0..poses.len())
                        .map(|i| f.step + i * REPLAN_STEPS)
                        .collect();
                    for &k in &steps {
                        cars.entry(k).or_insert_with(|| cars_at(episode, agents, k));
                    }
                    let boxes: Vec<&[[Vec2; 4]]> =
                        steps.iter().map(|k| cars[k].as_slice()).collect();
                    score_poses(episode, poses, &boxes)
                })
                .collect()
        },
        rc: (reached / episode.route_goal).clamp(0.0, 1.0),
    }
}
