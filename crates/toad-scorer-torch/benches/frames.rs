//! Throughput of TOAD's lockstep search with a TorchScript scorer: B frames optimised together
//! (K = 5, M = 64, 16 proposals each), one scorer call per iteration for all B×M samples. Criterion
//! reports frames per second (throughput in elements = frames).
//!
//! Run through `cargo xtask bench-latency` (it provisions libtorch), or with the environment of
//! `cargo xtask libtorch`: `cargo bench -p toad-scorer-torch --bench frames`.
//!
//! With `TOAD_FRAMES_INTERLEAVED=<rounds>` it skips criterion and times B = 1 and B = 16 calls
//! alternately, one by one (`TOAD_FRAMES_HEADS=drivor_bf16,drivor` picks the heads), and prints
//! their medians and the throughput ratio: on a shared, loaded machine a ratio taken this way
//! does not depend on when each group ran.

#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group};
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

/// B = 1 and B = 16 optimised alternately, `rounds` times each; prints medians and the ratio.
fn interleaved(rounds: usize, heads: &[&str]) {
    let pair = [1usize, 16];
    let plans: Vec<Vec<Trajectory>> = (0..16)
        .map(|b| proposals(5.0 + 0.1 * b as f64, b))
        .collect();
    for head in heads {
        let (mut scorer, features) = load(head, 16);
        let requests = |frames: usize| -> Vec<FrameRequest<'_, TorchFeatures>> {
            (0..frames)
                .map(|b| FrameRequest {
                    features: &features[b],
                    problem: Problem::new(&plans[b], 0, 5.0 + 0.1 * b as f64),
                    seed: b as u64,
                })
                .collect()
        };
        let reqs = [requests(pair[0]), requests(pair[1])];
        let mut optimizer = Optimizer::new(ToadConfig::default()).expect("valid config");
        let mut times = [Vec::new(), Vec::new()];
        for round in 0..rounds + 3 {
            for (i, r) in reqs.iter().enumerate() {
                let start = Instant::now();
                let results = optimizer.optimize_frames(&mut scorer, r);
                let t = start.elapsed().as_secs_f64();
                assert!(results.iter().all(|o| o.is_ok()));
                if round >= 3 {
                    times[i].push(t);
                }
            }
        }
        let fps: Vec<f64> = times
            .iter_mut()
            .zip(pair)
            .map(|(t, frames)| {
                t.sort_by(f64::total_cmp);
                frames as f64 / t[t.len() / 2]
            })
            .collect();
        println!(
            "{head}: B=1 {:.1} frames/s, B=16 {:.1} frames/s, ratio {:.2} ({rounds} rounds, medians)",
            fps[0],
            fps[1],
            fps[1] / fps[0]
        );
    }
}

criterion_group!(benches, bench);

fn main() {
    if let Ok(rounds) = std::env::var("TOAD_FRAMES_INTERLEAVED") {
        let rounds = rounds
            .parse()
            .expect("TOAD_FRAMES_INTERLEAVED: a number of rounds");
        let heads = std::env::var("TOAD_FRAMES_HEADS").unwrap_or_else(|_| "drivor_bf16".into());
        interleaved(rounds, &heads.split(',').collect::<Vec<_>>());
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
