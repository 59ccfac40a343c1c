//! The road builder and the draw context the scenario families share: a split's difficulty,
//! paths and lanes, agents following a path, and background traffic.

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use toad_kin::wrap_angle;

use super::PREV_STEPS;
use crate::SimError;
use crate::geometry::{Polygon, Polyline, Vec2};
use crate::scene::{
    AGENT_PAST_STEPS, AGENT_STEPS, Agent, AgentClass, AgentState, Area, AreaKind, Command, Lane,
    LaneKind, Map, Reaction, SCENE_DT, Split,
};

/// The knobs that make a split easy or hard.
#[derive(Debug, Clone, Copy)]
pub(super) struct Difficulty {
    pub(super) traffic: f64,
    pub(super) speed_spread: f64,
    pub(super) max_curvature: f64,
    pub(super) brake: (f64, f64),
    pub(super) cut_in_gap: (f64, f64),
    pub(super) lane_width: (f64, f64),
    pub(super) noise: f64,
    /// Deceleration of a highway lead braking hard at speed (m/s²).
    pub(super) highway_brake: (f64, f64),
}

pub(super) fn difficulty(split: Split) -> Difficulty {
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
pub(super) fn path_through_origin(back: &[(f64, f64)], fwd: &[(f64, f64)]) -> Vec<Vec2> {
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

pub(super) struct Builder {
    pub(super) lanes: Vec<Lane>,
    pub(super) areas: Vec<Area>,
    pub(super) next_id: u32,
}

impl Builder {
    pub(super) fn new() -> Self {
        Self {
            lanes: Vec::new(),
            areas: Vec::new(),
            next_id: 1,
        }
    }

    pub(super) fn lane(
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

    pub(super) fn strip(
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
    pub(super) fn road(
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
/// t = −1.0 s (index [`WORLD_T0`](super::WORLD_T0) is t = 0): `forward` of them from t = −0.5 s (a scene's
/// world: [`SCENE_FORWARD`], to 5 s; an episode's: longer).
pub(super) fn follow(
    forward: usize,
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
    let mut fwd = Vec::with_capacity(forward);
    let v0 = v0.max(0.0);
    let start = s0 - v0 * PREV_STEPS as f64 * SCENE_DT;
    let (mut s, mut v) = (start, v0);
    for k in 0..forward {
        let t = (k as f64 - PREV_STEPS as f64) * SCENE_DT;
        fwd.push(state(s, v, t));
        let a = accel(t, v);
        let v_new = (v + a * SCENE_DT).max(0.0);
        s += 0.5 * (v + v_new) * SCENE_DT;
        v = v_new;
    }
    // The previous frame's past, integrated backwards from t = −0.5 s (kept separate so that the
    // states from t = −0.5 s on are exactly what they were before agents had a past).
    let mut out = Vec::with_capacity(AGENT_PAST_STEPS + forward);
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

pub(super) fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// States a scene's world draws from t = −0.5 s on: the previous frame and the 5 s horizon.
pub(super) const SCENE_FORWARD: usize = AGENT_STEPS + PREV_STEPS;

pub(super) struct Ctx<'a> {
    pub(super) rng: &'a mut Pcg64Mcg,
    pub(super) d: Difficulty,
    /// States every agent gets from t = −0.5 s ([`follow`]'s `forward`).
    pub(super) forward: usize,
    /// Extra straight road (m) past every road's end, so an episode's ego and traffic stay on
    /// the map for its whole duration (0 for a scene: it changes no draw).
    pub(super) road_extra: f64,
    pub(super) agents: Vec<Agent>,
    pub(super) next_agent: u32,
    /// Ids of background traffic (the candidates for IDM reactions; the families' scripted
    /// protagonists always replay their script).
    pub(super) background: Vec<u32>,
}

impl Ctx<'_> {
    pub(super) fn push(
        &mut self,
        class: AgentClass,
        length: f64,
        width: f64,
        states: Vec<AgentState>,
    ) {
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
    pub(super) fn vehicle(&mut self, states: Vec<AgentState>) {
        let l = self.rng.random_range(4.2..5.2);
        let w = self.rng.random_range(1.8..2.1);
        self.push(AgentClass::Vehicle, l, w, states);
    }
    pub(super) fn count(&mut self, base: f64) -> usize {
        let lambda = base * self.d.traffic;
        let whole = lambda.floor();
        whole as usize + usize::from(self.rng.random::<f64>() < lambda - whole)
    }
    pub(super) fn speed(&mut self, nominal: f64) -> f64 {
        let s = self.d.speed_spread;
        (nominal * self.rng.random_range(1.0 - s..1.0 + s)).max(0.0)
    }
}

/// What a family generator returns.
pub(super) struct Layout {
    pub(super) map: Map,
    pub(super) route: Polyline,
    pub(super) ego_speed: f64,
    pub(super) command: Command,
}

/// A road ahead of the origin: straight, or a straight run, an arc of curvature up to
/// `max_curvature` turning at most 90° and a straight run. (Without the cap a navhard arc turned
/// up to 275° and the road ran back across itself: self-intersecting area polygons, whose
/// even-odd inside is wrong where they overlap.)
pub(super) fn curvy(ctx: &mut Ctx, straight_prob: f64, max_curvature: f64) -> Vec<(f64, f64)> {
    if ctx.rng.random::<f64>() < straight_prob {
        return vec![(200.0 + ctx.road_extra, 0.0)];
    }
    let k = ctx.rng.random_range(0.2..1.0)
        * max_curvature
        * if ctx.rng.random::<bool>() { 1.0 } else { -1.0 };
    let first = ctx.rng.random_range(0.0..40.0);
    let arc: f64 = ctx.rng.random_range(40.0..120.0);
    let arc = arc.min(std::f64::consts::FRAC_PI_2 / k.abs());
    vec![(first, 0.0), (arc, k), (100.0 + ctx.road_extra, 0.0)]
}

/// Same-direction and oncoming background traffic on a road's lanes.
pub(super) fn background(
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
        let st = follow(ctx.forward, &path, s0, v, |_, _| 0.0, |_| 0.0);
        ctx.background.push(ctx.next_agent);
        ctx.vehicle(st);
    }
}

pub(super) fn lane_width(ctx: &mut Ctx) -> f64 {
    let (a, b) = ctx.d.lane_width;
    ctx.rng.random_range(a..b)
}
