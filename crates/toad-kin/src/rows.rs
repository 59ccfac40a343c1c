//! BM over many control sequences at once, for samplers that hold a population as a row-major
//! matrix. Lanes of [`LANES`] rows advance in lockstep so the per-step arithmetic vectorises; every
//! lane performs exactly the operations of [`KinematicModel::rollout_unchecked`], in the same
//! order, so the results are bit-identical to rolling each row out on its own.

use crate::model::{SMALL_ANGLE, sin_cos, sin_cos_small};
use crate::{KinematicModel, Pose};

/// Rows rolled out together.
pub const LANES: usize = 8;

impl KinematicModel {
    /// BM of every row of `controls`, a row-major matrix of control sequences laid out
    /// `[a_1, ω_1, a_2, ω_2, …]` (2·n_p values per row), all from speed `v0`. Poses and speeds are
    /// written row-major, n_p per row. No validation beyond debug-build length checks; the
    /// result equals [`KinematicModel::rollout_unchecked`] on each row bit for bit.
    pub fn rollout_rows(&self, controls: &[f64], v0: f64, poses: &mut [Pose], speeds: &mut [f64]) {
        let n = self.horizon().steps();
        let d = 2 * n;
        let rows = controls.len() / d;
        debug_assert!(
            controls.len() == rows * d && poses.len() == rows * n && speeds.len() == rows * n
        );
        let dt = self.horizon().dt();
        let half_dt = 0.5 * dt;
        for first in (0..rows).step_by(LANES) {
            // A last, partial group computes on zero lanes and stores only its own rows.
            let count = LANES.min(rows - first);
            let mut x = [0.0_f64; LANES];
            let mut y = [0.0_f64; LANES];
            let mut theta = [0.0_f64; LANES];
            let mut cos_t = [1.0_f64; LANES];
            let mut sin_t = [0.0_f64; LANES];
            let mut cumulative = [v0; LANES];
            let mut v_prev = [v0; LANES];
            for k in 0..n {
                let mut accel = [0.0; LANES];
                let mut turn = [0.0; LANES];
                for l in 0..count {
                    accel[l] = controls[(first + l) * d + 2 * k];
                    turn[l] = controls[(first + l) * d + 2 * k + 1] * dt;
                }
                let mut sh = [0.0; LANES];
                let mut ch = [0.0; LANES];
                for l in 0..LANES {
                    (sh[l], ch[l]) = sin_cos_small(0.5 * turn[l]);
                }
                // Lanes whose half turn is too large for the polynomial take the library path,
                // exactly as the single-row rollout does.
                if turn.iter().any(|t| (0.5 * t).abs() > SMALL_ANGLE) {
                    for l in 0..LANES {
                        (sh[l], ch[l]) = sin_cos(0.5 * turn[l]);
                    }
                }
                for l in 0..LANES {
                    cumulative[l] += accel[l] * dt;
                    let v = if cumulative[l] < 0.0 {
                        0.0
                    } else {
                        cumulative[l]
                    };
                    let (sf, cf) = (2.0 * sh[l] * ch[l], ch[l] * ch[l] - sh[l] * sh[l]);
                    let cos_mid = cos_t[l] * ch[l] - sin_t[l] * sh[l];
                    let sin_mid = sin_t[l] * ch[l] + cos_t[l] * sh[l];
                    let step = (v_prev[l] + v) * half_dt;
                    x[l] += step * cos_mid;
                    y[l] += step * sin_mid;
                    theta[l] += turn[l];
                    (cos_t[l], sin_t[l]) =
                        (cos_t[l] * cf - sin_t[l] * sf, sin_t[l] * cf + cos_t[l] * sf);
                    v_prev[l] = v;
                }
                for l in 0..count {
                    poses[(first + l) * n + k] = Pose::new(x[l], y[l], theta[l]);
                    speeds[(first + l) * n + k] = v_prev[l];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::{Control, Horizon, KinematicModel, Pose};

    fn same(a: &[Pose], b: &[Pose]) -> bool {
        a.iter().zip(b).all(|(p, q)| {
            p.x.to_bits() == q.x.to_bits()
                && p.y.to_bits() == q.y.to_bits()
                && p.heading.to_bits() == q.heading.to_bits()
        })
    }

    #[test]
    fn rows_equal_single_rollouts_bit_for_bit() {
        let mut state = 12345_u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for (steps, dt, rows) in [
            (8, 0.5, 64),
            (8, 0.5, 13),
            (3, 0.1, 9),
            (12, 1.0, 17),
            (1, 0.5, 5),
        ] {
            let model = KinematicModel::new(Horizon::new(steps, dt).unwrap());
            // Include large turns (library path), braking through zero, and a few NaNs.
            let mut flat: Vec<f64> = (0..rows * 2 * steps)
                .map(|j| {
                    if j % 2 == 0 {
                        6.0 * next()
                    } else {
                        2.5 * next()
                    }
                })
                .collect();
            flat[7] = f64::NAN;
            let v0 = 3.0;
            let mut poses = vec![Pose::default(); rows * steps];
            let mut speeds = vec![0.0; rows * steps];
            model.rollout_rows(&flat, v0, &mut poses, &mut speeds);
            for r in 0..rows {
                let u: Vec<Control> = flat[r * 2 * steps..(r + 1) * 2 * steps]
                    .chunks_exact(2)
                    .map(|c| Control::new(c[0], c[1]))
                    .collect();
                let mut p = vec![Pose::default(); steps];
                let mut s = vec![0.0; steps];
                model.rollout_unchecked(&u, v0, &mut p, &mut s);
                assert!(
                    same(&p, &poses[r * steps..(r + 1) * steps]),
                    "row {r} of {rows}"
                );
                let sb: Vec<u64> = s.iter().map(|v| v.to_bits()).collect();
                let rb: Vec<u64> = speeds[r * steps..(r + 1) * steps]
                    .iter()
                    .map(|v| v.to_bits())
                    .collect();
                assert_eq!(sb, rb);
            }
        }
    }
}
