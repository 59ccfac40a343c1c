//! toad-sim's hand-written solvers as they were before `linalg.rs` moved to nalgebra, kept
//! verbatim (doc comments aside) as the reference that tests/linalg.rs checks the nalgebra
//! versions against and benches/linalg.rs times them next to. Included with `#[path]`.

/// Solves `a · x = b` for symmetric positive semi-definite `a` (n × n, row-major) by Cholesky
/// with a pivot floor: a pivot below `1e-13 · max diagonal` is treated as a zero direction, its
/// unknown left at 0 (not a pseudo-inverse, which the old comment likened it to: the other
/// unknowns are not re-fitted to minimum norm). Returns `None` only for non-finite input.
pub fn solve_spd(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    debug_assert_eq!(a.len(), n * n);
    debug_assert_eq!(b.len(), n);
    if a.iter().chain(b).any(|v| !v.is_finite()) {
        return None;
    }
    let max_diag = (0..n).map(|i| a[i * n + i].abs()).fold(0.0, f64::max);
    let floor = 1e-13 * max_diag.max(f64::MIN_POSITIVE);
    let mut l = vec![0.0; n * n];
    let mut zero = vec![false; n];
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= l[j * n + k] * l[j * n + k];
        }
        if d <= floor {
            zero[j] = true;
            continue;
        }
        let djj = d.sqrt();
        l[j * n + j] = djj;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = s / djj;
        }
    }
    // Forward: L y = b.
    let mut y = vec![0.0; n];
    for i in 0..n {
        if zero[i] {
            continue;
        }
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    // Backward: Lᵀ x = y.
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        if zero[i] {
            continue;
        }
        let mut s = y[i];
        for k in i + 1..n {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    Some(x)
}

/// Solves `a · x = b` for a general square `a` by Gaussian elimination with partial pivoting.
/// Returns `None` when `a` is singular to working precision.
pub fn solve_general(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut m = a.to_vec();
    let mut x = b.to_vec();
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| m[i * n + c].abs().total_cmp(&m[j * n + c].abs()))?;
        if m[p * n + c].abs() < 1e-300 || !m[p * n + c].is_finite() {
            return None;
        }
        if p != c {
            for k in 0..n {
                m.swap(p * n + k, c * n + k);
            }
            x.swap(p, c);
        }
        for r in c + 1..n {
            let f = m[r * n + c] / m[c * n + c];
            if f != 0.0 {
                for k in c..n {
                    m[r * n + k] -= f * m[c * n + k];
                }
                x[r] -= f * x[c];
            }
        }
    }
    for r in (0..n).rev() {
        let mut s = x[r];
        for k in r + 1..n {
            s -= m[r * n + k] * x[k];
        }
        x[r] = s / m[r * n + r];
    }
    Some(x)
}
