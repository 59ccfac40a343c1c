//! The smoothed inverse's normal-equation solve (n × n SPD, n = 8 for the NAVSIM horizon):
//! toad-kin's hand-written stack Cholesky next to nalgebra's, fixed-size (`SMatrix<f64, 8, 8>`,
//! on the stack) and dynamic (`DMatrix`, allocating), in one run so that the ratios are
//! comparable on these shared machines.
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};

#[path = "../tests/support/cholesky_reference.rs"]
mod reference;

const N: usize = 8;

fn bench(c: &mut Criterion) {
    let h = reference::normal_matrix(N, 1.0);
    let g: Vec<f64> = (0..N).map(|k| 7.0 + 0.3 * k as f64).collect();
    let mut group = c.benchmark_group("spd_solve_8");
    group.bench_function("handwritten", |b| {
        b.iter(|| {
            let mut hh = [0.0; N * N];
            let mut gg = [0.0; N];
            hh.copy_from_slice(black_box(&h));
            gg.copy_from_slice(black_box(&g));
            reference::cholesky_solve(&mut hh, &mut gg, N);
            gg
        })
    });
    group.bench_function("nalgebra_fixed", |b| {
        b.iter(|| {
            let m = SMatrix::<f64, N, N>::from_row_slice(black_box(&h));
            let rhs = SVector::<f64, N>::from_column_slice(black_box(&g));
            m.cholesky().map(|ch| ch.solve(&rhs))
        })
    });
    group.bench_function("nalgebra_dynamic", |b| {
        b.iter(|| {
            let m = DMatrix::from_row_slice(N, N, black_box(&h));
            let rhs = DVector::from_column_slice(black_box(&g));
            m.cholesky().map(|ch| ch.solve(&rhs))
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
