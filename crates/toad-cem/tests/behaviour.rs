//! Sampling, refitting, ranking, determinism and the objective adapters.

mod common;

use common::tables::R;
use toad_cem::{
    BatchObjective, Cem, CemConfig, CemError, Counting, FnObjective, IterationStats, PerSample,
    RunError,
};

fn config(population: usize, elites: usize, smoothing: f64) -> CemConfig {
    CemConfig {
        population,
        elites,
        smoothing,
    }
}

fn bits(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

fn stats_bits(s: &IterationStats) -> [u64; 7] {
    [
        s.best_value.to_bits(),
        s.best_index as u64,
        s.mean_value.to_bits(),
        s.elite_mean_value.to_bits(),
        s.worst_elite_value.to_bits(),
        s.non_finite as u64,
        s.elite_spread.to_bits(),
    ]
}

/// A mildly multimodal objective, so that runs explore and differ between seeds.
fn wavy(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(j, v)| (3.0 * v).sin() - 0.1 * (v - j as f64 * 0.1).powi(2))
        .sum()
}

/// Writes `rows` (row-major) over the fresh samples, as a caller repairing them would.
fn overwrite(cem: &mut Cem, rows: &[f64]) {
    cem.sample().copy_from_slice(rows);
}

#[test]
fn samples_are_mean_plus_std_times_row_major_standard_normals() {
    // Against the plain scalar re-implementation of the generator in tests/common: row-major,
    // x = μ + σ·ξ bit for bit, over several fills (the streams carry on between calls), with an
    // odd population size (so the streams end a fill unevenly) and, later, bounds; in 3
    // dimensions and in 6 (a block of four columns plus two, as `sample` splits them).
    // (μ, σ, lower, upper)
    type Case = (
        &'static [f64],
        &'static [f64],
        &'static [f64],
        &'static [f64],
    );
    let cases: [Case; 2] = [
        (
            &[1.0, -2.0, 0.5],
            &[0.5, 2.0, 0.0],
            &[0.0, -3.0, 0.5],
            &[1.5, 0.0, 0.5],
        ),
        (
            &[1.0, -2.0, 0.5, 0.0, 3.0, -0.25],
            &[0.5, 2.0, 0.0, 1.0, 1e-3, 4.0],
            &[0.0, -3.0, 0.5, -1.0, 2.0, -5.0],
            &[1.5, 0.0, 0.5, 2.0, 3.0, 1.0],
        ),
    ];
    for (mean, std, lower, upper) in cases {
        let dim = mean.len();
        let population = 2001;
        let mut cem = Cem::new(config(population, 2, 1.0), mean, std, 99).unwrap();
        let mut reference = common::Reference::new(99);
        let mut tail_values = 0;
        for fill in 0..8 {
            let bounded = fill >= 4;
            if bounded {
                cem.set_bounds(lower, upper).unwrap();
            }
            let samples = cem.sample().to_vec();
            let xi = reference.fill(population * dim);
            for r in 0..population {
                for j in 0..dim {
                    let mut expected = mean[j] + std[j] * xi[r * dim + j];
                    if bounded {
                        expected = expected.clamp(lower[j], upper[j]);
                    }
                    assert_eq!(
                        samples[r * dim + j].to_bits(),
                        expected.to_bits(),
                        "d {dim} fill {fill} row {r} dim {j}"
                    );
                }
            }
            tail_values += xi.iter().filter(|v| v.abs() > R).count();
            assert_eq!(cem.samples(), samples.as_slice());
            assert_eq!(cem.sample_row(4).unwrap(), &samples[4 * dim..5 * dim]);
            assert!(cem.sample_row(population).is_none());
        }
        // The comparison covered the slow path: wedges, the tail and further attempts.
        assert!(reference.slow_values > 100, "{}", reference.slow_values);
        assert!(tail_values > 0);
    }
}

#[test]
fn sample_moments_match_the_gaussian() {
    let mean = [3.0, -1.0];
    let std = [0.5, 2.0];
    let mut cem = Cem::new(config(20_000, 1, 1.0), &mean, &std, 5).unwrap();
    let samples = cem.sample();
    for j in 0..2 {
        let col: Vec<f64> = samples.chunks_exact(2).map(|r| r[j]).collect();
        let m = col.iter().sum::<f64>() / col.len() as f64;
        let s = (col.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / col.len() as f64).sqrt();
        assert!(
            (m - mean[j]).abs() < 4.0 * std[j] / 141.0,
            "dim {j}: mean {m}"
        );
        assert!((s / std[j] - 1.0).abs() < 0.03, "dim {j}: std {s}");
    }
}

#[test]
fn one_seed_is_bit_identical_and_seeds_differ() {
    let run = |seed: u64| {
        let mut cem = Cem::new(config(32, 6, 0.8), &[0.2; 6], &[0.7; 6], seed)
            .unwrap()
            .with_floor(&[0.01; 6])
            .unwrap()
            .with_bounds(&[-2.0; 6], &[2.0; 6])
            .unwrap();
        let stats = cem.run(&mut PerSample::new(wavy), 12).unwrap();
        let stats: Vec<[u64; 7]> = stats.iter().map(stats_bits).collect();
        (
            bits(cem.mean()),
            bits(cem.std()),
            bits(cem.samples()),
            stats,
        )
    };
    let a = run(2024);
    let b = run(2024);
    assert_eq!(a, b);
    let c = run(2025);
    assert_ne!(a.0, c.0);
    assert_ne!(a.2, c.2);
}

#[test]
fn reset_behaves_like_a_new_cem() {
    let build = |mean: &[f64], seed| {
        Cem::new(config(16, 4, 0.6), mean, &[0.3, 0.1, 0.2], seed)
            .unwrap()
            .with_floor(&[0.05, 0.15, 0.0])
            .unwrap()
            .with_bounds(&[-1.0; 3], &[1.5; 3])
            .unwrap()
    };
    let mut reused = build(&[0.0; 3], 1);
    reused.run(&mut PerSample::new(wavy), 7).unwrap();
    reused
        .reset(&[0.4, -0.2, 0.9], &[0.3, 0.1, 0.2], 77)
        .unwrap();
    assert!(reused.elite_indices().is_empty());
    assert!(reused.values().iter().all(|v| v.is_nan()));
    let mut fresh = build(&[0.4, -0.2, 0.9], 77);
    // σ0 was raised to the floor in both.
    assert_eq!(fresh.std(), &[0.3, 0.15, 0.2]);
    assert_eq!(bits(reused.std()), bits(fresh.std()));
    let a = reused.run(&mut PerSample::new(wavy), 5).unwrap();
    let b = fresh.run(&mut PerSample::new(wavy), 5).unwrap();
    assert_eq!(a, b);
    assert_eq!(bits(reused.mean()), bits(fresh.mean()));
    assert_eq!(bits(reused.samples()), bits(fresh.samples()));
}

#[test]
fn every_sample_respects_the_bounds() {
    let lower = [-1.0, 0.0, 2.0, -0.5];
    let upper = [1.0, 0.5, 2.0, 3.0];
    // The mean starts outside the box in three dimensions; it is clamped when sampled.
    let mut cem = Cem::new(config(64, 8, 1.0), &[5.0, -3.0, 0.0, 0.0], &[2.0; 4], 8)
        .unwrap()
        .with_bounds(&lower, &upper)
        .unwrap();
    let mut clamped = 0;
    // Pushes towards +∞ in every dimension, so the upper bounds are hit often.
    let mut objective = PerSample::new(|x: &[f64]| x.iter().sum());
    for _ in 0..20 {
        cem.step(&mut objective).unwrap();
        for row in cem.samples().chunks_exact(4) {
            for j in 0..4 {
                assert!(lower[j] <= row[j] && row[j] <= upper[j], "{row:?}");
                clamped += usize::from(row[j] == lower[j] || row[j] == upper[j]);
            }
        }
    }
    assert!(clamped > 64 * 20, "clamping happened: {clamped}");
    assert_eq!(cem.bounds(), Some((&lower[..], &upper[..])));
    // Dimension 2 has a zero-width box: its elites have no spread.
    assert_eq!(cem.mean()[2], 2.0);
}

#[test]
fn std_never_drops_below_the_floor() {
    let floor = [0.2, 0.0, 1e-3];
    let mut cem = Cem::new(config(40, 5, 1.0), &[0.0; 3], &[1.0; 3], 4)
        .unwrap()
        .with_floor(&floor)
        .unwrap();
    let mut objective = PerSample::new(|x: &[f64]| -x.iter().map(|v| v * v).sum::<f64>());
    let mut on_floor = [0usize; 3];
    for _ in 0..60 {
        cem.step(&mut objective).unwrap();
        for (j, (s, f)) in cem.std().iter().zip(&floor).enumerate() {
            assert!(s >= f, "σ {s} below ε {f}");
            on_floor[j] += usize::from(s == f);
        }
    }
    // The quadratic collapses the elites, so the floor binds (σ = ε exactly) again and again and
    // keeps σ near ε; without a floor σ collapses.
    assert!(on_floor[0] > 20 && on_floor[2] > 20, "{on_floor:?}");
    assert!(cem.std()[0] < 0.5 && cem.std()[2] < 5e-3, "{:?}", cem.std());
    assert!(cem.std()[1] < 1e-4, "{:?}", cem.std());
}

#[test]
fn floor_raises_the_initial_std() {
    let cem = Cem::new(config(4, 2, 1.0), &[0.0; 3], &[0.0, 0.5, 2.0], 0)
        .unwrap()
        .with_floor(&[0.1, 0.6, 0.1])
        .unwrap();
    assert_eq!(cem.std(), &[0.1, 0.6, 2.0]);
    assert_eq!(cem.floor(), &[0.1, 0.6, 0.1]);
}

#[test]
fn full_smoothing_refits_exactly_to_the_elites() {
    let mut cem = Cem::new(config(6, 3, 1.0), &[10.0, 10.0], &[1.0, 1.0], 1)
        .unwrap()
        .with_floor(&[0.0, 0.9])
        .unwrap();
    #[rustfmt::skip]
    let rows = [
        0.0, 0.0,
        1.0, 4.0,
        9.0, 9.0,
        2.0, 4.0,
        4.5, 4.0,
        -7.0, 1.0,
    ];
    overwrite(&mut cem, &rows);
    let values = [0.0, 5.0, -1.0, 7.0, 6.0, 1.0];
    let stats = cem.refit(&values).unwrap();
    assert_eq!(cem.elite_indices(), &[3, 4, 1]);
    assert_eq!(cem.mean(), &[2.5, 4.0]);
    // Population std (ddof = 0) of {2, 4.5, 1}; dimension 1 has none and sits on its floor.
    let var: f64 = [2.0f64, 4.5, 1.0]
        .iter()
        .map(|v| (v - 2.5) * (v - 2.5))
        .sum::<f64>()
        / 3.0;
    assert!((cem.std()[0] - var.sqrt()).abs() < 1e-15);
    assert_eq!(cem.std()[1], 0.9);
    assert_eq!(stats.best_index, 3);
    assert_eq!(stats.best_value, 7.0);
    assert_eq!(stats.worst_elite_value, 5.0);
    assert_eq!(stats.elite_mean_value, 6.0);
    assert_eq!(stats.mean_value, 3.0);
    assert_eq!(stats.non_finite, 0);
    assert!((stats.elite_spread - (var.sqrt() + 0.9) / 2.0).abs() < 1e-15);
}

#[test]
fn partial_smoothing_moves_a_fraction_of_the_way() {
    let alpha = 0.25;
    let mut cem = Cem::new(config(4, 2, alpha), &[8.0, -4.0], &[2.0, 1.0], 1)
        .unwrap()
        .with_floor(&[0.0, 0.5])
        .unwrap();
    overwrite(&mut cem, &[0.0, 0.0, 1.0, 2.0, 3.0, 2.0, 100.0, 100.0]);
    cem.refit(&[1.0, 3.0, 2.0, -5.0]).unwrap();
    // Elites are rows 1 and 2: m = (2, 2), s = (1, 0) → max(s, ε) = (1, 0.5).
    let expected_mean = [
        alpha * 2.0 + (1.0 - alpha) * 8.0,
        alpha * 2.0 + (1.0 - alpha) * -4.0,
    ];
    let expected_std = [
        alpha * 1.0 + (1.0 - alpha) * 2.0,
        alpha * 0.5 + (1.0 - alpha) * 1.0,
    ];
    for j in 0..2 {
        assert!((cem.mean()[j] - expected_mean[j]).abs() < 1e-12);
        assert!((cem.std()[j] - expected_std[j]).abs() < 1e-12);
    }
    assert!(
        cem.mean()[0] > 6.0,
        "only a quarter of the way to the elites"
    );
}

#[test]
fn a_single_elite_keeps_sigma() {
    for alpha in [1.0, 0.5] {
        let mut cem = Cem::new(config(5, 1, alpha), &[0.0; 3], &[0.3, 0.7, 1.1], 3).unwrap();
        let sigma = bits(cem.std());
        let mut objective = PerSample::new(|x: &[f64]| -(x[0] - 1.0).abs());
        for _ in 0..4 {
            let stats = cem.step(&mut objective).unwrap();
            assert_eq!(bits(cem.std()), sigma);
            assert_eq!(stats.best_value, stats.worst_elite_value);
        }
        if alpha == 1.0 {
            let best = cem.elite_indices()[0];
            assert_eq!(cem.mean(), cem.sample_row(best).unwrap());
        }
    }
}

#[test]
fn non_finite_values_rank_last() {
    let mut cem = Cem::new(config(8, 3, 1.0), &[0.0; 2], &[1.0; 2], 6).unwrap();
    let rows: Vec<f64> = (0..8).flat_map(|r| [r as f64, -(r as f64)]).collect();
    overwrite(&mut cem, &rows);
    // The "best" looking entries are NaN and +∞; the finite ones are 4 > 3 = 3 > ... .
    let values = [
        f64::NAN,
        f64::INFINITY,
        f64::NAN,
        3.0,
        f64::NEG_INFINITY,
        4.0,
        -1e300,
        3.0,
    ];
    let stats = cem.refit(&values).unwrap();
    assert_eq!(cem.elite_indices(), &[5, 3, 7]);
    assert_eq!(cem.mean(), &[5.0, -5.0]);
    assert_eq!(stats.best_index, 5);
    assert_eq!(stats.non_finite, 4);
    assert_eq!(stats.mean_value, (3.0 + 4.0 - 1e300 + 3.0) / 4.0);
    assert_eq!(stats.worst_elite_value, 3.0);

    // With fewer finite values than elites, non-finite ones fill up in row order.
    overwrite(&mut cem, &rows);
    let values = [
        f64::NAN,
        1.0,
        f64::INFINITY,
        f64::NAN,
        0.0,
        f64::NAN,
        2.0,
        f64::NAN,
    ];
    let stats = cem.refit(&values).unwrap();
    assert_eq!(cem.elite_indices(), &[6, 1, 4]);
    overwrite(&mut cem, &rows);
    let stats2 = cem
        .refit(&[f64::NAN, 1.0, f64::NAN, 2.0, f64::NAN, 0.0, 0.5, 0.5])
        .unwrap();
    assert_eq!(cem.elite_indices(), &[3, 1, 6]);
    assert!(stats.elite_mean_value == 1.0 && stats2.elite_mean_value == 3.5 / 3.0);
}

#[test]
fn all_nan_values_still_refit_deterministically() {
    let run = || {
        let mut cem = Cem::new(config(10, 4, 1.0), &[1.0; 3], &[0.5; 3], 12).unwrap();
        let mut elites = Vec::new();
        let mut stats = Vec::new();
        for _ in 0..3 {
            let rows = cem.sample().to_vec();
            let expected_mean: Vec<f64> = (0..3)
                .map(|j| (0..4).map(|r| rows[r * 3 + j]).sum::<f64>() / 4.0)
                .collect();
            let s = cem.refit(&[f64::NAN; 10]).unwrap();
            assert_eq!(cem.elite_indices(), &[0, 1, 2, 3]);
            for (m, e) in cem.mean().iter().zip(&expected_mean) {
                assert!((m - e).abs() < 1e-15);
            }
            assert!(s.best_value.is_nan() && s.mean_value.is_nan());
            assert!(s.elite_mean_value.is_nan() && s.worst_elite_value.is_nan());
            assert_eq!((s.best_index, s.non_finite), (0, 10));
            elites.push(bits(cem.mean()));
            stats.push(stats_bits(&s));
        }
        (elites, stats)
    };
    assert_eq!(run(), run());
}

#[test]
fn ties_go_to_the_lower_row() {
    let mut cem = Cem::new(config(6, 2, 1.0), &[0.0], &[1.0], 0).unwrap();
    overwrite(&mut cem, &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    cem.refit(&[1.0, 2.0, 1.0, 2.0, 2.0, -0.0]).unwrap();
    assert_eq!(cem.elite_indices(), &[1, 3]);
    overwrite(&mut cem, &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    cem.refit(&[-1.0, 0.0, -0.0, -3.0, 0.0, -0.0]).unwrap();
    assert_eq!(cem.elite_indices(), &[1, 2]);
}

#[test]
fn elites_equal_to_population_use_everyone() {
    let mut cem = Cem::new(config(3, 3, 1.0), &[0.0], &[1.0], 0).unwrap();
    overwrite(&mut cem, &[1.0, 2.0, 6.0]);
    cem.refit(&[0.0, 2.0, 1.0]).unwrap();
    assert_eq!(cem.elite_indices(), &[1, 2, 0]);
    assert_eq!(cem.mean(), &[3.0]);
}

#[test]
fn run_makes_one_batch_call_per_iteration() {
    let mut cem = Cem::new(config(24, 4, 1.0), &[0.0; 5], &[1.0; 5], 21).unwrap();
    let mut objective = Counting::new(PerSample::new(wavy));
    let stats = cem.run(&mut objective, 9).unwrap();
    assert_eq!(stats.len(), 9);
    assert_eq!(objective.calls(), 9);
    assert_eq!(objective.samples(), 9 * 24);
    // The recorded values are the last population's.
    let last: Vec<f64> = cem.samples().chunks_exact(5).map(wavy).collect();
    assert_eq!(cem.values(), last.as_slice());
    assert_eq!(stats[8].best_value, last[stats[8].best_index]);
    objective.reset_counts();
    assert_eq!((objective.calls(), objective.samples()), (0, 0));
    assert!(cem.run(&mut objective, 0).unwrap().is_empty());
    assert_eq!(objective.calls(), 0);
}

#[test]
fn closures_are_objectives_and_their_errors_surface() {
    let mut cem = Cem::new(config(8, 2, 1.0), &[0.0; 2], &[1.0; 2], 1).unwrap();
    let mut seen_dim = 0;
    let mut calls = 0;
    let mut objective = FnObjective::new(|x: &[f64], d: usize, v: &mut [f64]| {
        seen_dim = d;
        calls += 1;
        if calls == 3 {
            return Err(format!("scorer offline at call {calls}"));
        }
        assert_eq!(x.len(), v.len() * d);
        for (out, row) in v.iter_mut().zip(x.chunks_exact(d)) {
            *out = -row[0].abs();
        }
        Ok(())
    });
    cem.run(&mut objective, 2).unwrap();
    let mean = bits(cem.mean());
    let err = cem.run(&mut objective, 5).unwrap_err();
    assert_eq!(
        err,
        RunError::Objective("scorer offline at call 3".to_string())
    );
    assert!(err.to_string().contains("objective"), "{err}");
    assert_eq!(bits(cem.mean()), mean, "a failed evaluation leaves μ alone");
    let _ = objective.into_inner();
    assert_eq!(seen_dim, 2);
}

#[test]
fn unwritten_values_rank_as_worst() {
    let mut cem = Cem::new(config(10, 3, 1.0), &[0.0], &[1.0], 1).unwrap();
    // Values only the odd rows.
    let mut objective = FnObjective::new(|_: &[f64], _: usize, v: &mut [f64]| {
        for (i, out) in v.iter_mut().enumerate().filter(|(i, _)| i % 2 == 1) {
            *out = i as f64;
        }
        Ok::<(), ()>(())
    });
    let stats = cem.step(&mut objective).unwrap();
    assert_eq!(cem.elite_indices(), &[9, 7, 5]);
    assert_eq!(stats.non_finite, 5);
}

#[test]
fn cem_errors_surface_through_run() {
    // Huge σ without bounds overflows samples to ±∞; an objective that prefers those rows makes
    // them elites, and the refit refuses them.
    let mut cem = Cem::new(config(16, 4, 1.0), &[1e308], &[1e308], 3).unwrap();
    let mut objective = PerSample::new(|x: &[f64]| if x[0].is_finite() { 0.0 } else { 1.0 });
    let err = cem.run(&mut objective, 1).unwrap_err();
    assert!(
        matches!(
            err,
            RunError::Cem(CemError::NonFiniteSample { index: 0, .. })
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("CEM"), "{err}");
    assert_eq!(cem.mean(), &[1e308]);
}

#[test]
fn objective_adapters_work_by_mutable_reference() {
    fn evaluate_twice<O: BatchObjective>(mut o: O) -> Result<(), O::Error> {
        let mut v = [0.0; 2];
        o.evaluate(&[1.0, 2.0], 1, &mut v)?;
        o.evaluate(&[1.0, 2.0], 1, &mut v)
    }
    let mut counting = Counting::new(PerSample::new(|x: &[f64]| x[0]));
    evaluate_twice(&mut counting).unwrap();
    assert_eq!((counting.calls(), counting.samples()), (2, 4));
    let mut values = [0.0; 3];
    PerSample::new(|x: &[f64]| x.len() as f64)
        .evaluate(&[], 0, &mut values)
        .unwrap();
    assert_eq!(values, [0.0; 3]);
    assert_eq!(
        counting.into_inner().evaluate(&[5.0], 1, &mut values[..1]),
        Ok(())
    );
    assert_eq!(values[0], 5.0);
}

#[test]
fn config_serde_round_trip_and_defaults() {
    let default = CemConfig::default();
    assert_eq!(
        (default.population, default.elites, default.smoothing),
        (64, 8, 1.0)
    );
    assert_eq!(default.validate(), Ok(()));
    let json = serde_json::to_string(&config(32, 4, 0.5)).unwrap();
    assert_eq!(
        serde_json::from_str::<CemConfig>(&json).unwrap(),
        config(32, 4, 0.5)
    );
    let partial: CemConfig = serde_json::from_str(r#"{"population": 128}"#).unwrap();
    assert_eq!(partial, config(128, 8, 1.0));
    let stats = IterationStats {
        best_value: 1.5,
        best_index: 3,
        mean_value: -0.25,
        elite_mean_value: 1.0,
        worst_elite_value: 0.5,
        non_finite: 2,
        elite_spread: 0.125,
    };
    let back: IterationStats =
        serde_json::from_str(&serde_json::to_string(&stats).unwrap()).unwrap();
    assert_eq!(back, stats);
}

#[test]
fn in_place_setters_reconfigure_a_reused_cem() {
    let mut cem = Cem::new(config(8, 2, 1.0), &[0.0; 2], &[0.1, 1.0], 4).unwrap();
    cem.set_floor(&[0.3, 0.2]).unwrap();
    assert_eq!(cem.std(), &[0.3, 1.0]);
    cem.set_bounds(&[-0.1, 0.0], &[0.1, 0.5]).unwrap();
    assert!(
        cem.sample()
            .chunks_exact(2)
            .all(|r| r[0].abs() <= 0.1 && (0.0..=0.5).contains(&r[1]))
    );
    cem.set_bounds(&[5.0, 5.0], &[5.0, 6.0]).unwrap();
    assert!(
        cem.sample()
            .chunks_exact(2)
            .all(|r| r[0] == 5.0 && r[1] >= 5.0)
    );
    cem.clear_bounds();
    assert_eq!(cem.bounds(), None);
    assert!(cem.sample().iter().any(|&v| v < 4.0));

    cem.set_config(config(8, 3, 0.5)).unwrap();
    assert_eq!(cem.config(), &config(8, 3, 0.5));
    cem.refit(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
        .unwrap();
    assert_eq!(cem.elite_indices(), &[7, 6, 5]);

    // A reused CEM with the same settings matches a fresh one exactly.
    let mut fresh = Cem::new(config(8, 3, 0.5), &[1.0; 2], &[0.5; 2], 9)
        .unwrap()
        .with_floor(&[0.3, 0.2])
        .unwrap();
    cem.reset(&[1.0; 2], &[0.5; 2], 9).unwrap();
    let a = cem.run(&mut PerSample::new(wavy), 4).unwrap();
    let b = fresh.run(&mut PerSample::new(wavy), 4).unwrap();
    assert_eq!(a, b);
    assert_eq!(bits(cem.mean()), bits(fresh.mean()));
}
