//! BM⁻¹ inverts BM exactly where the speed stays positive, BM∘BM⁻¹ is idempotent on arbitrary
//! trajectories, and the reference's finite-difference inverse is not an inverse of BM.
mod common;

use common::*;
use proptest::prelude::*;
use std::f64::consts::PI;
use toad_kin::{Control, Pose, wrap_angle};

const CASES: u32 = 4096;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(CASES)))]

    /// BM⁻¹(BM(u, v0), v0) = u to 1e-9 whenever the cumulative speed stays above 1e-3 m/s.
    #[test]
    fn inverse_recovers_controls_while_speed_positive(
        (n, dt, v0, controls) in positive_speed_case()
    ) {
        let m = model(n, dt);
        // The generator's promise, checked so that a broken generator cannot weaken the test.
        let speeds = speeds_of(&controls, v0, dt);
        prop_assert!(speeds.iter().all(|&v| v > 1e-3), "speeds {speeds:?}");
        prop_assert!(controls.iter().all(|u| (A_MIN..=A_MAX).contains(&u.accel)
            && (-W_MAX..=W_MAX).contains(&u.yaw_rate)));

        let rollout = m.rollout(&controls, v0).unwrap();
        let recovered = m.invert(rollout.poses(), v0).unwrap();
        prop_assert_eq!(recovered.len(), n);
        for (k, (u, r)) in controls.iter().zip(&recovered).enumerate() {
            prop_assert!((u.accel - r.accel).abs() <= 1e-9,
                "step {}: accel {} recovered as {}", k, u.accel, r.accel);
            prop_assert!((u.yaw_rate - r.yaw_rate).abs() <= 1e-9,
                "step {}: yaw rate {} recovered as {}", k, u.yaw_rate, r.yaw_rate);
        }
        // And the recovered controls roll out to the same trajectory and speeds.
        let again = m.rollout(&recovered, v0).unwrap();
        assert_poses_close(again.poses(), rollout.poses(), 1e-9, "BM(BM⁻¹(τ))");
        for (a, b) in again.speeds().iter().zip(rollout.speeds()) {
            prop_assert!((a - b).abs() <= 1e-9);
        }
    }

    /// Where the speed touches zero several control sequences give the same motion; BM⁻¹ must still
    /// return one that reproduces the trajectory, and the one whose cumulative speed never goes
    /// below zero (c_k = v_k).
    #[test]
    fn inverse_reproduces_trajectories_that_stop(
        n in 1usize..=12,
        dt in dt_strategy(),
        v0 in 0.0..=5.0f64,
        controls in prop::collection::vec(boxed_control(), 12),
    ) {
        let m = model(n, dt);
        let controls = &controls[..n];
        let rollout = m.rollout(controls, v0).unwrap();
        let recovered = m.invert(rollout.poses(), v0).unwrap();
        let again = m.rollout(&recovered, v0).unwrap();
        let tol = 1e-9 * (1.0 + pose_scale(rollout.poses()));
        assert_poses_close(again.poses(), rollout.poses(), tol, "BM(BM⁻¹(BM(u)))");
        let mut c = v0;
        for (k, (r, v)) in recovered.iter().zip(rollout.speeds()).enumerate() {
            c += r.accel * dt;
            prop_assert!(c >= -1e-9, "step {}: cumulative speed {} of the recovered controls", k, c);
            prop_assert!((c - v).abs() <= 1e-9, "step {}: c = {} but v = {}", k, c, v);
        }
    }

    /// For any finite trajectory τ: with u = BM⁻¹(τ) and τ' = BM(u), BM⁻¹(τ') = u and
    /// BM(BM⁻¹(τ')) = τ'.
    #[test]
    fn bm_after_inverse_is_idempotent((n, dt, v0, poses) in arbitrary_case()) {
        let m = model(n, dt);
        let u = m.invert(&poses, v0).unwrap();
        prop_assert!(u.iter().all(Control::is_finite), "BM⁻¹(τ) = {:?}", u);
        for w in &u {
            prop_assert!((w.yaw_rate * dt).abs() <= std::f64::consts::PI * (1.0 + 1e-15));
        }
        // Away from half turns the yaw rate is the wrapped heading difference over dt.
        let mut prev_heading = 0.0;
        for (k, (w, p)) in u.iter().zip(&poses).enumerate() {
            let turn = wrap_angle(p.heading - prev_heading);
            if PI - turn.abs() > 1e-9 {
                prop_assert!((w.yaw_rate * dt - turn).abs() <= 1e-12,
                    "step {}: ω·dt = {} but the heading turns by {}", k, w.yaw_rate * dt, turn);
            } else {
                prop_assert!((w.yaw_rate.abs() * dt - PI).abs() <= 1e-9, "step {}: {:?}", k, w);
            }
            prev_heading = p.heading;
        }
        let tau1 = m.rollout(&u, v0).unwrap();
        prop_assert!(tau1.poses().iter().all(Pose::is_finite));
        let u2 = m.invert(tau1.poses(), v0).unwrap();

        let (a_scale, w_scale) = control_scale(&u);
        let v_scale = tau1.speeds().iter().fold(v0, |s, &v| s.max(v));
        let tol_a = 1e-9 * (1.0 + a_scale + v_scale / dt);
        let tol_w = 1e-9 * (1.0 + w_scale);
        for (k, (a, b)) in u.iter().zip(&u2).enumerate() {
            prop_assert!((a.accel - b.accel).abs() <= tol_a,
                "step {}: accel {} then {} (tol {:e})", k, a.accel, b.accel, tol_a);
            prop_assert!((a.yaw_rate - b.yaw_rate).abs() <= tol_w,
                "step {}: yaw rate {} then {} (tol {:e})", k, a.yaw_rate, b.yaw_rate, tol_w);
        }
        let tau2 = m.rollout(&u2, v0).unwrap();
        let tol_p = 1e-9 * (1.0 + pose_scale(tau1.poses()));
        assert_poses_close(tau2.poses(), tau1.poses(), tol_p, "BM(BM⁻¹(τ'))");
    }

    /// Half turns per step (ω·dt = ±π) are where the headings alone are ambiguous (a left and a
    /// right half turn end at the same heading, and BM's rounding can make either look like the
    /// other); while the car moves, BM⁻¹ still recovers the side from the motion.
    #[test]
    fn half_turns_are_recovered_from_the_motion(
        (n, dt, v0, controls) in positive_speed_case(),
        sides in prop::collection::vec(prop_oneof![Just(-1.0), Just(0.0), Just(1.0)], 12),
    ) {
        let controls: Vec<Control> = controls
            .iter()
            .zip(&sides)
            .map(|(u, &s)| if s == 0.0 { *u } else { Control::new(u.accel, s * PI / dt) })
            .collect();
        let m = model(n, dt);
        let tau = m.rollout(&controls, v0).unwrap();
        let recovered = m.invert(tau.poses(), v0).unwrap();
        for (k, (u, r)) in controls.iter().zip(&recovered).enumerate() {
            prop_assert!((u.accel - r.accel).abs() <= 1e-9 && (u.yaw_rate - r.yaw_rate).abs() <= 1e-9,
                "step {}: {:?} recovered as {:?}", k, u, r);
        }
    }

    /// On constant acceleration along a straight line, rolling the finite-difference controls out
    /// misses the first pose by exactly ¼·|a|·dt², while BM⁻¹ reproduces it.
    #[test]
    fn finite_differences_miss_what_the_exact_inverse_hits(
        n in 1usize..=12,
        dt in dt_strategy(),
        mag in 0.1..=A_MAX,
        braking in any::<bool>(),
        v_end in 0.0..=30.0f64,
    ) {
        let a = if braking { -mag } else { mag };
        // Start fast enough that the speed stays ≥ 0 over the horizon (x = v0·t + ½·a·t² holds).
        let v0 = if braking { v_end + mag * dt * n as f64 } else { v_end };
        let m = model(n, dt);
        let controls = vec![Control::new(a, 0.0); n];
        let tau = m.rollout(&controls, v0).unwrap();

        let fd = fd_inverse(tau.poses(), v0, dt);
        let fd_tau = m.rollout(&fd, v0).unwrap();
        let miss = (fd_tau.poses()[0].x - tau.poses()[0].x).abs();
        let predicted = 0.25 * mag * dt * dt;
        prop_assert!((miss - predicted).abs() <= 1e-9 * (1.0 + predicted),
            "FD misses pose 1 by {} (predicted {})", miss, predicted);
        prop_assert!(miss > 1e-5);

        let exact = m.invert(tau.poses(), v0).unwrap();
        let exact_tau = m.rollout(&exact, v0).unwrap();
        assert_poses_close(exact_tau.poses(), tau.poses(), 1e-9, "BM(BM⁻¹(τ))");
    }
}

/// The concrete case: a = 2 m/s² from rest over NAVSIM's grid. The poses are x_k = (k·dt)², the
/// FD inverse reads v_1 = 0.5 m/s and a_1 = 1 m/s², and its rollout lands at x_1 = 0.125 m instead
/// of 0.25 m; BM⁻¹ returns a = 2 at every step.
#[test]
fn finite_difference_counterexample() {
    let dt = 0.5;
    let m = model(8, dt);
    let tau: Vec<Pose> = (1..=8)
        .map(|k| Pose::new((k as f64 * dt).powi(2), 0.0, 0.0))
        .collect();
    let fd = fd_inverse(&tau, 0.0, dt);
    assert_eq!(fd[0], Control::new(1.0, 0.0));
    let fd_tau = m.rollout(&fd, 0.0).unwrap();
    assert!((fd_tau.poses()[0].x - 0.125).abs() < 1e-15);
    assert!(
        fd_tau
            .poses()
            .iter()
            .zip(&tau)
            .all(|(a, b)| (a.x - b.x).abs() > 0.1),
        "the FD rollout should miss every pose: {:?}",
        fd_tau.poses()
    );

    let exact = m.invert(&tau, 0.0).unwrap();
    for u in &exact {
        assert!((u.accel - 2.0).abs() < 1e-12 && u.yaw_rate == 0.0, "{u:?}");
    }
    assert_poses_close(
        m.rollout(&exact, 0.0).unwrap().poses(),
        &tau,
        1e-12,
        "exact",
    );
}

/// (steps, dt, v0, poses) for trajectories BM may or may not produce: random poses, noisy
/// rollouts, motion backwards, standing still, huge heading jumps.
fn arbitrary_case() -> impl Strategy<Value = (usize, f64, f64, Vec<Pose>)> {
    let n_dt_v0 = (1usize..=12, dt_strategy(), v0_strategy());
    let scale = (-3.0..3.0f64).prop_map(|e| 10f64.powf(e));
    let random = (n_dt_v0.clone(), scale.clone()).prop_flat_map(|((n, dt, v0), r)| {
        prop::collection::vec((-r..=r, -r..=r, -50.0..=50.0f64), n).prop_map(move |rows| {
            let poses = rows.iter().map(|&(x, y, h)| Pose::new(x, y, h)).collect();
            (n, dt, v0, poses)
        })
    });
    let noisy = (
        n_dt_v0.clone(),
        prop::collection::vec(boxed_control(), 12),
        (-4.0..0.0f64).prop_map(|e| 10f64.powf(e)),
        prop::collection::vec((normal(), normal(), normal()), 12),
    )
        .prop_map(|((n, dt, v0), u, sigma, noise)| {
            let mut poses = model(n, dt).rollout(&u[..n], v0).unwrap().into_parts().0;
            for (p, (ex, ey, eh)) in poses.iter_mut().zip(noise) {
                p.x += sigma * ex;
                p.y += sigma * ey;
                p.heading += sigma * eh;
            }
            (n, dt, v0, poses)
        });
    let backwards = (n_dt_v0.clone(), 0.0..=30.0f64, -4.0..=4.0f64).prop_map(
        |((n, dt, v0), speed, heading)| {
            let poses = (1..=n)
                .map(|k| Pose::new(-speed * k as f64 * dt, 0.0, heading))
                .collect();
            (n, dt, v0, poses)
        },
    );
    let stationary = (n_dt_v0.clone(), prop::collection::vec(-0.5..=0.5f64, 12)).prop_map(
        |((n, dt, v0), headings)| {
            let poses = headings[..n]
                .iter()
                .map(|&h| Pose::new(0.0, 0.0, h))
                .collect();
            (n, dt, v0, poses)
        },
    );
    let jumps = (
        n_dt_v0.clone(),
        prop::collection::vec(boxed_control(), 12),
        prop::collection::vec(-1e3..=1e3f64, 12),
    )
        .prop_map(|((n, dt, v0), u, headings)| {
            let mut poses = model(n, dt).rollout(&u[..n], v0).unwrap().into_parts().0;
            for (p, h) in poses.iter_mut().zip(headings) {
                p.heading = h;
            }
            (n, dt, v0, poses)
        });
    let half_turns = (
        n_dt_v0.clone(),
        prop::collection::vec((-20.0..=20.0f64, -20.0..=20.0f64, -3i32..=3), 12),
    )
        .prop_map(|((n, dt, v0), rows)| {
            // Headings at whole multiples of π: every step turns by 0 or exactly a half turn
            // modulo 2π, in either direction, with any motion.
            let poses = rows[..n]
                .iter()
                .scan(0.0, |h, &(x, y, k)| {
                    *h += f64::from(k) * PI;
                    Some(Pose::new(x, y, *h))
                })
                .collect();
            (n, dt, v0, poses)
        });
    let stopping_half_turns = (
        n_dt_v0.clone(),
        prop::collection::vec(boxed_control(), 12),
        prop::collection::vec(any::<bool>(), 12),
    )
        .prop_map(|((n, dt, v0), u, flips)| {
            let u: Vec<Control> = u
                .iter()
                .zip(flips)
                .map(|(c, f)| {
                    if f {
                        Control::new(c.accel, -PI / dt)
                    } else {
                        *c
                    }
                })
                .collect();
            (
                n,
                dt,
                v0,
                model(n, dt).rollout(&u[..n], v0).unwrap().into_parts().0,
            )
        });
    prop_oneof![
        1 => half_turns,
        1 => stopping_half_turns,
        2 => random,
        2 => noisy,
        1 => backwards,
        1 => stationary,
        1 => jumps,
        1 => Just((8, 0.5, 0.0, vec![Pose::default(); 8])),
    ]
}
