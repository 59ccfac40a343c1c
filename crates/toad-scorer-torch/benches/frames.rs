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

mod support;

use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group};
use toad::{FrameRequest, Optimizer, Problem, ToadConfig, Trajectory};
use toad_scorer_torch::TorchFeatures;

use support::{load, proposals, record_skipped, speed, try_load};

/// Frames per call.
const FRAMES: [usize; 4] = [1, 4, 16, 64];

fn bench(c: &mut Criterion) {
    let max_frames = FRAMES[FRAMES.len() - 1];
    let plans: Vec<Vec<Trajectory>> = (0..max_frames).map(|b| proposals(speed(b), b)).collect();
    for head in [
        "small",
        "drivor",
        "drivor_folded",
        "drivor_packed",
        "drivor_bf16",
        "drivor_bf16_packed",
        "drivor_int8",
    ] {
        let (mut scorer, features) = match try_load(head, max_frames) {
            Ok(loaded) => loaded,
            Err(reason) => {
                record_skipped(&format!("frames_{head}"), &reason);
                continue;
            }
        };
        let mut group = c.benchmark_group(format!("frames_{head}"));
        group.sample_size(10).warm_up_time(Duration::from_secs(1));
        for &frames in &FRAMES {
            let requests: Vec<FrameRequest<'_, TorchFeatures>> = (0..frames)
                .map(|b| FrameRequest {
                    features: &features[b],
                    problem: Problem::new(&plans[b], 0, speed(b)),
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
    let plans: Vec<Vec<Trajectory>> = (0..16).map(|b| proposals(speed(b), b)).collect();
    for head in heads {
        let (mut scorer, features) = load(head, 16);
        let requests = |frames: usize| -> Vec<FrameRequest<'_, TorchFeatures>> {
            (0..frames)
                .map(|b| FrameRequest {
                    features: &features[b],
                    problem: Problem::new(&plans[b], 0, speed(b)),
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

/// The file under target/criterion that records this bench's malloc settings
/// (`cargo xtask bench-latency` reads it).
const MALLOC_ENV_FILE: &str = "frames_malloc_env.json";

fn main() {
    if let Ok(rounds) = std::env::var("TOAD_FRAMES_INTERLEAVED") {
        let rounds = rounds
            .parse()
            .expect("TOAD_FRAMES_INTERLEAVED: a number of rounds");
        let heads = std::env::var("TOAD_FRAMES_HEADS").unwrap_or_else(|_| "drivor_bf16".into());
        interleaved(rounds, &heads.split(',').collect::<Vec<_>>());
        return;
    }
    // Beside criterion's results: the malloc settings they were measured under.
    let env_file = support::criterion_dir(MALLOC_ENV_FILE);
    std::fs::create_dir_all(env_file.parent().expect("under target/criterion"))
        .and_then(|()| std::fs::write(&env_file, format!("{:#}\n", support::malloc_env())))
        .unwrap_or_else(|e| panic!("writing {}: {e}", env_file.display()));
    benches();
    Criterion::default().configure_from_args().final_summary();
}
