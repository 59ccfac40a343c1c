//! Scene and trajectory builders shared by the hand-built-scene tests.
#![allow(dead_code)]

use toad_kin::{Pose, Trajectory};
use toad_sim::{
    geometry::{Polygon, Vec2},
    scene::{Command, EgoHistoryState, EgoState, HISTORY_STEPS},
};

/// The axis-aligned rectangle [x0, x1] × [y0, y1].
pub fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Polygon {
    Polygon::new(vec![
        Vec2::new(x0, y0),
        Vec2::new(x1, y0),
        Vec2::new(x1, y1),
        Vec2::new(x0, y1),
    ])
    .unwrap()
}

/// An ego cruising at `v` along y = 0, with `history_accel` recorded over its 1.5 s history.
pub fn ego(v: f64, history_accel: f64) -> EgoState {
    EgoState {
        speed: v,
        accel: 0.0,
        yaw_rate: 0.0,
        steering_angle: 0.0,
        history: (0..HISTORY_STEPS)
            .map(|i| {
                let t = -((HISTORY_STEPS - 1 - i) as f64) * 0.1;
                EgoHistoryState {
                    pose: Pose::new(v * t, 0.0, 0.0),
                    speed: v,
                    accel: history_accel,
                    yaw_rate: 0.0,
                }
            })
            .collect(),
        command: Command::Straight,
    }
}

/// Poses at 0.5 s with speed v + a·t (never negative) and lateral position `lat(t)`.
pub fn plan(v: f64, a: f64, lat: impl Fn(f64) -> f64) -> Trajectory {
    plan_floor(v, a, 0.0, lat)
}

/// As [`plan`], the speed held once it reaches `floor`.
pub fn plan_floor(v: f64, a: f64, floor: f64, lat: impl Fn(f64) -> f64) -> Trajectory {
    let mut poses = Vec::new();
    let (mut x, mut speed) = (0.0, v);
    let dt = 0.05;
    let mut t = 0.0;
    let mut prev = (0.0, lat(0.0));
    for k in 1..=8 {
        while t < 0.5 * k as f64 - 1e-9 {
            let nv = (speed + a * dt).max(floor.min(v));
            x += 0.5 * (speed + nv) * dt;
            speed = nv;
            t += dt;
        }
        let y = lat(t);
        let heading = (y - prev.1).atan2((x - prev.0).max(1e-6));
        poses.push(Pose::new(
            x,
            y,
            if x - prev.0 > 1e-3 { heading } else { 0.0 },
        ));
        prev = (x, y);
    }
    Trajectory::new(poses)
}
