//! Savitzky–Golay filtering with SciPy's `savgol_filter(..., mode="interp")` semantics, the
//! smoother NAVSIM's comfort metrics use.
//!
//! * Interior samples: least-squares polynomial of degree `polyorder` over a window of `window`
//!   samples, evaluated (or differentiated `deriv` times) at the window's centre. For an **even**
//!   window the centre lies half-way between two samples; as in SciPy, output i then uses samples
//!   i − w/2 + 1 … i + w/2 and is evaluated at i + ½ (a half-sample shift NAVSIM inherits with its
//!   window of 8).
//! * The first and last ⌊w/2⌋ samples: one polynomial fitted to the first (last) `window` samples,
//!   evaluated at each of those samples (SciPy's `_fit_edges_polyfit`).
//! * Derivatives are divided by `delta^deriv`.
//!
//! The weights come from the normal equations of the fit, solved once per filter.

use crate::SimError;
use crate::linalg::solve_general;

/// A Savitzky–Golay filter for inputs of at least `window` samples.
#[derive(Debug, Clone, PartialEq)]
pub struct SavGol {
    window: usize,
    /// Interior weights, applied to samples start..start+window.
    interior: Vec<f64>,
    /// Edge weights: `half` rows of `window` weights each, for the first samples.
    left: Vec<f64>,
    /// The same for the last samples.
    right: Vec<f64>,
    half: usize,
}

/// Weights h so that Σ_j h_j·y_j is the `deriv`-th derivative at position `at` of the degree
/// `polyorder` least-squares polynomial through (j, y_j), j = 0..window.
fn fit_weights(window: usize, polyorder: usize, deriv: usize, at: f64) -> Option<Vec<f64>> {
    let m = polyorder + 1;
    let c = (window as f64 - 1.0) / 2.0; // centre the abscissae for conditioning
    let ts: Vec<f64> = (0..window).map(|j| j as f64 - c).collect();
    let mut g = vec![0.0; m * m];
    for &t in &ts {
        for r in 0..m {
            for k in 0..m {
                g[r * m + k] += t.powi((r + k) as i32);
            }
        }
    }
    // D_k = d^deriv/dt^deriv t^k at t = at − c.
    let a = at - c;
    let d: Vec<f64> = (0..m)
        .map(|k| {
            if k < deriv {
                0.0
            } else {
                let falling: f64 = ((k - deriv + 1)..=k).map(|f| f as f64).product();
                falling * a.powi((k - deriv) as i32)
            }
        })
        .collect();
    let z = solve_general(&g, &d, m)?;
    Some(
        ts.iter()
            .map(|&t| (0..m).map(|k| z[k] * t.powi(k as i32)).sum())
            .collect(),
    )
}

impl SavGol {
    /// A filter of `window` samples, polynomial degree `polyorder`, derivative order `deriv` and
    /// sample spacing `delta`. Errors: `polyorder ≥ window`, `window == 0`, or a bad `delta`.
    pub fn new(
        window: usize,
        polyorder: usize,
        deriv: usize,
        delta: f64,
    ) -> Result<Self, SimError> {
        if window == 0 || polyorder >= window {
            return Err(SimError::InvalidArgument(format!(
                "Savitzky–Golay needs polyorder < window (got {polyorder} and {window})"
            )));
        }
        if !(delta.is_finite() && delta > 0.0) {
            return Err(SimError::InvalidArgument(format!(
                "bad sample spacing {delta}"
            )));
        }
        let scale = delta.powi(deriv as i32);
        let err = || SimError::InvalidArgument("singular Savitzky–Golay system".into());
        let at = (window as f64 - 1.0) / 2.0;
        let mut interior = fit_weights(window, polyorder, deriv, at).ok_or_else(err)?;
        interior.iter_mut().for_each(|w| *w /= scale);
        let half = window / 2;
        let mut left = Vec::with_capacity(half * window);
        let mut right = Vec::with_capacity(half * window);
        for i in 0..half {
            let w = fit_weights(window, polyorder, deriv, i as f64).ok_or_else(err)?;
            left.extend(w.into_iter().map(|v| v / scale));
        }
        for i in 0..half {
            let w = fit_weights(window, polyorder, deriv, (window - half + i) as f64)
                .ok_or_else(err)?;
            right.extend(w.into_iter().map(|v| v / scale));
        }
        Ok(Self {
            window,
            interior,
            left,
            right,
            half,
        })
    }

    /// The window length.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Filters `y` into `out` (same length, at least `window`). Errors on a length mismatch or a
    /// too-short input.
    pub fn apply(&self, y: &[f64], out: &mut [f64]) -> Result<(), SimError> {
        let (n, w) = (y.len(), self.window);
        if n < w || out.len() != n {
            return Err(SimError::InvalidArgument(format!(
                "Savitzky–Golay of window {w} on {n} samples into {} slots",
                out.len()
            )));
        }
        // Interior: output i uses samples i − (w−1)/2 (odd) or i − w/2 + 1 (even).
        let back = (w - 1) / 2;
        for i in self.half..n - self.half {
            let s = i - back;
            out[i] = self
                .interior
                .iter()
                .zip(&y[s..s + w])
                .map(|(a, b)| a * b)
                .sum();
        }
        for i in 0..self.half {
            let row = &self.left[i * w..(i + 1) * w];
            out[i] = row.iter().zip(&y[..w]).map(|(a, b)| a * b).sum();
            let row = &self.right[i * w..(i + 1) * w];
            out[n - self.half + i] = row.iter().zip(&y[n - w..]).map(|(a, b)| a * b).sum();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly(c: &[f64], t: f64) -> f64 {
        c.iter().rev().fold(0.0, |acc, &k| acc * t + k)
    }
    fn dpoly(c: &[f64], t: f64) -> f64 {
        (1..c.len())
            .map(|k| k as f64 * c[k] * t.powi(k as i32 - 1))
            .sum()
    }
    fn ddpoly(c: &[f64], t: f64) -> f64 {
        (2..c.len())
            .map(|k| (k * (k - 1)) as f64 * c[k] * t.powi(k as i32 - 2))
            .sum()
    }

    #[test]
    fn odd_window_reproduces_polynomials_and_their_derivatives_exactly() {
        let dt = 0.1;
        let n = 41;
        for (window, order, coeffs) in [
            (5, 2, vec![0.3, -1.2, 0.7]),
            (5, 3, vec![1.0, 0.5, -0.25, 0.125]),
            (15, 2, vec![-2.0, 3.0, 0.4]),
        ] {
            let y: Vec<f64> = (0..n).map(|i| poly(&coeffs, i as f64 * dt)).collect();
            for deriv in 0..=2.min(order) {
                let f = SavGol::new(window, order, deriv, dt).unwrap();
                let mut out = vec![0.0; n];
                f.apply(&y, &mut out).unwrap();
                for (i, o) in out.iter().enumerate() {
                    let t = i as f64 * dt;
                    let e = [poly(&coeffs, t), dpoly(&coeffs, t), ddpoly(&coeffs, t)][deriv];
                    assert!(
                        (o - e).abs() < 1e-8,
                        "w{window} p{order} d{deriv} i{i}: {o} vs {e}"
                    );
                }
            }
        }
    }

    #[test]
    fn even_window_has_scipys_half_sample_shift_in_the_interior_only() {
        let n = 41;
        let coeffs = [0.5, -0.3, 0.02];
        let y: Vec<f64> = (0..n).map(|i| poly(&coeffs, i as f64)).collect();
        let f = SavGol::new(8, 2, 0, 1.0).unwrap();
        let mut out = vec![0.0; n];
        f.apply(&y, &mut out).unwrap();
        for (i, o) in out.iter().enumerate() {
            let at = if (4..n - 4).contains(&i) {
                i as f64 + 0.5
            } else {
                i as f64
            };
            assert!((o - poly(&coeffs, at)).abs() < 1e-9, "i{i}: {o}");
        }
    }

    #[test]
    fn smooths_noise_and_rejects_bad_configurations() {
        // A constant plus alternating noise: window 5 / order 2 attenuates it.
        let y: Vec<f64> = (0..30)
            .map(|i| 1.0 + if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let f = SavGol::new(5, 2, 0, 0.1).unwrap();
        let mut out = vec![0.0; 30];
        f.apply(&y, &mut out).unwrap();
        for o in &out[2..28] {
            assert!((o - 1.0).abs() < 0.1 * 0.5);
        }
        assert!(SavGol::new(3, 3, 0, 0.1).is_err());
        assert!(SavGol::new(5, 2, 0, 0.0).is_err());
        assert!(f.apply(&y[..4], &mut out[..4]).is_err());
    }
}
