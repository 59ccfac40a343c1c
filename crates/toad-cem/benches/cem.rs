//! One sample + refit iteration at the paper's size (M = 64, d = 16), and a full 5-iteration run.

use std::hint::black_box;

use criterion::{Criterion, criterion_main};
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
