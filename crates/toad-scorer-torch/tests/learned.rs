//! The trained scorers of fixtures/learned/ (made by `cargo xtask train-scorers`): they load
//! with the manifest's digests, reproduce PyTorch's outputs at export (golden files), and their
//! aggregation weights can be switched through `set_weights`.

mod common;

use std::path::PathBuf;

use common::{
    Arch, fixture, log_pdms_tolerance, observation, perturb_first_trajectory_layer,
    plain_tolerance, poses, sub_score_tolerance, values, worst,
};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::tch::Tensor;
use toad_scorer_torch::{TorchFeatures, TorchScorer, TorchScorerError};

const V1: [f32; 6] = [1.0, 1.0, 0.0, 5.0, 5.0, 2.0];
const V2: [f32; 6] = [10.0, 13.0, 6.0, 14.0, 15.0, 2.0];

fn learned(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/learned")
        .join(name)
}

fn manifest() -> serde_json::Value {
    let text = std::fs::read_to_string(learned("manifest.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn manifest_sha(file: &str) -> String {
    manifest()["files"][file].as_str().unwrap().to_string()
}

fn golden(name: &str) -> std::collections::HashMap<String, Tensor> {
    Tensor::read_safetensors(learned(&format!("{name}.golden.safetensors")))
        .unwrap()
        .into_iter()
        .collect()
}

/// The learned scorers' shape, from the manifest train.py writes (its `CONFIG`) and the golden
/// inputs' shapes.
fn arch(g: &std::collections::HashMap<String, Tensor>) -> Arch {
    let a = &manifest()["architecture"];
    let get = |k: &str| a[k].as_u64().unwrap_or_else(|| panic!("architecture.{k}")) as usize;
    let tokens = g["observation.0"].size();
    Arch {
        d_in: tokens[1] as usize,
        d: get("d"),
        heads: get("heads"),
        scene_blocks: get("scene_blocks"),
        blocks: get("blocks"),
        scene_tokens: tokens[0] as usize,
        trajectories: g["trajectories"].size()[0] as usize,
        trajectory_in: a["trajectory_in"].as_u64().map_or(8 * 3, |v| v as usize),
        traj_hidden: get("traj_hidden"),
        score_hidden: get("score_hidden"),
        mlp_ratio: 4,
    }
}

/// The scores for `weights`, and their tolerance from this module's own sub-scores.
fn scores_and_tolerance(
    scorer: &mut TorchScorer,
    features: &TorchFeatures,
    batch: TrajectoryBatch<'_>,
    weights: &[f32],
    relative: f64,
) -> (Vec<f64>, Vec<f64>) {
    let names = scorer.sub_score_names().unwrap().to_vec();
    let mut sub = vec![0.0; batch.len() * names.len()];
    scorer.sub_scores(features, batch, &mut sub).unwrap();
    let sub: Vec<f32> = sub.iter().map(|&p| p as f32).collect();
    let mut scores = vec![0.0; batch.len()];
    scorer.score(features, batch, &mut scores).unwrap();
    (scores, log_pdms_tolerance(&names, &sub, weights, relative))
}

fn check(name: &str) {
    let g = golden(name);
    let relative = arch(&g).fp32_relative();
    let mut scorer = TorchScorer::options()
        .expect_sha256(manifest_sha(&format!("{name}.pt")))
        .load(learned(&format!("{name}.pt")))
        .expect("loads with the manifest's digest");
    assert!(scorer.supports_frames());
    assert_eq!(scorer.sub_score_names().map(<[String]>::len), Some(6));

    // The observation as plain f32 tokens, as toad-eval passes it.
    let obs = observation(&g, "observation.");
    let shape: Vec<usize> = obs[0].size().iter().map(|&n| n as usize).collect();
    let tokens = values(&obs[0]);
    let features = scorer.encode_slices(&[(&tokens, &shape)]).unwrap();
    for (i, (a, b)) in features
        .tensors()
        .iter()
        .zip(&observation(&g, "features."))
        .enumerate()
    {
        let a: Vec<f64> = values(a).into_iter().map(f64::from).collect();
        let b = values(b);
        let err = worst(&a, &b, &plain_tolerance(&b, relative));
        assert!(
            err <= 1.0,
            "{name}: features.{i} off by {err:.3} tolerances"
        );
    }
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let mut sub = vec![0.0; batch.len() * 6];
    scorer.sub_scores(&features, batch, &mut sub).unwrap();
    let want = values(&g["sub_scores"]);
    let err = worst(&sub, &want, &sub_score_tolerance(&want, relative));
    assert!(err <= 1.0, "{name}: sub-scores off by {err:.3} tolerances");

    let (scores, tol) = scores_and_tolerance(&mut scorer, &features, batch, &V1, relative);
    let err = worst(&scores, &values(&g["scores"]), &tol);
    eprintln!("{name}: v1 scores off by {err:.2e} tolerances (relative {relative:.2e})");
    assert!(err <= 1.0, "{name}: v1 scores off by {err:.3} tolerances");

    // Switching to the v2 weights changes the scores to PyTorch's v2 scores.
    scorer.set_aggregation_weights(&V2).unwrap();
    let (v2, tol) = scores_and_tolerance(&mut scorer, &features, batch, &V2, relative);
    let err = worst(&v2, &values(&g["scores_v2"]), &tol);
    eprintln!("{name}: v2 scores off by {err:.2e} tolerances");
    assert!(err <= 1.0, "{name}: v2 scores off by {err:.3} tolerances");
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

/// The derived tolerances are tight enough to catch real bugs: one aggregation weight off by
/// one unit, or the first trajectory layer off by 0.1 %, fails the golden check by a margin.
fn check_catches_bugs(name: &str) {
    let g = golden(name);
    let relative = arch(&g).fp32_relative();
    let obs = observation(&g, "observation.");
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let want = values(&g["scores_v2"]);

    let mut scorer = TorchScorer::load(learned(&format!("{name}.pt"))).unwrap();
    let features = scorer.encode(&obs).unwrap();
    scorer.set_aggregation_weights(&V2).unwrap();
    let (_, tol) = scores_and_tolerance(&mut scorer, &features, batch, &V2, relative);

    let mut wrong = V2;
    wrong[3] += 1.0; // ttc 14 → 15
    scorer.set_aggregation_weights(&wrong).unwrap();
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).unwrap();
    let err = worst(&scores, &want, &tol);
    eprintln!("{name}: a wrong aggregation weight is off by {err:.1} tolerances");
    assert!(
        err > 2.0,
        "{name}: a wrong aggregation weight passes ({err})"
    );

    scorer.set_aggregation_weights(&V2).unwrap();
    perturb_first_trajectory_layer(&scorer, 1.001);
    scorer.score(&features, batch, &mut scores).unwrap();
    let err = worst(&scores, &want, &tol);
    eprintln!("{name}: a layer ×1.001 is off by {err:.1} tolerances");
    assert!(err > 2.0, "{name}: a 0.1 % weight change passes ({err})");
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
fn the_learned_tolerances_catch_a_wrong_weight() {
    check_catches_bugs("generalising");
    check_catches_bugs("vocabulary");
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
