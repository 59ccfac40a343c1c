//! toad-sim's dense solves, nalgebra (src/linalg.rs) next to the hand-written solvers it replaced
//! (tests/support/linalg_reference.rs), on the systems toad-sim solves: the tracker's 40 × 40
//! velocity normal matrix (40 right-hand sides, once per process) and the Savitzky–Golay Gram
//! matrices, 3 × 3 and 4 × 4 (once per filter). One run, so the ratios compare.
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};

#[path = "../src/linalg.rs"]
// Its unit-test module is compiled here under clippy --all-targets, without its #[test]s.
#[allow(unused_imports)]
mod linalg;
#[path = "../tests/support/linalg_reference.rs"]
mod reference;
#[path = "../tests/support/linalg_systems.rs"]
mod systems;

type Solver = fn(&[f64], &[f64], usize) -> Option<Vec<f64>>;

fn bench(c: &mut Criterion) {
    let (g, col) = systems::velocity_normal_matrix();
    let n = systems::NF;
    let rhs: Vec<Vec<f64>> = (0..n)
        .map(|k| (0..n).map(|r| systems::DT * col(k, r)).collect())
        .collect();
    let mut group = c.benchmark_group("linalg_velocity_40x40_40rhs");
    for (name, solve) in [
        ("handwritten", reference::solve_spd as Solver),
        ("nalgebra", linalg::solve_spd as Solver),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                for r in &rhs {
                    black_box(solve(black_box(&g), r, n));
                }
            })
        });
    }
    group.finish();
    for (label, window, order, deriv) in [("savgol_3x3", 8, 2, 0), ("savgol_4x4", 5, 3, 2)] {
        let (g, d) = systems::savgol_system(window, order, deriv, 1.0);
        let m = order + 1;
        let mut group = c.benchmark_group(format!("linalg_{label}"));
        for (name, solve) in [
            ("handwritten", reference::solve_general as Solver),
            ("nalgebra", linalg::solve_general as Solver),
        ] {
            group.bench_function(name, |b| b.iter(|| solve(black_box(&g), black_box(&d), m)));
        }
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
