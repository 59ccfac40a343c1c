//! The highway scenario families: `Family::Highway` and `Family::HighwayMerge` (an on-ramp
//! merging into the mainline).

use rand::Rng;

use super::road::{Builder, Ctx, Layout, follow, lane_width, path_through_origin, smooth};
use crate::SimError;
use crate::geometry::{Polygon, Polyline, Vec2};
use crate::scene::{AgentClass, Area, AreaKind, Command, Lane, LaneKind, Map};
use crate::sim::VehicleParams;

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
    let extra = ctx.road_extra;
    let fwd = if ctx.rng.random::<f64>() < 0.5 {
        vec![(450.0 + extra, 0.0)]
    } else {
        let k = ctx.rng.random_range(1.0 / 3000.0..1.0 / 400.0)
            * if ctx.rng.random::<bool>() { 1.0 } else { -1.0 };
        let first = ctx.rng.random_range(0.0..100.0);
        let arc = ctx.rng.random_range(100.0..300.0);
        vec![(first, 0.0), (arc, k), (450.0 - first - arc + extra, 0.0)]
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
        let states = follow(ctx.forward, path, s_ego + centre, v, |_, _| 0.0, |_| 0.0);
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
pub(super) fn gen_highway(ctx: &mut Ctx) -> Result<Layout, SimError> {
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
                ctx.forward,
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
            follow(ctx.forward, &path, s_ego + centre, v, |_, _| 0.0, |_| 0.0)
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
pub(super) fn gen_highway_merge(ctx: &mut Ctx) -> Result<Layout, SimError> {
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
                    ctx.forward,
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
