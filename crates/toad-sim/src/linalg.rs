//! Dense solves for the least-squares fits, by nalgebra: the Savitzky–Golay weights (Gram
//! matrices of polyorder + 1 = 3 or 4 unknowns, `savgol.rs`) and the LQR tracker's velocity profile
//! (one 40 × 40 normal matrix, `sim.rs`). Both are solved once per process and cached, so the
//! dynamic, allocating `DMatrix` costs nothing that matters (benches/linalg.rs measures it next
//! to the hand-written solvers these replaced). Matrices are row-major slices of n × n.
//!
//! Near-singular rule: there is none. Every matrix solved here is nonsingular by construction
//! (the Gram matrix of 1, t, …, t^p over more than p distinct abscissae; the velocity normal
//! matrix dt²·CᵀC + λ·DᵀD with C lower triangular and nonzero on its diagonal), and a
//! factorisation that fails anyway gives `None`, never a made-up answer along a "zero
//! direction". NAVSIM's tracker applies `np.linalg.pinv` to the velocity normal matrix; its
//! condition number is about 3·10³ (tests/linalg.rs), far from pinv's cutoff (singular values
//! below 10⁻¹⁵ · the largest), so there the pseudo-inverse is the inverse and Cholesky gives
//! NAVSIM's answer up to rounding.

use nalgebra::{DMatrix, DVector};

/// Solves `a · x = b` for symmetric positive definite `a` (n × n, row-major) by Cholesky.
/// Returns `None` for non-finite input, an `a` that is not positive definite, or a non-finite
/// result.
pub fn solve_spd(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let (a, b) = checked(a, b, n)?;
    finite(a.cholesky()?.solve(&b))
}

/// Solves `a · x = b` for a general square `a` (n × n, row-major) by LU with partial pivoting.
/// Returns `None` for non-finite input, a singular `a` (an exactly zero pivot), or a non-finite
/// result.
pub fn solve_general(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let (a, b) = checked(a, b, n)?;
    finite(a.lu().solve(&b)?)
}

fn checked(a: &[f64], b: &[f64], n: usize) -> Option<(DMatrix<f64>, DVector<f64>)> {
    if a.len() != n * n || b.len() != n || a.iter().chain(b).any(|v| !v.is_finite()) {
        return None;
    }
    Some((
        DMatrix::from_row_slice(n, n, a),
        DVector::from_column_slice(b),
    ))
}

fn finite(x: DVector<f64>) -> Option<Vec<f64>> {
    x.iter()
        .all(|v| v.is_finite())
        .then(|| x.as_slice().to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spd_and_general_solvers_agree_on_a_known_system() {
        // A = Mᵀ M + I for a fixed M; x = [1, -2, 3].
        let a = [6.0, 2.0, 1.0, 2.0, 5.0, 2.0, 1.0, 2.0, 4.0];
        let x = [1.0, -2.0, 3.0];
        let b: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|k| a[i * 3 + k] * x[k]).sum())
            .collect();
        for got in [
            solve_spd(&a, &b, 3).unwrap(),
            solve_general(&a, &b, 3).unwrap(),
        ] {
            for (g, e) in got.iter().zip(x) {
                assert!((g - e).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn singular_or_bad_input_gives_none() {
        let a = [1.0, 0.0, 0.0, 0.0];
        assert!(solve_spd(&a, &[2.0, 0.0], 2).is_none());
        assert!(solve_general(&a, &[2.0, 0.0], 2).is_none());
        // Indefinite: LU solves it, Cholesky refuses.
        let a = [0.0, 1.0, 1.0, 0.0];
        assert!(solve_spd(&a, &[1.0, 2.0], 2).is_none());
        assert_eq!(solve_general(&a, &[1.0, 2.0], 2), Some(vec![2.0, 1.0]));
        assert!(solve_spd(&[f64::NAN], &[1.0], 1).is_none());
        assert!(solve_general(&[1.0], &[f64::INFINITY], 1).is_none());
        assert!(solve_spd(&[1.0, 2.0], &[1.0], 1).is_none());
    }
}
