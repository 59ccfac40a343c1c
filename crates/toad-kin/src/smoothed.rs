//! A regularised BM⁻¹ for trajectories BM cannot produce exactly (noisy network outputs,
//! vocabulary centroids): the speeds are fitted by least squares with a jerk penalty instead of
//! solved exactly, which damps the alternating speed mode the midpoint rule cannot observe.

use crate::{Control, KinError, KinematicModel, Pose, model::check_speed, wrap_angle};

/// Largest horizon the solver handles without allocating.
const MAX_STACK_STEPS: usize = 32;

impl KinematicModel {
    /// BM⁻¹ with a jerk penalty of weight `jerk_weight` (ρ ≥ 0, dimensionless).
    ///
    /// Yaw rates are the exact inverse's, ω_k = wrap(θ_k − θ_{k−1})/dt. The end-of-step speeds
    /// v_1..v_n minimise
    ///
    /// ```text
    /// Σ_k (m_k − ½(v_{k−1} + v_k))²  +  ρ · Σ_k (v_k − 2·v_{k−1} + v_{k−2})²
    /// ```
    ///
    /// with m_k the displacement projected on the mid-step heading (as in the exact inverse),
    /// v_0 = `v0` and v_{−1} = v0 − a_last·dt (the last executed acceleration `last_accel`), so
    /// the second differences are (a_k − a_{k−1})·dt. At ρ = 0 the minimiser is the exact
    /// inverse's; larger ρ trades fidelity to the poses for smoother accelerations. Speeds are
    /// then kept ≥ 0 and a_k = (v_k − v_{k−1})/dt.
    pub fn invert_smoothed_into(
        &self,
        poses: &[Pose],
        v0: f64,
        last_accel: f64,
        jerk_weight: f64,
        controls: &mut [Control],
    ) -> Result<(), KinError> {
        let n = check_inputs(self, poses, v0, last_accel, jerk_weight, controls)?;
        let mut stack = [0.0_f64; MAX_STACK_STEPS * (MAX_STACK_STEPS + 2)];
        let mut heap = Vec::new();
        let scratch: &mut [f64] = if n <= MAX_STACK_STEPS {
            &mut stack[..n * (n + 2)]
        } else {
            heap.resize(n * (n + 2), 0.0);
            &mut heap
        };
        let (normal, rest) = scratch.split_at_mut(n * n);
        normal_matrix_into(normal, n, jerk_weight);
        // H depends only on ρ and n (see `cholesky_factor`), so a failed factorisation is the
        // weight's fault: it only happens when ρ is so large that H overflows.
        if !cholesky_factor(normal, n) {
            return Err(KinError::InvalidJerkWeight { value: jerk_weight });
        }
        let (rhs, mids) = rest.split_at_mut(n);
        solve_speeds(
            self,
            normal,
            poses,
            v0,
            last_accel,
            jerk_weight,
            controls,
            rhs,
            mids,
        );
        Ok(())
    }
}

/// BM⁻¹ with a jerk penalty whose normal matrix is factorised once: H depends only on the
/// horizon's steps and ρ, so a search that inverts many proposals factorises it once per (n, ρ),
/// and each proposal then costs its right-hand side and two triangular solves. Results are
/// bit-identical to [`KinematicModel::invert_smoothed_into`]'s.
///
/// ```
/// use toad_kin::{Horizon, KinematicModel, Pose, Control, SmoothedInverse};
///
/// let model = KinematicModel::new(Horizon::NAVSIM);
/// let poses: Vec<Pose> = (1..=8).map(|k| Pose::new(5.0 * k as f64, 0.0, 0.0)).collect();
/// let mut inverse = SmoothedInverse::new();
/// inverse.prepare(&model, 1.0)?; // once per (horizon, ρ); later calls with the same are free
/// let mut controls = vec![Control::default(); 8];
/// inverse.invert_into(&model, &poses, 10.0, 0.0, &mut controls)?;
/// let mut direct = vec![Control::default(); 8];
/// model.invert_smoothed_into(&poses, 10.0, 0.0, 1.0, &mut direct)?;
/// assert_eq!(controls, direct);
/// # Ok::<(), toad_kin::KinError>(())
/// ```
#[derive(Debug, Clone, Default)]
pub struct SmoothedInverse {
    steps: usize,
    jerk_weight: f64,
    /// The Cholesky factor of H (its lower triangle, row-major n × n); empty until prepared.
    factor: Vec<f64>,
    /// Right-hand side and mid-step speeds of the trajectory being inverted.
    scratch: Vec<f64>,
}

impl SmoothedInverse {
    /// An inverse with no factor yet (call [`SmoothedInverse::prepare`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// Factorises H for `model`'s horizon and `jerk_weight` (ρ ≥ 0), unless it already holds
    /// that factor; the buffers are reused across calls.
    pub fn prepare(&mut self, model: &KinematicModel, jerk_weight: f64) -> Result<(), KinError> {
        if !(jerk_weight.is_finite() && jerk_weight >= 0.0) {
            self.factor.clear();
            return Err(KinError::InvalidJerkWeight { value: jerk_weight });
        }
        let n = model.horizon().steps();
        if !self.factor.is_empty()
            && self.steps == n
            && self.jerk_weight.to_bits() == jerk_weight.to_bits()
        {
            return Ok(());
        }
        self.factor.clear();
        self.factor.resize(n * n, 0.0);
        self.scratch.resize(2 * n, 0.0);
        normal_matrix_into(&mut self.factor, n, jerk_weight);
        if !cholesky_factor(&mut self.factor, n) {
            self.factor.clear();
            return Err(KinError::InvalidJerkWeight { value: jerk_weight });
        }
        self.steps = n;
        self.jerk_weight = jerk_weight;
        Ok(())
    }

    /// BM⁻¹(`poses`, `v0`) with the prepared weight, as
    /// [`KinematicModel::invert_smoothed_into`] gives it. `model` must have the horizon the
    /// factor was prepared for ([`KinError::LengthMismatch`] otherwise, or when unprepared).
    pub fn invert_into(
        &mut self,
        model: &KinematicModel,
        poses: &[Pose],
        v0: f64,
        last_accel: f64,
        controls: &mut [Control],
    ) -> Result<(), KinError> {
        let n = model.horizon().steps();
        if self.factor.is_empty() || self.steps != n {
            return Err(KinError::LengthMismatch {
                what: "smoothed inverse's prepared horizon",
                expected: n,
                got: if self.factor.is_empty() {
                    0
                } else {
                    self.steps
                },
            });
        }
        check_inputs(model, poses, v0, last_accel, self.jerk_weight, controls)?;
        let (rhs, mids) = self.scratch.split_at_mut(n);
        solve_speeds(
            model,
            &self.factor,
            poses,
            v0,
            last_accel,
            self.jerk_weight,
            controls,
            rhs,
            mids,
        );
        Ok(())
    }
}

/// The input checks of the smoothed inverse; the horizon's step count when they pass.
fn check_inputs(
    model: &KinematicModel,
    poses: &[Pose],
    v0: f64,
    last_accel: f64,
    jerk_weight: f64,
    controls: &[Control],
) -> Result<usize, KinError> {
    check_speed(v0)?;
    let n = model.horizon().steps();
    if poses.len() != n || controls.len() != n {
        return Err(KinError::LengthMismatch {
            what: if poses.len() != n {
                "poses"
            } else {
                "controls"
            },
            expected: n,
            got: if poses.len() != n {
                poses.len()
            } else {
                controls.len()
            },
        });
    }
    if let Some((index, p)) = poses.iter().enumerate().find(|(_, p)| !p.is_finite()) {
        let value = [p.x, p.y, p.heading]
            .into_iter()
            .find(|v| !v.is_finite())
            .unwrap_or(f64::NAN);
        return Err(KinError::NonFinite {
            what: "pose",
            index,
            value,
        });
    }
    if !last_accel.is_finite() {
        return Err(KinError::NonFinite {
            what: "last acceleration",
            index: 0,
            value: last_accel,
        });
    }
    if !(jerk_weight.is_finite() && jerk_weight >= 0.0) {
        return Err(KinError::InvalidJerkWeight { value: jerk_weight });
    }
    Ok(n)
}

/// The rows of the quadratic: for step k, the fidelity row ½v_{k−1} + ½v_k ≈ m_k (weight 1) and
/// the jerk row v_k − 2·v_{k−1} + v_{k−2} ≈ 0 (weight ρ), as (index, coefficient) pairs over the
/// unknowns v_1..v_n (`usize::MAX` marks an unused slot), with the known v_0 = `v0` and
/// v_{−1} = `v_before` moved into the targets.
fn rows(k: usize, v0: f64, v_before: f64) -> StepRows {
    let mut fidelity = [(k, 0.5), (usize::MAX, 0.0)];
    let mut known = 0.0;
    if k == 0 {
        known += 0.5 * v0;
    } else {
        fidelity[1] = (k - 1, 0.5);
    }
    let fidelity_known = known;
    let mut jerk = [(k, 1.0), (usize::MAX, 0.0), (usize::MAX, 0.0)];
    let mut known = 0.0;
    match k {
        0 => known += -2.0 * v0 + v_before,
        1 => {
            jerk[1] = (0, -2.0);
            known += v0;
        }
        _ => {
            jerk[1] = (k - 1, -2.0);
            jerk[2] = (k - 2, 1.0);
        }
    }
    StepRows {
        fidelity,
        fidelity_known,
        jerk,
        jerk_known: known,
    }
}

/// Step k's two rows of the quadratic and the known parts of their targets (see [`rows`]).
struct StepRows {
    fidelity: [(usize, f64); 2],
    fidelity_known: f64,
    jerk: [(usize, f64); 3],
    jerk_known: f64,
}

/// H of the quadratic, accumulated row by row in the same order as its right-hand side.
fn normal_matrix_into(normal: &mut [f64], n: usize, jerk_weight: f64) {
    normal.fill(0.0);
    for k in 0..n {
        // The known speeds only move the targets, not H.
        let r = rows(k, 0.0, 0.0);
        accumulate_normal(normal, n, &r.fidelity, 1.0);
        accumulate_normal(normal, n, &r.jerk, jerk_weight);
    }
}

/// The speeds from the factor of H and the trajectory's right-hand side, then the controls:
/// yaw rates from the exact inverse, a_k = (v_k − v_{k−1})/dt with speeds kept ≥ 0.
#[allow(clippy::too_many_arguments)] // one private kernel, called from two places
fn solve_speeds(
    model: &KinematicModel,
    factor: &[f64],
    poses: &[Pose],
    v0: f64,
    last_accel: f64,
    jerk_weight: f64,
    controls: &mut [Control],
    rhs: &mut [f64],
    mids: &mut [f64],
) {
    let n = rhs.len();
    // The exact inverse gives the yaw rates; the speeds are recomputed below.
    model.invert_trusted(poses, v0, controls);
    let dt = model.horizon().dt();
    mid_speeds(poses, dt, mids);
    rhs.fill(0.0);
    let v_before = v0 - last_accel * dt;
    for (k, &mid) in mids.iter().enumerate() {
        let r = rows(k, v0, v_before);
        accumulate_rhs(rhs, &r.fidelity, mid - r.fidelity_known, 1.0);
        accumulate_rhs(rhs, &r.jerk, -r.jerk_known, jerk_weight);
    }
    cholesky_substitute(factor, rhs, n);
    let inv_dt = 1.0 / dt;
    let mut v_prev = v0;
    for (c, &v) in controls.iter_mut().zip(rhs.iter()) {
        let v = v.max(0.0);
        c.accel = (v - v_prev) * inv_dt;
        v_prev = v;
    }
}

/// m_k: each step's displacement projected on its mid-step heading, per second.
fn mid_speeds(poses: &[Pose], dt: f64, out: &mut [f64]) {
    let mut prev = Pose::default();
    let mut heading = 0.0_f64;
    for (m, p) in out.iter_mut().zip(poses) {
        let turn = wrap_angle(p.heading - prev.heading);
        let mid = heading + 0.5 * turn;
        *m = ((p.x - prev.x) * mid.cos() + (p.y - prev.y) * mid.sin()) / dt;
        heading += turn;
        prev = *p;
    }
}

/// Adds weight·(row·v)² 's part of the normal matrix (row: (index, coefficient) pairs,
/// `usize::MAX` marking unused slots).
fn accumulate_normal(normal: &mut [f64], n: usize, row: &[(usize, f64)], weight: f64) {
    for &(i, a) in row.iter().filter(|(i, _)| *i != usize::MAX) {
        for &(j, b) in row.iter().filter(|(j, _)| *j != usize::MAX) {
            normal[i * n + j] += weight * a * b;
        }
    }
}

/// Adds weight·(row·v − target)²'s part of the right-hand side.
fn accumulate_rhs(rhs: &mut [f64], row: &[(usize, f64)], target: f64, weight: f64) {
    for &(i, a) in row.iter().filter(|(i, _)| *i != usize::MAX) {
        rhs[i] += weight * a * target;
    }
}

/// Solves H x = g in place (x overwrites g): [`cholesky_factor`] then [`cholesky_substitute`];
/// false when the factorisation fails, with `g` untouched. What the tests compare with the
/// earlier solver.
#[cfg(test)]
fn cholesky_solve(h: &mut [f64], g: &mut [f64], n: usize) -> bool {
    if !cholesky_factor(h, n) {
        return false;
    }
    cholesky_substitute(h, g, n);
    true
}

/// The Cholesky factor L of symmetric positive definite H in place (its lower triangle;
/// H = L·Lᵀ); false when a pivot is not positive (or NaN).
///
/// Near-singular rule: none is needed. H = AᵀA + ρ·RᵀR, where A (the fidelity rows) and R (the
/// jerk rows, with v_0 and v_{−1} known) are both lower triangular with nonzero diagonals, so H
/// is positive definite for every ρ ≥ 0 with a condition number bounded independently of ρ
/// (below 10⁴ at n = 8, tested against nalgebra's SVD). Its pivots therefore stay far from zero;
/// only an overflowing ρ (≳ 10³⁰⁶, H = ∞) makes one fail, and the caller reports that as a bad
/// weight. The arithmetic is the earlier solver's operation for operation (that one floored the
/// pivot at `f64::MIN_POSITIVE`, which never triggered), so the results are bit-identical; it is
/// kept hand-written because it beats nalgebra's fixed-size Cholesky at this size
/// (benches/spd_solve.rs).
fn cholesky_factor(h: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = h[j * n + j];
        for k in 0..j {
            d -= h[j * n + k] * h[j * n + k];
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        h[j * n + j] = d;
        for i in j + 1..n {
            let mut s = h[i * n + j];
            for k in 0..j {
                s -= h[i * n + k] * h[j * n + k];
            }
            h[i * n + j] = s / d;
        }
    }
    true
}

/// Solves L·Lᵀ x = g in place with the factor `l` of [`cholesky_factor`].
fn cholesky_substitute(l: &[f64], g: &mut [f64], n: usize) {
    for i in 0..n {
        let mut s = g[i];
        for k in 0..i {
            s -= l[i * n + k] * g[k];
        }
        g[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = g[i];
        for k in i + 1..n {
            s -= l[k * n + i] * g[k];
        }
        g[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
#[path = "../tests/support/cholesky_reference.rs"]
mod cholesky_reference;

#[cfg(test)]
#[path = "../tests/support/smoothed_reference.rs"]
mod smoothed_reference;

#[cfg(test)]
mod tests {
    use super::{
        SmoothedInverse, cholesky_reference as reference, cholesky_solve, smoothed_reference,
    };
    use crate::{Control, Horizon, KinError, KinematicModel, Pose};

    const RHOS: [f64; 8] = [0.0, 1e-4, 0.1, 1.0, 10.0, 1e4, 1e9, 1e300];

    #[test]
    fn normal_matrix_condition_is_bounded_for_every_weight() {
        for n in [1, 2, 4, 8, 16] {
            for rho in RHOS {
                let h = reference::normal_matrix(n, rho);
                let s = nalgebra::DMatrix::from_row_slice(n, n, &h).singular_values();
                let kappa = s.max() / s.min();
                let bound = if n <= 8 { 1e4 } else { 1e6 };
                assert!(kappa < bound, "n {n}, ρ {rho:e}: κ = {kappa:e}");
            }
        }
    }

    #[test]
    fn solver_is_bit_identical_to_the_earlier_one() {
        let mut next = lcg(11);
        for n in 1..=32 {
            for rho in RHOS {
                let h = reference::normal_matrix(n, rho);
                let g: Vec<f64> = (0..n).map(|_| 20.0 * next()).collect();
                let (mut h_new, mut g_new) = (h.clone(), g.clone());
                let (mut h_old, mut g_old) = (h, g);
                assert!(cholesky_solve(&mut h_new, &mut g_new, n));
                reference::cholesky_solve(&mut h_old, &mut g_old, n);
                for (a, b) in g_new.iter().zip(&g_old) {
                    assert_eq!(a.to_bits(), b.to_bits(), "n {n}, ρ {rho:e}");
                }
            }
        }
        // An overflowing weight: H holds ∞, a pivot is NaN, the solve refuses.
        let mut h = reference::normal_matrix(8, f64::MAX);
        assert!(!cholesky_solve(&mut h, &mut [1.0; 8], 8));
    }

    #[test]
    fn an_overflowing_weight_is_a_typed_error() {
        let model = KinematicModel::new(Horizon::NAVSIM);
        let poses: Vec<Pose> = (1..=8).map(|k| Pose::new(k as f64, 0.0, 0.0)).collect();
        let mut u = vec![Control::default(); 8];
        assert!(matches!(
            model.invert_smoothed_into(&poses, 2.0, 0.0, f64::MAX, &mut u),
            Err(KinError::InvalidJerkWeight { .. })
        ));
        model
            .invert_smoothed_into(&poses, 2.0, 0.0, 1e300, &mut u)
            .unwrap();
        assert!(u.iter().all(Control::is_finite));
    }

    #[test]
    fn the_factorised_inverse_is_bit_identical_to_the_earlier_one() {
        let mut next = lcg(5);
        let mut prepared = SmoothedInverse::new();
        for steps in [1, 2, 8, 16, 40] {
            let model = KinematicModel::new(Horizon::new(steps, 0.5).unwrap());
            for rho in [0.0, 0.3, 1.0, 1e4] {
                prepared.prepare(&model, rho).unwrap();
                for case in 0..50 {
                    let v0 = 10.0 * (next() + 1.0);
                    let last = 2.0 * next();
                    let u: Vec<Control> = (0..steps)
                        .map(|_| Control::new(2.0 * next(), 0.3 * next()))
                        .collect();
                    let mut poses = model.rollout(&u, v0).unwrap().into_parts().0;
                    for p in &mut poses {
                        p.x += 0.1 * next();
                        p.y += 0.1 * next();
                        p.heading += 0.01 * next();
                    }
                    let mut old = vec![Control::default(); steps];
                    smoothed_reference::invert_smoothed_into(
                        &model, &poses, v0, last, rho, &mut old,
                    )
                    .unwrap();
                    let mut direct = vec![Control::default(); steps];
                    model
                        .invert_smoothed_into(&poses, v0, last, rho, &mut direct)
                        .unwrap();
                    let mut factored = vec![Control::default(); steps];
                    prepared
                        .invert_into(&model, &poses, v0, last, &mut factored)
                        .unwrap();
                    for ((a, b), c) in old.iter().zip(&direct).zip(&factored) {
                        for (x, y) in [
                            (a.accel, b.accel),
                            (a.accel, c.accel),
                            (a.yaw_rate, c.yaw_rate),
                        ] {
                            assert_eq!(x.to_bits(), y.to_bits(), "n {steps}, ρ {rho}, case {case}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_factor_serves_only_its_horizon_and_refuses_bad_weights() {
        let mut inverse = SmoothedInverse::new();
        let navsim = KinematicModel::new(Horizon::NAVSIM);
        let poses: Vec<Pose> = (1..=8).map(|k| Pose::new(k as f64, 0.0, 0.0)).collect();
        let mut u = vec![Control::default(); 8];
        // Unprepared, then prepared for another horizon: typed errors, never a wrong answer.
        assert!(matches!(
            inverse.invert_into(&navsim, &poses, 2.0, 0.0, &mut u),
            Err(KinError::LengthMismatch { got: 0, .. })
        ));
        let longer = KinematicModel::new(Horizon::new(10, 0.5).unwrap());
        inverse.prepare(&longer, 1.0).unwrap();
        assert!(matches!(
            inverse.invert_into(&navsim, &poses, 2.0, 0.0, &mut u),
            Err(KinError::LengthMismatch {
                expected: 8,
                got: 10,
                ..
            })
        ));
        for bad in [f64::NAN, -1.0, f64::INFINITY, f64::MAX] {
            assert!(
                matches!(
                    inverse.prepare(&navsim, bad),
                    Err(KinError::InvalidJerkWeight { .. })
                ),
                "{bad}"
            );
        }
        // A failed prepare leaves no factor behind.
        assert!(
            inverse
                .invert_into(&navsim, &poses, 2.0, 0.0, &mut u)
                .is_err()
        );
        inverse.prepare(&navsim, 1.0).unwrap();
        inverse
            .invert_into(&navsim, &poses, 2.0, 0.0, &mut u)
            .unwrap();
        assert!(u.iter().all(Control::is_finite));
    }

    /// A seeded stream of uniform numbers in [−1, 1).
    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        move || rng.random_range(-1.0..1.0)
    }

    fn jerk_energy(u: &[Control], last_accel: f64) -> f64 {
        let mut prev = last_accel;
        u.iter()
            .map(|c| {
                let d = c.accel - prev;
                prev = c.accel;
                d * d
            })
            .sum()
    }

    #[test]
    fn zero_weight_is_the_exact_inverse_and_a_positive_weight_lowers_the_jerk() {
        let mut next = lcg(7);
        let model = KinematicModel::new(Horizon::NAVSIM);
        for case in 0..500 {
            let v0 = 4.0 + 10.0 * (next() + 1.0);
            let u: Vec<Control> = (0..8)
                .map(|_| Control::new(1.5 * next(), 0.3 * next()))
                .collect();
            let mut poses = model.rollout(&u, v0).unwrap().into_parts().0;
            let noise = if case % 2 == 0 { 0.0 } else { 0.05 };
            for p in &mut poses {
                p.x += noise * next();
                p.y += noise * next();
            }
            let exact = model.invert(&poses, v0).unwrap();
            let mut smooth = vec![Control::default(); 8];
            model
                .invert_smoothed_into(&poses, v0, 0.3, 0.0, &mut smooth)
                .unwrap();
            for (a, b) in exact.iter().zip(&smooth) {
                assert!(
                    (a.accel - b.accel).abs() < 1e-8,
                    "case {case}: {} vs {}",
                    a.accel,
                    b.accel
                );
                assert_eq!(a.yaw_rate.to_bits(), b.yaw_rate.to_bits());
            }
            model
                .invert_smoothed_into(&poses, v0, 0.3, 1.0, &mut smooth)
                .unwrap();
            assert!(smooth.iter().all(Control::is_finite));
            // The exact speeds are feasible for the penalised problem, so the optimum's jerk
            // term cannot exceed theirs (no clamping happens at these speeds).
            assert!(
                jerk_energy(&smooth, 0.3) <= jerk_energy(&exact, 0.3) + 1e-9,
                "case {case}"
            );
        }
    }

    #[test]
    fn noisy_standstill_and_bad_input() {
        let mut next = lcg(3);
        let model = KinematicModel::new(Horizon::NAVSIM);
        let poses: Vec<Pose> = (0..8)
            .map(|_| Pose::new(0.01 * next(), 0.01 * next(), 0.001 * next()))
            .collect();
        let mut u = vec![Control::default(); 8];
        model
            .invert_smoothed_into(&poses, 0.0, 0.0, 5.0, &mut u)
            .unwrap();
        assert!(u.iter().all(|c| c.is_finite() && c.accel.abs() < 1.0));
        assert!(matches!(
            model.invert_smoothed_into(&poses, 0.0, 0.0, -1.0, &mut u),
            Err(KinError::InvalidJerkWeight { .. })
        ));
        assert!(matches!(
            model.invert_smoothed_into(&poses[..7], 0.0, 0.0, 1.0, &mut u),
            Err(KinError::LengthMismatch { what: "poses", .. })
        ));
        let mut bad = poses.clone();
        bad[2].y = f64::NAN;
        assert!(matches!(
            model.invert_smoothed_into(&bad, 0.0, 0.0, 1.0, &mut u),
            Err(KinError::NonFinite {
                what: "pose",
                index: 2,
                ..
            })
        ));
        assert!(matches!(
            model.invert_smoothed_into(&poses, 0.0, f64::INFINITY, 1.0, &mut u),
            Err(KinError::NonFinite {
                what: "last acceleration",
                ..
            })
        ));
    }
}
