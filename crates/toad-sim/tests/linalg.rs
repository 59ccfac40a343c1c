//! The nalgebra solvers of `src/linalg.rs` against the hand-written ones they replaced, on the
//! matrices toad-sim actually solves (the tracker's 40 × 40 velocity normal matrix, the
//! Savitzky–Golay Gram matrices of the comfort filters) and on random SPD systems.
//!
//! The arithmetic order differs (nalgebra's back substitution subtracts a dot product, the old
//! one subtracted term by term; its LU updates column by column), so agreement is to a
//! tolerance, not bit for bit: both are backward-stable solves whose forward error is at most
//! about n · ε · κ(A) · ‖x‖ each (Higham, "Accuracy and Stability of Numerical Algorithms",
//! §10.1 and §9.4, first order), so they differ by at most twice that; the tolerance below is
//! 4 · n · ε · κ(A) · ‖x‖∞, with κ from nalgebra's SVD.

#[path = "../src/linalg.rs"]
#[allow(dead_code)]
mod linalg;
#[path = "support/linalg_reference.rs"]
mod reference;
#[path = "support/linalg_systems.rs"]
mod systems;

use nalgebra::DMatrix;

use systems::{DT, NF, savgol_system, velocity_normal_matrix};

fn condition(a: &[f64], n: usize) -> f64 {
    let s = DMatrix::from_row_slice(n, n, a).singular_values();
    s.max() / s.min()
}

/// Max |new − old| over the entries, and the tolerance 4·n·ε·κ·‖old‖∞.
fn check(new: &[f64], old: &[f64], n: usize, kappa: f64, what: &str) -> f64 {
    let scale = old.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let tol = 4.0 * n as f64 * f64::EPSILON * kappa * scale;
    let diff = new
        .iter()
        .zip(old)
        .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        diff <= tol,
        "{what}: max difference {diff:e} > tolerance {tol:e}"
    );
    diff
}

#[test]
fn velocity_normal_matrix_is_well_conditioned_so_pinv_is_the_inverse() {
    let (g, c) = velocity_normal_matrix();
    let kappa = condition(&g, NF);
    // NAVSIM's np.linalg.pinv zeroes singular values below 1e-15 · σ_max: none here.
    assert!(kappa < 1e4, "κ = {kappa:e}");
    let pinv = DMatrix::from_row_slice(NF, NF, &g)
        .pseudo_inverse(1e-15 * DMatrix::from_row_slice(NF, NF, &g).singular_values().max())
        .unwrap();
    let mut worst = (0.0_f64, 0.0_f64);
    for k in 0..NF {
        let rhs: Vec<f64> = (0..NF).map(|r| DT * c(k, r)).collect();
        let new = linalg::solve_spd(&g, &rhs, NF).unwrap();
        let old = reference::solve_spd(&g, &rhs, NF).unwrap();
        worst.0 = worst
            .0
            .max(check(&new, &old, NF, kappa, "Cholesky, old vs new"));
        let p: Vec<f64> = (0..NF)
            .map(|r| (0..NF).map(|s| pinv[(r, s)] * rhs[s]).sum())
            .collect();
        worst.1 = worst.1.max(check(&new, &p, NF, kappa, "Cholesky vs pinv"));
    }
    eprintln!(
        "velocity operator: κ = {kappa:.3e}, max |new − old| = {:e}, max |new − pinv| = {:e}",
        worst.0, worst.1
    );
}

#[test]
fn savgol_weights_agree_with_the_old_lu() {
    // The comfort filters' (window, polyorder, derivative) and every evaluation point they use.
    for (window, order, deriv) in [(8, 2, 0), (15, 2, 1), (5, 2, 1), (5, 3, 2), (5, 2, 2)] {
        let m = order + 1;
        let centre = (window as f64 - 1.0) / 2.0;
        let ats = std::iter::once(centre).chain((0..window).map(|i| i as f64));
        for at in ats {
            let (g, d) = savgol_system(window, order, deriv, at);
            let kappa = condition(&g, m);
            let new = linalg::solve_general(&g, &d, m).unwrap();
            let old = reference::solve_general(&g, &d, m).unwrap();
            let diff = check(&new, &old, m, kappa, "Savitzky–Golay");
            eprintln!("SG w{window} p{order} d{deriv} at {at}: κ = {kappa:.1}, diff {diff:e}");
            // The Gram matrix is SPD too: Cholesky must agree as well.
            let spd = linalg::solve_spd(&g, &d, m).unwrap();
            check(&spd, &old, m, kappa, "Savitzky–Golay by Cholesky");
        }
    }
}

#[test]
fn random_spd_systems_agree() {
    let mut s = 0x2545_f491_4f6c_dd1d_u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for case in 0..300 {
        let n = 1 + case % 12;
        let m: Vec<f64> = (0..n * n).map(|_| next()).collect();
        let shift = [1e-6, 1e-2, 1.0][case % 3];
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = (0..n).map(|k| m[k * n + i] * m[k * n + j]).sum::<f64>();
            }
            a[i * n + i] += shift;
        }
        let b: Vec<f64> = (0..n).map(|_| next()).collect();
        let kappa = condition(&a, n);
        let old = reference::solve_spd(&a, &b, n).unwrap();
        let new = linalg::solve_spd(&a, &b, n).unwrap();
        check(&new, &old, n, kappa, &format!("case {case} spd"));
        let old = reference::solve_general(&a, &b, n).unwrap();
        let new = linalg::solve_general(&a, &b, n).unwrap();
        check(&new, &old, n, kappa, &format!("case {case} general"));
    }
}
