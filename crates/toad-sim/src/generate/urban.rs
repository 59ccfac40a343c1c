//! The urban scenario families: the straight-road families (free road, lead braking, cut-in,
//! parked car, narrow passage, oncoming) and the intersection.

use rand::Rng;

use super::road::{
    Builder, Ctx, Layout, background, curvy, follow, lane_width, path_through_origin, smooth,
};
use crate::SimError;
use crate::geometry::{Polygon, Polyline, Vec2};
use crate::scene::{AgentClass, Area, AreaKind, Command, Family, LaneKind, Map};
use crate::sim::VehicleParams;

pub(super) fn gen_straight_family(family: Family, ctx: &mut Ctx) -> Result<Layout, SimError> {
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
                ctx.forward,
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
                ctx.forward,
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
            let st = follow(
                ctx.forward,
                &lane,
                s_ego + dist,
                0.0,
                |_, _| 0.0,
                move |_| off,
            );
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
                let st = follow(ctx.forward, &lane, s, 0.0, |_, _| 0.0, move |_| off);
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
                let st = follow(ctx.forward, &onc_lane, s0, v, |_, _| 0.0, move |_| drift);
                ctx.vehicle(st);
            }
            // A slow cyclist ahead in the ego lane, tempting an overtake.
            if ctx.rng.random::<f64>() < 0.6 {
                let lane = b.lanes[same[0]].centerline.clone();
                let se = lane.project(Vec2::new(0.0, 0.0)).s;
                let off = 0.5 * w - 0.6;
                let dist = ctx.rng.random_range(15.0..35.0) * gap_scale(ego_speed);
                let st = follow(
                    ctx.forward,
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

pub(super) fn gen_intersection(ctx: &mut Ctx) -> Result<Layout, SimError> {
    let w = lane_width(ctx);
    let limit = [10.0, 13.9][ctx.rng.random_range(0..2)];
    let xc = ctx.rng.random_range(18.0..40.0);
    let big_h = w + ctx.rng.random_range(4.0..8.0);
    let ax = 0.5 * w; // road axis y of the main road
    let (x0, x1) = (xc - big_h, xc + big_h);
    let (y0, y1) = (ax - big_h, ax + big_h);
    let arm = 70.0 + ctx.road_extra;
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
            ctx.forward,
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
        let st = follow(ctx.forward, &east_path, s0, v, |_, _| 0.0, |_| 0.0);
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
        let st = follow(ctx.forward, &path, start.max(0.0), v, |_, _| 0.0, |_| 0.0);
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
