//! The bfloat16 DrivoR-size head (fixtures/scorers/make_bf16.py): it loads under the unchanged
//! float32 contract, reproduces PyTorch's export-time outputs, and ranks like the float32 head.

mod common;

use common::{
    BF16_STAGES, DRIVOR, assert_drivor_golden, bf16_inner_products_available, fixture, golden,
    golden_scores, observation, own_log_pdms_tolerance, perturb_first_trajectory_layer, poses,
    spearman, values, worst,
};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::{TorchFeatures, TorchScorer, TorchScorerError};

/// The bf16 head, or `None` where oneDNN cannot run it: there the module must be refused at
/// load, by the dry run, with a typed error naming `forward` (checked here), never run.
fn load_bf16() -> Option<TorchScorer> {
    match TorchScorer::load(fixture("drivor_bf16.pt")) {
        Ok(scorer) => Some(scorer),
        Err(e) if !bf16_inner_products_available() => {
            assert!(
                matches!(&e, TorchScorerError::Module { method, .. } if *method == "forward"),
                "without AVX-512 the bf16 head must be refused in its dry run: {e}"
            );
            eprintln!("bf16: no bf16 inner products at this instruction set; refused at load");
            None
        }
        Err(e) => panic!("loads: {e}"),
    }
}

/// Per-trajectory tolerance of the bf16 head's scores: its own sub-scores give the aggregate's
/// scale, `Arch::bf16_relative` the relative error.
fn tolerance(
    scorer: &mut TorchScorer,
    features: &TorchFeatures,
    batch: TrajectoryBatch<'_>,
) -> Vec<f64> {
    own_log_pdms_tolerance(scorer, features, batch, DRIVOR.bf16_relative(BF16_STAGES))
}

#[test]
fn the_bf16_head_reproduces_its_golden_outputs() {
    let g = golden("drivor_bf16");
    let Some(mut scorer) = load_bf16() else {
        return;
    };
    assert!(scorer.supports_frames());
    assert_drivor_golden("bf16", &mut scorer, &g, DRIVOR.bf16_relative(BF16_STAGES));
}

#[test]
fn the_bf16_tolerance_still_catches_a_layer_off_by_ten_percent() {
    // bfloat16 keeps 8 significant bits: its tolerance (≈ 1 % of the aggregate's scale) cannot
    // see a 0.1 % change, but a layer off by 10 % must still fail.
    let g = golden("drivor_bf16");
    let Some(mut scorer) = load_bf16() else {
        return;
    };
    let features = scorer.encode(&observation(&g, "observation.")).unwrap();
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, scorer.steps()).unwrap();
    let tol = tolerance(&mut scorer, &features, batch);
    perturb_first_trajectory_layer(&scorer, 1.1);
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).unwrap();
    let err = worst(&scores, &values(&g["scores"]), &tol);
    eprintln!("bf16: a layer ×1.1 is off by {err:.1} tolerances");
    assert!(err > 2.0, "a 10 % weight change passes ({err})");
}

#[test]
fn the_bf16_head_ranks_like_the_float32_head() {
    if load_bf16().is_none() {
        return;
    }
    // Same seed, same weights: on the bf16 head's golden inputs the two heads' scores must
    // agree in order (Spearman's rank correlation computed here, independently of the export).
    let g = golden("drivor_bf16");
    let (exact, approx) = (
        golden_scores("drivor.pt", &g),
        golden_scores("drivor_bf16.pt", &g),
    );
    let spearman = spearman(&exact, &approx);
    assert!(spearman > 0.95, "Spearman {spearman}");
    assert_ne!(exact, approx, "the bf16 head must actually compute in bf16");
}

#[test]
fn the_bf16_sub_scores_match_the_float32_heads_column_by_column() {
    if load_bf16().is_none() {
        return;
    }
    // The six score heads are fused into one product in the bf16 module: each column must
    // still be its own head. bf16 moves these probabilities by at most ~0.005 on the golden
    // inputs; a swapped or mixed-up column moves them by ~0.1.
    let g = golden("drivor_bf16");
    let obs = observation(&g, "observation.");
    let traj = poses(&g["trajectories"]);
    let probabilities = |name: &str| {
        let mut scorer = TorchScorer::load(fixture(name)).expect("loads");
        let names = scorer.sub_score_names().expect("has sub_scores").to_vec();
        let features = scorer.encode(&obs).expect("encodes");
        let batch = TrajectoryBatch::new(&traj, scorer.steps()).unwrap();
        let mut out = vec![0.0; batch.len() * names.len()];
        scorer.sub_scores(&features, batch, &mut out).unwrap();
        (names, out)
    };
    let (names, exact) = probabilities("drivor.pt");
    let (bf16_names, approx) = probabilities("drivor_bf16.pt");
    assert_eq!(names, bf16_names);
    let k = names.len();
    for (c, name) in names.iter().enumerate() {
        let err = exact
            .iter()
            .zip(&approx)
            .skip(c)
            .step_by(k)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err <= 0.02, "{name}: bf16 differs from float32 by {err}");
    }
}
