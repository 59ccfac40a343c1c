//! Scoring 64 trajectories with each fixture head, next to the module's own `forward` on a
//! prebuilt tensor, so the wrapper's overhead reads as a ratio.
//!
//! Run: `cargo xtask libtorch` for the environment, then
//! `cargo bench -p toad-scorer-torch --bench score`. After criterion's groups, an interleaved
//! A/B run prints the ratio of the medians (robust to other load on a shared machine).
//! `TOAD_BENCH_THREADS=n` sets libtorch's intra-op threads (default 2).

#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

mod support;

use std::collections::HashMap;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use toad_kin::Pose;
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::tch::{IValue, Tensor};
use toad_scorer_torch::{TorchFeatures, TorchScorer};

/// libtorch intra-op threads: `TOAD_BENCH_THREADS`, 2 by default (the machines' core count).
fn threads() -> usize {
    std::env::var("TOAD_BENCH_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2)
}

struct Case {
    name: &'static str,
    scorer: TorchScorer,
    features: TorchFeatures,
    poses: Vec<Pose>,
    /// The same trajectories as a ready float32 [64, n_p, 3] tensor.
    prebuilt: Tensor,
}

fn case(name: &'static str) -> Case {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scorers");
    let golden: HashMap<String, Tensor> =
        Tensor::read_safetensors(dir.join(format!("{name}.golden.safetensors")))
            .expect("golden file")
            .into_iter()
            .collect();
    let mut scorer = TorchScorer::options()
        .intra_op_threads(threads())
        .load(dir.join(format!("{name}.pt")))
        .expect("fixture loads");
    let observation: Vec<Tensor> = (0..)
        .map_while(|i| {
            golden
                .get(&format!("observation.{i}"))
                .map(Tensor::shallow_clone)
        })
        .collect();
    let features = scorer.encode(&observation).expect("encodes");
    let prebuilt = golden["trajectories"].contiguous();
    let n = prebuilt.numel();
    let mut flat = vec![0.0f32; n];
    prebuilt.copy_data(&mut flat, n);
    let poses = flat
        .chunks_exact(3)
        .map(|c| Pose::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2])))
        .collect();
    Case {
        name,
        scorer,
        features,
        poses,
        prebuilt,
    }
}

impl Case {
    fn wrapper(&mut self, scores: &mut [f64]) {
        let batch = TrajectoryBatch::new(&self.poses, self.scorer.steps()).unwrap();
        self.scorer.score(&self.features, batch, scores).unwrap();
    }

    fn module(&self) -> IValue {
        let _guard = toad_scorer_torch::tch::no_grad_guard();
        let traj = IValue::Tensor(self.prebuilt.shallow_clone());
        self.scorer
            .module()
            .method_is("forward", &[self.features.to_value(), traj])
            .unwrap()
    }
}

fn bench(c: &mut Criterion) {
    let mut cases = vec![case("small"), case("drivor")];
    for case in &mut cases {
        let m = case.poses.len() / case.scorer.steps();
        let mut scores = vec![0.0; m];
        let mut group = c.benchmark_group(format!("score_64/{}", case.name));
        if case.name == "drivor" {
            group
                .sample_size(30)
                .measurement_time(Duration::from_secs(8));
        }
        group.bench_function("module_forward", |b| b.iter(|| black_box(case.module())));
        group.bench_function("torch_scorer", |b| {
            b.iter(|| {
                case.wrapper(&mut scores);
                black_box(scores[0])
            })
        });
        group.finish();
    }
    for case in &mut cases {
        interleaved(case);
    }
}

/// Alternates module-only and wrapper calls and prints the medians and their ratio.
fn interleaved(case: &mut Case) {
    let m = case.poses.len() / case.scorer.steps();
    let mut scores = vec![0.0; m];
    let rounds = if case.name == "drivor" { 300 } else { 2000 };
    let (mut module, mut wrapper) = (Vec::with_capacity(rounds), Vec::with_capacity(rounds));
    for _ in 0..20 {
        black_box(case.module());
        case.wrapper(&mut scores);
    }
    for _ in 0..rounds {
        let t = Instant::now();
        black_box(case.module());
        module.push(t.elapsed());
        let t = Instant::now();
        case.wrapper(&mut scores);
        black_box(scores[0]);
        wrapper.push(t.elapsed());
    }
    let median = |v: &mut Vec<Duration>| {
        v.sort();
        v[v.len() / 2]
    };
    let (a, b) = (median(&mut module), median(&mut wrapper));
    // Beside criterion's own results, for `cargo xtask bench-latency` to report.
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../target/criterion")
        .join(format!("score_64_{}", case.name));
    let json = format!(
        "{:#}\n",
        serde_json::json!({
            "module_ns": a.as_nanos() as u64, "wrapper_ns": b.as_nanos() as u64,
            "rounds": rounds, "threads": threads(), "malloc_env": support::malloc_env(),
        })
    );
    if let Err(e) = std::fs::create_dir_all(&dir)
        .and_then(|()| std::fs::write(dir.join("interleaved.json"), json))
    {
        eprintln!("could not record the interleaved medians: {e}");
    }
    eprintln!(
        "interleaved {}: module forward {:?}, TorchScorer::score {:?}, overhead {:+.2} % ({} rounds, {} threads)",
        case.name,
        a,
        b,
        (b.as_secs_f64() / a.as_secs_f64() - 1.0) * 100.0,
        rounds,
        threads()
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
