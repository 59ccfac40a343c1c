//! `set_jit_profiling`: the learned scorer scores the same with libtorch's profiling executor
//! (after it has profiled and re-optimised each shape) as without it, to the bit. One test in
//! its own binary, because the mode is process-wide.

mod common;

use std::path::PathBuf;

use common::{observation, poses};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::tch::Tensor;
use toad_scorer_torch::{TorchScorer, set_jit_profiling};

fn learned(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/learned")
        .join(name)
}

/// The scores' bits of a few calls of different sizes, each made several times so that the
/// profiling executor has profiled the shape and runs its optimised graph by the last ones.
fn scores_bits() -> Vec<Vec<u64>> {
    let g: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(learned("generalising.golden.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let mut scorer = TorchScorer::load(learned("generalising.pt")).expect("loads");
    let features = scorer.encode(&observation(&g, "observation.")).unwrap();
    let traj = poses(&g["trajectories"]);
    let n = traj.len() / 8;
    assert!(n >= 4, "the golden file has {n} trajectories");
    let mut out = Vec::new();
    for m in [n, n / 2, 1] {
        let batch = TrajectoryBatch::new(&traj[..m * 8], 8).unwrap();
        for _ in 0..4 {
            let mut scores = vec![0.0; m];
            scorer.score(&features, batch, &mut scores).unwrap();
            out.push(scores.iter().map(|s| s.to_bits()).collect());
        }
    }
    out
}

#[test]
fn scores_are_the_same_to_the_bit_with_and_without_the_profiling_executor() {
    let profiled = scores_bits();
    set_jit_profiling(false).unwrap();
    let plain = scores_bits();
    set_jit_profiling(true).unwrap();
    assert_eq!(profiled.len(), plain.len());
    for (call, (a, b)) in profiled.iter().zip(&plain).enumerate() {
        assert_eq!(a, b, "call {call}: the executors' scores differ");
    }
    // The calls differ from each other (the check compares real scores, not constants).
    assert_ne!(profiled[0][0], profiled[0][1]);
}
