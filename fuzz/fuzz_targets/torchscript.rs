//! The TorchScript loader on arbitrary bytes: a module that loads (its dry run passed) must also
//! score a batch on its example observation; anything else must be a typed error. The seeded,
//! stable version of this target is crates/toad-scorer-torch/tests/fuzz.rs (mutated fixtures).
#![no_main]
use toad_kin::Pose;
use toad_reward::TrajectoryBatch;
use toad_scorer_torch::TorchScorer;
use toad_scorer_torch::tch::IValue;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = toad_scorer_torch::set_intra_op_threads(1);
    let Ok(mut scorer) = TorchScorer::options().load_bytes(data, "fuzz input") else {
        return;
    };
    let poses = vec![Pose::default(); 2 * scorer.steps()];
    let batch = TrajectoryBatch::new(&poses, scorer.steps()).expect("whole trajectories");
    if let Ok(IValue::TensorList(observation)) = scorer
        .module()
        .method_is::<IValue>("example_observation", &[])
        && let Ok(features) = scorer.encode_observation(&observation)
    {
        let mut scores = [0.0; 2];
        let _ = scorer.score_batch(&features, batch, &mut scores);
    }
});
