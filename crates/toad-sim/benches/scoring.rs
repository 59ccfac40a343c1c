//! Scoring speed: one trajectory on one scene (target ≤ 50 µs), and generating and scoring
//! 1 000 scenes × 64 trajectories with rayon (target ≤ 10 s on 2 cores); perception of one
//! frame's observation tokens (target well under 1 ms), on a scene seen before (the drivable
//! area's outline cached) and on a fresh one.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use rayon::prelude::*;
use toad_sim::{Benchmark, Family, Observation, SceneEval, Split, Vocabulary};

/// The evaluations of `bench`'s scenes.
fn evaluations(bench: &Benchmark) -> Vec<SceneEval> {
    let scenes = bench.generate_all().expect("scenes");
    scenes
        .into_iter()
        .map(|s| SceneEval::new(s).expect("valid scene"))
        .collect()
}

fn bench(c: &mut Criterion) {
    let vocab = Vocabulary::cluster(256, 3, 11).expect("vocabulary");
    let trajs: Vec<_> = vocab
        .trajectories()
        .iter()
        .step_by(4)
        .take(64)
        .cloned()
        .collect();
    let bench = Benchmark::new(Split::Navtest, Family::ALL.len(), 3);
    let scenes = evaluations(&bench);
    for s in &scenes {
        // Warm the per-scene caches (agent boxes, reference planner, expert).
        s.score(&s.expert).expect("score");
    }
    let mut g = c.benchmark_group("score");
    g.measurement_time(Duration::from_secs(5));
    for s in &scenes {
        g.bench_function(format!("one_trajectory/{}", s.family.name()), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % trajs.len();
                black_box(s.score(&trajs[i]).expect("score"))
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("perceive");
    g.measurement_time(Duration::from_secs(3));
    let navhard = evaluations(&Benchmark::new(Split::Navhard, Family::ALL.len(), 3));
    for (split, set) in [("navtest", &scenes), ("navhard", &navhard)] {
        for s in set.iter() {
            let name = format!("{}/{split}", s.family.name());
            g.bench_function(format!("cached/{name}"), |b| {
                let mut seed = 0;
                b.iter(|| {
                    seed += 1;
                    black_box(s.perceive(seed))
                })
            });
            g.bench_function(format!("fresh/{name}"), |b| {
                b.iter_batched(
                    || s.scene().clone(),
                    |fresh| black_box(Observation::perceive(&fresh, 1)),
                    criterion::BatchSize::SmallInput,
                )
            });
        }
    }
    g.finish();

    let mut g = c.benchmark_group("throughput");
    g.sample_size(10).measurement_time(Duration::from_secs(60));
    for split in [Split::Navtest, Split::Navhard] {
        g.bench_function(format!("generate_and_score_1000x64/{split:?}"), |b| {
            b.iter(|| {
                let bench = Benchmark::new(split, 1000, 17);
                let total: f64 = (0..1000)
                    .into_par_iter()
                    .map(|i| {
                        let scene = SceneEval::new(bench.scene(i).expect("scene")).expect("valid");
                        trajs
                            .iter()
                            .map(|t| scene.score(t).expect("score").pdms())
                            .sum::<f64>()
                    })
                    .sum();
                black_box(total)
            })
        });
    }
    g.finish();
}

// criterion_group! generates an undocumented function.
#[allow(missing_docs)]
mod group {
    use super::*;
    criterion_group!(benches, bench);
}
use group::benches;
criterion_main!(benches);
