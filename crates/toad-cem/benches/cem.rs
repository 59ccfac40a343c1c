//! One sample + refit iteration at the paper's size (M = 64, d = 16), and a full 5-iteration run;
//! and the sampling alone next to the `rand_distr::StandardNormal` + `Pcg64Mcg` loop that
//! `Cem::sample` used before its bulk ziggurat, so that one run compares the two (the machines
//! are shared and noisy: compare ratios within a run).

use std::hint::black_box;

use criterion::{Criterion, criterion_main};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;
use toad_cem::{Cem, CemConfig, PerSample};

const DIM: usize = 16;

fn paper_cem() -> Cem {
    Cem::new(CemConfig::default(), &[0.0; DIM], &[0.5; DIM], 1)
        .and_then(|cem| cem.with_floor(&[0.025; DIM]))
        .and_then(|cem| cem.with_bounds(&[-4.0; DIM], &[4.0; DIM]))
        .expect("valid configuration")
}

fn bench(c: &mut Criterion) {
    let mut cem = paper_cem();
    let mut values = vec![0.0; cem.config().population];
    c.bench_function("sample_refit_m64_d16", |b| {
        b.iter(|| {
            let samples = cem.sample();
            for (v, row) in values.iter_mut().zip(samples.chunks_exact(DIM)) {
                *v = -row[0] * row[0] - row[DIM - 1];
            }
            black_box(cem.refit(&values).expect("refit"))
        })
    });

    let mut cem = paper_cem();
    c.bench_function("sample_m64_d16", |b| b.iter(|| black_box(cem.sample()[0])));

    // The previous `Cem::sample`: one `StandardNormal` draw per entry, row by row, then
    // μ + σ·ξ clamped to the bounds.
    let (mean, std, lower, upper) = ([0.0; DIM], [0.5; DIM], [-4.0; DIM], [4.0; DIM]);
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let mut samples = vec![0.0; CemConfig::default().population * DIM];
    c.bench_function("legacy_standard_normal_sample_m64_d16", |b| {
        b.iter(|| {
            for row in samples.chunks_exact_mut(DIM) {
                for ((x, &mu), &sigma) in row.iter_mut().zip(&mean).zip(&std) {
                    let xi: f64 = rng.sample(StandardNormal);
                    *x = mu + sigma * xi;
                }
                for ((x, &lo), &hi) in row.iter_mut().zip(&lower).zip(&upper) {
                    *x = x.clamp(lo, hi);
                }
            }
            black_box(samples[0])
        })
    });

    let mut cem = paper_cem();
    let mut objective = PerSample::new(|x: &[f64]| -x.iter().map(|v| v * v).sum::<f64>());
    c.bench_function("run_5_iterations_m64_d16", |b| {
        b.iter(|| {
            cem.reset(&[0.3; DIM], &[0.5; DIM], 7).expect("reset");
            black_box(cem.run(&mut objective, 5).expect("run"))
        })
    });
}

mod group {
    // The macro defines a public function; inside a private module it needs no docs.
    criterion::criterion_group!(benches, super::bench);
}

criterion_main!(group::benches);
