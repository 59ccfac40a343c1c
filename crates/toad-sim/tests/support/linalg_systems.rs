//! The systems toad-sim solves, rebuilt from their definitions for tests/linalg.rs and
//! benches/linalg.rs (included with `#[path]`).

pub const DT: f64 = 0.1;
pub const NF: usize = 40;
const JERK_PENALTY: f64 = 1e-4;

/// The tracker's velocity normal matrix dt²·CᵀC + λ·DᵀD (sim.rs, rebuilt from its definition:
/// unknowns v_0, a_0 … a_38; v_k = v_0 + Σ_{j<k} a_j·dt; D the first difference of the a_j).
pub fn velocity_normal_matrix() -> (Vec<f64>, impl Fn(usize, usize) -> f64) {
    let c = |k: usize, j: usize| -> f64 {
        if j == 0 {
            1.0
        } else if j <= k {
            DT
        } else {
            0.0
        }
    };
    let mut g = vec![0.0; NF * NF];
    for r in 0..NF {
        for s in 0..NF {
            let acc: f64 = (0..NF).map(|k| c(k, r) * c(k, s)).sum();
            g[r * NF + s] = DT * DT * acc;
        }
    }
    for i in 1..NF - 1 {
        let (a, b) = (i, i + 1);
        g[a * NF + a] += JERK_PENALTY;
        g[b * NF + b] += JERK_PENALTY;
        g[a * NF + b] -= JERK_PENALTY;
        g[b * NF + a] -= JERK_PENALTY;
    }
    (g, c)
}

/// The Savitzky–Golay normal equations of savgol.rs: Gram matrix of t^0..t^p over the centred
/// window, right-hand side the `deriv`-th derivative of the monomials at `at`.
pub fn savgol_system(
    window: usize,
    polyorder: usize,
    deriv: usize,
    at: f64,
) -> (Vec<f64>, Vec<f64>) {
    let m = polyorder + 1;
    let c = (window as f64 - 1.0) / 2.0;
    let mut g = vec![0.0; m * m];
    for j in 0..window {
        let t = j as f64 - c;
        for r in 0..m {
            for k in 0..m {
                g[r * m + k] += t.powi((r + k) as i32);
            }
        }
    }
    let a = at - c;
    let d = (0..m)
        .map(|k| {
            if k < deriv {
                0.0
            } else {
                let falling: f64 = ((k - deriv + 1)..=k).map(|f| f as f64).product();
                falling * a.powi((k - deriv) as i32)
            }
        })
        .collect();
    (g, d)
}
