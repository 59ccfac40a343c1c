//! The deadline under a scorer of controlled cost: K = 100 (so the budget always binds), M = 64,
//! 8 proposals, a scorer that spins for a fixed time per call. Criterion times the calls; every
//! call's wall time is also kept, and p50, p99 and max against the budget are written as JSON to
//! `$TOAD_DEADLINE_SUMMARY` (default target/criterion/deadline/summary.json) for
//! `cargo xtask bench-latency`.
#![allow(missing_docs)] // criterion_group! generates undocumented functions
use std::fs;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, black_box, criterion_group, criterion_main};
use toad::{
    BatchFnScorer, Control, Horizon, KinematicModel, Optimizer, Pose, Problem, RewardError, Scorer,
    Stop, ToadConfig, Trajectory, TrajectoryBatch,
};

/// Scorer costs per call (µs) and budgets (ms) of the grid.
const COSTS_US: [u64; 5] = [250, 500, 1_000, 2_000, 5_000];
const BUDGETS_MS: [u64; 4] = [2, 5, 10, 20];

/// Busy-waits `cost` per call (a sleep's granularity is too coarse), then rates the end point.
fn spin_scorer(cost: Duration) -> impl Scorer<Observation = (), Features = ()> {
    BatchFnScorer::new(move |batch: TrajectoryBatch<'_>, scores: &mut [f64]| {
        let until = Instant::now() + cost;
        while Instant::now() < until {
            std::hint::spin_loop();
        }
        for (s, t) in scores.iter_mut().zip(batch.iter()) {
            let end: Pose = t[t.len() - 1];
            *s = -((end.x - 36.0).powi(2) + (end.y - 2.0).powi(2)) / 10.0;
        }
        Ok::<(), RewardError>(())
    })
}

fn proposals() -> Vec<Trajectory> {
    let model = KinematicModel::new(Horizon::NAVSIM);
    (0..8)
        .map(|i| {
            let controls = vec![Control::new(-1.0 + 0.3 * i as f64, 0.02 * i as f64 - 0.08); 8];
            Trajectory::new(model.rollout(&controls, 8.0).unwrap().into_parts().0)
        })
        .collect()
}

/// One grid cell's distribution of call times.
#[derive(serde::Serialize)]
struct Cell {
    scorer_us: u64,
    budget_ms: u64,
    calls: usize,
    p50_ns: u64,
    p99_ns: u64,
    max_ns: u64,
    /// Median number of CEM iterations per call.
    iterations_p50: usize,
    /// Share of calls that returned τ_base unscored (no time for the final selection).
    unscored_share: f64,
}

fn quantile(sorted: &[u64], q: f64) -> u64 {
    let rank = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

fn bench(c: &mut Criterion) {
    let proposals = proposals();
    let problem = Problem::new(&proposals, 3, 8.0);
    let mut cells = Vec::new();
    let mut group = c.benchmark_group("deadline");
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for cost_us in COSTS_US {
        for budget_ms in BUDGETS_MS {
            // The planner knows its scorer's cost per call (what it would measure once at start
            // up) and configures it as the estimate: the floor of the optimiser's predictions.
            let mut toad = Optimizer::new(ToadConfig {
                iterations: 100,
                deadline: Some(Duration::from_millis(budget_ms)),
                iteration_estimate: Some(Duration::from_micros(cost_us)),
                ..ToadConfig::default()
            })
            .unwrap();
            let mut scorer = spin_scorer(Duration::from_micros(cost_us));
            // The first call of an optimiser predicts from the estimate alone; it is left out of
            // the distribution.
            toad.optimize(&mut scorer, &(), &problem).unwrap();
            let mut times = Vec::new();
            let mut iterations = Vec::new();
            let mut unscored = 0usize;
            let id = BenchmarkId::new(format!("scorer_{cost_us}us"), format!("{budget_ms}ms"));
            group.bench_function(id, |b| {
                b.iter_custom(|calls| {
                    let mut total = Duration::ZERO;
                    for _ in 0..calls {
                        let began = Instant::now();
                        let out = toad
                            .optimize(&mut scorer, &(), black_box(&problem))
                            .unwrap();
                        let took = began.elapsed();
                        total += took;
                        times.push(took.as_nanos() as u64);
                        iterations.push(out.iterations.len());
                        unscored += usize::from(out.stop == Stop::DeadlineBeforeSelection);
                    }
                    total
                })
            });
            if times.is_empty() {
                continue; // filtered out on the command line
            }
            times.sort_unstable();
            iterations.sort_unstable();
            cells.push(Cell {
                scorer_us: cost_us,
                budget_ms,
                calls: times.len(),
                p50_ns: quantile(&times, 0.5),
                p99_ns: quantile(&times, 0.99),
                max_ns: *times.last().unwrap(),
                iterations_p50: iterations[iterations.len() / 2],
                unscored_share: unscored as f64 / times.len() as f64,
            });
        }
    }
    group.finish();
    let path = std::env::var_os("TOAD_DEADLINE_SUMMARY")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../../target/criterion/deadline/summary.json")
        });
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir).unwrap();
    }
    fs::write(&path, serde_json::to_string_pretty(&cells).unwrap()).unwrap();
    println!("deadline summary: {}", path.display());
}

criterion_group!(benches, bench);
criterion_main!(benches);
