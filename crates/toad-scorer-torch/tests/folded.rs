//! The folded float32 DrivoR-size head (fixtures/scorers/make_folded.py): drivor.pt's function
//! with its attention projections folded and its score heads fused, 16 % fewer multiply-adds. It reproduces PyTorch's export-time outputs within float32's cross-CPU
//! tolerance, scores like drivor.pt up to the folding's rounding, batches frames, and
//! `select_fastest` measures it like any other export.

mod common;

use common::{
    DRIVOR, assert_drivor_golden, assert_scores_like_drivor, fixture, golden, observation,
    own_log_pdms_tolerance, perturb_first_trajectory_layer, poses, values, worst,
};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::{SelectOptions, TorchFeatures, TorchScorer, Variant, select_fastest};

/// Per-trajectory tolerance of the folded head's scores at `relative` per logit. The
/// unfolded head's reduction count ([`DRIVOR`]) bounds the folded one's, so its float32
/// tolerance is a valid, slightly loose one here.
fn tolerance(
    scorer: &mut TorchScorer,
    features: &TorchFeatures,
    batch: TrajectoryBatch<'_>,
    relative: f64,
) -> Vec<f64> {
    own_log_pdms_tolerance(scorer, features, batch, relative)
}

fn load() -> TorchScorer {
    TorchScorer::load(fixture("drivor_folded.pt")).expect("loads")
}

#[test]
fn the_folded_head_reproduces_its_golden_outputs() {
    let g = golden("drivor_folded");
    let mut scorer = load();
    assert!(scorer.supports_frames());
    // Frames in one call (batched, not one by one) give the golden's per-frame scores too.
    assert_drivor_golden("folded", &mut scorer, &g, DRIVOR.fp32_relative());
}

#[test]
fn the_folded_tolerance_still_catches_a_layer_off_by_a_tenth_of_a_percent() {
    let g = golden("drivor_folded");
    let mut scorer = load();
    let features = scorer.encode(&observation(&g, "observation.")).unwrap();
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, scorer.steps()).unwrap();
    let tol = tolerance(&mut scorer, &features, batch, DRIVOR.fp32_relative());
    perturb_first_trajectory_layer(&scorer, 1.001);
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).unwrap();
    let err = worst(&scores, &values(&g["scores"]), &tol);
    assert!(
        err > 2.0,
        "a 0.1 % weight change hides within the tolerance ({err})"
    );
}

#[test]
fn the_folded_head_scores_like_the_float32_head() {
    // The folding also rounded the weights once.
    assert_scores_like_drivor("folded", "drivor_folded.pt", "drivor_folded");
}

#[test]
fn select_fastest_measures_the_folded_export_like_any_other() {
    let g = golden("drivor_folded");
    let load_file = |file: &str| TorchScorer::load(fixture(file)).expect("loads");
    let variants = vec![
        Variant::new("float32", load_file("drivor.pt")),
        Variant::new("folded float32", load_file("drivor_folded.pt")),
    ];
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let selection = select_fastest(
        variants,
        &observation(&g, "observation."),
        batch,
        &SelectOptions::default().rounds(3),
    )
    .expect("selects");
    let folded = &selection.reports[1];
    assert_eq!(folded.name, "folded float32");
    assert!(folded.agreement >= 0.999, "{folded:?}");
    assert!(folded.accepted);
    assert!(selection.chosen < 2);
}
