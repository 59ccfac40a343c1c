//! The trained scorers of fixtures/learned/ (made by `cargo xtask train-scorers`): they load
//! with the manifest's digests, reproduce PyTorch's outputs at export (golden files), and their
//! aggregation weights can be switched through `set_weights`.

mod common;

use std::path::PathBuf;

use common::{fixture, max_err, observation, poses, values};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::tch::Tensor;
use toad_scorer_torch::{TorchScorer, TorchScorerError};

const TOL: f64 = 1e-5;
const V2: [f32; 6] = [10.0, 13.0, 6.0, 14.0, 15.0, 2.0];

fn learned(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/learned")
        .join(name)
}

fn manifest_sha(file: &str) -> String {
    let text = std::fs::read_to_string(learned("manifest.json")).unwrap();
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    m["files"][file].as_str().unwrap().to_string()
}

fn golden(name: &str) -> std::collections::HashMap<String, Tensor> {
    Tensor::read_safetensors(learned(&format!("{name}.golden.safetensors")))
        .unwrap()
        .into_iter()
        .collect()
}

fn check(name: &str) {
    let g = golden(name);
    let mut scorer = TorchScorer::options()
        .expect_sha256(manifest_sha(&format!("{name}.pt")))
        .load(learned(&format!("{name}.pt")))
        .expect("loads with the manifest's digest");
    assert!(scorer.supports_frames());
    assert_eq!(scorer.sub_score_names().map(<[String]>::len), Some(6));

    // The observation as plain f32 tokens, as toad-eval passes it.
    let obs = observation(&g, "observation.");
    let tokens = values(&obs[0]);
    let features = scorer.encode_slices(&[(&tokens, &[61, 16])]).unwrap();
    for (i, (a, b)) in features
        .tensors()
        .iter()
        .zip(&observation(&g, "features."))
        .enumerate()
    {
        let a: Vec<f64> = values(a).into_iter().map(f64::from).collect();
        let err = max_err(&a, &values(b));
        assert!(err <= TOL, "{name}: features.{i} differ by {err:e}");
    }
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).unwrap();
    let err = max_err(&scores, &values(&g["scores"]));
    assert!(err <= TOL, "{name}: v1 scores differ by {err:e}");
    let mut sub = vec![0.0; batch.len() * 6];
    scorer.sub_scores(&features, batch, &mut sub).unwrap();
    assert!(max_err(&sub, &values(&g["sub_scores"])) <= TOL);

    // Switching to the v2 weights changes the scores to PyTorch's v2 scores.
    scorer.set_aggregation_weights(&V2).unwrap();
    let mut v2 = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut v2).unwrap();
    let err = max_err(&v2, &values(&g["scores_v2"]));
    assert!(err <= TOL, "{name}: v2 scores differ by {err:e}");
    assert!(
        v2.iter().zip(&scores).any(|(a, b)| (a - b).abs() > 1e-3),
        "the weights matter"
    );

    // The same through the load option.
    let mut again = TorchScorer::options()
        .aggregation_weights(&V2)
        .load(learned(&format!("{name}.pt")))
        .unwrap();
    let f = again.encode(&obs).unwrap();
    let mut v2_again = vec![0.0; batch.len()];
    again.score(&f, batch, &mut v2_again).unwrap();
    assert_eq!(v2, v2_again);
}

#[test]
fn the_generalising_scorer_matches_pytorch() {
    check("generalising");
}

#[test]
fn the_fixed_vocabulary_scorer_matches_pytorch() {
    check("vocabulary");
}

#[test]
fn weights_need_a_set_weights_method_and_finite_values() {
    match TorchScorer::options()
        .aggregation_weights(&V2)
        .load(fixture("small.pt"))
    {
        Err(TorchScorerError::MissingMethod { method, .. }) => assert_eq!(method, "set_weights"),
        other => panic!("expected MissingMethod, got {other:?}"),
    }
    let mut scorer = TorchScorer::load(learned("generalising.pt")).unwrap();
    assert!(matches!(
        scorer.set_aggregation_weights(&[1.0, f32::NAN, 0.0, 5.0, 5.0, 2.0]),
        Err(TorchScorerError::Setting(_))
    ));
    // Five weights: the module itself refuses them, as a typed module error.
    assert!(matches!(
        scorer.set_aggregation_weights(&[1.0; 5]),
        Err(TorchScorerError::Module { .. })
    ));
}

#[test]
fn encode_slices_checks_lengths() {
    let mut scorer = TorchScorer::load(learned("generalising.pt")).unwrap();
    let short = vec![0.0f32; 61 * 16 - 1];
    match scorer.encode_slices(&[(&short, &[61, 16])]) {
        Err(TorchScorerError::Setting(msg)) => assert!(msg.contains("975 values"), "{msg}"),
        other => panic!("expected Setting, got {other:?}"),
    }
}
