//! BM⁻¹ is defined and finite where finite differences are fragile (v0 = 0, standing still,
//! noise), and position noise moves the recovered speeds by no more than the documented bound.
mod common;

use common::*;
use proptest::prelude::*;
use toad_kin::{Control, Pose};

/// The bound of `KinematicModel`'s documentation on the speed change that position noise δ_j
/// (δ_0 = 0: the origin is exact) causes at step k: 2·Σ_{j≤k} (|δ_j| + |δ_{j−1}|)/dt.
///
/// Derivation, from the solver: the mid-step speed m_k = ⟨Δp_k, h_k⟩/dt moves by
/// ⟨δ_k − δ_{k−1}, h_k⟩/dt, at most (|δ_k| + |δ_{k−1}|)/dt since h_k is a unit vector (headings are
/// not perturbed); v_k = max(2·m_k − v_{k−1}, 0) and max(·, 0) is 1-Lipschitz, so
/// |Δv_k| ≤ 2·|Δm_k| + |Δv_{k−1}|, and by induction |Δv_k| ≤ 2·Σ_{j≤k} |Δm_j|.
fn noise_bound(noise: &[(f64, f64)], dt: f64) -> Vec<f64> {
    let mut prev = 0.0;
    let mut sum = 0.0;
    noise
        .iter()
        .map(|&(dx, dy)| {
            let d = dx.hypot(dy);
            sum += d + prev;
            prev = d;
            2.0 * sum / dt
        })
        .collect()
}

/// Speeds of the controls BM⁻¹ returns (their cumulative sums never go below zero).
fn recovered_speeds(controls: &[Control], v0: f64, dt: f64) -> Vec<f64> {
    speeds_of(controls, v0, dt)
}

#[test]
fn standing_still_at_the_origin_gives_exactly_zero_controls() {
    for (n, dt) in [(1, 0.5), (8, 0.5), (12, 0.05), (5, 1.0), (40, 0.1)] {
        let u = model(n, dt).invert(&vec![Pose::default(); n], 0.0).unwrap();
        assert!(
            u.iter().all(|c| c.accel == 0.0 && c.yaw_rate == 0.0),
            "{u:?}"
        );
    }
}

/// Stopping dead from v0: m_1 = 0, so v_1 = max(0 − v0, 0) = 0 and a_1 = −v0/dt; then nothing.
#[test]
fn standing_still_from_a_moving_start_brakes_in_one_step() {
    let u = model(8, 0.5).invert(&[Pose::default(); 8], 3.0).unwrap();
    assert_eq!(u[0], Control::new(-6.0, 0.0));
    assert!(u[1..].iter().all(|c| *c == Control::default()), "{u:?}");
}

/// The bound above is attained: at constant speed 10 m/s (dt = 0.5) a single pose pulled back by
/// ε along the path changes v_1 by −2ε/dt and v_2 by +4ε/dt, twice the 2·Σ|δ|/dt = 2ε/dt the
/// documentation used to claim.
#[test]
fn noise_bound_is_sharp() {
    let (v, dt, eps) = (10.0, 0.5, 0.01);
    let m = model(2, dt);
    let mut poses = vec![Pose::new(5.0, 0.0, 0.0), Pose::new(10.0, 0.0, 0.0)];
    poses[0].x -= eps;
    let speeds = recovered_speeds(&m.invert(&poses, v).unwrap(), v, dt);
    assert!(
        (speeds[0] - (v - 2.0 * eps / dt)).abs() < 1e-12,
        "{speeds:?}"
    );
    assert!(
        (speeds[1] - (v + 4.0 * eps / dt)).abs() < 1e-12,
        "{speeds:?}"
    );
    let bound = noise_bound(&[(-eps, 0.0), (0.0, 0.0)], dt);
    assert!((bound[1] - 4.0 * eps / dt).abs() < 1e-12);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(4096)))]

    /// At v0 = 0 the inverse of any finite trajectory of moderate size is finite, with speeds ≥ 0
    /// and |ω·dt| ≤ π.
    #[test]
    fn inverse_is_finite_from_rest(
        n in 1usize..=12,
        dt in dt_strategy(),
        rows in prop::collection::vec((-1e4..1e4f64, -1e4..1e4f64, -1e3..1e3f64), 12),
    ) {
        let poses: Vec<Pose> = rows[..n].iter().map(|&(x, y, h)| Pose::new(x, y, h)).collect();
        let u = model(n, dt).invert(&poses, 0.0).unwrap();
        prop_assert!(u.iter().all(Control::is_finite), "{:?}", u);
        prop_assert!(u.iter().all(|c| (c.yaw_rate * dt).abs() <= std::f64::consts::PI * (1.0 + 1e-15)));
        let mut c = 0.0;
        for w in &u {
            c += w.accel * dt;
            prop_assert!(c >= -1e-9 * (1.0 + 1e4 / dt));
        }
    }

    /// Standing still with 1 cm position noise and 0.01 rad heading noise, from rest: finite, and
    /// every recovered speed is within the noise bound of 0.
    #[test]
    fn noisy_standstill(
        n in 1usize..=12,
        dt in dt_strategy(),
        noise in prop::collection::vec((normal(), normal(), normal()), 12),
    ) {
        let noise: Vec<(f64, f64, f64)> =
            noise[..n].iter().map(|&(a, b, c)| (0.01 * a, 0.01 * b, 0.01 * c)).collect();
        let poses: Vec<Pose> = noise.iter().map(|&(x, y, h)| Pose::new(x, y, h)).collect();
        let u = model(n, dt).invert(&poses, 0.0).unwrap();
        prop_assert!(u.iter().all(Control::is_finite), "{:?}", u);
        let xy: Vec<(f64, f64)> = noise.iter().map(|&(x, y, _)| (x, y)).collect();
        // The clean trajectory has Δp = 0, so heading noise cannot add anything here:
        // |⟨Δp_k, h⟩| ≤ |Δp_k| ≤ |δ_k| + |δ_{k−1}| whatever h is.
        let bound = noise_bound(&xy, dt);
        for (k, (v, b)) in recovered_speeds(&u, 0.0, dt).iter().zip(&bound).enumerate() {
            prop_assert!(*v >= 0.0 && *v <= b + 1e-12, "step {}: speed {} > bound {}", k, v, b);
        }
    }

    /// A moving rollout with position noise of size σ (10 µm to 1 m): finite, and each recovered
    /// speed moves from the clean one by at most 2·Σ_{j≤k}(|δ_j| + |δ_{j−1}|)/dt. Adding heading
    /// noise as well still gives finite controls.
    #[test]
    fn noisy_motion_stays_within_the_bound(
        n in 1usize..=12,
        dt in dt_strategy(),
        v0 in v0_strategy(),
        controls in prop::collection::vec(boxed_control(), 12),
        sigma in (-5.0..0.0f64).prop_map(|e| 10f64.powf(e)),
        noise in prop::collection::vec((normal(), normal(), normal()), 12),
    ) {
        let m = model(n, dt);
        let clean = m.rollout(&controls[..n], v0).unwrap().into_parts().0;
        let clean_speeds = recovered_speeds(&m.invert(&clean, v0).unwrap(), v0, dt);
        let delta: Vec<(f64, f64)> = noise[..n].iter().map(|&(a, b, _)| (sigma * a, sigma * b)).collect();
        let noisy: Vec<Pose> = clean
            .iter()
            .zip(&delta)
            .map(|(p, &(dx, dy))| Pose::new(p.x + dx, p.y + dy, p.heading))
            .collect();
        let u = m.invert(&noisy, v0).unwrap();
        prop_assert!(u.iter().all(Control::is_finite));
        let speeds = recovered_speeds(&u, v0, dt);
        let bound = noise_bound(&delta, dt);
        let tol = 1e-10 * (1.0 + pose_scale(&noisy) / dt);
        for k in 0..n {
            let err = (speeds[k] - clean_speeds[k]).abs();
            prop_assert!(err <= bound[k] + tol,
                "step {}: speed error {} > bound {} (σ = {})", k, err, bound[k], sigma);
        }

        let jittered: Vec<Pose> = noisy
            .iter()
            .zip(&noise)
            .map(|(p, &(_, _, dh))| Pose::new(p.x, p.y, p.heading + sigma * dh))
            .collect();
        prop_assert!(m.invert(&jittered, v0).unwrap().iter().all(Control::is_finite));
    }
}
