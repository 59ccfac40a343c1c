//! Path-following IDM rollouts: the motion primitive of the reference planner, the expert and the
//! imitation planners.

use toad_kin::{Pose, Trajectory};

use crate::geometry::{Polyline, Projection, Vec2};
use crate::scene::TRAJ_POSES;
use crate::sim::VehicleParams;

/// IDM parameters (PDM-Closed's `BatchIDMPolicy` defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdmParams {
    /// Desired speed (m/s).
    pub target_speed: f64,
    /// Minimum gap to the lead (m).
    pub min_gap: f64,
    /// Time headway (s).
    pub headway: f64,
    /// Maximum acceleration (m/s²).
    pub accel_max: f64,
    /// Maximum deceleration (m/s², positive).
    pub decel_max: f64,
    /// Largest change of acceleration per second (m/s³); `f64::INFINITY` for plain IDM.
    pub max_jerk: f64,
}

impl IdmParams {
    /// PDM-Closed's values at `target_speed`.
    pub fn pdm(target_speed: f64) -> Self {
        Self {
            target_speed,
            min_gap: 1.0,
            headway: 1.5,
            accel_max: 1.5,
            decel_max: 3.0,
            max_jerk: f64::INFINITY,
        }
    }

    /// IDM acceleration at speed `v` behind a lead `gap` metres ahead moving at `v_lead`
    /// (`gap = ∞` for a free road), clamped to [−decel_max, accel_max].
    pub fn accel(&self, v: f64, gap: f64, v_lead: f64) -> f64 {
        let v0 = self.target_speed.max(0.1);
        let free = 1.0 - (v / v0).powi(4);
        let interaction = if gap.is_finite() {
            let s_star = self.min_gap
                + (v * self.headway
                    + v * (v - v_lead) / (2.0 * (self.accel_max * self.decel_max).sqrt()))
                .max(0.0);
            (s_star / gap.max(0.1)).powi(2)
        } else {
            0.0
        };
        (self.accel_max * (free - interaction)).clamp(-self.decel_max, self.accel_max)
    }
}

/// An obstacle as a path follower sees it at one instant: its centre, speed along its heading,
/// heading and half extents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Centre.
    pub center: Vec2,
    /// Heading (rad).
    pub heading: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Half length (m).
    pub half_length: f64,
    /// Half width (m).
    pub half_width: f64,
}

/// Rolls an IDM follower along `path` for 4 s at 0.1 s and returns NAVSIM's 8 poses.
///
/// * `s0`, `v0`: arc length and speed at t = 0; `lat0`: the follower's lateral offset at t = 0,
///   blended smoothly to the path over the distance `blend_s` seconds cover at `v0` (never
///   turning tighter than an 8 m radius), so a stopped follower stays where it is; each
///   pose heads along the blended track.
/// * `vehicle`: the follower's dimensions (its front bumper keeps the gap; its width decides
///   which obstacles are in its way).
/// * `obstacles(k)`: what the follower believes is around at step k (0..40).
/// * `react_after`: steps during which the follower ignores obstacles it has not reacted to yet
///   (a reaction delay; 0 for none) and keeps its initial acceleration `a0`.
#[allow(clippy::too_many_arguments)]
pub fn idm_rollout(
    path: &Polyline,
    s0: f64,
    v0: f64,
    a0: f64,
    lat0: f64,
    blend_s: f64,
    idm: &IdmParams,
    vehicle: &VehicleParams,
    react_after: usize,
    mut obstacles: impl FnMut(usize) -> Vec<Obstacle>,
) -> Trajectory {
    let veh = *vehicle;
    let lead = |k: usize, s: f64| lead_gap(path, s, &obstacles(k), &veh);
    rollout(path, s0, v0, a0, lat0, blend_s, idm, react_after, lead)
}

/// The obstacles of every step of a rollout, each with its projection on one path: followers
/// on that path that differ only in their IDM parameters (the reference planners' speed
/// variants) project each obstacle once, not once per follower.
pub(crate) struct ProjectedObstacles {
    steps: Vec<Vec<(Obstacle, Projection)>>,
}

impl ProjectedObstacles {
    /// `obstacles(k)` for the 40 steps of a rollout, projected on `path`.
    pub(crate) fn new(path: &Polyline, mut obstacles: impl FnMut(usize) -> Vec<Obstacle>) -> Self {
        let steps = (0..TRAJ_POSES * ROLLOUT_PER_POSE)
            .map(|k| {
                obstacles(k)
                    .into_iter()
                    .map(|o| (o, path.project(o.center)))
                    .collect()
            })
            .collect();
        ProjectedObstacles { steps }
    }
}

/// [`idm_rollout`] among obstacles already projected on `path` (reacting at once): the same
/// trajectory, bit for bit, as `idm_rollout` with their obstacle function and `react_after` 0.
#[allow(clippy::too_many_arguments)]
pub(crate) fn idm_rollout_projected(
    path: &Polyline,
    s0: f64,
    v0: f64,
    a0: f64,
    lat0: f64,
    blend_s: f64,
    idm: &IdmParams,
    vehicle: &VehicleParams,
    obstacles: &ProjectedObstacles,
) -> Trajectory {
    let veh = *vehicle;
    let lead = |k: usize, s: f64| {
        let step = obstacles.steps[k].iter().map(|(o, pr)| (o, *pr));
        lead_gap_projected(s, step, &veh)
    };
    rollout(path, s0, v0, a0, lat0, blend_s, idm, 0, lead)
}

/// The tightest turning radius (m) of the lateral blend on a straight path: a passenger car
/// turns about 5 m at full lock, and a lateral correction is no full-lock manoeuvre. A 1 m
/// offset closes over at least √(6 · 8) ≈ 6.9 m.
const BLEND_MIN_RADIUS: f64 = 8.0;

/// Rollout steps per trajectory pose (0.1 s steps, poses every [`TRAJ_DT`](crate::scene::TRAJ_DT)).
const ROLLOUT_PER_POSE: usize = 5;

/// The rollout of [`idm_rollout`]; `lead(k, s)` is the gap to the leader and its speed at step
/// `k` for the follower at arc length `s`.
#[allow(clippy::too_many_arguments)]
fn rollout(
    path: &Polyline,
    s0: f64,
    v0: f64,
    a0: f64,
    lat0: f64,
    blend_s: f64,
    idm: &IdmParams,
    react_after: usize,
    mut lead: impl FnMut(usize, f64) -> (f64, f64),
) -> Trajectory {
    let dt = 0.1;
    let (mut s, mut v) = (s0, v0.max(0.0));
    // The distance (m) over which the offset closes: what `blend_s` seconds cover at the
    // initial speed, and never so short that the blend turns tighter than a car can. The
    // smoothstep offset's curvature peaks at 6·|lat0| / L².
    let blend_len = if blend_s > 0.0 {
        (blend_s * v).max((6.0 * lat0.abs() * BLEND_MIN_RADIUS).sqrt())
    } else {
        0.0
    };
    let mut poses = Vec::with_capacity(TRAJ_POSES);
    let per = ROLLOUT_PER_POSE;
    let mut a_prev = a0;
    for k in 1..=TRAJ_POSES * per {
        let a = if k <= react_after {
            a0
        } else {
            let (gap, v_lead) = lead(k - 1, s);
            let curve = IdmParams {
                target_speed: idm.target_speed.min(curve_speed(path, s, v)),
                ..*idm
            };
            let a = curve.accel(v, gap, v_lead);
            let dj = idm.max_jerk * dt;
            a_prev + (a - a_prev).clamp(-dj, dj)
        };
        a_prev = a;
        let v_new = (v + a * dt).max(0.0);
        s += 0.5 * (v + v_new) * dt;
        v = v_new;
        if k % per == 0 {
            // The offset closes over distance driven, never over time alone: a car that does
            // not move cannot move sideways either. The pose heads along its own track, the
            // path's heading turned by the offset's slope.
            let (lat, slope) = if blend_len > 0.0 {
                let x = ((s - s0) / blend_len).clamp(0.0, 1.0);
                (
                    lat0 * (1.0 - smoothstep(x)),
                    -lat0 * 6.0 * x * (1.0 - x) / blend_len,
                )
            } else {
                (0.0, 0.0)
            };
            let (p, h) = path.sample(s);
            let n = Vec2::from_angle(h).perp();
            let q = p + n * lat;
            poses.push(Pose::new(q.x, q.y, toad_kin::wrap_angle(h + slope.atan())));
        }
    }
    Trajectory::new(poses)
}

/// Lateral acceleration a path follower accepts in curves (m/s²).
pub const CURVE_LAT_ACCEL: f64 = 2.5;

/// The speed at which the sharpest curvature within the next 2 s (at least 10 m) of `path` from
/// `s` gives [`CURVE_LAT_ACCEL`]: √(a / κ_max), curvature measured over 2 m chords.
fn curve_speed(path: &Polyline, s: f64, v: f64) -> f64 {
    let horizon = (2.0 * v).max(10.0);
    let mut kmax: f64 = 0.0;
    let mut x = s;
    let (_, mut h_prev) = path.sample(x);
    // Past the path's end the heading is the last segment's, so later chords add nothing: stop
    // there. That bounds the loop by the path, whatever the speed (above 2⁵³ a step of 2 m no
    // longer moves x, and `x < s + horizon` alone never ends).
    let end = path.length();
    while x < s + horizon {
        x += 2.0;
        let (_, h) = path.sample(x);
        kmax = kmax.max(toad_kin::wrap_angle(h - h_prev).abs() / 2.0);
        h_prev = h;
        if x >= end {
            break;
        }
    }
    if kmax < 1e-6 {
        f64::INFINITY
    } else {
        (CURVE_LAT_ACCEL / kmax).sqrt()
    }
}

fn smoothstep(x: f64) -> f64 {
    x * x * (3.0 - 2.0 * x)
}

/// The gap (bumper to bumper) to the nearest obstacle ahead in the path's corridor, and its speed
/// along the path.
fn lead_gap(path: &Polyline, s: f64, obstacles: &[Obstacle], veh: &VehicleParams) -> (f64, f64) {
    lead_gap_projected(
        s,
        obstacles.iter().map(|o| (o, path.project(o.center))),
        veh,
    )
}

/// [`lead_gap`] with each obstacle's projection on the path given.
fn lead_gap_projected<'a>(
    s: f64,
    obstacles: impl Iterator<Item = (&'a Obstacle, Projection)>,
    veh: &VehicleParams,
) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0);
    let half_w = 0.5 * veh.width;
    for (o, pr) in obstacles {
        if pr.s <= s || pr.distance > 30.0 {
            continue;
        }
        // Lateral extent of the obstacle across the path, from its heading relative to it.
        let rel = o.heading - pr.heading;
        let across = o.half_width * rel.cos().abs() + o.half_length * rel.sin().abs();
        let along = o.half_length * rel.cos().abs() + o.half_width * rel.sin().abs();
        if pr.lateral.abs() > half_w + across + 0.1 {
            continue;
        }
        let gap = pr.s - along - (s + veh.front_length);
        if gap < best.0 {
            best = (gap.max(0.0), o.speed * rel.cos());
        }
    }
    best
}

/// `route` shifted sideways by `d` metres (left positive); `route` itself when the offset is
/// degenerate.
pub(crate) fn offset_path(route: &Polyline, d: f64) -> Polyline {
    if d == 0.0 {
        return route.clone();
    }
    Polyline::new(route.offset(d)).unwrap_or_else(|_| route.clone())
}

/// `route` shifted sideways by `shift` metres (left positive), blended in smoothly between arc
/// lengths `start_s` and `start_s + length`: a lane-change path. Long segments are densified to
/// 2 m first so the shifted path bends smoothly.
pub(crate) fn lane_change_path(
    route: &Polyline,
    shift: f64,
    start_s: f64,
    length: f64,
) -> Polyline {
    let dense = crate::geometry::densify(route.points(), 2.0);
    let out: Vec<Vec2> = dense
        .iter()
        .map(|&p| {
            let pr = route.project(p);
            let x = ((pr.s - start_s) / length.max(1.0)).clamp(0.0, 1.0);
            let w = x * x * (3.0 - 2.0 * x);
            let (q, h) = route.sample(pr.s);
            q + Vec2::from_angle(h).perp() * (shift * w)
        })
        .collect();
    Polyline::new(out).unwrap_or_else(|_| route.clone())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::TRAJ_DT;

    fn road() -> Polyline {
        Polyline::new(vec![Vec2::new(-50.0, 0.0), Vec2::new(200.0, 0.0)]).unwrap()
    }

    #[test]
    fn the_curve_look_ahead_is_bounded_by_the_path_whatever_the_speed() {
        let bend = Polyline::new(vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(50.0, 0.0),
            Vec2::new(80.0, 20.0),
        ])
        .unwrap();
        // Above 2⁵³ m/s the old `x += 2` loop never ended; now the chords stop past the end.
        for v in [1e16, 1e300, f64::MAX] {
            let limit = curve_speed(&bend, 10.0, v);
            assert!(limit.is_finite() && limit > 0.0, "{v}: {limit}");
        }
        // The early stop changes nothing where the look-ahead ends inside the path.
        assert_eq!(curve_speed(&road(), 0.0, 10.0), f64::INFINITY);
        assert_eq!(
            curve_speed(&bend, 10.0, 30.0).to_bits(),
            curve_speed(&bend, 10.0, 1e9).to_bits()
        );
    }

    #[test]
    fn free_road_converges_to_the_target_speed() {
        let idm = IdmParams::pdm(10.0);
        let t = idm_rollout(
            &road(),
            50.0,
            10.0,
            0.0,
            0.0,
            0.0,
            &idm,
            &VehicleParams::PACIFICA,
            0,
            |_| vec![],
        );
        let p = t.poses();
        assert_eq!(p.len(), 8);
        assert!((p[7].x - 40.0).abs() < 1e-9, "{}", p[7].x);
        assert!(p.iter().all(|q| q.y == 0.0 && q.heading == 0.0));
    }

    #[test]
    fn stops_behind_a_stopped_obstacle() {
        let idm = IdmParams::pdm(15.0);
        let wall = Obstacle {
            center: Vec2::new(25.0, 0.0),
            heading: 0.0,
            speed: 0.0,
            half_length: 2.0,
            half_width: 1.0,
        };
        let t = idm_rollout(
            &road(),
            50.0,
            8.0,
            0.0,
            0.0,
            0.0,
            &idm,
            &VehicleParams::PACIFICA,
            0,
            |_| vec![wall],
        );
        let end = t.poses()[7].x;
        // Front bumper = x + 4.049 must stay behind the obstacle's rear (23 m).
        assert!(end + 4.049 < 23.0, "ends at {end}");
        assert!(end > 5.0);
        // An obstacle in the next lane is ignored.
        let side = Obstacle {
            center: Vec2::new(25.0, 3.5),
            ..wall
        };
        let t = idm_rollout(
            &road(),
            50.0,
            8.0,
            0.0,
            0.0,
            0.0,
            &idm,
            &VehicleParams::PACIFICA,
            0,
            |_| vec![side],
        );
        assert!(t.poses()[7].x > 35.0);
    }

    /// A rollout from `(x0, lat0)` on [`road`] at `v0`, a stopped wall `wall_x` ahead.
    fn offset_rollout(v0: f64, lat0: f64, blend_s: f64, wall_x: f64) -> Trajectory {
        let wall = Obstacle {
            center: Vec2::new(wall_x, 0.0),
            heading: 0.0,
            speed: 0.0,
            half_length: 2.0,
            half_width: 1.0,
        };
        idm_rollout(
            &road(),
            50.0,
            v0,
            0.0,
            lat0,
            blend_s,
            &IdmParams::pdm(10.0),
            &VehicleParams::PACIFICA,
            0,
            |_| vec![wall],
        )
    }

    #[test]
    fn a_stopped_follower_does_not_slide_sideways() {
        // At rest behind a stopped car, with a 1 m offset from the path: it stays put (the old
        // time-based blend slid it 1 m sideways in place, which no car can do).
        let t = offset_rollout(0.0, 1.0, 2.0, 6.5);
        for p in t.poses() {
            assert!(p.x.abs() < 0.05, "{p:?}");
            assert!((p.y - 1.0).abs() < 1e-3, "slid sideways: {p:?}");
        }
    }

    #[test]
    fn offset_poses_head_along_their_own_track() {
        // Closing a 1 m offset while moving: every pose's heading is the direction from the
        // previous pose within the chord's own error (the old blend kept the path's heading,
        // 0, while the track turned), and the track never turns tighter than the blend's
        // minimum radius.
        for (v0, blend_s) in [(10.0, 1.0), (2.0, 1.0), (0.5, 2.0), (15.0, 2.0)] {
            let t = offset_rollout(v0, 1.0, blend_s, 1e4);
            let mut prev = Pose::new(0.0, 1.0, 0.0);
            for p in t.poses() {
                let (dx, dy) = (p.x - prev.x, p.y - prev.y);
                let turn = (p.heading - prev.heading).abs();
                if dx > 0.5 {
                    let travel = dy.atan2(dx);
                    let mean = 0.5 * (p.heading + prev.heading);
                    // A chord heads along the mean of its end tangents, exactly on a circle;
                    // the blend's curvature varies, so allow a share of the turn.
                    assert!(
                        (travel - mean).abs() < 0.01 + 0.2 * turn,
                        "v0 {v0}: heading {mean} vs travel {travel} ({p:?})"
                    );
                }
                // No tighter than a car turns: the heading changes by at most the distance
                // over the blend's radius (on this straight road).
                let ds = (dx * dx + dy * dy).sqrt();
                assert!(
                    turn <= ds / BLEND_MIN_RADIUS * 1.05 + 1e-9,
                    "v0 {v0}: {turn} over {ds}"
                );
                prev = *p;
            }
        }
    }

    #[test]
    fn a_rollout_has_five_steps_per_pose() {
        assert_eq!((TRAJ_DT / 0.1).round() as usize, ROLLOUT_PER_POSE);
    }
}
