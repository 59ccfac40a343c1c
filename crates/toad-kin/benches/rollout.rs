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
    c.bench_function("bm_rollout_unchecked_8x0.5s", |b| {
        b.iter(|| {
            model.rollout_unchecked(
                black_box(&controls),
                black_box(7.0),
                &mut poses,
                &mut speeds,
            )
        })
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
