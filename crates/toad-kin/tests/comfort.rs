//! Comfort quantities on cases derived by hand, and the comfort limits' boundaries.
mod common;

use common::*;
use proptest::prelude::*;
use toad_kin::{ComfortLimits, ComfortStep, Control, KinError};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(2048)))]

    /// Constant acceleration a, no yaw, after a last executed control (a_last, 0): the first
    /// longitudinal jerk is (a − a_last)/dt, later ones 0; no lateral or yaw motion; the jerk
    /// magnitude is |lon_jerk|.
    #[test]
    fn constant_acceleration(
        n in 1usize..=12, dt in dt_strategy(), v0 in 0.0..=30.0f64,
        a in A_MIN..=A_MAX, a_last in A_MIN..=A_MAX,
    ) {
        let profile = model(n, dt)
            .comfort_profile(&vec![Control::new(a, 0.0); n], v0, Control::new(a_last, 0.0))
            .unwrap();
        prop_assert_eq!(profile.len(), n);
        for (k, s) in profile.iter().enumerate() {
            let lon_jerk = if k == 0 { (a - a_last) / dt } else { 0.0 };
            prop_assert_eq!(s.lon_accel, a);
            prop_assert!((s.lon_jerk - lon_jerk).abs() <= 1e-12 * (1.0 + lon_jerk.abs()),
                "step {}: lon_jerk {} != {}", k, s.lon_jerk, lon_jerk);
            prop_assert!((s.jerk - lon_jerk.abs()).abs() <= 1e-12 * (1.0 + lon_jerk.abs()));
            prop_assert_eq!(s.lat_accel, 0.0);
            prop_assert_eq!(s.yaw_rate, 0.0);
            prop_assert_eq!(s.yaw_accel, 0.0);
        }
    }

    /// Constant speed v and yaw rate ω after (a_last, ω_last): lat_accel = v·ω at every step; the
    /// first step has yaw_accel (ω − ω_last)/dt, lon_jerk −a_last/dt and lateral jerk
    /// (v·ω − v·ω_last)/dt (history v0·ω_last), so jerk = hypot(a_last/dt, v·(ω − ω_last)/dt);
    /// later steps have no yaw acceleration and no jerk.
    #[test]
    fn constant_turn(
        n in 1usize..=12, dt in dt_strategy(), v in 0.0..=30.0f64,
        w in -W_MAX..=W_MAX, w_last in -W_MAX..=W_MAX, a_last in A_MIN..=A_MAX,
    ) {
        let profile = model(n, dt)
            .comfort_profile(&vec![Control::new(0.0, w); n], v, Control::new(a_last, w_last))
            .unwrap();
        for (k, s) in profile.iter().enumerate() {
            let tol = 1e-12 * (1.0 + v / dt);
            prop_assert!((s.lat_accel - v * w).abs() <= tol, "step {}: lat {} != {}", k, s.lat_accel, v * w);
            prop_assert_eq!(s.yaw_rate, w);
            prop_assert_eq!(s.lon_accel, 0.0);
            if k == 0 {
                let lon_jerk = -a_last / dt;
                let lat_jerk = v * (w - w_last) / dt;
                prop_assert!((s.yaw_accel - (w - w_last) / dt).abs() <= 1e-12 / dt);
                prop_assert!((s.lon_jerk - lon_jerk).abs() <= tol);
                prop_assert!((s.jerk - lon_jerk.hypot(lat_jerk)).abs() <= tol,
                    "first jerk {} != {}", s.jerk, lon_jerk.hypot(lat_jerk));
            } else {
                prop_assert_eq!(s.yaw_accel, 0.0);
                prop_assert_eq!(s.lon_jerk, 0.0);
                prop_assert!(s.jerk.abs() <= tol, "step {}: jerk {}", k, s.jerk);
            }
        }
    }

    /// Accelerating in a steady turn from a steady turn (last control equal to the controls): the
    /// speed is v_k = v0 + a·k·dt, so lat_accel = v_k·ω and the lateral jerk is a·ω at every step
    /// (also the first, the history being v0·ω); there is no longitudinal jerk.
    #[test]
    fn accelerating_in_a_turn(
        n in 1usize..=12, dt in dt_strategy(), v0 in 0.0..=30.0f64,
        a in 0.0..=A_MAX, w in -W_MAX..=W_MAX,
    ) {
        let u = Control::new(a, w);
        let profile = model(n, dt).comfort_profile(&vec![u; n], v0, u).unwrap();
        for (k, s) in profile.iter().enumerate() {
            let v = v0 + a * (k + 1) as f64 * dt;
            let tol = 1e-12 * (1.0 + v / dt);
            prop_assert!((s.lat_accel - v * w).abs() <= tol);
            prop_assert_eq!(s.lon_jerk, 0.0);
            prop_assert_eq!(s.yaw_accel, 0.0);
            prop_assert!((s.jerk - (a * w).abs()).abs() <= 1e-9 * (1.0 + v / dt),
                "step {}: jerk {} != |a·ω| = {}", k, s.jerk, (a * w).abs());
        }
    }

    /// On any controls the profile follows its definitions, with the speeds of the rollout.
    #[test]
    fn follows_the_definitions(
        n in 1usize..=12, dt in dt_strategy(), v0 in v0_strategy(),
        controls in prop::collection::vec(boxed_control(), 12), last in boxed_control(),
    ) {
        let controls = &controls[..n];
        let profile = model(n, dt).comfort_profile(controls, v0, last).unwrap();
        let speeds = speeds_of(controls, v0, dt);
        let (mut prev, mut prev_lat) = (last, v0 * last.yaw_rate);
        for ((s, u), v) in profile.iter().zip(controls).zip(&speeds) {
            let lat = v * u.yaw_rate;
            let lon_jerk = (u.accel - prev.accel) / dt;
            let lat_jerk = (lat - prev_lat) / dt;
            let tol = 1e-9 * (1.0 + v / dt);
            prop_assert!((s.lat_accel - lat).abs() <= tol);
            prop_assert!((s.lon_jerk - lon_jerk).abs() <= tol);
            prop_assert!((s.jerk - (lon_jerk * lon_jerk + lat_jerk * lat_jerk).sqrt()).abs() <= tol);
            prop_assert!((s.yaw_accel - (u.yaw_rate - prev.yaw_rate) / dt).abs() <= tol);
            prop_assert_eq!((s.lon_accel, s.yaw_rate), (u.accel, u.yaw_rate));
            prev = *u;
            prev_lat = lat;
        }
    }
}

/// By hand: v = 10 m/s, ω = 0.2 rad/s after (a_last, ω_last) = (1, 0.1), dt = 0.5: lat_accel = 2,
/// lon_jerk = (0 − 1)/0.5 = −2, lateral jerk = (10·0.2 − 10·0.1)/0.5 = 2, jerk = √8,
/// yaw_accel = (0.2 − 0.1)/0.5 = 0.2.
#[test]
fn first_step_by_hand() {
    let s = model(8, 0.5)
        .comfort_profile(&[Control::new(0.0, 0.2); 8], 10.0, Control::new(1.0, 0.1))
        .unwrap()[0];
    assert!((s.lat_accel - 2.0).abs() < 1e-15);
    assert!((s.lon_jerk + 2.0).abs() < 1e-15);
    assert!((s.jerk - 8f64.sqrt()).abs() < 1e-14, "{}", s.jerk);
    assert!((s.yaw_accel - 0.2).abs() < 1e-15);
    assert_eq!(s.yaw_rate, 0.2);

    // Already in the same steady turn: nothing changes, so no jerk at all (the reference, which
    // takes 0 as the lateral history, would charge v·ω/dt = 4 m/s³ here).
    let s = model(8, 0.5)
        .comfort_profile(&[Control::new(0.0, 0.2); 8], 10.0, Control::new(0.0, 0.2))
        .unwrap()[0];
    assert_eq!((s.lon_jerk, s.jerk, s.yaw_accel), (0.0, 0.0, 0.0));
}

/// Braking to a stop in a turn: once the speed is 0 there is no lateral acceleration.
#[test]
fn no_lateral_acceleration_once_stopped() {
    let p = model(4, 0.5)
        .comfort_profile(&[Control::new(-6.0, 0.4); 4], 2.0, Control::default())
        .unwrap();
    for s in &p {
        assert_eq!(s.lat_accel, 0.0);
    }
    // Step 1 goes from lateral history 0 to 0: jerk is the longitudinal one only.
    assert_eq!(p[0].jerk, 12.0);
}

fn inside() -> ComfortStep {
    ComfortStep {
        lon_accel: 0.1,
        lat_accel: -0.2,
        lon_jerk: 0.3,
        jerk: 0.4,
        yaw_rate: -0.05,
        yaw_accel: 0.06,
    }
}

#[test]
fn limits_are_open_intervals() {
    let l = ComfortLimits::NUPLAN;
    assert_eq!(ComfortLimits::default(), l);
    assert!(l.contains(&inside()));
    assert!(l.contains(&ComfortStep::default()));
    type Set = fn(&mut ComfortStep, f64);
    let fields: [(&str, Set, f64, f64); 7] = [
        ("lon_accel", |s, v| s.lon_accel = v, -4.05, 2.40),
        ("lat_accel", |s, v| s.lat_accel = v, -4.89, 4.89),
        ("lon_jerk", |s, v| s.lon_jerk = v, -4.13, 4.13),
        ("jerk", |s, v| s.jerk = v, -8.37, 8.37),
        ("yaw_rate", |s, v| s.yaw_rate = v, -0.95, 0.95),
        ("yaw_accel", |s, v| s.yaw_accel = v, -1.93, 1.93),
        (
            "lon_accel (nan)",
            |s, v| s.lon_accel = v,
            f64::NAN,
            f64::NAN,
        ),
    ];
    for (name, set, lo, hi) in fields {
        for bound in [lo, hi] {
            let mut s = inside();
            set(&mut s, bound);
            assert!(
                !l.contains(&s),
                "{name} = {bound} is on the bound, so outside"
            );
            if bound.is_finite() {
                // Just inside the bound is inside; just beyond is outside.
                set(&mut s, bound - bound.signum() * 1e-12);
                assert!(l.contains(&s), "{name} just inside {bound}");
                set(&mut s, bound + bound.signum() * 1e-12);
                assert!(!l.contains(&s), "{name} just beyond {bound}");
            }
        }
    }
    for name in ["lat_accel", "jerk", "yaw_accel"] {
        let mut s = inside();
        match name {
            "lat_accel" => s.lat_accel = f64::NAN,
            "jerk" => s.jerk = f64::INFINITY,
            _ => s.yaw_accel = f64::NEG_INFINITY,
        }
        assert!(!l.contains(&s), "non-finite {name} is outside");
    }
}

#[test]
fn control_box_at_the_reference_margin() {
    let (lo, hi) = ComfortLimits::NUPLAN.control_box(1.5);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12;
    assert!(
        close(lo.accel, -6.075) && close(lo.yaw_rate, -1.425),
        "{lo:?}"
    );
    assert!(close(hi.accel, 3.6) && close(hi.yaw_rate, 1.425), "{hi:?}");
    let (lo, hi) = ComfortLimits::NUPLAN.control_box(1.0);
    assert_eq!(
        (lo, hi),
        (Control::new(-4.05, -0.95), Control::new(2.40, 0.95))
    );
}

#[test]
fn comfort_profile_rejects_bad_input() {
    let m = model(8, 0.5);
    let u = [Control::default(); 8];
    for bad in [f64::NAN, f64::INFINITY] {
        for last in [Control::new(bad, 0.0), Control::new(0.0, bad)] {
            match m.comfort_profile(&u, 1.0, last) {
                Err(KinError::NonFinite {
                    what,
                    index: 0,
                    value,
                }) => {
                    assert_eq!(what, "last executed control");
                    assert!(value.is_nan() == bad.is_nan() && !value.is_finite());
                }
                other => panic!("{other:?}"),
            }
        }
    }
    assert!(matches!(
        m.comfort_profile(&u[..7], 1.0, Control::default()),
        Err(KinError::LengthMismatch {
            what: "controls",
            expected: 8,
            got: 7
        })
    ));
    assert!(matches!(
        m.comfort_profile(&u, -1.0, Control::default()),
        Err(KinError::NegativeSpeed { .. })
    ));
}

#[test]
fn limits_deserialise_strictly() {
    let json = serde_json::to_string(&ComfortLimits::NUPLAN).unwrap();
    let back: ComfortLimits = serde_json::from_str(&json).unwrap();
    assert_eq!(back, ComfortLimits::NUPLAN);
    let extra = json.replacen('{', "{\"max_speed\":30.0,", 1);
    assert!(serde_json::from_str::<ComfortLimits>(&extra).is_err());
}
