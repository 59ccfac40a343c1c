//! The scene model: ego state and history, map, agents with their futures, route and expert.
//!
//! Every scene lives in the ego rear-axle frame at t = 0 (ego at the origin, heading 0), so
//! trajectories in NAVSIM's local format need no transformation.

use serde::{Deserialize, Serialize};
use toad_kin::{Pose, Trajectory};

use crate::SimError;
use crate::geometry::{
    MAX_COORD, MAX_HEADING, MAX_RATE, MAX_SPEED, OrientedBox, Polygon, Polyline, Vec2,
};
use crate::sim::VehicleParams;

/// NAVSIM's trajectory grid: 8 poses, 0.5 s apart (the expert, every planned and scored
/// trajectory).
pub const TRAJ_POSES: usize = 8;
/// Its step (s).
pub const TRAJ_DT: f64 = 0.5;
/// Agent states per agent: t = 0, 0.1, …, 5.0 s (4 s of scoring plus the 1 s TTC look-ahead).
pub const AGENT_STEPS: usize = 51;
/// Ego history states: t = −1.5, −1.4, …, 0 s (the last one is the current state).
pub const HISTORY_STEPS: usize = 16;
/// Time step of agent futures and ego history (s).
pub const SCENE_DT: f64 = 0.1;
/// The most past states an agent carries ([`Agent::past`]): t = −0.5 … −0.1 s.
pub const AGENT_PAST_STEPS: usize = 5;

/// What kind of object an agent is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum AgentClass {
    /// A car, van, truck or bus (an nuPlan `Agent`, at-fault score 0).
    Vehicle,
    /// A bicycle (an `Agent`, at-fault score 0).
    Cyclist,
    /// A pedestrian (an `Agent`, at-fault score 0).
    Pedestrian,
    /// A static object: cone, barrier, debris (not an `Agent`; at-fault score 0.5; always
    /// "stopped").
    Static,
}

impl AgentClass {
    /// All classes, in the order of the observation's one-hot encoding.
    pub const ALL: [AgentClass; 4] = [
        AgentClass::Vehicle,
        AgentClass::Cyclist,
        AgentClass::Pedestrian,
        AgentClass::Static,
    ];

    /// NC's value for an at-fault collision with this class.
    pub fn at_fault_score(self) -> f64 {
        match self {
            AgentClass::Static => 0.5,
            _ => 0.0,
        }
    }
}

/// One state of an agent: the centre of its box, its heading and its speed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AgentState {
    /// Box centre x (m).
    pub x: f64,
    /// Box centre y (m).
    pub y: f64,
    /// Heading (rad).
    pub heading: f64,
    /// Speed along the heading (m/s).
    pub speed: f64,
}

/// Another road user or object, with its whole future (privileged; never in the observation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    /// Unique id within the scene.
    pub id: u32,
    /// What it is.
    pub class: AgentClass,
    /// Box length (m).
    pub length: f64,
    /// Box width (m).
    pub width: f64,
    /// [`AGENT_STEPS`] states at 0.1 s from t = 0: the replayed ("logged") future.
    pub states: Vec<AgentState>,
    /// Whether the future is replayed as is or re-simulated against each scored trajectory
    /// (absent in older serde data: replayed).
    #[serde(default)]
    pub reaction: Reaction,
    /// What a tracker saw before t = 0, oldest first, in the scene frame: up to
    /// [`AGENT_PAST_STEPS`] states at 0.1 s whose last one is at t = −0.1 s (five: t = −0.5, −0.4,
    /// …, −0.1 s). Empty when unknown (older data). Perception estimates yaw rate and
    /// acceleration from it; scoring never reads it.
    #[serde(default)]
    pub past: Vec<AgentState>,
}

/// How an agent's future responds to the ego's simulated motion when a trajectory is scored.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub enum Reaction {
    /// Non-reactive log replay: [`Agent::states`] as they are (NAVSIM v1).
    #[default]
    Replay,
    /// Re-simulated at 0.1 s along the path of its replayed future: it tracks the replayed
    /// speed and brakes by IDM behind the nearest box ahead on that path overlapping its lane
    /// (the simulated ego or another agent).
    Idm(IdmReaction),
}

/// The IDM parameters of a reactive agent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IdmReaction {
    /// Width of the agent's lane (m): a box ahead is a leader when it overlaps the corridor of
    /// this width around the agent's path.
    pub lane_width: f64,
    /// Minimum bumper-to-bumper gap (m).
    pub min_gap: f64,
    /// Desired time headway (s).
    pub headway: f64,
    /// Maximum acceleration (m/s²).
    pub accel_max: f64,
    /// Comfortable and maximum deceleration (m/s², positive): IDM's b and the braking limit.
    pub decel_max: f64,
}

impl IdmReaction {
    /// A human-like follower in a lane of `lane_width`: 2 m minimum gap, 1 s headway,
    /// 1.5 m/s² acceleration, braking up to 4 m/s².
    pub fn follower(lane_width: f64) -> Self {
        Self {
            lane_width,
            min_gap: 2.0,
            headway: 1.0,
            accel_max: 1.5,
            decel_max: 4.0,
        }
    }

    /// IDM's interaction term at speed `v` behind a leader `gap` metres ahead moving at
    /// `v_lead` (∞ without a leader), in [−decel_max, accel_max]: the free-road term is left
    /// out because a reactive agent tracks its replayed speed instead of a desired speed.
    pub fn interaction(&self, v: f64, gap: f64, v_lead: f64) -> f64 {
        if !gap.is_finite() {
            return f64::INFINITY;
        }
        let s_star = self.min_gap
            + (v * self.headway
                + v * (v - v_lead) / (2.0 * (self.accel_max * self.decel_max).sqrt()))
            .max(0.0);
        // max/min rather than clamp: parameters that fail validation must not panic here.
        (self.accel_max * (1.0 - (s_star / gap.max(0.1)).powi(2)))
            .max(-self.decel_max)
            .min(self.accel_max)
    }

    fn is_valid(&self) -> bool {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        ok(self.lane_width)
            && ok(self.min_gap)
            && ok(self.headway)
            && ok(self.accel_max)
            && ok(self.decel_max)
            && self.lane_width > 0.0
            && self.accel_max > 0.0
            && self.decel_max > 0.0
    }
}

impl Agent {
    /// The box at step `t` (clamped to the last state; an agent without states is at the origin).
    pub fn box_at(&self, t: usize) -> OrientedBox {
        let s = self
            .states
            .get(t.min(self.states.len().saturating_sub(1)))
            .copied()
            .unwrap_or_default();
        OrientedBox::new(Vec2::new(s.x, s.y), s.heading, self.length, self.width)
    }
}

/// Whether a lane is an ordinary lane or a connector through an intersection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LaneKind {
    /// A lane of a road segment.
    Lane,
    /// A lane connector inside an intersection.
    Connector,
}

/// A lane: its centreline (in the direction of travel), width and polygon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    /// Unique id within the scene.
    pub id: u32,
    /// Lane or connector.
    pub kind: LaneKind,
    /// Centreline, in the direction of travel.
    pub centerline: Polyline,
    /// Width (m).
    pub width: f64,
    /// Whether the lane belongs to the route corridor (the same-direction lanes of the route's
    /// road blocks, and the route's connector): what DDC's "on-route lanes" are.
    pub on_route: bool,
    /// Speed limit (m/s).
    pub speed_limit: f64,
    /// The lane's polygon (the centreline buffered by the width).
    pub polygon: Polygon,
}

/// The map layers that count as drivable for DAC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AreaKind {
    /// A road block (all lanes of a road segment, both directions where it is two-way).
    Roadblock,
    /// An intersection.
    Intersection,
    /// Other drivable area (shoulders, bays).
    DrivableArea,
    /// A car park.
    Carpark,
}

/// A drivable-area polygon of one layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Area {
    /// The layer.
    pub kind: AreaKind,
    /// Its polygon.
    pub polygon: Polygon,
}

/// The map: lanes and drivable areas.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Map {
    /// Lanes and lane connectors.
    pub lanes: Vec<Lane>,
    /// Drivable areas (road blocks, intersections, …).
    pub areas: Vec<Area>,
}

/// NAVSIM's driving command (one-hot in the ego status).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Command {
    /// Turn left at the next intersection.
    Left,
    /// Go straight.
    Straight,
    /// Turn right at the next intersection.
    Right,
    /// No command.
    Unknown,
}

impl Command {
    /// Index of the one-hot encoding (NAVSIM's order: left, straight, right, unknown).
    pub fn index(self) -> usize {
        match self {
            Command::Left => 0,
            Command::Straight => 1,
            Command::Right => 2,
            Command::Unknown => 3,
        }
    }
}

/// One past state of the ego (rear axle).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EgoHistoryState {
    /// Rear-axle pose in the t = 0 frame.
    pub pose: Pose,
    /// Longitudinal speed (m/s).
    pub speed: f64,
    /// Longitudinal acceleration (m/s²).
    pub accel: f64,
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
}

/// The ego vehicle's current state and recent past.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgoState {
    /// Longitudinal speed at t = 0 (m/s), ≥ 0.
    pub speed: f64,
    /// Longitudinal acceleration at t = 0 (m/s²).
    pub accel: f64,
    /// Yaw rate at t = 0 (rad/s).
    pub yaw_rate: f64,
    /// Front-wheel steering angle at t = 0 (rad), consistent with speed and yaw rate.
    pub steering_angle: f64,
    /// [`HISTORY_STEPS`] states at 0.1 s, t = −1.5 … 0 s (the last one is the current state).
    pub history: Vec<EgoHistoryState>,
    /// The driving command.
    pub command: Command,
}

/// The split a scene belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Split {
    /// The easier, in-distribution split (like NAVSIM's navtest).
    Navtest,
    /// The hard, out-of-distribution split (like navhard): denser traffic, unusual speeds and
    /// curvatures, noisier perception.
    Navhard,
}

/// Train / val / test partition of a split; each has a fixed seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Subset {
    /// Training scenes.
    Train,
    /// Validation scenes.
    Val,
    /// Test scenes.
    Test,
}

impl Subset {
    /// The fixed base seed of this subset of `split`: scene i is generated from
    /// `scene_seed(base, i)`.
    pub fn base_seed(self, split: Split) -> u64 {
        match (split, self) {
            (Split::Navtest, Subset::Train) => 0x7E57_0001,
            (Split::Navtest, Subset::Val) => 0x7E57_0002,
            (Split::Navtest, Subset::Test) => 0x7E57_0003,
            (Split::Navhard, Subset::Train) => 0x4A2D_0001,
            (Split::Navhard, Subset::Val) => 0x4A2D_0002,
            (Split::Navhard, Subset::Test) => 0x4A2D_0003,
        }
    }
}

/// The scenario families; each stresses different sub-metrics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Family {
    /// Free road, straight or curved (EP, LK, comfort).
    FreeRoad,
    /// A lead vehicle braking hard or already stopped (NC, TTC).
    LeadBraking,
    /// A vehicle cutting in from the adjacent lane (NC, TTC).
    CutIn,
    /// A parked car blocking the ego lane (lane change vs stop: NC, EP, LK, DDC).
    ParkedCar,
    /// A turn or crossing at an intersection, with crossing traffic (NC, TTC, DAC).
    Intersection,
    /// A narrow passage between static objects (DAC, NC with static objects).
    NarrowPassage,
    /// A two-way road with oncoming traffic and a slow lead (DDC, NC).
    Oncoming,
    /// A 3–4 lane highway at 25–33.3 m/s with dense traffic: free flow, a lead braking hard, or
    /// slower traffic in the ego lane (NC, TTC, EP, DAC at speed).
    Highway,
    /// A highway with an acceleration lane on the right that ends: a vehicle merges into the ego
    /// lane ahead, or the ego itself is in the ending lane and must merge (NC, TTC, DAC, LK).
    HighwayMerge,
}

impl Family {
    /// All families, in generation order.
    pub const ALL: [Family; 9] = [
        Family::FreeRoad,
        Family::LeadBraking,
        Family::CutIn,
        Family::ParkedCar,
        Family::Intersection,
        Family::NarrowPassage,
        Family::Oncoming,
        Family::Highway,
        Family::HighwayMerge,
    ];

    /// A short lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Family::FreeRoad => "free_road",
            Family::LeadBraking => "lead_braking",
            Family::CutIn => "cut_in",
            Family::ParkedCar => "parked_car",
            Family::Intersection => "intersection",
            Family::NarrowPassage => "narrow_passage",
            Family::Oncoming => "oncoming",
            Family::Highway => "highway",
            Family::HighwayMerge => "highway_merge",
        }
    }
}

/// Where a scene comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SceneId {
    /// The split.
    pub split: Split,
    /// The index within the generated sequence.
    pub index: u64,
    /// The seed the scene was generated from.
    pub seed: u64,
}

/// One frame of the benchmark.
///
/// Plain data, built by the generator, [`Scene::new`] or [`Scene::from_bytes`], all of which
/// validate it. The fields are public for reading and for building variants; scoring and
/// perception go through a [`crate::SceneEval`], which validates the scene again when it is
/// built and keeps the per-scene caches (so an edited scene never meets stale ones).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Provenance.
    pub id: SceneId,
    /// Scenario family.
    pub family: Family,
    /// Ego state and history.
    pub ego: EgoState,
    /// The ego vehicle's dimensions: its box in NC, DAC, TTC and the other per-step checks, its
    /// wheel base in the bicycle model, its length in the reactive agents' gaps (default and
    /// in the generator's scenes: [`VehicleParams::PACIFICA`]).
    pub vehicle: VehicleParams,
    /// Map.
    pub map: Map,
    /// Other agents with their futures.
    pub agents: Vec<Agent>,
    /// The route's centreline (the lane the ego follows, through its connector): EP and LK are
    /// measured along it, as NAVSIM measures them along PDM-Closed's centreline.
    pub route: Polyline,
    /// The expert ("human") trajectory: 8 poses at 0.5 s.
    pub expert: Trajectory,
    /// Perception noise scale of this scene's split (1 on navtest; larger on navhard).
    pub perception_noise: f64,
}

const MAX_SCENE_BYTES: usize = 64 << 20;

/// The first bytes of [`Scene::to_bytes`]' output.
const SCENE_MAGIC: [u8; 4] = *b"TSCN";

/// The version of [`Scene::to_bytes`]' format: 4 added [`Scene::vehicle`], 3 added
/// [`Agent::past`], 2 added [`Agent::reaction`] and the header. 3 (read as the Pacifica),
/// 2 (also with empty pasts) and 1 (headerless, also with replayed agents) are still read.
pub const SCENE_FORMAT_VERSION: u32 = 4;

/// Decodes one `T` that must use every byte.
fn decode_exact<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, SimError> {
    let cfg = bincode::config::standard().with_limit::<MAX_SCENE_BYTES>();
    let (value, used): (T, usize) = bincode::serde::decode_from_slice(bytes, cfg)
        .map_err(|e| SimError::Decode(e.to_string()))?;
    if used != bytes.len() {
        return Err(SimError::Decode(format!(
            "{} trailing bytes after the scene",
            bytes.len() - used
        )));
    }
    Ok(value)
}

/// The layout of formats 1 to 3, without [`Scene::vehicle`] (bincode is positional: format 2's
/// agents had no `past`, format 1's neither `past` nor `reaction`); `A` is the agent of the
/// format.
#[derive(Deserialize)]
struct LegacyScene<A> {
    id: SceneId,
    family: Family,
    ego: EgoState,
    map: Map,
    agents: Vec<A>,
    route: Polyline,
    expert: Trajectory,
    perception_noise: f64,
}

/// An agent of format 1.
#[derive(Deserialize)]
struct AgentV1 {
    id: u32,
    class: AgentClass,
    length: f64,
    width: f64,
    states: Vec<AgentState>,
}

/// An agent of format 2.
#[derive(Deserialize)]
struct AgentV2 {
    id: u32,
    class: AgentClass,
    length: f64,
    width: f64,
    states: Vec<AgentState>,
    reaction: Reaction,
}

impl From<AgentV1> for Agent {
    fn from(a: AgentV1) -> Agent {
        Agent {
            id: a.id,
            class: a.class,
            length: a.length,
            width: a.width,
            states: a.states,
            reaction: Reaction::Replay,
            past: Vec::new(),
        }
    }
}

impl From<AgentV2> for Agent {
    fn from(a: AgentV2) -> Agent {
        Agent {
            id: a.id,
            class: a.class,
            length: a.length,
            width: a.width,
            states: a.states,
            reaction: a.reaction,
            past: Vec::new(),
        }
    }
}

impl<A: Into<Agent>> From<LegacyScene<A>> for Scene {
    fn from(l: LegacyScene<A>) -> Scene {
        Scene {
            id: l.id,
            family: l.family,
            ego: l.ego,
            vehicle: VehicleParams::PACIFICA,
            map: l.map,
            agents: l.agents.into_iter().map(Into::into).collect(),
            route: l.route,
            expert: l.expert,
            perception_noise: l.perception_noise,
        }
    }
}

impl Scene {
    /// A scene from its parts, validated (see [`Scene::validate`]), with the Pacifica as its
    /// ego vehicle (set [`Scene::vehicle`] for another and validate again).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        id: SceneId,
        family: Family,
        ego: EgoState,
        map: Map,
        agents: Vec<Agent>,
        route: Polyline,
        expert: Trajectory,
        perception_noise: f64,
    ) -> Result<Scene, SimError> {
        let s = Scene {
            id,
            family,
            ego,
            vehicle: VehicleParams::PACIFICA,
            map,
            agents,
            route,
            expert,
            perception_noise,
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks every invariant the scorer relies on.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |m: String| Err(SimError::InvalidScene(m));
        let e = &self.ego;
        // Speeds beyond MAX_SPEED and positions beyond MAX_COORD are refused: within them one
        // scoring call does bounded work (a bit flip can make a speed 1e300).
        let speed_ok = |v: f64| v.is_finite() && (0.0..=MAX_SPEED).contains(&v);
        let place_ok = |x: f64, y: f64| x.abs() <= MAX_COORD && y.abs() <= MAX_COORD;
        if !speed_ok(e.speed) {
            return bad(format!(
                "ego speed {} must be finite and in 0 ..= {MAX_SPEED} m/s",
                e.speed
            ));
        }
        // Rates and angles a vehicle can have; beyond them the observation's float32 tokens
        // would overflow (a yaw rate of 1e57 is finite in f64, −∞ in f32).
        let rate_ok = |x: f64| x.is_finite() && x.abs() <= MAX_RATE;
        let heading_ok = |x: f64| x.is_finite() && x.abs() <= MAX_HEADING;
        if !(rate_ok(e.accel) && rate_ok(e.yaw_rate) && heading_ok(e.steering_angle)) {
            return bad(format!(
                "ego acceleration, yaw rate or steering angle is not finite or beyond {MAX_RATE}                  (m/s², rad/s) / {MAX_HEADING} rad"
            ));
        }
        if let Err(m) = self.vehicle.validate() {
            return bad(m);
        }
        if e.history.len() != HISTORY_STEPS {
            return bad(format!(
                "ego history has {} states, expected {HISTORY_STEPS}",
                e.history.len()
            ));
        }
        if e.history.iter().any(|h| {
            !(h.pose.is_finite()
                && h.speed.is_finite()
                && h.accel.is_finite()
                && h.yaw_rate.is_finite())
        }) {
            return bad("ego history contains a non-finite value".into());
        }
        if e.history.iter().any(|h| {
            !(h.speed.abs() <= MAX_SPEED
                && place_ok(h.pose.x, h.pose.y)
                && heading_ok(h.pose.heading)
                && rate_ok(h.accel)
                && rate_ok(h.yaw_rate))
        }) {
            return bad(format!(
                "ego history has a speed beyond {MAX_SPEED} m/s, a position beyond {MAX_COORD} m,                  a heading beyond {MAX_HEADING} rad or a rate beyond {MAX_RATE}"
            ));
        }
        for a in &self.agents {
            if a.states.len() != AGENT_STEPS {
                return bad(format!(
                    "agent {} has {} states, expected {AGENT_STEPS}",
                    a.id,
                    a.states.len()
                ));
            }
            if !(a.length.is_finite() && a.width.is_finite() && a.length > 0.0 && a.width > 0.0) {
                return bad(format!("agent {} has a degenerate box", a.id));
            }
            let finite = |s: &AgentState| {
                s.x.is_finite() && s.y.is_finite() && s.heading.is_finite() && s.speed.is_finite()
            };
            if !a.states.iter().all(finite) {
                return bad(format!("agent {} has a non-finite state", a.id));
            }
            if a.past.len() > AGENT_PAST_STEPS {
                return bad(format!(
                    "agent {} has {} past states, at most {AGENT_PAST_STEPS}",
                    a.id,
                    a.past.len()
                ));
            }
            if !a.past.iter().all(finite) {
                return bad(format!("agent {} has a non-finite past state", a.id));
            }
            let in_range = |s: &AgentState| {
                s.speed.abs() <= MAX_SPEED && place_ok(s.x, s.y) && heading_ok(s.heading)
            };
            if !(a.states.iter().all(in_range) && a.past.iter().all(in_range)) {
                return bad(format!(
                    "agent {} has a speed beyond {MAX_SPEED} m/s, a position beyond {MAX_COORD} m \
                     or a heading beyond {MAX_HEADING} rad",
                    a.id
                ));
            }
            if !(a.length <= MAX_COORD && a.width <= MAX_COORD) {
                return bad(format!(
                    "agent {} has a box larger than {MAX_COORD} m",
                    a.id
                ));
            }
            if let Reaction::Idm(p) = &a.reaction
                && !p.is_valid()
            {
                return bad(format!(
                    "agent {} has IDM parameters that are not finite and positive",
                    a.id
                ));
            }
        }
        for l in &self.map.lanes {
            if !(l.width.is_finite()
                && l.width > 0.0
                && l.width <= MAX_COORD
                && speed_ok(l.speed_limit))
            {
                return bad(format!("lane {} has a bad width or speed limit", l.id));
            }
        }
        if self.expert.len() != TRAJ_POSES
            || self.expert.first_non_finite().is_some()
            || !self
                .expert
                .poses()
                .iter()
                .all(|p| place_ok(p.x, p.y) && heading_ok(p.heading))
        {
            return bad(format!(
                "the expert trajectory must have 8 finite poses within {MAX_COORD} m"
            ));
        }
        if !(self.perception_noise.is_finite() && (0.0..=MAX_RATE).contains(&self.perception_noise))
        {
            return bad(format!("perception noise must be in 0 ..= {MAX_RATE}"));
        }
        let (ahead, needed) = (self.route_ahead(), self.route_needed());
        if ahead < needed {
            return bad(format!(
                "the route runs {ahead:.1} m ahead of the ego, less than the {needed:.1} m a \
                 comfortable trajectory can cover in {:.0} s: EP projects on the route and would \
                 give every faster trajectory the same progress; extend the route's centreline",
                TRAJ_POSES as f64 * TRAJ_DT
            ));
        }
        Ok(())
    }

    /// How far the route runs ahead of the ego's centre at t = 0 (m).
    pub fn route_ahead(&self) -> f64 {
        let centre = Vec2::new(self.vehicle.rear_axle_to_center(), 0.0);
        self.route.length() - self.route.project(centre).s
    }

    /// The route length ahead a scene must have (m): what a trajectory can cover in the
    /// horizon (4 s) starting at the higher of the ego's speed and the fastest on-route lane's
    /// limit and accelerating at nuPlan's comfort limit (2.40 m/s²) throughout. EP is a
    /// projection on the route clamped to its ends, so a shorter route would saturate it
    /// silently.
    pub fn route_needed(&self) -> f64 {
        const COMFORT_ACCEL: f64 = 2.40;
        let horizon = TRAJ_POSES as f64 * TRAJ_DT;
        let top = self
            .map
            .lanes
            .iter()
            .filter(|l| l.on_route)
            .map(|l| l.speed_limit)
            .fold(self.ego.speed, f64::max);
        top * horizon + 0.5 * COMFORT_ACCEL * horizon * horizon
    }

    /// Encodes the scene: the 4 bytes `TSCN`, the format version ([`SCENE_FORMAT_VERSION`],
    /// u32 little endian), then the scene with bincode (standard configuration).
    pub fn to_bytes(&self) -> Result<Vec<u8>, SimError> {
        let mut out = Vec::with_capacity(4096);
        out.extend_from_slice(&SCENE_MAGIC);
        out.extend_from_slice(&SCENE_FORMAT_VERSION.to_le_bytes());
        bincode::serde::encode_into_std_write(self, &mut out, bincode::config::standard())
            .map_err(|e| SimError::Encode(e.to_string()))?;
        Ok(out)
    }

    /// Decodes and validates a scene; corrupt, truncated or unknown-version input is a
    /// [`SimError::Decode`] or [`SimError::InvalidScene`], never a panic (allocations are capped
    /// at 64 MiB). Format 3 (before [`Scene::vehicle`]) reads with the Pacifica; format 2
    /// (before agent pasts) also with empty [`Agent::past`]s; data without the `TSCN` header is
    /// read as format 1 (before reactive agents): its agents are also replayed.
    pub fn from_bytes(bytes: &[u8]) -> Result<Scene, SimError> {
        let scene = match bytes.strip_prefix(&SCENE_MAGIC) {
            Some(rest) => {
                let (version, body) = rest.split_first_chunk::<4>().ok_or_else(|| {
                    SimError::Decode("truncated scene header (no format version)".into())
                })?;
                match u32::from_le_bytes(*version) {
                    SCENE_FORMAT_VERSION => decode_exact::<Scene>(body)?,
                    3 => decode_exact::<LegacyScene<Agent>>(body)?.into(),
                    2 => decode_exact::<LegacyScene<AgentV2>>(body)?.into(),
                    version => {
                        return Err(SimError::Decode(format!(
                            "scene format version {version} is not supported (this build reads \
                             1 to {SCENE_FORMAT_VERSION})"
                        )));
                    }
                }
            }
            None => decode_exact::<LegacyScene<AgentV1>>(bytes)?.into(),
        };
        scene.validate()?;
        Ok(scene)
    }

    /// The current speed limit: that of the first on-route lane containing the ego (or of the
    /// first on-route lane).
    pub fn speed_limit(&self) -> f64 {
        let o = Vec2::new(0.0, 0.0);
        self.map
            .lanes
            .iter()
            .filter(|l| l.on_route)
            .find(|l| l.polygon.contains(o))
            .or_else(|| self.map.lanes.iter().find(|l| l.on_route))
            .map_or(15.0, |l| l.speed_limit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headerless_format_1_reads_as_replayed_agents() {
        let mut s = crate::Benchmark::new(Split::Navtest, 1, 5)
            .scene(0)
            .unwrap();
        s.agents[0].reaction = Reaction::Idm(IdmReaction::follower(3.5));
        // Format 1 wrote the same fields in the same order, the agents without `reaction`
        // (bincode encodes a struct and the tuple of its fields alike).
        let agents: Vec<_> = s
            .agents
            .iter()
            .map(|a| (a.id, a.class, a.length, a.width, &a.states))
            .collect();
        let v1 = (
            s.id,
            s.family,
            &s.ego,
            &s.map,
            agents,
            &s.route,
            &s.expert,
            s.perception_noise,
        );
        let bytes = bincode::serde::encode_to_vec(&v1, bincode::config::standard()).unwrap();
        let back = Scene::from_bytes(&bytes).unwrap();
        assert!(back.agents.iter().all(|a| a.reaction == Reaction::Replay));
        assert_eq!(back.agents.len(), s.agents.len());
        assert_eq!(back.agents[0].states, s.agents[0].states);
        assert_eq!(back.map, s.map);
        // The current format keeps the reaction.
        let now = Scene::from_bytes(&s.to_bytes().unwrap()).unwrap();
        assert_eq!(now.agents[0].reaction, s.agents[0].reaction);
        // A truncated format-1 stream is still a decode error.
        assert!(matches!(
            Scene::from_bytes(&bytes[..bytes.len() - 5]),
            Err(SimError::Decode(_))
        ));
    }

    /// The bytes format 2 wrote for `s`: the header with version 2, then the scene whose agents
    /// have no `past` (bincode encodes a struct and the tuple of its fields alike).
    fn format_2_bytes(s: &Scene) -> Vec<u8> {
        let agents: Vec<_> = s
            .agents
            .iter()
            .map(|a| (a.id, a.class, a.length, a.width, &a.states, a.reaction))
            .collect();
        let v2 = (
            s.id,
            s.family,
            &s.ego,
            &s.map,
            agents,
            &s.route,
            &s.expert,
            s.perception_noise,
        );
        let mut out = b"TSCN".to_vec();
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend(bincode::serde::encode_to_vec(&v2, bincode::config::standard()).unwrap());
        out
    }

    #[test]
    fn format_2_reads_with_empty_pasts_and_format_3_keeps_them() {
        let mut s = crate::Benchmark::new(Split::Navtest, 2, 5)
            .scene(1)
            .unwrap();
        assert!(!s.agents.is_empty());
        assert!(
            s.agents.iter().all(|a| a.past.len() == AGENT_PAST_STEPS),
            "generated agents carry a 0.5 s past"
        );
        s.agents[0].reaction = Reaction::Idm(IdmReaction::follower(3.5));
        let v2 = Scene::from_bytes(&format_2_bytes(&s)).unwrap();
        assert!(v2.agents.iter().all(|a| a.past.is_empty()));
        assert_eq!(v2.agents[0].reaction, s.agents[0].reaction);
        assert_eq!(v2.agents[1].states, s.agents[1].states);
        assert_eq!(v2.map, s.map);
        let bytes = s.to_bytes().unwrap();
        assert_eq!(bytes[4..8], SCENE_FORMAT_VERSION.to_le_bytes());
        let now = Scene::from_bytes(&bytes).unwrap();
        assert_eq!(now, s, "the current format round-trips, pasts included");
        // Unknown versions and truncated format-2 streams are typed errors.
        let mut v9 = bytes.clone();
        v9[4..8].copy_from_slice(&9u32.to_le_bytes());
        assert!(matches!(Scene::from_bytes(&v9), Err(SimError::Decode(_))));
        let b2 = format_2_bytes(&s);
        assert!(matches!(
            Scene::from_bytes(&b2[..b2.len() - 3]),
            Err(SimError::Decode(_))
        ));
        // A past that is too long or not finite is rejected.
        let mut long = s.clone();
        let extra = long.agents[0].states[0];
        long.agents[0].past.push(extra);
        assert!(matches!(long.validate(), Err(SimError::InvalidScene(_))));
        let mut nan = s.clone();
        nan.agents[0].past[2].heading = f64::NAN;
        assert!(matches!(nan.validate(), Err(SimError::InvalidScene(_))));
        assert!(matches!(
            Scene::from_bytes(&nan.to_bytes().unwrap()),
            Err(SimError::InvalidScene(_))
        ));
    }

    #[test]
    fn format_3_reads_as_the_pacifica_and_format_4_keeps_the_vehicle() {
        let mut s = crate::Benchmark::new(Split::Navhard, 1, 9)
            .scene(0)
            .unwrap();
        assert_eq!(s.vehicle, VehicleParams::PACIFICA, "the generator's ego");
        s.vehicle = VehicleParams {
            wheel_base: 3.6,
            front_length: 4.8,
            rear_length: 1.3,
            width: 2.1,
        };
        s.validate().unwrap();
        // Format 3 is format 4 without the vehicle (bincode encodes a struct and the tuple of
        // its fields alike).
        let v3 = (
            s.id,
            s.family,
            &s.ego,
            &s.map,
            &s.agents,
            &s.route,
            &s.expert,
            s.perception_noise,
        );
        let mut bytes = b"TSCN".to_vec();
        bytes.extend_from_slice(&3u32.to_le_bytes());
        bytes.extend(bincode::serde::encode_to_vec(v3, bincode::config::standard()).unwrap());
        let old = Scene::from_bytes(&bytes).unwrap();
        assert_eq!(old.vehicle, VehicleParams::PACIFICA);
        assert_eq!(old.agents, s.agents);
        let now = s.to_bytes().unwrap();
        assert_eq!(now[4..8], 4u32.to_le_bytes());
        assert_eq!(SCENE_FORMAT_VERSION, 4);
        assert_eq!(
            Scene::from_bytes(&now).unwrap(),
            s,
            "format 4 keeps the vehicle"
        );
        // A vehicle whose front axle is outside its body is refused on reading too.
        s.vehicle.wheel_base = 5.0;
        assert!(matches!(
            Scene::from_bytes(&s.to_bytes().unwrap()),
            Err(SimError::InvalidScene(m)) if m.contains("wheel_base")
        ));
    }
}
