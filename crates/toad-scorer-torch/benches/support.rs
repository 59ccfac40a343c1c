//! What the lockstep benches share: the fixture heads, their golden observation, and the
//! planner proposals every frame starts from.

// Each bench that includes this module uses part of it.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;

use toad::{Control, Horizon, KinematicModel, Scorer, Trajectory};
use toad_scorer_torch::tch::Tensor;
use toad_scorer_torch::{TorchFeatures, TorchScorer};

/// A file of fixtures/scorers.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/scorers")
        .join(name)
}

/// The golden observation of a fixture head (the inputs of its `encode`).
pub fn observation(head: &str) -> Vec<Tensor> {
    let golden: HashMap<String, Tensor> =
        Tensor::read_safetensors(fixture(&format!("{head}.golden.safetensors")))
            .expect("golden file")
            .into_iter()
            .collect();
    (0..)
        .map_while(|i| {
            golden
                .get(&format!("observation.{i}"))
                .map(Tensor::shallow_clone)
        })
        .collect()
}

/// The head on 2 intra-op threads and its golden observation encoded once per frame.
pub fn load(head: &str, frames: usize) -> (TorchScorer, Vec<TorchFeatures>) {
    let observation = observation(head);
    let mut scorer = TorchScorer::options()
        .intra_op_threads(2)
        .load(fixture(&format!("{head}.pt")))
        .expect("fixture loads");
    let features = (0..frames)
        .map(|_| scorer.encode(&observation).expect("encodes"))
        .collect();
    (scorer, features)
}

/// The ego speed of frame `frame` (m/s).
pub fn speed(frame: usize) -> f64 {
    5.0 + 0.1 * frame as f64
}

/// The constant controls of frame `frame`'s 16 proposals: a fan of accelerations and yaw rates.
pub fn proposal_controls(frame: usize) -> Vec<Vec<Control>> {
    (0..16)
        .map(|i| {
            let accel = -1.5 + 0.2 * i as f64 + 0.01 * frame as f64;
            let yaw_rate = 0.02 * (i as f64 - 8.0);
            vec![Control::new(accel, yaw_rate); 8]
        })
        .collect()
}

/// 16 proposals of a planner at `speed`: [`proposal_controls`] rolled out by BM.
pub fn proposals(speed: f64, frame: usize) -> Vec<Trajectory> {
    let model = KinematicModel::new(Horizon::NAVSIM);
    proposal_controls(frame)
        .into_iter()
        .map(|controls| {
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
