//! PDMS / EPDMS and every sub-metric of one simulated trajectory, following NAVSIM's PDM scorer
//! (facts §2–§4). EP's normaliser (the reference planner) and the human penalty filter are
//! applied above, by [`crate::scene_eval::SceneEval`].

use toad_kin::Pose;

use crate::SimError;
use crate::comfort_checks::{ComfortInput, extended_comfort, is_comfortable};
use crate::geometry::{
    Aabb, MAX_COORD, OrientedBox, Polygon, PolygonIndex, Vec2, convex_intersect,
    segment_intersects_convex,
};
use crate::reactive::{ReactiveBaseline, ReactivePath, ReactiveScratch, resimulate};
use crate::scene::{
    Agent, AgentClass, AgentState, Area, AreaKind, Lane, Scene, TRAJ_DT, TRAJ_POSES,
};
use crate::sim::{
    EgoSimState, SIM_STATES, Simulation, VehicleParams, initial_state, simulate_with_directions,
};

const STOPPED_SPEED_TTC: f64 = 5e-3;
const STOPPED_SPEED_COLLISION: f64 = 5e-2;
const PROGRESS_THRESHOLD: f64 = 5.0;
const LK_DEVIATION: f64 = 0.5;
const LK_STEPS: usize = 20;
const DDC_WINDOW: usize = 10;
const DDC_COMPLIANCE: f64 = 2.0;
const DDC_VIOLATION: f64 = 6.0;
/// TTC projection offsets (steps of 0.1 s): 0, 0.3, 0.6, 0.9 s.
const TTC_OFFSETS: [usize; 4] = [0, 3, 6, 9];
/// Last TTC step in NAVSIM v2 (40 − 9); v1 evaluates all 41 steps.
const TTC_LAST_V2: usize = 31;
const AHEAD_DEG: f64 = 30.0;
const BEHIND_DEG: f64 = 150.0;

/// The sub-metrics of one trajectory on one scene, and their aggregates.
///
/// The fields are the raw values. [`Metrics::epdms`] applies NAVSIM v2's human penalty filter
/// (a metric the expert fails counts as 1 for the agent); [`Metrics::pdms`] does not (v1 had no
/// filter).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics {
    /// No at-fault collision: 1, 0.5 (static object) or 0.
    pub nc: f64,
    /// Drivable area compliance: 1 or 0.
    pub dac: f64,
    /// Driving direction compliance: 1, 0.5 or 0.
    pub ddc: f64,
    /// Traffic light compliance: always 1 (no traffic lights are modelled).
    pub tlc: f64,
    /// Ego progress, NAVSIM v2 normalisation (EPDMS).
    pub ep: f64,
    /// Ego progress, NAVSIM v1 normalisation (PDMS).
    pub ep_v1: f64,
    /// Time to collision within bound, v2 steps 0..=31 (EPDMS).
    pub ttc: f64,
    /// Time to collision within bound, v1 steps 0..=40 (PDMS).
    pub ttc_v1: f64,
    /// Lane keeping: 1 or 0.
    pub lk: f64,
    /// Comfort of the 41 simulated states (PDMS's C).
    pub c: f64,
    /// History comfort: the past 1.5 s followed by the simulation.
    pub hc: f64,
    /// Two-frame extended comfort, when a previous frame was scored ([`Metrics::epdms`] uses 1
    /// when absent).
    pub ec: Option<f64>,
    /// Raw progress along the route (m, ≥ 0).
    pub progress: f64,
    /// Bit i set when the expert scores 0 on EPDMS term i (order NC, DAC, DDC, TLC, EP, TTC, LK,
    /// HC, EC).
    pub human_zero: u16,
}

impl Metrics {
    /// PDMS = NC·DAC·(5·TTC + 5·EP + 2·C)/12 (NAVSIM v1).
    pub fn pdms(&self) -> f64 {
        self.nc * self.dac * (5.0 * self.ttc_v1 + 5.0 * self.ep_v1 + 2.0 * self.c) / 12.0
    }

    /// EPDMS = NC·DAC·DDC·TLC·(5·EP + 5·TTC + 2·LK + 2·HC + 2·EC)/16 (NAVSIM v2), with the human
    /// penalty filter; EC = 1 when no previous frame was scored.
    pub fn epdms(&self) -> f64 {
        let v = [
            self.nc,
            self.dac,
            self.ddc,
            self.tlc,
            self.ep,
            self.ttc,
            self.lk,
            self.hc,
            self.ec.unwrap_or(1.0),
        ];
        let f = |i: usize| {
            if self.human_zero & (1 << i) != 0 {
                1.0
            } else {
                v[i]
            }
        };
        f(0) * f(1) * f(2) * f(3) * (5.0 * f(4) + 5.0 * f(5) + 2.0 * f(6) + 2.0 * f(7) + 2.0 * f(8))
            / 16.0
    }

    /// The EPDMS terms in the order of `human_zero`, unfiltered.
    pub fn epdms_terms(&self) -> [f64; 9] {
        [
            self.nc,
            self.dac,
            self.ddc,
            self.tlc,
            self.ep,
            self.ttc,
            self.lk,
            self.hc,
            self.ec.unwrap_or(1.0),
        ]
    }
}

/// Which aggregate a scorer or planner optimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum MetricKind {
    /// NAVSIM v1's PDMS.
    Pdms,
    /// NAVSIM v2's EPDMS.
    Epdms,
}

impl MetricKind {
    /// The aggregate of `m`.
    pub fn of(self, m: &Metrics) -> f64 {
        match self {
            MetricKind::Pdms => m.pdms(),
            MetricKind::Epdms => m.epdms(),
        }
    }
}

/// An agent's boxes over time, precomputed.
pub(crate) struct Track {
    class: AgentClass,
    corners: Vec<[Vec2; 4]>,
    aabbs: Vec<Aabb>,
    speeds: Vec<f64>,
}

impl Default for Track {
    fn default() -> Self {
        Track {
            class: AgentClass::Vehicle,
            corners: Vec::new(),
            aabbs: Vec::new(),
            speeds: Vec::new(),
        }
    }
}

impl Track {
    /// Refills the track from `states`, reusing its buffers.
    fn fill(&mut self, class: AgentClass, length: f64, width: f64, states: &[AgentState]) {
        self.class = class;
        self.corners.clear();
        self.aabbs.clear();
        self.speeds.clear();
        for s in states {
            let c = OrientedBox::new(Vec2::new(s.x, s.y), s.heading, length, width).corners();
            self.corners.push(c);
            self.aabbs.push(Aabb::of(&c));
            self.speeds.push(s.speed);
        }
    }

    fn of(agent: &Agent) -> Track {
        Track::of_states(agent, &agent.states)
    }

    /// `agent`'s boxes at `states` (a re-simulation of it).
    fn of_states(agent: &Agent, states: &[AgentState]) -> Track {
        let mut t = Track::default();
        t.fill(agent.class, agent.length, agent.width, states);
        t
    }
}

/// Per-thread buffers of an evaluation (the ego's headings as unit vectors, the reactive
/// re-simulation), reused across evaluations.
#[derive(Default)]
struct ScoringBuffers {
    directions: Vec<Vec2>,
    scratch: ReactiveScratch,
    states: Vec<Vec<AgentState>>,
    tracks: Vec<Track>,
}

thread_local! {
    static SCORING_BUFFERS: std::cell::Cell<Option<Box<ScoringBuffers>>> =
        const { std::cell::Cell::new(None) };
}

/// What scoring precomputes once per scene: the agents' boxes over time, the reactive agents'
/// paths, the history's comfort inputs and the ego's initial simulation state. Built from a
/// validated scene; it is only valid for that scene's agents and ego.
pub(crate) struct ScoringCache {
    tracks: Vec<Track>,
    /// The reactive agents' paths (empty when every agent is replayed).
    reactive: Vec<ReactivePath>,
    /// Their re-simulation without the ego, and its tracks: what most trajectories leave as is.
    baseline: ReactiveBaseline,
    baseline_tracks: Vec<Track>,
    history: Vec<ComfortInput>,
    initial: EgoSimState,
    /// The scene's ego vehicle, for the bicycle model.
    vehicle: VehicleParams,
    /// Which lanes and areas (lanes first) may hold each point near the ego.
    map_index: PolygonIndex,
}

/// Unnormalised sub-metrics of one simulated trajectory.
#[derive(Debug, Clone)]
pub(crate) struct Evaluation {
    pub(crate) nc: f64,
    pub(crate) dac: f64,
    pub(crate) ddc: f64,
    pub(crate) tlc: f64,
    pub(crate) ttc: f64,
    pub(crate) ttc_v1: f64,
    pub(crate) lk: f64,
    pub(crate) c: f64,
    pub(crate) hc: f64,
    pub(crate) progress: f64,
    pub(crate) sim: Simulation,
}

impl Evaluation {
    /// NC or DAC is 0, so PDMS is +0 whatever the rest (where a PDMS-only evaluation stops).
    pub(crate) fn pdms_is_zero(&self) -> bool {
        self.dac == 0.0 || self.nc == 0.0
    }

    pub(crate) fn multi_v1(&self) -> f64 {
        self.nc * self.dac
    }
    pub(crate) fn multi_v2(&self) -> f64 {
        self.nc * self.dac * self.tlc * self.ddc
    }

    /// Metrics with EP normalised against `reference` (progress, multi_v1, multi_v2).
    pub(crate) fn metrics(
        &self,
        ref_progress: f64,
        ref_multi_v1: f64,
        ref_multi_v2: f64,
    ) -> Metrics {
        let m1 = self.multi_v1();
        let raw1 = self.progress * m1;
        let max1 = raw1.max(ref_progress * ref_multi_v1);
        let ep_v1 = if max1 > PROGRESS_THRESHOLD {
            raw1 / max1
        } else if m1 == 0.0 {
            0.0
        } else {
            1.0
        };
        let max2 = (self.progress * self.multi_v2()).max(ref_progress * ref_multi_v2);
        let ep = if max2 > PROGRESS_THRESHOLD {
            (self.progress / max2).clamp(0.0, 1.0)
        } else {
            1.0
        };
        Metrics {
            nc: self.nc,
            dac: self.dac,
            ddc: self.ddc,
            tlc: self.tlc,
            ep,
            ep_v1,
            ttc: self.ttc,
            ttc_v1: self.ttc_v1,
            lk: self.lk,
            c: self.c,
            hc: self.hc,
            ec: None,
            progress: self.progress,
            human_zero: 0,
        }
    }
}

pub(crate) fn comfort_inputs(states: &[EgoSimState]) -> Vec<ComfortInput> {
    states
        .iter()
        .map(|s| ComfortInput {
            heading: s.heading,
            accel_x: s.accel,
            accel_y: 0.0,
            yaw_rate: s.yaw_rate,
            yaw_accel: s.yaw_accel,
        })
        .collect()
}

/// EC between the previous frame's simulation (0.5 s earlier) and the current one; sets
/// `current.ec` and returns it.
pub fn two_frame_comfort(
    previous: &Simulation,
    current: &Simulation,
    metrics: &mut Metrics,
) -> f64 {
    let ec = extended_comfort(
        &comfort_inputs(&previous.states),
        &comfort_inputs(&current.states),
    );
    metrics.ec = Some(ec);
    ec
}

impl ScoringCache {
    /// The precomputation for `scene` (which the caller has validated).
    pub(crate) fn build(scene: &Scene) -> ScoringCache {
        let tracks = scene.agents.iter().map(Track::of).collect();
        let reactive = ReactivePath::all(&scene.agents);
        let baseline = ReactiveBaseline::new(&scene.agents, &reactive);
        let baseline_tracks = reactive
            .iter()
            .enumerate()
            .map(|(r, p)| Track::of_states(&scene.agents[p.agent], baseline.states(r)))
            .collect();
        let h = &scene.ego.history;
        // The past 1.5 s without its last sample (that is the current state).
        let history = (0..h.len().saturating_sub(1))
            .map(|i| {
                let next = h[(i + 1).min(h.len() - 1)].yaw_rate;
                ComfortInput {
                    heading: h[i].pose.heading,
                    accel_x: h[i].accel,
                    accel_y: 0.0,
                    yaw_rate: h[i].yaw_rate,
                    yaw_accel: (next - h[i].yaw_rate) / 0.1,
                }
            })
            .collect();
        let e = &scene.ego;
        ScoringCache {
            tracks,
            reactive,
            baseline,
            baseline_tracks,
            history,
            initial: initial_state(e.speed, e.accel, e.steering_angle, &scene.vehicle),
            vehicle: scene.vehicle,
            map_index: map_index(scene),
        }
    }

    /// Simulates and evaluates `poses` on `scene`, the scene this cache was built for (EP left
    /// unnormalised).
    pub(crate) fn evaluate(&self, scene: &Scene, poses: &[Pose]) -> Result<Evaluation, SimError> {
        self.evaluate_for(scene, poses, Needs::All)
    }

    /// As [`ScoringCache::evaluate`], computing only what `needs` asks for (see [`Needs`]).
    pub(crate) fn evaluate_for(
        &self,
        scene: &Scene,
        poses: &[Pose],
        needs: Needs,
    ) -> Result<Evaluation, SimError> {
        let mut buffers = SCORING_BUFFERS.take().unwrap_or_default();
        let result = self
            .simulate_ego(poses, &mut buffers.directions)
            .map(|sim| evaluate_with(scene, self, sim, &mut buffers, needs));
        SCORING_BUFFERS.set(Some(buffers));
        result
    }

    /// Checks `poses` and simulates the ego (its headings as unit vectors into `directions`).
    fn simulate_ego(
        &self,
        poses: &[Pose],
        directions: &mut Vec<Vec2>,
    ) -> Result<Simulation, SimError> {
        if poses.len() != TRAJ_POSES {
            return Err(SimError::TrajectoryLength {
                expected: TRAJ_POSES,
                got: poses.len(),
            });
        }
        if let Some(i) = poses.iter().position(|p| !p.is_finite()) {
            return Err(SimError::NonFiniteTrajectory { index: i });
        }
        if let Some(i) = poses
            .iter()
            .position(|p| p.x.abs().max(p.y.abs()) > MAX_COORD)
        {
            let p = poses[i];
            let value = if p.x.abs() > p.y.abs() { p.x } else { p.y };
            return Err(SimError::TrajectoryOutOfRange { index: i, value });
        }
        let sim =
            simulate_with_directions(&self.initial, poses, TRAJ_DT, &self.vehicle, directions);
        if sim
            .states
            .iter()
            .any(|s| !(s.x.is_finite() && s.y.is_finite() && s.heading.is_finite()))
        {
            return Err(SimError::NonFiniteTrajectory { index: 0 });
        }
        Ok(sim)
    }

    /// The agents' futures as `poses` is scored on `scene`: the replayed states of
    /// non-reactive agents, the re-simulated ones of reactive agents.
    pub(crate) fn agent_futures(
        &self,
        scene: &Scene,
        poses: &[Pose],
    ) -> Result<Vec<Vec<AgentState>>, SimError> {
        let sim = self.simulate_ego(poses, &mut Vec::new())?;
        let mut out: Vec<Vec<AgentState>> = scene.agents.iter().map(|a| a.states.clone()).collect();
        if !self.reactive.is_empty() {
            let mut states = Vec::new();
            resimulate(
                &scene.vehicle,
                &scene.agents,
                &self.reactive,
                &sim.states,
                Some(&self.baseline),
                &mut ReactiveScratch::default(),
                &mut states,
            );
            for (p, st) in self.reactive.iter().zip(states) {
                out[p.agent] = st;
            }
        }
        Ok(out)
    }
}

/// Per-step ego geometry and map areas.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EgoStep {
    corners: [Vec2; 4],
    aabb: Aabb,
    center: Vec2,
    rear: Vec2,
    /// The heading as a unit vector.
    direction: Vec2,
    speed: f64,
    /// The box touches more than one lane and no lane holds all four corners; `None` until a
    /// rule reads it (see [`Footprint`]).
    pub(crate) multiple_lanes: Option<bool>,
    pub(crate) non_drivable: bool,
    /// No lane holding the centre is on the route (also when no lane holds it); `None` until
    /// read.
    pub(crate) oncoming: Option<bool>,
    pub(crate) in_intersection: bool,
}

impl EgoStep {
    /// [`EgoStep::multiple_lanes`], computed on `map` when the step did not compute it.
    fn multiple_lanes(&self, map: &Footprint) -> bool {
        self.multiple_lanes
            .unwrap_or_else(|| map.multiple_lanes(&self.corners, &mut Vec::new()))
    }

    /// [`EgoStep::oncoming`], computed on `map` when the step did not compute it.
    fn oncoming(&self, map: &Footprint) -> bool {
        self.oncoming.unwrap_or_else(|| map.oncoming(self.center))
    }
}

/// A scene's lanes and areas as the ego's footprint meets them. Most trajectories never ask
/// which lanes their box touches (only the at-fault and TTC rules read it, on contact), so a
/// one-aggregate evaluation leaves the lane tests, the bulk of the point-in-polygon work near
/// lane markings, until a rule asks.
#[derive(Clone, Copy)]
pub(crate) struct Footprint<'a> {
    lanes: &'a [Lane],
    areas: &'a [Area],
    index: Option<&'a PolygonIndex>,
}

impl<'a> Footprint<'a> {
    /// `scene`'s map, through `index` ([`map_index`]'s) when there is one.
    pub(crate) fn new(scene: &'a Scene, index: Option<&'a PolygonIndex>) -> Footprint<'a> {
        Footprint {
            lanes: &scene.map.lanes,
            areas: &scene.map.areas,
            index,
        }
    }

    /// Polygon `i` of the lanes followed by the areas.
    fn polygon(&self, i: usize) -> &'a Polygon {
        match self.lanes.get(i) {
            Some(l) => &l.polygon,
            None => &self.areas[i - self.lanes.len()].polygon,
        }
    }

    /// Calls `f` with the position (lanes first) of every lane containing `p` when `lanes`,
    /// else of every area containing it.
    fn each_containing(&self, p: Vec2, lanes: bool, f: &mut dyn FnMut(usize)) {
        let n = self.lanes.len();
        let wanted = if lanes { 0..n } else { n..n + self.areas.len() };
        match self.index.and_then(|x| x.candidates(p)) {
            Some(entries) => {
                for e in entries {
                    let i = e.polygon as usize;
                    if wanted.contains(&i) && (e.inside || self.polygon(i).contains(p)) {
                        f(i);
                    }
                }
            }
            None => wanted.filter(|&i| self.polygon(i).contains(p)).for_each(f),
        }
    }

    /// A box with `corners` touches more than one lane and no lane holds all four;
    /// `touched` is scratch.
    fn multiple_lanes(&self, corners: &[Vec2; 4], touched: &mut Vec<(usize, usize)>) -> bool {
        // (lane, corners inside it)
        touched.clear();
        for &c in corners {
            self.each_containing(c, true, &mut |i| {
                if let Some(t) = touched.iter_mut().find(|t| t.0 == i) {
                    t.1 += 1;
                } else {
                    touched.push((i, 1));
                }
            });
        }
        touched.len() > 1 && !touched.iter().any(|t| t.1 == 4)
    }

    /// No lane holding `center` is on the route (also when none holds it).
    fn oncoming(&self, center: Vec2) -> bool {
        let mut oncoming = true;
        self.each_containing(center, true, &mut |i| oncoming &= !self.lanes[i].on_route);
        oncoming
    }
}

/// The index of `scene`'s lanes and areas (in that order) over the square the ego can reach in
/// the 4 s horizon at up to five times its speed (beyond it, queries test every polygon).
pub(crate) fn map_index(scene: &Scene) -> PolygonIndex {
    let reach = 50.0 + 5.0 * scene.ego.speed.abs();
    let region = Aabb {
        min: Vec2::new(-reach, -reach),
        max: Vec2::new(reach, reach),
    };
    let map = &scene.map;
    let lanes = map.lanes.iter().map(|l| &l.polygon);
    PolygonIndex::new(
        lanes.chain(map.areas.iter().map(|a| &a.polygon)),
        &region,
        0.5,
        1 << 16,
    )
}

/// Each state's heading as a unit vector (what [`simulate_with_directions`] also gives).
pub(crate) fn directions_of(states: &[EgoSimState]) -> Vec<Vec2> {
    states.iter().map(|s| Vec2::from_angle(s.heading)).collect()
}

/// The ego's footprint and what it touches at each state on `map`, whose headings are
/// `directions` (unit vectors), every flag computed (the answers are the same with and without
/// the map's index, only slower without).
pub(crate) fn ego_steps(
    scene: &Scene,
    map: &Footprint,
    states: &[EgoSimState],
    directions: &[Vec2],
) -> Vec<EgoStep> {
    ego_steps_until(scene, map, states, directions, false, true)
}

/// [`ego_steps`], ending after the first step off the drivable area when `stop_off_road`, and
/// leaving the lane flags for later ([`EgoStep::multiple_lanes`], [`EgoStep::oncoming`])
/// unless `lanes`.
fn ego_steps_until(
    scene: &Scene,
    map: &Footprint,
    states: &[EgoSimState],
    directions: &[Vec2],
    stop_off_road: bool,
    lanes: bool,
) -> Vec<EgoStep> {
    let veh = scene.vehicle;
    let d = veh.rear_axle_to_center();
    let mut touched: Vec<(usize, usize)> = Vec::new();
    let mut steps = Vec::with_capacity(states.len());
    for (s, &f) in states.iter().zip(directions) {
        let rear = Vec2::new(s.x, s.y);
        let center = rear + f * d;
        let corners = OrientedBox::new(center, s.heading, veh.length(), veh.width).corners();
        let mut drivable_corners = 0;
        for c in corners {
            let mut drivable = false;
            map.each_containing(c, false, &mut |_| drivable = true);
            drivable_corners += usize::from(drivable);
        }
        let mut in_intersection = false;
        map.each_containing(center, false, &mut |i| {
            in_intersection |= map.areas[i - map.lanes.len()].kind == AreaKind::Intersection;
        });
        let step = EgoStep {
            corners,
            aabb: Aabb::of(&corners),
            center,
            rear,
            direction: f,
            speed: s.speed.abs(),
            multiple_lanes: lanes.then(|| map.multiple_lanes(&corners, &mut touched)),
            non_drivable: drivable_corners < 4,
            oncoming: lanes.then(|| map.oncoming(center)),
            in_intersection,
        };
        steps.push(step);
        if stop_off_road && step.non_drivable {
            break;
        }
    }
    steps
}

/// Angle (degrees) between the ego heading (`direction`, a unit vector) at `rear` and the
/// direction to `target`.
fn relative_angle_deg(rear: Vec2, direction: Vec2, target: Vec2) -> f64 {
    let d = target - rear;
    let n = d.norm();
    if n < 1e-12 {
        return 0.0;
    }
    let c = (direction.dot(d) / n).clamp(-1.0, 1.0);
    c.acos().to_degrees()
}

fn centroid(c: &[Vec2; 4]) -> Vec2 {
    (c[0] + c[1] + c[2] + c[3]) * 0.25
}

/// NAVSIM's at-fault rules for an ego step overlapping an agent of `class` moving at `speed`
/// with box `corners`.
fn at_fault(
    ego: &EgoStep,
    map: &Footprint,
    class: AgentClass,
    speed: f64,
    corners: &[Vec2; 4],
) -> bool {
    let track_stopped = class == AgentClass::Static || speed <= STOPPED_SPEED_COLLISION;
    if ego.speed <= STOPPED_SPEED_COLLISION {
        false // STOPPED_EGO
    } else if track_stopped {
        true // STOPPED_TRACK
    } else if relative_angle_deg(ego.rear, ego.direction, centroid(corners)) > BEHIND_DEG {
        false // ACTIVE_REAR
    } else if segment_intersects_convex(ego.corners[0], ego.corners[3], corners) {
        true // ACTIVE_FRONT
    } else {
        ego.non_drivable || ego.multiple_lanes(map) // ACTIVE_LATERAL
    }
}

/// The first at-fault collision of an executed ego motion (`ego`, 0.1 s apart, in `scene`'s
/// frame) with what the agents actually did (`agents[i][k]`: agent i of the scene at step k),
/// by NAVSIM's at-fault rules: `(step, agent index)`. Agents that overlap the ego at step 0
/// are skipped (they were in contact before this motion), as NC skips them.
pub(crate) fn executed_collision(
    scene: &Scene,
    ego: &[EgoSimState],
    agents: &[&[AgentState]],
) -> Option<(usize, usize)> {
    let map = Footprint::new(scene, None);
    let steps = ego_steps(scene, &map, ego, &directions_of(ego));
    let boxes = |i: usize, k: usize| {
        let a = &scene.agents[i];
        let st = agents[i][k.min(agents[i].len() - 1)];
        OrientedBox::new(Vec2::new(st.x, st.y), st.heading, a.length, a.width).corners()
    };
    let touching = |i: usize, k: usize| {
        let c = boxes(i, k);
        Aabb::of(&c).overlaps(&steps[k].aabb) && convex_intersect(&c, &steps[k].corners)
    };
    let skipped: Vec<bool> = (0..agents.len()).map(|i| touching(i, 0)).collect();
    for (k, step) in steps.iter().enumerate().skip(1) {
        for (i, a) in scene.agents.iter().enumerate() {
            if skipped[i] || !touching(i, k) {
                continue;
            }
            let st = agents[i][k.min(agents[i].len() - 1)];
            if at_fault(step, &map, a.class, st.speed, &boxes(i, k)) {
                return Some((k, i));
            }
        }
    }
    None
}

/// Which sub-metrics an evaluation computes. A scorer that wants one aggregate skips the
/// sub-metrics the aggregate does not read (the search scores hundreds of trajectories per
/// frame); what it computes is bit for bit what [`Needs::All`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Needs {
    /// Every sub-metric.
    All,
    /// Only what [`MetricKind::of`] reads for this aggregate: PDMS skips DDC, v2's TTC, LK and
    /// HC, and stops at DAC = 0 or NC = 0 (the aggregate is then 0 whatever the rest); EPDMS
    /// skips v1's TTC and C. What is skipped is NaN.
    Aggregate(MetricKind),
}

/// What an evaluation that stopped early ([`Needs::Aggregate`] of PDMS) knows.
fn stopped_early(nc: f64, dac: f64, sim: Simulation) -> Evaluation {
    Evaluation {
        nc,
        dac,
        ddc: f64::NAN,
        tlc: 1.0,
        ttc: f64::NAN,
        ttc_v1: f64::NAN,
        lk: f64::NAN,
        c: f64::NAN,
        hc: f64::NAN,
        progress: f64::NAN,
        sim,
    }
}

fn evaluate_with(
    scene: &Scene,
    cache: &ScoringCache,
    sim: Simulation,
    buffers: &mut ScoringBuffers,
    needs: Needs,
) -> Evaluation {
    let (v1, v2) = match needs {
        Needs::All => (true, true),
        Needs::Aggregate(MetricKind::Pdms) => (true, false),
        Needs::Aggregate(MetricKind::Epdms) => (false, true),
    };
    // PDMS is NC·DAC·(…): once either is 0 nothing else changes it.
    let stops_at_zero = !v2;
    let map = Footprint::new(scene, Some(&cache.map_index));
    // The lane flags are computed where a rule reads them.
    let directions = &buffers.directions;
    let steps = ego_steps_until(scene, &map, &sim.states, directions, stops_at_zero, false);
    let dac = if steps.iter().any(|s| s.non_drivable) {
        0.0
    } else {
        1.0
    };
    if stops_at_zero && dac == 0.0 {
        return stopped_early(f64::NAN, dac, sim);
    }

    // Reactive agents' tracks replace their replayed ones for this trajectory.
    let mut tracks: Vec<&Track> = cache.tracks.iter().collect();
    if !cache.reactive.is_empty() {
        let ScoringBuffers {
            directions: _,
            scratch,
            states,
            tracks: reactive_tracks,
        } = buffers;
        resimulate(
            &scene.vehicle,
            &scene.agents,
            &cache.reactive,
            &sim.states,
            Some(&cache.baseline),
            scratch,
            states,
        );
        reactive_tracks.resize_with(cache.reactive.len(), Track::default);
        for (r, ((p, st), tr)) in cache
            .reactive
            .iter()
            .zip(states.iter())
            .zip(reactive_tracks.iter_mut())
            .enumerate()
        {
            if scratch.deviated(r) {
                let a = &scene.agents[p.agent];
                tr.fill(a.class, a.length, a.width, st);
            }
        }
        for (r, p) in cache.reactive.iter().enumerate() {
            tracks[p.agent] = if scratch.deviated(r) {
                &reactive_tracks[r]
            } else {
                &cache.baseline_tracks[r]
            };
        }
    }
    let tracks = &tracks[..];

    // NC, with NAVSIM's at-fault rules; tracks overlapping the ego at t = 0 are ignored.
    let overlaps = |i: usize, t: usize, ego: &EgoStep| -> bool {
        let tr = &tracks[i];
        tr.aabbs[t].overlaps(&ego.aabb) && convex_intersect(&tr.corners[t], &ego.corners)
    };
    let mut ignored: Vec<bool> = (0..tracks.len())
        .map(|i| overlaps(i, 0, &steps[0]))
        .collect();
    let mut nc: f64 = 1.0;
    for (t, ego) in steps.iter().enumerate() {
        for (i, tr) in tracks.iter().enumerate() {
            if ignored[i] || !overlaps(i, t, ego) {
                continue;
            }
            if at_fault(ego, &map, tr.class, tr.speeds[t], &tr.corners[t]) {
                nc = nc.min(tr.class.at_fault_score());
            } else {
                ignored[i] = true;
            }
        }
    }

    if stops_at_zero && nc == 0.0 {
        return stopped_early(nc, dac, sim);
    }

    let ddc = if v2 { ddc(&steps, &map) } else { f64::NAN };
    let ttc_v1 = if v1 {
        ttc(&steps, &map, tracks, &ignored, SIM_STATES - 1)
    } else {
        f64::NAN
    };
    let ttc = if v2 {
        ttc(&steps, &map, tracks, &ignored, TTC_LAST_V2)
    } else {
        f64::NAN
    };
    let lk = if v2 { lk(scene, &steps) } else { f64::NAN };

    let d = scene.vehicle.rear_axle_to_center();
    let sim_inputs = comfort_inputs(&sim.states);
    let comfortable = |ok: bool| if ok { 1.0 } else { 0.0 };
    let c = if v1 {
        comfortable(is_comfortable(&sim_inputs, d))
    } else {
        f64::NAN
    };
    let hc = if v2 {
        let mut padded = cache.history.clone();
        padded.extend_from_slice(&sim_inputs);
        comfortable(is_comfortable(&padded, d))
    } else {
        f64::NAN
    };

    let s0 = scene.route.project(steps[0].center).s;
    let s1 = scene.route.project(steps[steps.len() - 1].center).s;
    let progress = (s1 - s0).max(0.0);

    Evaluation {
        nc,
        dac,
        ddc,
        tlc: 1.0,
        ttc,
        ttc_v1,
        lk,
        c,
        hc,
        progress,
        sim,
    }
}

/// DDC: rolling 1 s sums of the centre's displacement while against traffic (outside
/// intersections).
fn ddc(steps: &[EgoStep], map: &Footprint) -> f64 {
    let mut disp = vec![0.0; steps.len()];
    for t in 1..steps.len() {
        if !steps[t].in_intersection && steps[t].oncoming(map) {
            disp[t] = (steps[t].center - steps[t - 1].center).norm();
        }
    }
    let mut worst: f64 = 0.0;
    for t in 0..steps.len() {
        let lo = t.saturating_sub(DDC_WINDOW);
        worst = worst.max(disp[lo..=t].iter().sum());
    }
    if worst < DDC_COMPLIANCE {
        1.0
    } else if worst < DDC_VIOLATION {
        0.5
    } else {
        0.0
    }
}

/// LK: > 0.5 m from the route centreline for 20 consecutive non-intersection steps.
fn lk(scene: &Scene, steps: &[EgoStep]) -> f64 {
    let mut run = 0;
    for s in steps {
        if s.in_intersection {
            continue;
        }
        if scene.route.project(s.center).distance > LK_DEVIATION {
            run += 1;
            if run >= LK_STEPS {
                return 0.0;
            }
        } else {
            run = 0;
        }
    }
    1.0
}

/// TTC over steps 0..=last (agents are looked up at t + offset, clamped to their horizon).
fn ttc(
    steps: &[EgoStep],
    map: &Footprint,
    tracks: &[&Track],
    ignored: &[bool],
    last: usize,
) -> f64 {
    let mut temp = ignored.to_vec();
    for t in 0..=last.min(steps.len() - 1) {
        let ego = &steps[t];
        if ego.speed < STOPPED_SPEED_TTC {
            continue;
        }
        let dir = ego.direction;
        for off in TTC_OFFSETS {
            let shift = dir * (ego.speed * off as f64 * 0.1);
            let proj = ego.corners.map(|c| c + shift);
            let aabb = Aabb {
                min: ego.aabb.min + shift,
                max: ego.aabb.max + shift,
            };
            for (i, tr) in tracks.iter().enumerate() {
                if temp[i] {
                    continue;
                }
                let k = (t + off).min(tr.corners.len() - 1);
                if !tr.aabbs[k].overlaps(&aabb) || !convex_intersect(&tr.corners[k], &proj) {
                    continue;
                }
                let angle = relative_angle_deg(ego.rear, ego.direction, centroid(&tr.corners[k]));
                let special = || ego.non_drivable || ego.in_intersection || ego.multiple_lanes(map);
                if angle < AHEAD_DEG || (angle <= BEHIND_DEG && special()) {
                    return 0.0;
                }
                temp[i] = true;
            }
        }
    }
    1.0
}
