//! Bad input gives the right `KinError`, never a panic; horizons cannot be deserialised invalid;
//! `wrap_angle` maps onto (−π, π].
mod common;

use common::*;
use proptest::prelude::*;
use std::f64::consts::{PI, TAU};
use toad_kin::{
    ComfortLimits, Control, Horizon, KinError, KinematicModel, Pose, Trajectory, wrap_angle,
};

const NON_FINITE: [f64; 3] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];

/// `value` is the same number as `want`, NaN included.
fn same(value: f64, want: f64) -> bool {
    value == want || (value.is_nan() && want.is_nan())
}

#[test]
fn horizon_validation() {
    assert_eq!(Horizon::new(0, 0.5), Err(KinError::EmptyHorizon));
    assert_eq!(Horizon::new(0, f64::NAN), Err(KinError::EmptyHorizon));
    for dt in [0.0, -0.0, -0.5, -1e-300, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(
            Horizon::new(8, dt),
            Err(KinError::BadTimeStep { dt }),
            "dt = {dt}"
        );
    }
    assert!(matches!(Horizon::new(8, f64::NAN), Err(KinError::BadTimeStep { dt }) if dt.is_nan()));
    let h = Horizon::new(8, 0.5).unwrap();
    assert_eq!(h, Horizon::NAVSIM);
    assert_eq!(Horizon::default(), Horizon::NAVSIM);
    assert_eq!((h.steps(), h.dt(), h.duration()), (8, 0.5, 4.0));
    assert!(Horizon::new(1, 1e-300).is_ok());
}

#[test]
fn horizon_deserialisation_validates() {
    let ok: Horizon = serde_json::from_str(r#"{"steps": 8, "dt": 0.5}"#).unwrap();
    assert_eq!(ok, Horizon::NAVSIM);
    let json = serde_json::to_string(&Horizon::NAVSIM).unwrap();
    assert_eq!(
        serde_json::from_str::<Horizon>(&json).unwrap(),
        Horizon::NAVSIM
    );
    for bad in [
        r#"{"steps": 0, "dt": 0.5}"#,
        r#"{"steps": 8, "dt": -1}"#,
        r#"{"steps": 8, "dt": -1.0}"#,
        r#"{"steps": 8, "dt": 0}"#,
        r#"{"steps": -1, "dt": 0.5}"#,
        r#"{"steps": 8}"#,
    ] {
        assert!(
            serde_json::from_str::<Horizon>(bad).is_err(),
            "{bad} was accepted"
        );
    }
    let err = serde_json::from_str::<Horizon>(r#"{"steps": 0, "dt": 0.5}"#).unwrap_err();
    assert!(err.to_string().contains("at least one step"), "{err}");
    let err = serde_json::from_str::<Horizon>(r#"{"steps": 8, "dt": -1}"#).unwrap_err();
    assert!(err.to_string().contains("time step"), "{err}");
}

#[test]
fn trajectory_serialises_as_its_poses() {
    let t = Trajectory::from_rows(&[[1.0, 2.0, 0.1], [3.0, 4.0, 0.2]]);
    assert_eq!(t.poses()[1], Pose::new(3.0, 4.0, 0.2));
    let json = serde_json::to_string(&t).unwrap();
    assert!(json.starts_with('['), "{json}");
    assert_eq!(serde_json::from_str::<Trajectory>(&json).unwrap(), t);
    let mut t = t;
    t.poses_mut()[1].y = f64::NAN;
    assert!(matches!(t.first_non_finite(), Some((1, v)) if v.is_nan()));
}

#[test]
fn wrong_lengths() {
    let m = KinematicModel::new(Horizon::NAVSIM);
    let mismatch = |what, got| KinError::LengthMismatch {
        what,
        expected: 8,
        got,
    };
    for len in [0, 1, 7, 9, 16] {
        assert_eq!(
            m.rollout(&vec![Control::default(); len], 1.0),
            Err(mismatch("controls", len))
        );
        assert_eq!(
            m.invert(&vec![Pose::default(); len], 1.0),
            Err(mismatch("poses", len))
        );
        let (mut p, mut s, mut c) = (
            vec![Pose::default(); len],
            vec![0.0; len],
            vec![Control::default(); len],
        );
        let (mut p8, mut s8) = (vec![Pose::default(); 8], vec![0.0; 8]);
        let u8 = [Control::default(); 8];
        assert_eq!(
            m.rollout_into(&u8, 1.0, &mut p, &mut s8),
            Err(mismatch("poses", len))
        );
        assert_eq!(
            m.rollout_into(&u8, 1.0, &mut p8, &mut s),
            Err(mismatch("speeds", len))
        );
        assert_eq!(
            m.invert_into(&p8, 1.0, &mut c),
            Err(mismatch("controls", len))
        );
    }
}

#[test]
fn bad_initial_speed() {
    let m = KinematicModel::new(Horizon::NAVSIM);
    let u = [Control::default(); 8];
    let p = [Pose::default(); 8];
    for v0 in NON_FINITE {
        for r in [m.rollout(&u, v0).err(), m.invert(&p, v0).err()] {
            match r {
                Some(KinError::NonFinite {
                    what: "initial speed",
                    index: 0,
                    value,
                }) => {
                    assert!(same(value, v0));
                }
                other => panic!("v0 = {v0}: {other:?}"),
            }
        }
    }
    for v0 in [-1e-300, -0.1, -30.0, f64::MIN] {
        assert_eq!(
            m.rollout(&u, v0),
            Err(KinError::NegativeSpeed { speed: v0 })
        );
        assert_eq!(m.invert(&p, v0), Err(KinError::NegativeSpeed { speed: v0 }));
    }
    // −0 is not negative.
    assert!(m.rollout(&u, -0.0).is_ok() && m.invert(&p, -0.0).is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(1024)))]

    /// A non-finite coordinate anywhere in the poses is reported with its index and value.
    #[test]
    fn non_finite_pose(
        n in 1usize..=12, index in 0usize..12, coord in 0usize..3, which in 0usize..3,
        rows in prop::collection::vec((-1e3..1e3f64, -1e3..1e3f64, -10.0..10.0f64), 12),
    ) {
        let index = index % n;
        let bad = NON_FINITE[which];
        let mut poses: Vec<Pose> = rows[..n].iter().map(|&(x, y, h)| Pose::new(x, y, h)).collect();
        match coord {
            0 => poses[index].x = bad,
            1 => poses[index].y = bad,
            _ => poses[index].heading = bad,
        }
        let m = model(n, 0.5);
        match m.invert(&poses, 3.0) {
            Err(KinError::NonFinite { what: "pose", index: i, value }) => {
                prop_assert_eq!(i, index);
                prop_assert!(same(value, bad));
            }
            other => prop_assert!(false, "{:?}", other),
        }
        let mut out = vec![Control::default(); n];
        prop_assert!(m.invert_into(&poses, 3.0, &mut out).is_err());
        prop_assert_eq!(Trajectory::new(poses).first_non_finite().map(|(i, _)| i), Some(index));
    }

    /// A non-finite control component is reported with the control's index and that value.
    #[test]
    fn non_finite_control(
        n in 1usize..=12, index in 0usize..12, yaw in any::<bool>(), which in 0usize..3,
        controls in prop::collection::vec(boxed_control(), 12),
    ) {
        let index = index % n;
        let bad = NON_FINITE[which];
        let mut controls = controls[..n].to_vec();
        if yaw { controls[index].yaw_rate = bad } else { controls[index].accel = bad }
        match model(n, 0.5).rollout(&controls, 3.0) {
            Err(KinError::NonFinite { what: "control", index: i, value }) => {
                prop_assert_eq!(i, index);
                prop_assert!(same(value, bad));
            }
            other => prop_assert!(false, "{:?}", other),
        }
    }

    /// Arbitrary input, f64s of any kind (NaN, ±∞, subnormals, huge) and lengths that may not
    /// match: rollout, invert and comfort_profile never panic; they succeed exactly when the input
    /// is valid, and then, unless the input is so large that the arithmetic overflows, every
    /// output is finite.
    #[test]
    fn never_panics(
        steps in 1usize..=10,
        len in 0usize..=12,
        v0 in prop_oneof![3 => 0.0..30.0f64, 1 => any::<f64>()],
        raw in prop::collection::vec(prop_oneof![6 => -1e6..1e6f64, 1 => any::<f64>()], 36),
    ) {
        let m = model(steps, 0.25);
        let poses: Vec<Pose> = raw.chunks(3).take(len).map(|c| Pose::new(c[0], c[1], c[2])).collect();
        let controls: Vec<Control> = raw.chunks(3).take(len).map(|c| Control::new(c[0], c[1])).collect();
        let valid = len == steps && v0.is_finite() && v0 >= 0.0;
        let moderate = v0 <= 1e6 && raw.iter().take(3 * len).all(|r| r.abs() <= 1e6);
        let inv = m.invert(&poses, v0);
        prop_assert_eq!(inv.is_ok(), valid && poses.iter().all(Pose::is_finite));
        if let (Ok(u), true) = (&inv, moderate) {
            prop_assert!(u.iter().all(Control::is_finite), "{:?}", u);
        }
        let roll = m.rollout(&controls, v0);
        prop_assert_eq!(roll.is_ok(), valid && controls.iter().all(Control::is_finite));
        if let (Ok(r), true) = (&roll, moderate) {
            prop_assert!(r.poses().iter().all(Pose::is_finite) && r.speeds().iter().all(|v| v.is_finite()));
        }
        let comfort = m.comfort_profile(&controls, v0, Control::default());
        prop_assert_eq!(comfort.is_ok(), roll.is_ok());
    }

    /// wrap_angle lands in (−π, π], differs from its input by a whole number of turns, and is the
    /// identity (bit for bit) on (−π, π].
    #[test]
    fn wrap_angle_range(a in prop_oneof![
        4 => -1e3..1e3f64,
        2 => -PI..=PI,
        1 => -1e12..1e12f64,
        1 => any::<f64>().prop_filter("finite", |a| a.is_finite()),
        1 => (-20i32..=20, -1e-12..1e-12f64).prop_map(|(k, e)| f64::from(k) * PI + e),
    ]) {
        let w = wrap_angle(a);
        prop_assert!(w > -PI && w <= PI, "wrap({}) = {}", a, w);
        if a > -PI && a <= PI {
            prop_assert_eq!(w.to_bits(), a.to_bits(), "wrap({}) = {} is not the identity", a, w);
        }
        if a.abs() < 1e12 {
            let turns = (a - w) / TAU;
            let tol = 1e-12 * (1.0 + a.abs());
            prop_assert!((turns - turns.round()).abs() * TAU <= tol, "{} − {} = {} turns", a, w, turns);
        }
    }
}

#[test]
fn wrap_angle_edges() {
    assert_eq!(wrap_angle(PI), PI);
    assert_eq!(wrap_angle(-PI), PI);
    assert_eq!(wrap_angle(0.0), 0.0);
    assert_eq!(wrap_angle(1e-300), 1e-300);
    assert_eq!(wrap_angle(-1e-20), -1e-20);
    assert!((wrap_angle(TAU) - 0.0).abs() < 1e-15);
    assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-15 || (wrap_angle(3.0 * PI) + PI).abs() < 1e-15);
    assert!((wrap_angle(-PI - 0.1) - (PI - 0.1)).abs() < 1e-15);
    assert!((wrap_angle(PI + 0.1) - (0.1 - PI)).abs() < 1e-15);
    for a in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(wrap_angle(a).is_nan());
    }
    let w = wrap_angle(f64::MAX);
    assert!(w > -PI && w <= PI);
}

#[test]
fn comfort_limits_that_cannot_bound_a_clamp_are_refused() {
    assert!(ComfortLimits::NUPLAN.validate().is_ok());
    let cases = [
        ComfortLimits {
            min_lon_accel: f64::NAN,
            ..ComfortLimits::NUPLAN
        },
        ComfortLimits {
            max_lon_accel: -5.0,
            ..ComfortLimits::NUPLAN
        },
        ComfortLimits {
            max_abs_yaw_rate: -0.1,
            ..ComfortLimits::NUPLAN
        },
        ComfortLimits {
            max_abs_jerk: f64::INFINITY,
            ..ComfortLimits::NUPLAN
        },
        ComfortLimits {
            max_abs_lat_accel: 0.0,
            ..ComfortLimits::NUPLAN
        },
    ];
    for limits in cases {
        let err = limits.validate().unwrap_err();
        assert!(
            matches!(err, KinError::BadComfortLimit { .. }),
            "{limits:?}: {err}"
        );
    }
}
