//! The smoothed inverse's hand-written Cholesky solver as it was before the near-singular rule
//! became an error (toad-kin 0.1, `smoothed.rs`), kept verbatim as the reference the current
//! solver is tested and benchmarked against. Included with `#[path]` by tests and benches.

/// Solves H x = g in place (x overwrites g) for symmetric positive definite H by Cholesky; a
/// non-positive pivot was floored at `f64::MIN_POSITIVE`.
pub fn cholesky_solve(h: &mut [f64], g: &mut [f64], n: usize) {
    for j in 0..n {
        let mut d = h[j * n + j];
        for k in 0..j {
            d -= h[j * n + k] * h[j * n + k];
        }
        let d = d.max(f64::MIN_POSITIVE).sqrt();
        h[j * n + j] = d;
        for i in j + 1..n {
            let mut s = h[i * n + j];
            for k in 0..j {
                s -= h[i * n + k] * h[j * n + k];
            }
            h[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = g[i];
        for k in 0..i {
            s -= h[i * n + k] * g[k];
        }
        g[i] = s / h[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = g[i];
        for k in i + 1..n {
            s -= h[k * n + i] * g[k];
        }
        g[i] = s / h[i * n + i];
    }
}

/// The normal matrix H of the smoothed inverse for `n` steps and jerk weight `rho`, row-major:
/// fidelity rows ½(v_{k−1} + v_k) and jerk rows v_k − 2v_{k−1} + v_{k−2} (unknowns v_1..v_n;
/// the known v_0 and v_{−1} only move the right-hand side). Built independently of
/// `smoothed.rs`, entry by entry.
pub fn normal_matrix(n: usize, rho: f64) -> Vec<f64> {
    let mut h = vec![0.0; n * n];
    let mut add = |row: &[(usize, f64)], w: f64| {
        for &(i, a) in row {
            for &(j, b) in row {
                h[i * n + j] += w * a * b;
            }
        }
    };
    for k in 0..n {
        match k {
            0 => add(&[(0, 0.5)], 1.0),
            _ => add(&[(k, 0.5), (k - 1, 0.5)], 1.0),
        }
        match k {
            0 => add(&[(0, 1.0)], rho),
            1 => add(&[(1, 1.0), (0, -2.0)], rho),
            _ => add(&[(k, 1.0), (k - 1, -2.0), (k - 2, 1.0)], rho),
        }
    }
    h
}
