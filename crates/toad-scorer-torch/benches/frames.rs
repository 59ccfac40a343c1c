//! Throughput of TOAD's lockstep search with a TorchScript scorer: B frames optimised together
//! (K = 5, M = 64, 16 proposals each), one scorer call per iteration for all B×M samples. Criterion
//! reports frames per second (throughput in elements = frames).
//!
//! Run through `cargo xtask bench-latency` (it provisions libtorch), or with the environment of
//! `cargo xtask libtorch`: `cargo bench -p toad-scorer-torch --bench frames`.

#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use toad::{
    Control, FrameRequest, Horizon, KinematicModel, Optimizer, Problem, Scorer, ToadConfig,
    Trajectory,
};
use toad_scorer_torch::tch::Tensor;
use toad_scorer_torch::{TorchFeatures, TorchScorer};

/// Frames per call.
const FRAMES: [usize; 4] = [1, 4, 16, 64];

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/scorers")
        .join(name)
}

/// The head and its golden observation encoded once per frame.
fn load(head: &str, frames: usize) -> (TorchScorer, Vec<TorchFeatures>) {
    let golden: HashMap<String, Tensor> =
        Tensor::read_safetensors(fixture(&format!("{head}.golden.safetensors")))
            .expect("golden file")
            .into_iter()
            .collect();
    let observation: Vec<Tensor> = (0..)
        .map_while(|i| {
            golden
                .get(&format!("observation.{i}"))
                .map(Tensor::shallow_clone)
        })
        .collect();
    let mut scorer = TorchScorer::options()
        .intra_op_threads(2)
        .load(fixture(&format!("{head}.pt")))
        .expect("fixture loads");
    let features = (0..frames)
        .map(|_| scorer.encode(&observation).expect("encodes"))
        .collect();
    (scorer, features)
}

/// 16 proposals of a planner at `speed`: a fan of accelerations and yaw rates.
fn proposals(speed: f64, frame: usize) -> Vec<Trajectory> {
    let model = KinematicModel::new(Horizon::NAVSIM);
    (0..16)
        .map(|i| {
            let accel = -1.5 + 0.2 * i as f64 + 0.01 * frame as f64;
            let yaw_rate = 0.02 * (i as f64 - 8.0);
            let controls = vec![Control::new(accel, yaw_rate); 8];
            Trajectory::new(
                model
                    .rollout(&controls, speed)
                    .expect("finite")
                    .into_parts()
                    .0,
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let max_frames = FRAMES[FRAMES.len() - 1];
    let plans: Vec<Vec<Trajectory>> = (0..max_frames)
        .map(|b| proposals(5.0 + 0.1 * b as f64, b))
        .collect();
    for head in ["small", "drivor", "drivor_bf16"] {
        let (mut scorer, features) = load(head, max_frames);
        let mut group = c.benchmark_group(format!("frames_{head}"));
        group.sample_size(10).warm_up_time(Duration::from_secs(1));
        for &frames in &FRAMES {
            let requests: Vec<FrameRequest<'_, TorchFeatures>> = (0..frames)
                .map(|b| FrameRequest {
                    features: &features[b],
                    problem: Problem::new(&plans[b], 0, 5.0 + 0.1 * b as f64),
                    seed: b as u64,
                })
                .collect();
            let mut optimizer = Optimizer::new(ToadConfig::default()).expect("valid config");
            group.throughput(Throughput::Elements(frames as u64));
            group.bench_with_input(BenchmarkId::from_parameter(frames), &frames, |b, _| {
                b.iter(|| {
                    let results = optimizer.optimize_frames(&mut scorer, &requests);
                    assert!(
                        results
                            .iter()
                            .all(|r| r.as_ref().is_ok_and(|o| o.scorer_error.is_none()))
                    );
                    results
                })
            });
        }
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
