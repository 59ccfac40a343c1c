//! The smoothed inverse as it was before its normal matrix was factorised once per (n, ρ)
//! (toad-kin 0.1, `smoothed.rs`: H, its right-hand side and the Cholesky solve built together for
//! every trajectory), kept verbatim as the reference the factorised path is tested against,
//! except that its Cholesky solve is `cholesky_reference.rs`'s (bit-identical to the one it had
//! for every weight that does not overflow H, which the solver's own test checks). Included with
//! `#[path]` by the crate's unit tests, beside `cholesky_reference`.

use crate::{Control, KinError, KinematicModel, Pose, model::check_speed, wrap_angle};

/// Largest horizon the solver handles without allocating.
const MAX_STACK_STEPS: usize = 32;

/// The earlier `KinematicModel::invert_smoothed_into`.
pub fn invert_smoothed_into(
    model: &KinematicModel,
    poses: &[Pose],
    v0: f64,
    last_accel: f64,
    jerk_weight: f64,
    controls: &mut [Control],
) -> Result<(), KinError> {
    check_speed(v0)?;
    let h = model.horizon();
    let n = h.steps();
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
    // The exact inverse gives the yaw rates and, through its speeds, the projected
    // mid-step speeds m_k = ½(v_{k−1} + v_k) before the clamp; recompute them directly.
    model.invert_trusted(poses, v0, controls);
    let dt = h.dt();
    let mut stack = [0.0_f64; MAX_STACK_STEPS * (MAX_STACK_STEPS + 2)];
    let mut heap = Vec::new();
    let scratch: &mut [f64] = if n <= MAX_STACK_STEPS {
        &mut stack[..n * (n + 2)]
    } else {
        heap.resize(n * (n + 2), 0.0);
        &mut heap
    };
    let (normal, rest) = scratch.split_at_mut(n * n);
    let (rhs, mids) = rest.split_at_mut(n);
    mid_speeds(poses, dt, mids);

    // Normal equations H v = g of the quadratic above, H pentadiagonal and positive definite.
    normal.fill(0.0);
    rhs.fill(0.0);
    let v_before = v0 - last_accel * dt;
    for (k, &mid) in mids.iter().enumerate() {
        // Fidelity: ½v_{k−1} + ½v_k ≈ m_k (v_{−1+1} = v0 is known).
        let mut row = [(k, 0.5), (usize::MAX, 0.0)];
        let mut known = 0.0;
        if k == 0 {
            known += 0.5 * v0;
        } else {
            row[1] = (k - 1, 0.5);
        }
        accumulate(normal, rhs, n, &row, mid - known, 1.0);
        // Jerk: v_k − 2·v_{k−1} + v_{k−2} ≈ 0.
        let mut row = [(k, 1.0), (usize::MAX, 0.0), (usize::MAX, 0.0)];
        let mut known = 0.0;
        match k {
            0 => known += -2.0 * v0 + v_before,
            1 => {
                row[1] = (0, -2.0);
                known += v0;
            }
            _ => {
                row[1] = (k - 1, -2.0);
                row[2] = (k - 2, 1.0);
            }
        }
        accumulate(normal, rhs, n, &row, -known, jerk_weight);
    }
    super::cholesky_reference::cholesky_solve(normal, rhs, n);
    let inv_dt = 1.0 / dt;
    let mut v_prev = v0;
    for (c, &v) in controls.iter_mut().zip(rhs.iter()) {
        let v = v.max(0.0);
        c.accel = (v - v_prev) * inv_dt;
        v_prev = v;
    }
    Ok(())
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

/// Adds weight·(row·v − target)² to the normal equations (row: (index, coefficient) pairs,
/// `usize::MAX` marking unused slots).
fn accumulate(
    normal: &mut [f64],
    rhs: &mut [f64],
    n: usize,
    row: &[(usize, f64)],
    target: f64,
    weight: f64,
) {
    for &(i, a) in row.iter().filter(|(i, _)| *i != usize::MAX) {
        rhs[i] += weight * a * target;
        for &(j, b) in row.iter().filter(|(j, _)| *j != usize::MAX) {
            normal[i * n + j] += weight * a * b;
        }
    }
}
