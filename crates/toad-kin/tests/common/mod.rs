//! Helpers shared by the integration tests: independent re-implementations of the formulas the
//! crate documents, and proptest strategies for the inputs the tests draw.
#![allow(dead_code)]

use proptest::prelude::*;
use toad_kin::{Control, Horizon, KinematicModel, Pose, wrap_angle};

/// The number of cases a property runs: `default`, or `PROPTEST_CASES` when it is set (for
/// longer soak runs).
pub fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// The reference's control box (nuPlan limits × 1.5).
pub const A_MIN: f64 = -6.075;
/// Upper end of the acceleration box.
pub const A_MAX: f64 = 3.6;
/// Bound on |yaw rate| in the box.
pub const W_MAX: f64 = 1.425;

/// A model on `steps` poses every `dt` seconds (panics on an invalid horizon: tests only build
/// valid ones).
pub fn model(steps: usize, dt: f64) -> KinematicModel {
    KinematicModel::new(Horizon::new(steps, dt).expect("valid horizon"))
}

/// BM written straight from the formula in `KinematicModel`'s documentation, with cos/sin of the
/// absolute mid-step heading, no rotation tricks and no polynomial.
pub fn naive_rollout(controls: &[Control], v0: f64, dt: f64) -> (Vec<Pose>, Vec<f64>) {
    let (mut x, mut y, mut theta) = (0.0, 0.0, 0.0);
    let mut c = v0;
    let mut v_prev = v0;
    let mut poses = Vec::with_capacity(controls.len());
    let mut speeds = Vec::with_capacity(controls.len());
    for u in controls {
        c += u.accel * dt;
        let v = f64::max(c, 0.0);
        let theta_next = theta + u.yaw_rate * dt;
        let mid = 0.5 * (theta + theta_next);
        x += 0.5 * (v_prev + v) * mid.cos() * dt;
        y += 0.5 * (v_prev + v) * mid.sin() * dt;
        theta = theta_next;
        poses.push(Pose::new(x, y, theta));
        speeds.push(v);
        v_prev = v;
    }
    (poses, speeds)
}

/// The public reference's finite-difference inverse (facts note §6.1): v_k = ‖Δxy_k‖/dt,
/// ω_k = wrap(Δθ_k)/dt, a_k = (v_k − v_{k−1})/dt with v_{−1} = v0, the origin prepended.
pub fn fd_inverse(poses: &[Pose], v0: f64, dt: f64) -> Vec<Control> {
    let mut prev = Pose::default();
    let mut v_prev = v0;
    poses
        .iter()
        .map(|p| {
            let v = (p.x - prev.x).hypot(p.y - prev.y) / dt;
            let w = wrap_angle(p.heading - prev.heading) / dt;
            let a = (v - v_prev) / dt;
            prev = *p;
            v_prev = v;
            Control::new(a, w)
        })
        .collect()
}

/// The speeds v_k = max(v0 + Σ_{j≤k} a_j·dt, 0) a control sequence gives (cumulative clamp).
pub fn speeds_of(controls: &[Control], v0: f64, dt: f64) -> Vec<f64> {
    let mut c = v0;
    controls
        .iter()
        .map(|u| {
            c += u.accel * dt;
            c.max(0.0)
        })
        .collect()
}

/// Largest absolute coordinate of a pose sequence (x, y and heading).
pub fn pose_scale(poses: &[Pose]) -> f64 {
    poses
        .iter()
        .flat_map(|p| [p.x.abs(), p.y.abs(), p.heading.abs()])
        .fold(0.0, f64::max)
}

/// Largest |accel| and |yaw rate| of a control sequence.
pub fn control_scale(controls: &[Control]) -> (f64, f64) {
    controls.iter().fold((0.0, 0.0), |(a, w), u| {
        (f64::max(a, u.accel.abs()), f64::max(w, u.yaw_rate.abs()))
    })
}

/// Asserts two pose sequences agree to `tol` in every coordinate.
pub fn assert_poses_close(got: &[Pose], want: &[Pose], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        let err = (g.x - w.x)
            .abs()
            .max((g.y - w.y).abs())
            .max((g.heading - w.heading).abs());
        assert!(
            err <= tol,
            "{what}: pose {k} differs by {err:e} > {tol:e}: got {g:?}, want {w:?}"
        );
    }
}

/// A standard normal sample from two uniforms in (0, 1] and [0, 1) (Box–Muller).
pub fn gauss(u1: f64, u2: f64) -> f64 {
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A strategy for one standard normal sample.
pub fn normal() -> impl Strategy<Value = f64> + Clone {
    (f64::EPSILON..=1.0, 0.0..1.0).prop_map(|(u1, u2)| gauss(u1, u2))
}

/// A time step in [0.05, 1.0] s, NAVSIM's 0.5 s included often.
pub fn dt_strategy() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![1 => Just(0.5), 3 => 0.05..=1.0]
}

/// An initial speed in [0, 30] m/s, exactly 0 often.
pub fn v0_strategy() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![1 => Just(0.0), 4 => 0.0..=30.0]
}

/// A control inside the reference's clamp box.
pub fn boxed_control() -> impl Strategy<Value = Control> + Clone {
    (A_MIN..=A_MAX, -W_MAX..=W_MAX).prop_map(|(a, w)| Control::new(a, w))
}

/// (steps, dt, v0, controls): controls in the clamp box such that the cumulative speed stays above
/// 1e-3 m/s at every step. Each acceleration is drawn uniformly from the part of the box that
/// keeps the speed above 2e-3 m/s.
pub fn positive_speed_case() -> impl Strategy<Value = (usize, f64, f64, Vec<Control>)> {
    (1usize..=12, dt_strategy(), v0_strategy()).prop_flat_map(|(n, dt, v0)| {
        let fractions = prop::collection::vec((0.0..=1.0f64, -W_MAX..=W_MAX), n);
        fractions.prop_map(move |fr| {
            let mut c = v0;
            let controls = fr
                .iter()
                .map(|&(f, w)| {
                    let lo = f64::max(A_MIN, (2e-3 - c) / dt);
                    let a = lo + f * (A_MAX - lo);
                    c += a * dt;
                    Control::new(a, w)
                })
                .collect();
            (n, dt, v0, controls)
        })
    })
}
