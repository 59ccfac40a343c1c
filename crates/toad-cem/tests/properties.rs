//! Properties of one refit over random configurations, populations and values.

use proptest::prelude::*;
use std::cmp::Ordering;
use toad_cem::{Cem, CemConfig};

/// A value: mostly finite, sometimes NaN or ±∞, with frequent ties.
fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -10.0..10.0f64,
        2 => (-3i32..3).prop_map(f64::from),
        1 => Just(f64::NAN),
        1 => prop_oneof![Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
    ]
}

#[derive(Debug, Clone)]
struct Case {
    population: usize,
    elites: usize,
    smoothing: f64,
    mean: Vec<f64>,
    std: Vec<f64>,
    floor: Vec<f64>,
    seed: u64,
    values: Vec<f64>,
}

fn case() -> impl Strategy<Value = Case> {
    (1usize..6, 1usize..40)
        .prop_flat_map(|(dim, population)| {
            (
                Just(population),
                1..=population,
                prop_oneof![Just(1.0), 0.01..1.0f64],
                prop::collection::vec(-5.0..5.0f64, dim),
                prop::collection::vec(0.0..3.0f64, dim),
                prop::collection::vec(prop_oneof![Just(0.0), 0.0..0.5f64], dim),
                any::<u64>(),
                prop::collection::vec(value(), population),
            )
        })
        .prop_map(
            |(population, elites, smoothing, mean, std, floor, seed, values)| Case {
                population,
                elites,
                smoothing,
                mean,
                std,
                floor,
                seed,
                values,
            },
        )
}

fn build(c: &Case) -> Cem {
    let config = CemConfig {
        population: c.population,
        elites: c.elites,
        smoothing: c.smoothing,
    };
    Cem::new(config, &c.mean, &c.std, c.seed)
        .unwrap()
        .with_floor(&c.floor)
        .unwrap()
}

/// The reference ranking, by a full sort: finite values descending, then row index.
fn reference_elites(values: &[f64], elites: usize) -> Vec<usize> {
    let mut rows: Vec<usize> = (0..values.len()).collect();
    rows.sort_by(|&a, &b| {
        let key = |v: f64| if v.is_finite() { v } else { f64::NEG_INFINITY };
        let (fa, fb) = (values[a].is_finite(), values[b].is_finite());
        fb.cmp(&fa)
            .then(
                key(values[b])
                    .partial_cmp(&key(values[a]))
                    .unwrap_or(Ordering::Equal),
            )
            .then(a.cmp(&b))
    });
    rows.truncate(elites);
    rows
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn one_refit_obeys_the_update_rule(c in case()) {
        let mut cem = build(&c);
        let dim = c.mean.len();
        let mu0 = cem.mean().to_vec();
        let sigma0 = cem.std().to_vec();
        let samples = cem.sample().to_vec();
        let stats = cem.refit(&c.values).unwrap();

        let elites = reference_elites(&c.values, c.elites);
        prop_assert_eq!(cem.elite_indices(), elites.as_slice());
        prop_assert_eq!(stats.best_index, elites[0]);
        prop_assert_eq!(stats.non_finite, c.values.iter().filter(|v| !v.is_finite()).count());

        for j in 0..dim {
            let col: Vec<f64> = elites.iter().map(|&r| samples[r * dim + j]).collect();
            let lo = col.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = col.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mu = cem.mean()[j];
            let sigma = cem.std()[j];
            // μ lies in the hull of the elites and the old mean (exactly the elites' for α = 1).
            let (lo_all, hi_all) = if c.smoothing == 1.0 {
                (lo, hi)
            } else {
                (lo.min(mu0[j]), hi.max(mu0[j]))
            };
            let slack = 1e-12 * (1.0 + lo_all.abs().max(hi_all.abs()));
            prop_assert!(lo_all - slack <= mu && mu <= hi_all + slack,
                "dim {}: μ {} outside [{}, {}]", j, mu, lo_all, hi_all);
            prop_assert!(sigma >= c.floor[j], "dim {}: σ {} < ε {}", j, sigma, c.floor[j]);
            if c.elites == 1 {
                prop_assert_eq!(sigma.to_bits(), sigma0[j].to_bits());
            } else {
                // σ is at most the largest of the elites' spread, the old σ and ε.
                let bound = (hi - lo).max(sigma0[j]).max(c.floor[j]);
                prop_assert!(sigma <= bound * (1.0 + 1e-12) + 1e-300,
                    "dim {}: σ {} > {}", j, sigma, bound);
            }
        }
    }

    #[test]
    fn refits_are_deterministic(c in case(), iterations in 1usize..5) {
        let run = || {
            let mut cem = build(&c);
            let mut out = Vec::new();
            for _ in 0..iterations {
                out.extend(cem.sample().iter().map(|v| v.to_bits()));
                let s = cem.refit(&c.values).unwrap();
                out.extend([s.best_value.to_bits(), s.mean_value.to_bits(),
                    s.elite_spread.to_bits(), s.best_index as u64]);
                out.extend(cem.mean().iter().chain(cem.std()).map(|v| v.to_bits()));
            }
            out
        };
        prop_assert_eq!(run(), run());
    }
}
