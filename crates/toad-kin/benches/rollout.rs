//! BM and BM⁻¹ of one NAVSIM-horizon trajectory (8 steps of 0.5 s).
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use toad_kin::{Control, Horizon, KinematicModel, Pose};

fn bench(c: &mut Criterion) {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let controls: Vec<Control> = (0..8)
        .map(|k| Control::new(0.3 - 0.1 * k as f64, 0.04 * (k as f64 - 3.0)))
        .collect();
    let mut poses = vec![Pose::default(); 8];
    let mut speeds = vec![0.0; 8];
    c.bench_function("bm_rollout_8x0.5s", |b| {
        b.iter(|| {
            model.rollout_into(
                black_box(&controls),
                black_box(7.0),
                &mut poses,
                &mut speeds,
            )
        })
    });
    c.bench_function("bm_rollout_trusted_8x0.5s", |b| {
        b.iter(|| {
            model.rollout_trusted(
                black_box(&controls),
                black_box(7.0),
                &mut poses,
                &mut speeds,
            )
        })
    });
    // A CEM population: 64 rows of 8 controls, rolled out one by one and in lanes.
    let rows: Vec<f64> = (0..64 * 16)
        .map(|j| {
            if j % 2 == 0 {
                0.01 * (j % 37) as f64 - 0.2
            } else {
                0.002 * (j % 23) as f64 - 0.02
            }
        })
        .collect();
    let mut many_poses = vec![Pose::default(); 64 * 8];
    let mut many_speeds = vec![0.0; 64 * 8];
    c.bench_function("bm_64_rows_one_by_one", |b| {
        b.iter(|| {
            for (r, row) in black_box(&rows).chunks_exact(16).enumerate() {
                let mut u = [Control::default(); 8];
                for (k, pair) in row.chunks_exact(2).enumerate() {
                    u[k] = Control::new(pair[0], pair[1]);
                }
                let span = r * 8..(r + 1) * 8;
                model.rollout_trusted(
                    &u,
                    7.0,
                    &mut many_poses[span.clone()],
                    &mut many_speeds[span],
                );
            }
        })
    });
    c.bench_function("bm_64_rows_in_lanes", |b| {
        b.iter(|| model.rollout_rows(black_box(&rows), 7.0, &mut many_poses, &mut many_speeds))
    });
    model
        .rollout_into(&controls, 7.0, &mut poses, &mut speeds)
        .expect("valid input");
    let mut recovered = vec![Control::default(); 8];
    c.bench_function("bm_inverse_8x0.5s", |b| {
        b.iter(|| model.invert_into(black_box(&poses), black_box(7.0), &mut recovered))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
