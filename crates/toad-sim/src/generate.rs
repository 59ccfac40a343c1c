//! Deterministic scene generation: road builder, scenario families, splits.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use toad_kin::{Pose, Trajectory, wrap_angle};

use crate::SimError;
use crate::geometry::{Polygon, Polyline, Vec2};
use crate::reference::Expert;
use crate::scene::{
    AGENT_PAST_STEPS, AGENT_STEPS, Agent, AgentClass, AgentState, Area, AreaKind, Command,
    EgoHistoryState, EgoState, Family, HISTORY_STEPS, IdmReaction, Lane, LaneKind, Map, Reaction,
    SCENE_DT, Scene, SceneId, Split, Subset, TRAJ_POSES,
};
use crate::sim::VehicleParams;

/// Steps between the previous frame and the current one (0.5 s).
const PREV_STEPS: usize = 5;
/// Index of t = 0 (the current frame) in a world agent's states: the world starts 1.0 s
/// earlier, 0.5 s for the previous frame plus the 0.5 s past that frame's agents carry.
const WORLD_T0: usize = AGENT_PAST_STEPS + PREV_STEPS;

/// Scene i of a sequence with base seed `base` is generated from `scene_seed(base, i)`.
pub fn scene_seed(base: u64, index: u64) -> u64 {
    let mut z = base ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The knobs that make a split easy or hard.
#[derive(Debug, Clone, Copy)]
struct Difficulty {
    traffic: f64,
    speed_spread: f64,
    max_curvature: f64,
    brake: (f64, f64),
    cut_in_gap: (f64, f64),
    lane_width: (f64, f64),
    noise: f64,
    /// Deceleration of a highway lead braking hard at speed (m/s²).
    highway_brake: (f64, f64),
}

fn difficulty(split: Split) -> Difficulty {
    match split {
        Split::Navtest => Difficulty {
            traffic: 1.0,
            speed_spread: 0.15,
            max_curvature: 1.0 / 80.0,
            brake: (2.0, 4.0),
            cut_in_gap: (8.0, 16.0),
            lane_width: (3.4, 3.8),
            noise: 1.0,
            highway_brake: (3.0, 6.0),
        },
        Split::Navhard => Difficulty {
            traffic: 2.0,
            speed_spread: 0.45,
            max_curvature: 1.0 / 25.0,
            brake: (4.0, 7.0),
            cut_in_gap: (3.0, 9.0),
            lane_width: (3.0, 3.5),
            noise: 3.0,
            highway_brake: (5.0, 8.0),
        },
    }
}

/// Samples a path through the origin (heading 0 there): `back` segments behind, `fwd` ahead,
/// each (length m, curvature 1/m). Straight runs keep only their end points; arcs are sampled
/// every 2 m.
fn path_through_origin(back: &[(f64, f64)], fwd: &[(f64, f64)]) -> Vec<Vec2> {
    fn run(start_heading: f64, segs: &[(f64, f64)], sign: f64) -> Vec<Vec2> {
        let mut p = Vec2::new(0.0, 0.0);
        let mut h = start_heading;
        let mut out = vec![p];
        for &(len, k) in segs {
            let k = k * sign;
            if k.abs() < 1e-9 {
                p = p + Vec2::from_angle(h) * len;
                out.push(p);
                continue;
            }
            let n = (len / 2.0).ceil().max(1.0) as usize;
            let ds = len / n as f64;
            for _ in 0..n {
                // Exact arc step.
                let dh = k * ds;
                let chord = 2.0 * (0.5 * dh).sin() / k;
                p = p + Vec2::from_angle(h + 0.5 * dh) * chord;
                h += dh;
                out.push(p);
            }
        }
        out
    }
    let mut b = run(std::f64::consts::PI, back, -1.0);
    b.reverse();
    b.pop();
    b.extend(run(0.0, fwd, 1.0));
    b
}

struct Builder {
    lanes: Vec<Lane>,
    areas: Vec<Area>,
    next_id: u32,
}

impl Builder {
    fn new() -> Self {
        Self {
            lanes: Vec::new(),
            areas: Vec::new(),
            next_id: 1,
        }
    }

    fn lane(
        &mut self,
        centre: Polyline,
        width: f64,
        kind: LaneKind,
        on_route: bool,
        limit: f64,
    ) -> Result<usize, SimError> {
        let polygon = centre.buffer(width)?;
        self.lanes.push(Lane {
            id: self.next_id,
            kind,
            centerline: centre,
            width,
            on_route,
            speed_limit: limit,
            polygon,
        });
        self.next_id += 1;
        Ok(self.lanes.len() - 1)
    }

    fn strip(
        &mut self,
        spine: &Polyline,
        left: f64,
        right: f64,
        kind: AreaKind,
    ) -> Result<(), SimError> {
        let mut pts = spine.offset(left);
        pts.extend(spine.offset(-right).into_iter().rev());
        self.areas.push(Area {
            kind,
            polygon: Polygon::new(pts)?,
        });
        Ok(())
    }

    /// A road along `spine` (the ego-direction lane 0 centre): `left`/`right` extra same-direction
    /// lanes, `oncoming` lanes beyond the left ones. Returns lane indices by offset slot:
    /// (same-direction lanes from right to left, oncoming lanes).
    #[allow(clippy::too_many_arguments)]
    fn road(
        &mut self,
        spine: &Polyline,
        width: f64,
        left: usize,
        right: usize,
        oncoming: usize,
        limit: f64,
        on_route: bool,
        shoulder: f64,
    ) -> Result<(Vec<usize>, Vec<usize>), SimError> {
        let mut same = Vec::new();
        for i in -(right as i64)..=(left as i64) {
            let c = Polyline::new(spine.offset(width * i as f64))?;
            same.push(self.lane(c, width, LaneKind::Lane, on_route, limit)?);
        }
        let mut onc = Vec::new();
        for j in 1..=oncoming {
            let mut pts = spine.offset(width * (left + j) as f64);
            pts.reverse();
            onc.push(self.lane(Polyline::new(pts)?, width, LaneKind::Lane, false, limit)?);
        }
        let top = width * (left as f64 + 0.5);
        let bottom = width * (right as f64 + 0.5);
        self.strip(spine, top, bottom + shoulder, AreaKind::Roadblock)?;
        if oncoming > 0 {
            let far = width * ((left + oncoming) as f64 + 0.5) + shoulder;
            let mut pts = spine.offset(far);
            pts.extend(spine.offset(top).into_iter().rev());
            self.areas.push(Area {
                kind: AreaKind::Roadblock,
                polygon: Polygon::new(pts)?,
            });
        }
        Ok((same, onc))
    }
}

/// Agent states following `path` from arc length `s0` at speed `v0`: `accel(t, v)` gives the
/// acceleration, `lat(t)` the lateral offset (m, left positive). The states run at 0.1 s from
/// t = −1.0 s (index [`WORLD_T0`] is t = 0) to 5 s.
fn follow(
    path: &Polyline,
    s0: f64,
    v0: f64,
    accel: impl Fn(f64, f64) -> f64,
    lat: impl Fn(f64) -> f64,
) -> Vec<AgentState> {
    let state = |s: f64, v: f64, t: f64| {
        let (p, h) = path.sample(s);
        let d = lat(t);
        let ds = (v * SCENE_DT).max(1e-3);
        let slope = (lat(t + SCENE_DT) - d) / ds;
        let q = p + Vec2::from_angle(h).perp() * d;
        let heading = if v > 0.05 { h + slope.atan() } else { h };
        AgentState {
            x: q.x,
            y: q.y,
            heading: wrap_angle(heading),
            speed: v,
        }
    };
    // The previous frame (t = −0.5 s) and everything after: the agent is placed so that it is at
    // s0 with speed v0 at t = 0 when it cruises before then.
    let mut fwd = Vec::with_capacity(AGENT_STEPS + PREV_STEPS);
    let v0 = v0.max(0.0);
    let start = s0 - v0 * PREV_STEPS as f64 * SCENE_DT;
    let (mut s, mut v) = (start, v0);
    for k in 0..AGENT_STEPS + PREV_STEPS {
        let t = (k as f64 - PREV_STEPS as f64) * SCENE_DT;
        fwd.push(state(s, v, t));
        let a = accel(t, v);
        let v_new = (v + a * SCENE_DT).max(0.0);
        s += 0.5 * (v + v_new) * SCENE_DT;
        v = v_new;
    }
    // The previous frame's past, integrated backwards from t = −0.5 s (kept separate so that the
    // states from t = −0.5 s on are exactly what they were before agents had a past).
    let mut out = Vec::with_capacity(WORLD_T0 + AGENT_STEPS);
    let (mut s, mut v) = (start, v0);
    for j in 1..=AGENT_PAST_STEPS {
        let t = -((PREV_STEPS + j) as f64) * SCENE_DT;
        let v_old = (v - accel(t, v) * SCENE_DT).max(0.0);
        s -= 0.5 * (v + v_old) * SCENE_DT;
        v = v_old;
        out.push(state(s, v, t));
    }
    out.reverse();
    out.extend(fwd);
    out
}

fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

struct Ctx<'a> {
    rng: &'a mut Pcg64Mcg,
    d: Difficulty,
    agents: Vec<Agent>,
    next_agent: u32,
    /// Ids of background traffic (the candidates for IDM reactions; the families' scripted
    /// protagonists always replay their script).
    background: Vec<u32>,
}

impl Ctx<'_> {
    fn push(&mut self, class: AgentClass, length: f64, width: f64, states: Vec<AgentState>) {
        self.agents.push(Agent {
            id: self.next_agent,
            class,
            length,
            width,
            states,
            reaction: Reaction::Replay,
            past: Vec::new(),
        });
        self.next_agent += 1;
    }
    fn vehicle(&mut self, states: Vec<AgentState>) {
        let l = self.rng.random_range(4.2..5.2);
        let w = self.rng.random_range(1.8..2.1);
        self.push(AgentClass::Vehicle, l, w, states);
    }
    fn count(&mut self, base: f64) -> usize {
        let lambda = base * self.d.traffic;
        let whole = lambda.floor();
        whole as usize + usize::from(self.rng.random::<f64>() < lambda - whole)
    }
    fn speed(&mut self, nominal: f64) -> f64 {
        let s = self.d.speed_spread;
        (nominal * self.rng.random_range(1.0 - s..1.0 + s)).max(0.0)
    }
}

/// What a family generator returns.
struct Layout {
    map: Map,
    route: Polyline,
    ego_speed: f64,
    command: Command,
}

/// A road ahead of the origin: straight, or a straight run, an arc of curvature up to
/// `max_curvature` turning at most 90° and a straight run. (Without the cap a navhard arc turned
/// up to 275° and the road ran back across itself: self-intersecting area polygons, whose
/// even-odd inside is wrong where they overlap.)
fn curvy(ctx: &mut Ctx, straight_prob: f64, max_curvature: f64) -> Vec<(f64, f64)> {
    if ctx.rng.random::<f64>() < straight_prob {
        return vec![(200.0, 0.0)];
    }
    let k = ctx.rng.random_range(0.2..1.0)
        * max_curvature
        * if ctx.rng.random::<bool>() { 1.0 } else { -1.0 };
    let first = ctx.rng.random_range(0.0..40.0);
    let arc: f64 = ctx.rng.random_range(40.0..120.0);
    let arc = arc.min(std::f64::consts::FRAC_PI_2 / k.abs());
    vec![(first, 0.0), (arc, k), (100.0, 0.0)]
}

/// Same-direction and oncoming background traffic on a road's lanes.
fn background(
    ctx: &mut Ctx,
    b: &Builder,
    lanes: &[usize],
    base: f64,
    limit: f64,
    exclude_ego_lane: Option<usize>,
) {
    let n = ctx.count(base);
    for _ in 0..n {
        let li = lanes[ctx.rng.random_range(0..lanes.len())];
        let lane = &b.lanes[li];
        let s_ego = lane.centerline.project(Vec2::new(0.0, 0.0)).s;
        let mut s0 = s_ego + ctx.rng.random_range(-35.0..70.0);
        if Some(li) == exclude_ego_lane {
            s0 = s_ego + ctx.rng.random_range(35.0..80.0);
        }
        if (s0 - s_ego).abs() < 8.0 {
            s0 += 12.0;
        }
        let v = ctx.speed(limit * 0.8);
        let path = lane.centerline.clone();
        let st = follow(&path, s0, v, |_, _| 0.0, |_| 0.0);
        ctx.background.push(ctx.next_agent);
        ctx.vehicle(st);
    }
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
    let states = follow(&layout.route, s0, v, |_, _| 0.0, |_| 0.0);
    ctx.background.push(ctx.next_agent);
    ctx.push(AgentClass::Vehicle, length, width, states);
}

/// Marks the background vehicles an ego trajectory can get in front of as IDM-reactive: moving
/// in the route's direction, in the ego lane or a neighbouring one, and behind the ego's front
/// bumper at t = 0 or slow enough for the ego to overtake them within the 4 s horizon.
fn mark_reactive(agents: &mut [Agent], background: &[u32], layout: &Layout) {
    let veh = VehicleParams::PACIFICA;
    let origin = Vec2::new(0.0, 0.0);
    let s_ego = layout.route.project(origin).s;
    let lane_width = layout
        .map
        .lanes
        .iter()
        .find(|l| l.on_route && l.polygon.contains(origin))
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

fn lane_width(ctx: &mut Ctx) -> f64 {
    let (a, b) = ctx.d.lane_width;
    ctx.rng.random_range(a..b)
}

fn gen_straight_family(family: Family, ctx: &mut Ctx) -> Result<Layout, SimError> {
    let w = lane_width(ctx);
    // Rural roads (22.2 m/s, 80 km/h) where a family makes sense there; a parked car or a
    // narrow passage at that speed is not a scene a driver meets.
    let limit = match family {
        Family::FreeRoad | Family::LeadBraking | Family::CutIn | Family::Oncoming => {
            [10.0, 13.9, 16.7, 22.2][ctx.rng.random_range(0..4)]
        }
        _ => [10.0, 13.9, 16.7][ctx.rng.random_range(0..3)],
    };
    // Rural curves are gentle: at most 3.3 m/s² of lateral acceleration at the limit.
    let max_curvature = if limit > 20.0 {
        ctx.d.max_curvature.min(1.0 / 150.0)
    } else {
        ctx.d.max_curvature
    };
    let fwd = match family {
        Family::NarrowPassage | Family::Oncoming | Family::FreeRoad => {
            curvy(ctx, 0.4, max_curvature)
        }
        _ => curvy(ctx, 0.6, max_curvature),
    };
    // Gaps to scripted vehicles grow with speed above urban speeds (a headway, not a distance).
    let gap_scale = |v: f64| (v / 14.0).max(1.0);
    let spine = Polyline::new(path_through_origin(&[(60.0, 0.0)], &fwd))?;
    let mut b = Builder::new();
    let ego_speed;
    match family {
        Family::FreeRoad => {
            let left = ctx.rng.random_range(0..2);
            let (same, onc) = b.road(
                &spine,
                w,
                left,
                0,
                ctx.rng.random_range(0..2),
                limit,
                true,
                0.5,
            )?;
            ego_speed = ctx.speed(limit * 0.9);
            let mut all = same.clone();
            all.extend(&onc);
            background(ctx, &b, &all, 2.0, limit, Some(same[0]));
        }
        Family::LeadBraking => {
            let (same, onc) = b.road(&spine, w, 1, 0, 1, limit, true, 0.5)?;
            ego_speed = ctx.speed(limit * 0.85);
            let lane = b.lanes[same[0]].centerline.clone();
            let s_ego = lane.project(Vec2::new(0.0, 0.0)).s;
            let gap =
                ctx.rng.random_range(12.0..30.0) / ctx.d.traffic.sqrt() * gap_scale(ego_speed);
            let stopped = ctx.rng.random::<f64>() < 0.3;
            let v_lead = if stopped {
                0.0
            } else {
                ego_speed * ctx.rng.random_range(0.8..1.05)
            };
            let (lo, hi) = ctx.d.brake;
            let decel = ctx.rng.random_range(lo..hi);
            let t_brake = ctx.rng.random_range(0.0..1.5);
            let st = follow(
                &lane,
                s_ego + gap + 5.0,
                v_lead,
                move |t, _| if t >= t_brake { -decel } else { 0.0 },
                |_| 0.0,
            );
            ctx.vehicle(st);
            let mut all = vec![same[1]];
            all.extend(&onc);
            background(ctx, &b, &all, 1.0, limit, None);
        }
        Family::CutIn => {
            let (same, onc) = b.road(&spine, w, 1, 0, 0, limit, true, 0.5)?;
            let _ = onc;
            ego_speed = ctx.speed(limit * 0.9);
            let lane = b.lanes[same[1]].centerline.clone();
            let s_ego = lane.project(Vec2::new(0.0, 0.0)).s;
            let (lo, hi) = ctx.d.cut_in_gap;
            let gap = ctx.rng.random_range(lo..hi) * gap_scale(ego_speed);
            let v = ego_speed * ctx.rng.random_range(0.6..0.95);
            let t0 = ctx.rng.random_range(0.0..1.0);
            let dur = ctx.rng.random_range(1.5..3.0);
            let st = follow(
                &lane,
                s_ego + gap + 5.0,
                v,
                |_, _| 0.0,
                move |t| -w * smooth((t - t0) / dur),
            );
            ctx.vehicle(st);
            background(ctx, &b, &same, 1.0, limit, Some(same[0]));
        }
        Family::ParkedCar => {
            let two_lanes = ctx.rng.random::<bool>();
            let (same, onc) = if two_lanes {
                b.road(&spine, w, 1, 0, 0, limit, true, 0.5)?
            } else {
                b.road(&spine, w, 0, 0, 1, limit, true, 0.5)?
            };
            ego_speed = ctx.speed(limit * 0.7);
            let lane = b.lanes[same[0]].centerline.clone();
            let s_ego = lane.project(Vec2::new(0.0, 0.0)).s;
            let dist = ctx.rng.random_range(20.0..40.0);
            let off = ctx.rng.random_range(-0.4..0.3);
            let st = follow(&lane, s_ego + dist, 0.0, |_, _| 0.0, move |_| off);
            ctx.vehicle(st);
            let others: Vec<usize> = same[1..].iter().chain(&onc).copied().collect();
            if !others.is_empty() {
                background(ctx, &b, &others, 1.0, limit, None);
            }
        }
        Family::NarrowPassage => {
            let (same, _) = b.road(&spine, w.min(3.3), 0, 0, 0, limit.min(10.0), true, 0.2)?;
            ego_speed = ctx.speed(6.0);
            let lane = b.lanes[same[0]].centerline.clone();
            let s_ego = lane.project(Vec2::new(0.0, 0.0)).s;
            // Cones on both sides, leaving the ego (2.297 m wide) `clearance` on each side of the
            // lane centre.
            let half_ego = 0.5 * VehicleParams::PACIFICA.width;
            let n = 6 + ctx.count(3.0);
            let (lo, hi) = if ctx.d.traffic > 1.0 {
                (0.15, 0.4)
            } else {
                (0.25, 0.6)
            };
            for i in 0..n {
                let s = s_ego + 12.0 + 5.0 * i as f64;
                let side = if i % 2 == 0 { 1.0 } else { -1.0 };
                let off = side * (half_ego + 0.25 + ctx.rng.random_range(lo..hi));
                let st = follow(&lane, s, 0.0, |_, _| 0.0, move |_| off);
                ctx.push(AgentClass::Static, 0.5, 0.5, st);
            }
        }
        Family::Oncoming => {
            let (same, onc) = b.road(&spine, w, 0, 0, 1, limit, true, 0.3)?;
            ego_speed = ctx.speed(limit * 0.8);
            let onc_lane = b.lanes[onc[0]].centerline.clone();
            let s_ego = onc_lane.project(Vec2::new(0.0, 0.0)).s;
            let n = 1 + ctx.count(1.5);
            for i in 0..n {
                let v = ctx.speed(limit * 0.9);
                let drift = ctx.rng.random_range(-0.6..0.0) * ctx.d.traffic;
                let s0 = s_ego - ctx.rng.random_range(20.0..90.0) + 10.0 * i as f64;
                let st = follow(&onc_lane, s0, v, |_, _| 0.0, move |_| drift);
                ctx.vehicle(st);
            }
            // A slow cyclist ahead in the ego lane, tempting an overtake.
            if ctx.rng.random::<f64>() < 0.6 {
                let lane = b.lanes[same[0]].centerline.clone();
                let se = lane.project(Vec2::new(0.0, 0.0)).s;
                let off = 0.5 * w - 0.6;
                let dist = ctx.rng.random_range(15.0..35.0) * gap_scale(ego_speed);
                let st = follow(
                    &lane,
                    se + dist,
                    ctx.rng.random_range(3.0..5.5),
                    |_, _| 0.0,
                    move |_| -off,
                );
                ctx.push(AgentClass::Cyclist, 1.8, 0.7, st);
            }
        }
        // Generated elsewhere (`draw_world` dispatches them); a plain road if it ever gets here.
        Family::Intersection | Family::Highway | Family::HighwayMerge => {
            b.road(&spine, w, 0, 0, 0, limit, true, 0.5)?;
            ego_speed = ctx.speed(limit * 0.8);
        }
    }
    let route = b.lanes[0].centerline.clone();
    Ok(Layout {
        map: Map {
            lanes: b.lanes,
            areas: b.areas,
        },
        route,
        ego_speed,
        command: Command::Straight,
    })
}

/// Highway speed limits (m/s): 90, 105 and 120 km/h.
const HIGHWAY_LIMITS: [f64; 3] = [25.0, 29.0, 33.3];
/// Background traffic on a highway lane is placed from this far behind the ego (m) …
const HIGHWAY_BACK: f64 = -100.0;
/// … to this far ahead (m).
const HIGHWAY_FRONT: f64 = 230.0;
/// The smallest bumper gap (m) a replayed highway vehicle keeps to the one ahead over 5 s.
const HIGHWAY_MIN_GAP: f64 = 8.0;

/// A highway alignment through the origin: 250 m straight behind (room for an on-ramp); ahead straight, or a straight
/// run, a gentle arc (radius 400–3000 m) and a straight run, 450 m in all.
fn highway_spine(ctx: &mut Ctx) -> Result<Polyline, SimError> {
    let fwd = if ctx.rng.random::<f64>() < 0.5 {
        vec![(450.0, 0.0)]
    } else {
        let k = ctx.rng.random_range(1.0 / 3000.0..1.0 / 400.0)
            * if ctx.rng.random::<bool>() { 1.0 } else { -1.0 };
        let first = ctx.rng.random_range(0.0..100.0);
        let arc = ctx.rng.random_range(100.0..300.0);
        vec![(first, 0.0), (arc, k), (450.0 - first - arc, 0.0)]
    };
    Polyline::new(path_through_origin(&[(250.0, 0.0)], &fwd))
}

/// The points of `spine` at arc lengths `s0 … s1` (relative to the origin's projection, ≤ 2 m
/// apart), each shifted left by `d(s)` along the spine's local normal (taken over ±1 m, so that
/// the shift is smooth across the spine's vertices).
fn offset_profile(spine: &Polyline, s0: f64, s1: f64, d: impl Fn(f64) -> f64) -> Vec<Vec2> {
    let base = spine.project(Vec2::new(0.0, 0.0)).s;
    let n = ((s1 - s0) / 2.0).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| {
            let s = s0 + (s1 - s0) * i as f64 / n as f64;
            let (p, _) = spine.sample(base + s);
            let (a, _) = spine.sample(base + s - 1.0);
            let (b, _) = spine.sample(base + s + 1.0);
            let dir = (b - a) * (1.0 / (b - a).norm().max(1e-9));
            p + dir.perp() * d(s)
        })
        .collect()
}

/// A car, or with probability `truck_prob` a truck: (length, width, top speed).
fn highway_vehicle(ctx: &mut Ctx, truck_prob: f64) -> (f64, f64, f64) {
    if ctx.rng.random::<f64>() < truck_prob {
        (
            ctx.rng.random_range(10.0..16.5),
            ctx.rng.random_range(2.4..2.6),
            25.0,
        )
    } else {
        (
            ctx.rng.random_range(4.2..5.2),
            ctx.rng.random_range(1.8..2.1),
            38.0,
        )
    }
}

/// The largest speed a replayed vehicle `gap` metres (bumper to bumper) behind one at `v_lead`
/// can have without closing to less than [`HIGHWAY_MIN_GAP`] within 5 s (replays do not follow).
fn no_closing(gap: f64, v_lead: f64) -> f64 {
    (v_lead + (gap - HIGHWAY_MIN_GAP) / 5.0).max(0.0)
}

/// Dense same-direction traffic on one highway lane (`path` its centreline): vehicle centres at
/// arc lengths in (`back`, `front`] relative to the ego's projection, walked from the front with
/// bumper gaps of 1–4 s (÷ √traffic, sometimes a hole of 2–6 s more) at speeds around `nominal`
/// (± half the split's spread), each capped by [`no_closing`] behind the vehicle ahead (`ahead`:
/// the rear arc length and speed of one already placed). Every vehicle is background traffic.
/// Returns the last (rearmost) vehicle placed, or `ahead`.
#[allow(clippy::too_many_arguments)]
fn lane_traffic(
    ctx: &mut Ctx,
    path: &Polyline,
    nominal: f64,
    truck_prob: f64,
    front: f64,
    back: f64,
    mut ahead: Option<(f64, f64)>,
) -> Option<(f64, f64)> {
    let s_ego = path.project(Vec2::new(0.0, 0.0)).s;
    let spread = 0.5 * ctx.d.speed_spread;
    let mut cursor = front - ctx.rng.random_range(0.0..40.0);
    let mut first = true;
    loop {
        let (length, width, top) = highway_vehicle(ctx, truck_prob);
        let mut v = (nominal * ctx.rng.random_range(1.0 - spread..1.0 + spread)).min(top);
        let mut headway = ctx.rng.random_range(1.0..4.0) / ctx.d.traffic.sqrt();
        if ctx.rng.random::<f64>() < 0.15 {
            headway += ctx.rng.random_range(2.0..6.0);
        }
        let centre = if first {
            cursor - 0.5 * length
        } else {
            cursor - (v * headway).max(HIGHWAY_MIN_GAP) - 0.5 * length
        };
        first = false;
        if centre <= back {
            break;
        }
        if let Some((rear, v_lead)) = ahead {
            v = v.min(no_closing(rear - centre - 0.5 * length, v_lead));
        }
        let states = follow(path, s_ego + centre, v, |_, _| 0.0, |_| 0.0);
        ctx.background.push(ctx.next_agent);
        ctx.push(AgentClass::Vehicle, length, width, states);
        ahead = Some((centre - 0.5 * length, v));
        cursor = centre - 0.5 * length;
    }
    ahead
}

/// Nominal traffic speed of lane `i` of `n` (0 rightmost): 0.82 × the limit on the right to
/// 1.0 × on the left.
fn lane_nominal(limit: f64, i: usize, n: usize) -> f64 {
    limit * (0.82 + 0.18 * i as f64 / (n.max(2) - 1) as f64)
}

/// Trucks keep to the right: 30 % of lane 0's vehicles, 15 % of lane 1's.
fn truck_share(i: usize) -> f64 {
    match i {
        0 => 0.3,
        1 => 0.15,
        _ => 0.0,
    }
}

/// `n` same-direction lanes at offsets `o0 + w·i` from the spine (lane 0 rightmost), all on the
/// route, and their road block with a 0.75 m left and a `right_shoulder` right shoulder.
fn highway_lanes(
    b: &mut Builder,
    spine: &Polyline,
    w: f64,
    n: usize,
    o0: f64,
    right_shoulder: f64,
    limit: f64,
) -> Result<Vec<usize>, SimError> {
    let mut lanes = Vec::with_capacity(n);
    for i in 0..n {
        let c = Polyline::new(spine.offset(o0 + w * i as f64))?;
        lanes.push(b.lane(c, w, LaneKind::Lane, true, limit)?);
    }
    let top = o0 + w * (n as f64 - 0.5) + 0.75;
    let bottom = -(o0 - 0.5 * w - right_shoulder);
    b.strip(spine, top, bottom, AreaKind::Roadblock)?;
    Ok(lanes)
}

/// `Family::Highway`: 3–4 same-direction lanes at 25–33.3 m/s, the ego at 0.8–1.05 × the limit in
/// one of them, dense traffic faster to the left, and in the ego lane free flow, a lead braking
/// hard at speed, or slower traffic.
fn gen_highway(ctx: &mut Ctx) -> Result<Layout, SimError> {
    let w = lane_width(ctx);
    let limit = HIGHWAY_LIMITS[ctx.rng.random_range(0..HIGHWAY_LIMITS.len())];
    let n = ctx.rng.random_range(3..5);
    let e = ctx.rng.random_range(0..n);
    let spine = highway_spine(ctx)?;
    let mut b = Builder::new();
    let lanes = highway_lanes(&mut b, &spine, w, n, -w * e as f64, 2.5, limit)?;
    let ego_speed = limit * ctx.rng.random_range(0.8..1.05);
    let front_bumper = VehicleParams::PACIFICA.front_length;
    for i in 0..n {
        let path = b.lanes[lanes[i]].centerline.clone();
        let nominal = lane_nominal(limit, i, n);
        if i != e {
            lane_traffic(
                ctx,
                &path,
                nominal,
                truck_share(i),
                HIGHWAY_FRONT,
                HIGHWAY_BACK,
                None,
            );
            continue;
        }
        // The ego lane: nothing between the ego and its scripted or free-flow leader, and
        // nothing behind (the ego's follower, if any, is added later).
        let case = ctx.rng.random::<f64>();
        let s_ego = path.project(Vec2::new(0.0, 0.0)).s;
        if case < 0.35 {
            // Free flow: the first vehicle ahead 1.5–3.5 s away.
            let clear = front_bumper + ego_speed * ctx.rng.random_range(1.5..3.5);
            lane_traffic(
                ctx,
                &path,
                nominal,
                truck_share(i),
                HIGHWAY_FRONT,
                clear,
                None,
            );
            continue;
        }
        let braking = case < 0.7;
        let (length, width, top) = if braking {
            highway_vehicle(ctx, 0.0)
        } else {
            highway_vehicle(ctx, 0.5)
        };
        let (centre, v) = if braking {
            let gap = ego_speed * ctx.rng.random_range(1.4..2.6) / ctx.d.traffic.powf(0.25);
            (
                front_bumper + gap + 0.5 * length,
                ego_speed * ctx.rng.random_range(0.9..1.02),
            )
        } else {
            (
                front_bumper + ctx.rng.random_range(40.0..110.0) * ego_speed / 30.0,
                ego_speed * ctx.rng.random_range(0.5..0.75),
            )
        };
        // Traffic ahead of the protagonist, then the protagonist capped behind it.
        let ahead = lane_traffic(
            ctx,
            &path,
            nominal,
            truck_share(i),
            HIGHWAY_FRONT,
            centre + 0.5 * length + 40.0,
            None,
        );
        let v = ahead
            .map_or(v, |(rear, v_lead)| {
                v.min(no_closing(rear - centre - 0.5 * length, v_lead))
            })
            .min(top);
        let states = if braking {
            let (lo, hi) = ctx.d.highway_brake;
            let decel = ctx.rng.random_range(lo..hi);
            let t_brake = ctx.rng.random_range(0.0..1.5);
            let floor = v * ctx.rng.random_range(0.0..0.6);
            follow(
                &path,
                s_ego + centre,
                v,
                move |t, v| {
                    if t >= t_brake && v > floor {
                        -decel
                    } else {
                        0.0
                    }
                },
                |_| 0.0,
            )
        } else {
            follow(&path, s_ego + centre, v, |_, _| 0.0, |_| 0.0)
        };
        ctx.push(AgentClass::Vehicle, length, width, states);
    }
    let route = b.lanes[lanes[e]].centerline.clone();
    Ok(Layout {
        map: Map {
            lanes: b.lanes,
            areas: b.areas,
        },
        route,
        ego_speed,
        command: Command::Straight,
    })
}

/// `Family::HighwayMerge`: 2–3 mainline lanes and, on the right, an on-ramp that becomes an
/// acceleration lane and ends in a taper (a lane drop). Either a vehicle in the acceleration
/// lane merges into the ego lane (the rightmost) ahead at speed, or the ego is in the
/// acceleration lane and its route changes into the mainline before the lane ends (command
/// left), with a gap left in the mainline's right lane around it.
fn gen_highway_merge(ctx: &mut Ctx) -> Result<Layout, SimError> {
    let w = lane_width(ctx);
    let limit = HIGHWAY_LIMITS[ctx.rng.random_range(0..HIGHWAY_LIMITS.len())];
    let n = ctx.rng.random_range(2..4);
    let ego_merges = ctx.rng.random::<f64>() < 0.4;
    let spine = highway_spine(ctx)?;
    let ego_speed = limit * ctx.rng.random_range(0.8..1.0);
    let front_bumper = VehicleParams::PACIFICA.front_length;
    // Offsets from the spine (the ego lane's centre): mainline lane 0 and the acceleration lane.
    let o0 = if ego_merges { w } else { 0.0 };
    let c_acc = o0 - w;
    let edge0 = o0 - 0.5 * w;
    // Arc lengths relative to the ego: ramp start, parallel start, taper start, lane end.
    let s_a = -ctx.rng.random_range(30.0..80.0);
    // A 150 m ramp from 6 m to the right: its tightest radius is about 600 m.
    let s_r = s_a - 150.0;
    let gore = 6.0;
    // The ego's lane change (ego_merges) or the merging vehicle's script.
    let lc_start = ctx.rng.random_range(10.0..40.0);
    let lc_len = (3.0 * ego_speed).max(40.0);
    let merger = if ego_merges {
        None
    } else {
        let (length, width, _) = highway_vehicle(ctx, 0.0);
        let gap = ctx.rng.random_range(10.0..40.0) / ctx.d.traffic.powf(0.25);
        let v = ego_speed * ctx.rng.random_range(0.7..0.95);
        let t0 = ctx.rng.random_range(0.0..1.0);
        let dur = ctx.rng.random_range(2.5..4.0);
        Some((front_bumper + gap + 0.5 * length, v, t0, dur, length, width))
    };
    let s_t = match merger {
        None => lc_start + lc_len + ctx.rng.random_range(10.0..60.0),
        Some((centre, v, t0, dur, ..)) => {
            centre + v * (t0 + dur) + ctx.rng.random_range(10.0..40.0)
        }
    };
    let s_e = s_t + ctx.rng.random_range(50.0..80.0);
    let ramp = move |s: f64| c_acc - gore * (1.0 - smooth((s - s_r) / (s_a - s_r)));
    let shoulder = ctx.rng.random_range(1.0..2.5);
    let main_edge = edge0 - shoulder;
    // The non-drivable gore between the ramp and the mainline ends in a 1 m wide nose (a gore
    // tapering to nothing would leave a sliver no outline test can resolve): from there on the
    // ramp's left edge overlaps the mainline's shoulder by 0.5 m.
    let nose = {
        let (mut lo, mut hi) = (s_r, s_a);
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if ramp(mid) + 0.5 * w < main_edge - 1.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        hi
    };
    let left = move |s: f64| (ramp(s) + 0.5 * w).max(main_edge + 0.5);
    let right = move |s: f64| {
        if s < s_t {
            ramp(s) - 0.5 * w
        } else {
            edge0 - w * ((s_e - s) / (s_e - s_t)).max(0.0)
        }
    };
    let mut b = Builder::new();
    let lanes = highway_lanes(&mut b, &spine, w, n, o0, shoulder, limit)?;
    // The ramp, acceleration lane and taper: one drivable polygon, which is also the lane's.
    let mut ring = offset_profile(&spine, s_r, nose, |s| ramp(s) + 0.5 * w);
    ring.extend(offset_profile(&spine, nose, s_e, left));
    ring.extend(offset_profile(&spine, s_r, s_e, right).into_iter().rev());
    let polygon = Polygon::new(ring)?;
    b.areas.push(Area {
        kind: AreaKind::Roadblock,
        polygon: polygon.clone(),
    });
    let centre = Polyline::new(offset_profile(&spine, s_r, s_e, |s| {
        if s < s_t {
            ramp(s)
        } else {
            0.5 * (edge0 + right(s))
        }
    }))?;
    b.lanes.push(Lane {
        id: b.next_id,
        kind: LaneKind::Lane,
        centerline: centre,
        width: w,
        on_route: true,
        speed_limit: limit,
        polygon,
    });
    b.next_id += 1;
    let lane0 = b.lanes[lanes[0]].centerline.clone();
    for i in 0..n {
        let path = b.lanes[lanes[i]].centerline.clone();
        let nominal = lane_nominal(limit, i, n);
        match (i, merger) {
            (0, Some((centre, v, t0, dur, length, width))) => {
                // Room ahead of the merger in the ego lane, then the merger capped behind it.
                let ahead = lane_traffic(
                    ctx,
                    &path,
                    nominal,
                    truck_share(0),
                    HIGHWAY_FRONT,
                    centre + v * 5.0 + 30.0,
                    None,
                );
                let v = ahead.map_or(v, |(rear, v_lead)| {
                    v.min(no_closing(rear - centre - 0.5 * length, v_lead))
                });
                let s0 = path.project(Vec2::new(0.0, 0.0)).s;
                let st = follow(
                    &path,
                    s0 + centre,
                    v,
                    |_, _| 0.0,
                    move |t| -w * (1.0 - smooth((t - t0) / dur)),
                );
                ctx.push(AgentClass::Vehicle, length, width, st);
            }
            (0, None) => {
                // A gap in the right lane around the merging ego (0.8–1.5 s each way).
                let clear = ego_speed * ctx.rng.random_range(0.8..1.5) + 10.0;
                let ahead = lane_traffic(
                    ctx,
                    &path,
                    nominal,
                    truck_share(0),
                    HIGHWAY_FRONT,
                    clear,
                    None,
                );
                lane_traffic(
                    ctx,
                    &path,
                    nominal,
                    truck_share(0),
                    -clear,
                    HIGHWAY_BACK,
                    ahead,
                );
            }
            _ => {
                lane_traffic(
                    ctx,
                    &path,
                    nominal,
                    truck_share(i),
                    HIGHWAY_FRONT,
                    HIGHWAY_BACK,
                    None,
                );
            }
        }
    }
    let (route, command) = if ego_merges {
        let s_end = spine.length() - spine.project(Vec2::new(0.0, 0.0)).s;
        let route = Polyline::new(offset_profile(&spine, s_r, s_end, move |s| {
            if s < lc_start {
                ramp(s)
            } else {
                c_acc + w * smooth((s - lc_start) / lc_len)
            }
        }))?;
        (route, Command::Left)
    } else {
        (lane0, Command::Straight)
    };
    Ok(Layout {
        map: Map {
            lanes: b.lanes,
            areas: b.areas,
        },
        route,
        ego_speed,
        command,
    })
}

fn arc_points(start: Vec2, heading: f64, radius: f64, angle: f64) -> Vec<Vec2> {
    // angle > 0: left turn.
    let k = angle.signum() / radius;
    let len = radius * angle.abs();
    let n = (len / 1.5).ceil().max(2.0) as usize;
    let ds = len / n as f64;
    let mut p = start;
    let mut h = heading;
    let mut out = vec![p];
    for _ in 0..n {
        let dh = k * ds;
        let chord = 2.0 * (0.5 * dh).sin() / k;
        p = p + Vec2::from_angle(h + 0.5 * dh) * chord;
        h += dh;
        out.push(p);
    }
    out
}

fn line(a: Vec2, b: Vec2) -> Result<Polyline, SimError> {
    Polyline::new(vec![a, b])
}

fn join(parts: &[&Polyline]) -> Result<Polyline, SimError> {
    let mut pts = Vec::new();
    for p in parts {
        pts.extend_from_slice(p.points());
    }
    Polyline::new(pts)
}

fn gen_intersection(ctx: &mut Ctx) -> Result<Layout, SimError> {
    let w = lane_width(ctx);
    let limit = [10.0, 13.9][ctx.rng.random_range(0..2)];
    let xc = ctx.rng.random_range(18.0..40.0);
    let big_h = w + ctx.rng.random_range(4.0..8.0);
    let ax = 0.5 * w; // road axis y of the main road
    let (x0, x1) = (xc - big_h, xc + big_h);
    let (y0, y1) = (ax - big_h, ax + big_h);
    let arm = 70.0;
    let mut b = Builder::new();
    // Main road (west arm): ego lane y = 0 heading +x; oncoming y = w heading −x.
    let ego_in = line(Vec2::new(-60.0, 0.0), Vec2::new(x0, 0.0))?;
    let west_out = line(Vec2::new(x0, w), Vec2::new(-60.0, w))?;
    // East arm.
    let east_out = line(Vec2::new(x1, 0.0), Vec2::new(x1 + arm, 0.0))?;
    let east_in = line(Vec2::new(x1 + arm, w), Vec2::new(x1, w))?;
    // North arm (axis x = xc): outgoing (heading +y) at x = xc + w/2, incoming at xc − w/2.
    let north_out = line(
        Vec2::new(xc + 0.5 * w, y1),
        Vec2::new(xc + 0.5 * w, y1 + arm),
    )?;
    let north_in = line(
        Vec2::new(xc - 0.5 * w, y1 + arm),
        Vec2::new(xc - 0.5 * w, y1),
    )?;
    // South arm: outgoing (heading −y) at x = xc − w/2, incoming at xc + w/2.
    let south_out = line(
        Vec2::new(xc - 0.5 * w, y0),
        Vec2::new(xc - 0.5 * w, y0 - arm),
    )?;
    let south_in = line(
        Vec2::new(xc + 0.5 * w, y0 - arm),
        Vec2::new(xc + 0.5 * w, y0),
    )?;

    let turn = ctx.rng.random_range(0..3);
    let (command, exit, conn): (Command, &Polyline, Polyline) = match turn {
        0 => (
            Command::Straight,
            &east_out,
            line(Vec2::new(x0, 0.0), Vec2::new(x1, 0.0))?,
        ),
        1 => (
            Command::Left,
            &north_out,
            Polyline::new(arc_points(
                Vec2::new(x0, 0.0),
                0.0,
                big_h + 0.5 * w,
                std::f64::consts::FRAC_PI_2,
            ))?,
        ),
        _ => (
            Command::Right,
            &south_out,
            Polyline::new(arc_points(
                Vec2::new(x0, 0.0),
                0.0,
                big_h - 0.5 * w,
                -std::f64::consts::FRAC_PI_2,
            ))?,
        ),
    };
    let lim = limit;
    b.lane(ego_in.clone(), w, LaneKind::Lane, true, lim)?;
    b.lane(conn.clone(), w, LaneKind::Connector, true, lim.min(8.0))?;
    b.lane(exit.clone(), w, LaneKind::Lane, true, lim)?;
    for l in [
        &west_out, &east_in, &north_in, &south_in, &east_out, &north_out, &south_out,
    ] {
        if std::ptr::eq(l, exit) {
            continue;
        }
        b.lane(l.clone(), w, LaneKind::Lane, false, lim)?;
    }
    // Crossing connector: north_in straight through to south_out.
    let cross = line(Vec2::new(xc - 0.5 * w, y1), Vec2::new(xc - 0.5 * w, y0))?;
    b.lane(cross.clone(), w, LaneKind::Connector, false, lim)?;
    // Oncoming straight: east_in through to west_out.
    let onc = line(Vec2::new(x1, w), Vec2::new(x0, w))?;
    b.lane(onc.clone(), w, LaneKind::Connector, false, lim)?;
    // Areas: four arms and the square.
    let rect =
        |a: Vec2, c: Vec2| Polygon::new(vec![a, Vec2::new(c.x, a.y), c, Vec2::new(a.x, c.y)]);
    let m = 0.3;
    b.areas.push(Area {
        kind: AreaKind::Roadblock,
        polygon: rect(Vec2::new(-60.0, -0.5 * w - m), Vec2::new(x0, 1.5 * w + m))?,
    });
    b.areas.push(Area {
        kind: AreaKind::Roadblock,
        polygon: rect(
            Vec2::new(x1, -0.5 * w - m),
            Vec2::new(x1 + arm, 1.5 * w + m),
        )?,
    });
    b.areas.push(Area {
        kind: AreaKind::Roadblock,
        polygon: rect(Vec2::new(xc - w - m, y1), Vec2::new(xc + w + m, y1 + arm))?,
    });
    b.areas.push(Area {
        kind: AreaKind::Roadblock,
        polygon: rect(Vec2::new(xc - w - m, y0 - arm), Vec2::new(xc + w + m, y0))?,
    });
    b.areas.push(Area {
        kind: AreaKind::Intersection,
        polygon: rect(Vec2::new(x0, y0), Vec2::new(x1, y1))?,
    });
    let ego_speed = ctx.speed(limit * if turn == 0 { 0.7 } else { 0.5 });
    // Crossing traffic from the north, timed to conflict with the ego.
    let t_ego = (xc / ego_speed.max(2.0)).min(4.0);
    let n_cross = 1 + ctx.count(0.8);
    let north_path = join(&[&north_in, &cross, &south_out])?;
    for i in 0..n_cross {
        let v = ctx.speed(limit * 0.6);
        let t_conf = t_ego + ctx.rng.random_range(-1.0..1.5) + 2.0 * i as f64;
        let s_conf = north_in.length() + big_h - ax;
        let s0 = s_conf - v * t_conf;
        let yielding = ctx.rng.random::<f64>() < 0.5;
        let st = follow(
            &north_path,
            s0,
            v,
            move |t, v| {
                if yielding && t > 0.5 {
                    -(v.min(3.0))
                } else {
                    0.0
                }
            },
            |_| 0.0,
        );
        ctx.vehicle(st);
    }
    // Oncoming vehicle going straight (conflicts with a left turn).
    if ctx.rng.random::<f64>() < 0.7 {
        let east_path = join(&[&east_in, &onc, &west_out])?;
        let v = ctx.speed(limit * 0.8);
        let s0 = east_in.length() - ctx.rng.random_range(5.0..40.0);
        let st = follow(&east_path, s0, v, |_, _| 0.0, |_| 0.0);
        ctx.vehicle(st);
    }
    // A pedestrian crossing the exit arm.
    if ctx.rng.random::<f64>() < 0.4 * ctx.d.traffic {
        let (p0, dir) = match turn {
            0 => (
                Vec2::new(x1 + 3.0, -0.5 * w - 1.5),
                std::f64::consts::FRAC_PI_2,
            ),
            1 => (Vec2::new(xc + w + 1.5, y1 + 3.0), std::f64::consts::PI),
            _ => (Vec2::new(xc + w + 1.5, y0 - 3.0), std::f64::consts::PI),
        };
        let path = Polyline::new(vec![p0, p0 + Vec2::from_angle(dir) * 30.0])?;
        let v = ctx.rng.random_range(0.8..1.6);
        let start: f64 = -ctx.rng.random_range(0.0..3.0);
        let st = follow(&path, start.max(0.0), v, |_, _| 0.0, |_| 0.0);
        ctx.push(AgentClass::Pedestrian, 0.6, 0.6, st);
    }
    let route = join(&[&ego_in, &conn, exit])?;
    Ok(Layout {
        map: Map {
            lanes: b.lanes,
            areas: b.areas,
        },
        route,
        ego_speed,
        command,
    })
}

/// A reproducible sequence of scenes of one split.
///
/// Scene i has family `Family::ALL[i % 9]` (so every family is equally represented) and is
/// generated from `scene_seed(seed, i)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Benchmark {
    /// The split.
    pub split: Split,
    /// Number of scenes.
    pub n_scenes: usize,
    /// Base seed.
    pub seed: u64,
}

impl Benchmark {
    /// `n_scenes` scenes of `split` from `seed`.
    pub fn new(split: Split, n_scenes: usize, seed: u64) -> Self {
        Self {
            split,
            n_scenes,
            seed,
        }
    }

    /// The fixed train / val / test subset of `split` (its seed is [`Subset::base_seed`]).
    pub fn subset(split: Split, subset: Subset, n_scenes: usize) -> Self {
        Self::new(split, n_scenes, subset.base_seed(split))
    }

    /// Scene `index` (any index works; the sequence is infinite, `n_scenes` bounds iteration).
    pub fn scene(&self, index: usize) -> Result<Scene, SimError> {
        let family = Family::ALL[index % Family::ALL.len()];
        generate_scene(
            self.split,
            index as u64,
            scene_seed(self.seed, index as u64),
            Some(family),
        )
    }

    /// Scene `index` and its previous frame (0.5 s earlier, in its own ego frame), as
    /// `(previous, current)`, for EC (see [`generate_scene_pair`] and [`two_frame_comfort`]).
    pub fn scene_pair(&self, index: usize) -> Result<(Scene, Scene), SimError> {
        let family = Family::ALL[index % Family::ALL.len()];
        generate_scene_pair(
            self.split,
            index as u64,
            scene_seed(self.seed, index as u64),
            Some(family),
        )
    }

    /// The scenes, one after another.
    pub fn scenes(&self) -> impl Iterator<Item = Result<Scene, SimError>> + '_ {
        (0..self.n_scenes).map(|i| self.scene(i))
    }

    /// All scenes, generated in parallel (rayon), in order.
    pub fn generate_all(&self) -> Result<Vec<Scene>, SimError> {
        (0..self.n_scenes)
            .into_par_iter()
            .map(|i| self.scene(i))
            .collect()
    }
}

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
    Ok(accepted_world(split, index, seed, family)?.1)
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
    let (world, current) = accepted_world(split, index, seed, family)?;
    Ok((world.frame(PREV_STEPS)?.scene, current))
}

fn accepted_world(
    split: Split,
    index: u64,
    seed: u64,
    family: Option<Family>,
) -> Result<(World, Scene), SimError> {
    let mut last = None;
    for attempt in 0..MAX_TRIES {
        let s = if attempt == 0 {
            seed
        } else {
            scene_seed(seed, 0xA77E_0000 + attempt)
        };
        let world = draw_world(split, index, s, family)?;
        let frame = world.frame(0)?;
        if frame.expert_clean {
            return Ok((world, frame.scene));
        }
        last = Some((world, frame.scene));
    }
    last.ok_or_else(|| SimError::InvalidArgument("no scene generated".into()))
}

/// Everything drawn for a scene, in the current frame's coordinates, over t = −1.0 … 5 s.
struct World {
    id: SceneId,
    family: Family,
    layout: Layout,
    /// Agents with `WORLD_T0 + AGENT_STEPS` states from t = −1.0 s.
    agents: Vec<Agent>,
    /// Ego states every 0.1 s from t = −2.0 s to 0 (21 states).
    ego_track: Vec<EgoHistoryState>,
    kappa: f64,
    noise: f64,
}

fn draw_world(
    split: Split,
    index: u64,
    seed: u64,
    family: Option<Family>,
) -> Result<World, SimError> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let family = family.unwrap_or_else(|| Family::ALL[rng.random_range(0..Family::ALL.len())]);
    let d = difficulty(split);
    let mut ctx = Ctx {
        rng: &mut rng,
        d,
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
struct Frame {
    scene: Scene,
    expert_clean: bool,
}

/// A rigid transform into the frame of `origin`.
#[derive(Clone, Copy)]
struct Transform {
    origin: Vec2,
    cos: f64,
    sin: f64,
    heading: f64,
}

impl Transform {
    fn at(p: Pose) -> Transform {
        Transform {
            origin: Vec2::new(p.x, p.y),
            cos: p.heading.cos(),
            sin: p.heading.sin(),
            heading: p.heading,
        }
    }
    fn point(&self, q: Vec2) -> Vec2 {
        let d = q - self.origin;
        Vec2::new(
            self.cos * d.x + self.sin * d.y,
            -self.sin * d.x + self.cos * d.y,
        )
    }
    fn pose(&self, p: Pose) -> Pose {
        let q = self.point(Vec2::new(p.x, p.y));
        Pose::new(q.x, q.y, wrap_angle(p.heading - self.heading))
    }
    fn polyline(&self, l: &Polyline) -> Result<Polyline, SimError> {
        Polyline::new(l.points().iter().map(|p| self.point(*p)).collect())
    }
    fn polygon(&self, l: &Polygon) -> Result<Polygon, SimError> {
        Polygon::new(l.vertices().iter().map(|p| self.point(*p)).collect())
    }
}

impl World {
    /// The scene `back` steps (0.1 s) before the current frame, in the ego frame of that time.
    fn frame(&self, back: usize) -> Result<Frame, SimError> {
        let n_track = self.ego_track.len();
        let now = n_track - 1 - back;
        let ego_now = self.ego_track[now];
        let f = Transform::at(ego_now.pose);
        let history: Vec<EgoHistoryState> = self.ego_track[now + 1 - HISTORY_STEPS..=now]
            .iter()
            .map(|h| EgoHistoryState {
                pose: f.pose(h.pose),
                ..*h
            })
            .collect();
        let start = WORLD_T0 - back;
        let to_frame = |s: &AgentState| {
            let q = f.point(Vec2::new(s.x, s.y));
            AgentState {
                x: q.x,
                y: q.y,
                heading: wrap_angle(s.heading - f.heading),
                speed: s.speed,
            }
        };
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
            Map {
                lanes: self
                    .layout
                    .map
                    .lanes
                    .iter()
                    .map(|l| -> Result<Lane, SimError> {
                        Ok(Lane {
                            centerline: f.polyline(&l.centerline)?,
                            polygon: f.polygon(&l.polygon)?,
                            ..l.clone()
                        })
                    })
                    .collect::<Result<_, _>>()?,
                areas: self
                    .layout
                    .map
                    .areas
                    .iter()
                    .map(|a| -> Result<Area, SimError> {
                        Ok(Area {
                            kind: a.kind,
                            polygon: f.polygon(&a.polygon)?,
                        })
                    })
                    .collect::<Result<_, _>>()?,
            }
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
