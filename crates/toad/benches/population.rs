//! The population pass (BM, C_comf and C_anchor of all M samples of one iteration in one
//! column-major pass, W = 8 lanes) on each instruction set this CPU has, against the same work
//! done one sample at a time with toad-kin's and toad-reward's scalar functions. M = 64, n_p = 8.
//! `cargo xtask bench-latency` renders the ratios in docs/performance.md.
#![allow(missing_docs)] // criterion_group! generates undocumented functions
use criterion::{Criterion, black_box, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use toad::bench_internals::{Isa, PopulationPass, evaluate_population};
use toad::{Control, Horizon, KinematicModel, Objective, Pose, mean_squared_deviation};

const M: usize = 64;
const N: usize = 8;

fn bench(c: &mut Criterion) {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let objective = Objective::default();
    let mut rng = Pcg64Mcg::seed_from_u64(3);
    let anchor: Vec<f64> = (0..2 * N)
        .map(|j| {
            if j % 2 == 0 {
                rng.random_range(-1.0..1.0)
            } else {
                rng.random_range(-0.1..0.1)
            }
        })
        .collect();
    // Column-major samples around the anchor, as the CEM stores them: dimension j of sample i
    // at j·M + i.
    let mut samples = vec![0.0; 2 * N * M];
    for j in 0..2 * N {
        for i in 0..M {
            samples[j * M + i] = anchor[j] + rng.random_range(-0.5..0.5);
        }
    }
    let (speed, last_control) = (8.0, Control::new(0.2, 0.01));
    let pass = PopulationPass {
        model,
        speed,
        last_control,
        objective: &objective,
        anchor: &anchor,
    };
    let mut poses = vec![Pose::default(); M * N];
    let (mut anchor_costs, mut comfort_costs) = (vec![0.0; M], vec![0.0; M]);

    let mut group = c.benchmark_group("population_pass");
    group.bench_function("one_by_one", |b| {
        let mut row = vec![0.0; 2 * N];
        let mut controls = vec![Control::default(); N];
        let mut speeds = vec![0.0; N];
        b.iter(|| {
            for i in 0..M {
                for (j, x) in row.iter_mut().enumerate() {
                    *x = samples[j * M + i];
                }
                for (u, pair) in controls.iter_mut().zip(row.chunks_exact(2)) {
                    *u = Control::new(pair[0], pair[1]);
                }
                let rows = &mut poses[i * N..(i + 1) * N];
                model.rollout_trusted(&controls, speed, rows, &mut speeds);
                comfort_costs[i] = objective.comfort_cost_of(
                    &controls,
                    &speeds,
                    speed,
                    last_control,
                    model.horizon().dt(),
                );
                anchor_costs[i] = mean_squared_deviation(&row, &anchor);
            }
            black_box((&poses, &anchor_costs, &comfort_costs));
        })
    });
    for isa in Isa::available() {
        group.bench_function(isa.name(), |b| {
            b.iter(|| {
                evaluate_population(
                    isa,
                    &pass,
                    black_box(&samples),
                    &mut poses,
                    &mut anchor_costs,
                    &mut comfort_costs,
                );
                black_box((&poses, &anchor_costs, &comfort_costs));
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
