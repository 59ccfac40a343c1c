//! BM on cases whose answer can be derived by hand from the documented discretisation.
mod common;

use common::*;
use proptest::prelude::*;
use toad_kin::{Control, Pose};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(2048)))]

    /// Zero controls from speed v: x_k = v·k·dt, y_k = 0, θ_k = 0, v_k = v.
    #[test]
    fn constant_speed_straight_line(n in 1usize..=12, dt in dt_strategy(), v in 0.0..=30.0f64) {
        let r = model(n, dt).rollout(&vec![Control::default(); n], v).unwrap();
        for (k, (p, s)) in r.poses().iter().zip(r.speeds()).enumerate() {
            let t = (k + 1) as f64 * dt;
            prop_assert!((p.x - v * t).abs() <= 1e-12 * (1.0 + v * t), "x_{} = {}", k + 1, p.x);
            prop_assert_eq!(p.y, 0.0);
            prop_assert_eq!(p.heading, 0.0);
            prop_assert!((s - v).abs() <= 1e-12 * (1.0 + v));
        }
    }

    /// Constant acceleration a from v0 with the speed staying non-negative: the midpoint speed is
    /// exact, so x(t) = v0·t + ½·a·t² and v(t) = v0 + a·t.
    #[test]
    fn constant_acceleration(
        n in 1usize..=12, dt in dt_strategy(), v0 in 0.0..=30.0f64, f in 0.0..=1.0f64,
    ) {
        // a uniform over the part of the box that keeps v0 + a·n·dt ≥ 0.
        let lo = f64::max(A_MIN, -v0 / (n as f64 * dt));
        let a = lo + f * (A_MAX - lo);
        let r = model(n, dt).rollout(&vec![Control::new(a, 0.0); n], v0).unwrap();
        for (k, (p, s)) in r.poses().iter().zip(r.speeds()).enumerate() {
            let t = (k + 1) as f64 * dt;
            let x = v0 * t + 0.5 * a * t * t;
            prop_assert!((p.x - x).abs() <= 1e-12 * (1.0 + x.abs()), "x_{} = {} != {}", k + 1, p.x, x);
            prop_assert_eq!(p.y, 0.0);
            prop_assert!((s - (v0 + a * t)).abs() <= 1e-12 * (1.0 + v0));
        }
    }

    /// Constant speed v and yaw rate ω: θ_k = k·ω·dt and, by the midpoint rule,
    /// x_k = Σ_{j≤k} v·dt·cos((j−½)·ω·dt), y_k = Σ_{j≤k} v·dt·sin((j−½)·ω·dt). These chords of length
    /// v·dt are inscribed in the circle of radius R = v·dt / (2·sin(ω·dt/2)) centred at (0, R).
    #[test]
    fn constant_turn(
        n in 1usize..=12, dt in dt_strategy(), v in 0.1..=30.0f64, w in -W_MAX..=W_MAX,
    ) {
        let r = model(n, dt).rollout(&vec![Control::new(0.0, w); n], v).unwrap();
        let (mut x, mut y) = (0.0, 0.0);
        for (k, p) in r.poses().iter().enumerate() {
            let j = (k + 1) as f64;
            x += v * dt * ((j - 0.5) * w * dt).cos();
            y += v * dt * ((j - 0.5) * w * dt).sin();
            let tol = 1e-12 * (1.0 + v * j * dt);
            prop_assert!((p.x - x).abs() <= tol && (p.y - y).abs() <= tol,
                "pose {}: ({}, {}) != ({}, {})", k + 1, p.x, p.y, x, y);
            prop_assert!((p.heading - j * w * dt).abs() <= 1e-14 * j);
        }
        if w.abs() > 1e-3 {
            let radius = v * dt / (2.0 * (0.5 * w * dt).sin());
            for p in r.poses() {
                let d = p.x.hypot(p.y - radius);
                prop_assert!((d - radius.abs()).abs() <= 1e-9 * (1.0 + radius.abs()),
                    "|p − c| = {} but R = {}", d, radius);
            }
        }
    }

    /// Any controls: BM agrees with the formula written out naively (absolute heading, library
    /// sin/cos), and its speeds are max(v0 + Σ a·dt, 0).
    #[test]
    fn matches_the_documented_formula(
        n in 1usize..=12,
        dt in dt_strategy(),
        v0 in v0_strategy(),
        controls in prop::collection::vec(
            prop_oneof![3 => boxed_control(), 1 => (-20.0..20.0f64, -6.0..6.0f64)
                .prop_map(|(a, w)| Control::new(a, w))],
            12,
        ),
    ) {
        let controls = &controls[..n];
        let m = model(n, dt);
        let r = m.rollout(controls, v0).unwrap();
        let (poses, speeds) = naive_rollout(controls, v0, dt);
        let tol = 1e-12 * (1.0 + pose_scale(&poses));
        assert_poses_close(r.poses(), &poses, tol, "BM vs the formula");
        let want = speeds_of(controls, v0, dt);
        for (k, ((a, b), c)) in r.speeds().iter().zip(&speeds).zip(&want).enumerate() {
            prop_assert!(*a >= 0.0);
            prop_assert!((a - b).abs() <= 1e-12 * (1.0 + b) && (a - c).abs() <= 1e-12 * (1.0 + c),
                "speed {}: {} vs {} / {}", k, a, b, c);
        }
        // The allocation-free entry points give the same numbers, bit for bit.
        let mut p2 = vec![Pose::default(); n];
        let mut s2 = vec![0.0; n];
        m.rollout_into(controls, v0, &mut p2, &mut s2).unwrap();
        prop_assert_eq!(&p2[..], r.poses());
        prop_assert_eq!(&s2[..], r.speeds());
        let mut p3 = vec![Pose::default(); n];
        let mut s3 = vec![0.0; n];
        m.rollout_trusted(controls, v0, &mut p3, &mut s3);
        prop_assert_eq!(&p3[..], r.poses());
        prop_assert_eq!(&s3[..], r.speeds());
    }

    /// Driving straight, the vehicle never moves backwards, whatever the accelerations: x is
    /// non-decreasing, and it stays put exactly while the cumulative speed is ≤ 0.
    #[test]
    fn straight_line_never_reverses(
        n in 1usize..=12,
        dt in dt_strategy(),
        v0 in 0.0..=10.0f64,
        accels in prop::collection::vec(-20.0..=10.0f64, 12),
    ) {
        let controls: Vec<Control> = accels[..n].iter().map(|&a| Control::new(a, 0.0)).collect();
        let r = model(n, dt).rollout(&controls, v0).unwrap();
        let mut x_prev = 0.0;
        let mut v_prev = v0;
        for (p, &v) in r.poses().iter().zip(r.speeds()) {
            prop_assert!(p.x >= x_prev);
            if v == 0.0 && v_prev == 0.0 {
                prop_assert_eq!(p.x, x_prev);
            }
            x_prev = p.x;
            v_prev = v;
        }
    }
}

/// Braking through zero, with the cumulative clamp: from v0 = 2 m/s on a 0.5 s grid, a = −10 gives
/// c_1 = 2 − 5 = −3, so v_1 = 0 and x_1 = ½·(2 + 0)·0.5 = 0.5 m.
#[test]
fn braking_to_a_stop_with_the_cumulative_clamp() {
    let m = model(4, 0.5);
    // Then +10: c_2 = −3 + 5 = 2, v_2 = 2, x_2 = 0.5 + ½·(0 + 2)·0.5 = 1.0; then hold: x = 2.0, 3.0.
    let r = m
        .rollout(
            &[
                Control::new(-10.0, 0.0),
                Control::new(10.0, 0.0),
                Control::new(0.0, 0.0),
                Control::new(0.0, 0.0),
            ],
            2.0,
        )
        .unwrap();
    assert_eq!(r.speeds(), &[0.0, 2.0, 2.0, 2.0]);
    let xs: Vec<f64> = r.poses().iter().map(|p| p.x).collect();
    assert_eq!(xs, [0.5, 1.0, 2.0, 3.0]);

    // Then only +4: c_2 = −3 + 2 = −1 is still negative, so v_2 = 0 (a per-step clamp would give 2);
    // +4 again: c_3 = 1, v_3 = 1, x_3 = 0.5 + ½·(0 + 1)·0.5 = 0.75; +4: c_4 = 3, x_4 = 0.75 + 1 = 1.75.
    let r = m
        .rollout(
            &[
                Control::new(-10.0, 0.0),
                Control::new(4.0, 0.0),
                Control::new(4.0, 0.0),
                Control::new(4.0, 0.0),
            ],
            2.0,
        )
        .unwrap();
    assert_eq!(r.speeds(), &[0.0, 0.0, 1.0, 3.0]);
    let xs: Vec<f64> = r.poses().iter().map(|p| p.x).collect();
    assert_eq!(xs, [0.5, 0.5, 0.75, 1.75]);

    // Braking then holding: the speed stays 0 and the position stops at 0.5 m, yaw or not.
    let r = m
        .rollout(
            &[
                Control::new(-10.0, 0.0),
                Control::new(0.0, 0.3),
                Control::new(0.0, -0.3),
                Control::new(0.0, 0.0),
            ],
            2.0,
        )
        .unwrap();
    assert_eq!(r.speeds(), &[0.0; 4]);
    for p in &r.poses()[1..] {
        assert_eq!((p.x, p.y), (0.5, 0.0));
    }
}

/// A NAVSIM-horizon example in the crate documentation's terms, checked pose by pose against the
/// formula evaluated by hand for the first step: v0 = 6, a = 0.5, ω = 0.05, dt = 0.5.
#[test]
fn first_step_by_hand() {
    let r = model(8, 0.5)
        .rollout(&[Control::new(0.5, 0.05); 8], 6.0)
        .unwrap();
    let p = r.poses()[0];
    // v_1 = 6.25, mid speed 6.125, mid heading 0.0125, heading 0.025, step 3.0625 m.
    assert!((r.speeds()[0] - 6.25).abs() < 1e-15);
    assert!((p.x - 3.0625 * 0.0125f64.cos()).abs() < 1e-14);
    assert!((p.y - 3.0625 * 0.0125f64.sin()).abs() < 1e-14);
    assert!((p.heading - 0.025).abs() < 1e-16);
}
