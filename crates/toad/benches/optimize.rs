//! One `optimize` call with a zero-cost scorer: the search's own cost (paper defaults M = 64,
//! E = 8; K = 5 and K = 100), against 64 proposals on NAVSIM's 8 × 0.5 s grid; and K = 5 with
//! the exact BM⁻¹ instead of the default smoothed one.
#![allow(missing_docs)] // criterion_group! generates undocumented functions
use criterion::{BenchmarkId, Criterion, black_box, criterion_group, criterion_main};
use toad::{
    Control, Horizon, Inverse, KinematicModel, Optimizer, Problem, ToadConfig, Trajectory,
    ZeroScorer,
};

/// A fan of 64 plausible proposals at 8 m/s: accelerations and yaw rates on a grid.
fn proposals() -> Vec<Trajectory> {
    let model = KinematicModel::new(Horizon::NAVSIM);
    (0..64)
        .map(|i| {
            let accel = -2.0 + 0.5 * (i % 8) as f64;
            let yaw_rate = -0.2 + 0.05 * (i / 8) as f64;
            let controls = vec![Control::new(accel, yaw_rate); 8];
            Trajectory::new(model.rollout(&controls, 8.0).unwrap().into_parts().0)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let proposals = proposals();
    let problem = Problem::new(&proposals, 27, 8.0).with_last_control(Control::new(0.2, 0.01));
    let mut group = c.benchmark_group("optimize_zero_scorer");
    for iterations in [5, 100] {
        let mut toad = Optimizer::new(ToadConfig {
            iterations,
            ..ToadConfig::default()
        })
        .unwrap();
        let mut scorer = ZeroScorer;
        group.bench_with_input(BenchmarkId::new("K", iterations), &iterations, |b, _| {
            b.iter(|| {
                toad.optimize(&mut scorer, &(), black_box(&problem))
                    .unwrap()
            })
        });
    }
    group.finish();
    // The same K = 5 call with the exact BM⁻¹ for the proposals: what the default smoothed one
    // costs on top (64 least-squares inversions at the init).
    let mut group = c.benchmark_group("optimize_zero_scorer_exact_inverse");
    let mut toad = Optimizer::new(ToadConfig {
        inverse: Inverse::Exact,
        ..ToadConfig::default()
    })
    .unwrap();
    let mut scorer = ZeroScorer;
    group.bench_with_input(BenchmarkId::new("K", 5), &5, |b, _| {
        b.iter(|| {
            toad.optimize(&mut scorer, &(), black_box(&problem))
                .unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
