//! The standard normals behind `Cem::sample`: the ziggurat tables against their definition, and
//! the generator's output against N(0, 1) (moments, a binned chi-square and a
//! Kolmogorov–Smirnov test against Φ, tail frequencies), all with tolerances derived from the
//! statistics' standard errors.
//!
//! A `Cem` with μ = 0, σ = 1, d = 1 and no bounds returns the generator's ξ unchanged, in order.

mod common;

use common::tables::{R, V, ZF, ZX};
use toad_cem::{Cem, CemConfig};

/// 2²² draws: the standard errors below are ≈ 5·10⁻⁴ (mean) and smaller.
const DRAWS: usize = 1 << 22;
/// Tolerances are this many standard errors (a correct generator fails one with probability
/// below 10⁻⁶).
const Z: f64 = 5.0;

/// `DRAWS` standard normals from `seed`, drawn over many `sample` calls.
fn draws(seed: u64) -> Vec<f64> {
    let population = 4096;
    let config = CemConfig {
        population,
        elites: 1,
        smoothing: 1.0,
    };
    let mut cem = Cem::new(config, &[0.0], &[1.0], seed).unwrap();
    let mut out = Vec::with_capacity(DRAWS);
    while out.len() < DRAWS {
        out.extend_from_slice(cem.sample());
    }
    out
}

/// The standard normal density.
fn phi(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// The upper tail Q(x) = 1 − Φ(x) for x >= 0, to ≈ 1e-15 relative: the series
/// Φ(x) − ½ = φ(x)·Σ x^(2n+1)/(2n+1)!! below 3, a continued fraction above.
fn upper_tail(x: f64) -> f64 {
    assert!(x >= 0.0);
    if x < 3.0 {
        let (mut term, mut sum, mut n) = (x, x, 0.0);
        while term > 1e-17 * sum {
            n += 1.0;
            term *= x * x / (2.0 * n + 1.0);
            sum += term;
        }
        0.5 - phi(x) * sum
    } else {
        // Q(x) = φ(x) / (x + 1/(x + 2/(x + 3/(x + …)))), evaluated from the bottom up.
        let mut fraction = x;
        for k in (1..200).rev() {
            fraction = x + f64::from(k) / fraction;
        }
        phi(x) / fraction
    }
}

/// Φ(x).
fn cdf(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 - upper_tail(x)
    } else {
        upper_tail(-x)
    }
}

#[test]
fn the_tail_function_is_accurate() {
    // Reference values of Q (mpmath, 30 digits, rounded).
    let cases = [
        (0.0, 0.5),
        (1.0, 0.15865525393145705),
        (2.5, 0.006209665325776135),
        (3.0, 0.0013498980316300946),
        (4.0, 3.1671241833119924e-5),
        (6.0, 9.86587645037698e-10),
    ];
    for (x, q) in cases {
        let got = upper_tail(x);
        assert!((got - q).abs() <= 1e-13 * q, "Q({x}) = {got}, not {q}");
    }
}

#[test]
fn the_ziggurat_tables_satisfy_their_definition() {
    let f = |x: f64| (-0.5 * x * x).exp();
    let layers = ZX.len() - 1;
    assert_eq!(ZX[1], R);
    assert_eq!((ZX[layers], ZF[layers]), (0.0, 1.0));
    // V = R·f(R) + ∫_R^∞ f, and the base strip is V / f(R) wide.
    let tail = (2.0 * std::f64::consts::PI).sqrt() * upper_tail(R);
    assert!((R * f(R) + tail - V).abs() <= 1e-13 * V);
    assert!((ZX[0] * f(R) - V).abs() <= 1e-13 * V);
    for i in 1..layers {
        assert!(ZX[i + 1] < ZX[i], "edges decrease at {i}");
        assert!((ZF[i] - f(ZX[i])).abs() <= 1e-15, "ZF[{i}]");
        // Every layer has area V: x_i·(f(x_{i+1}) − f(x_i)).
        let area = ZX[i] * (ZF[i + 1] - ZF[i]);
        assert!((area - V).abs() <= 1e-9 * V, "layer {i}: area {area}");
    }
}

#[test]
fn moments_match_the_standard_normal() {
    for seed in [1, 2024] {
        let x = draws(seed);
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let central = |p: i32| x.iter().map(|v| (v - mean).powi(p)).sum::<f64>() / n;
        let var = central(2);
        let skew = central(3) / var.powf(1.5);
        let excess = central(4) / (var * var) - 3.0;
        // Standard errors under N(0, 1): 1/√n, √(2/n), √(6/n), √(24/n).
        let checks = [
            ("mean", mean, 0.0, (1.0 / n).sqrt()),
            ("variance", var, 1.0, (2.0 / n).sqrt()),
            ("skewness", skew, 0.0, (6.0 / n).sqrt()),
            ("excess kurtosis", excess, 0.0, (24.0 / n).sqrt()),
        ];
        for (what, got, expected, se) in checks {
            assert!(
                (got - expected).abs() <= Z * se,
                "seed {seed}: {what} {got} (expected {expected} ± {})",
                Z * se
            );
        }
    }
}

#[test]
fn a_binned_chi_square_against_phi_passes() {
    // 80 bins of width 0.1 on [−4, 4] plus the two tails beyond ±4.
    let x = draws(3);
    let n = x.len() as f64;
    let bins = 80;
    let mut counts = vec![0u64; bins + 2];
    for &v in &x {
        let slot = if v < -4.0 {
            0
        } else if v >= 4.0 {
            bins + 1
        } else {
            1 + (((v + 4.0) * 10.0) as usize).min(bins - 1)
        };
        counts[slot] += 1;
    }
    let edge = |k: usize| -4.0 + k as f64 / 10.0;
    let mut chi2 = 0.0;
    for (slot, &count) in counts.iter().enumerate() {
        let p = match slot {
            0 => upper_tail(4.0),
            s if s == bins + 1 => upper_tail(4.0),
            s => cdf(edge(s)) - cdf(edge(s - 1)),
        };
        let expected = n * p;
        assert!(expected > 50.0);
        chi2 += (count as f64 - expected).powi(2) / expected;
    }
    // χ² with k − 1 degrees of freedom has mean k − 1 and standard deviation √(2(k − 1)).
    let dof = (counts.len() - 1) as f64;
    assert!(
        chi2 <= dof + Z * (2.0 * dof).sqrt(),
        "chi-square {chi2} on {dof} degrees of freedom"
    );
}

#[test]
fn a_kolmogorov_smirnov_test_against_phi_passes() {
    let mut x = draws(4);
    x.truncate(1 << 20);
    x.sort_unstable_by(f64::total_cmp);
    let n = x.len() as f64;
    let mut d: f64 = 0.0;
    for (i, &v) in x.iter().enumerate() {
        let f = cdf(v);
        d = d.max(f - i as f64 / n).max((i + 1) as f64 / n - f);
    }
    // P(√n·D > 2.23) ≈ 2·exp(−2·2.23²) ≈ 10⁻⁴ for a correct generator.
    assert!(d * n.sqrt() <= 2.23, "KS statistic √n·D = {}", d * n.sqrt());
}

#[test]
fn tail_frequencies_match_the_standard_normal() {
    let x = draws(5);
    let n = x.len() as f64;
    for threshold in [3.0, 4.0] {
        let p = 2.0 * upper_tail(threshold);
        let count = x.iter().filter(|v| v.abs() > threshold).count() as f64;
        let (expected, se) = (n * p, (n * p * (1.0 - p)).sqrt());
        assert!(
            (count - expected).abs() <= Z * se,
            "|ξ| > {threshold}: {count} (expected {expected} ± {})",
            Z * se
        );
    }
    // The tail beyond 4 has the right shape: E[|ξ| − 4 | |ξ| > 4] = φ(4)/Q(4) − 4, whose
    // conditional standard deviation is below 0.25.
    let beyond: Vec<f64> = x.iter().map(|v| v.abs()).filter(|&v| v > 4.0).collect();
    let excess = beyond.iter().map(|v| v - 4.0).sum::<f64>() / beyond.len() as f64;
    let expected = phi(4.0) / upper_tail(4.0) - 4.0;
    let se = 0.25 / (beyond.len() as f64).sqrt();
    assert!(
        (excess - expected).abs() <= Z * se,
        "mean excess beyond 4: {excess} (expected {expected})"
    );
    // Values well past the base layer's edge R occur: the tail is not cut off.
    let max = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(max > 4.5, "largest |ξ| {max}");
    // Both signs, symmetrically.
    let positive = x.iter().filter(|&&v| v > 0.0).count() as f64;
    assert!((positive - n / 2.0).abs() <= Z * (n / 4.0).sqrt());
}
