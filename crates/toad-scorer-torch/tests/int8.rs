//! The int8 DrivoR-size head (fixtures/scorers/make_int8.py): it loads under the unchanged
//! float32 contract, reproduces PyTorch's export-time outputs, ranks like the float32 head, and
//! `select_fastest` treats it as one more candidate.

mod common;

use common::{
    fixture, golden, golden_frames_scores, golden_scores, observation, poses, spearman, values,
};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::{SelectOptions, TorchScorer, Variant, select_fastest};

fn rms(a: &[f64], b: &[f32]) -> f64 {
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(x, &y)| (x - f64::from(y)).powi(2))
        .sum();
    (sum / a.len() as f64).sqrt()
}

/// How far this machine's int8 scores may sit from PyTorch's (RMS over the frame), from the
/// golden's own measurements: `quantisation` is the RMS of int8 − float32 scores on the golden
/// inputs, `last_bit_sensitivity` how far 16-ulp perturbations of the features moved the int8
/// scores at export, as a share of it (make_int8.py). On another CPU the float32 parts (layer
/// norms, softmax, the attention's float32 products) differ in their last bits, and where such
/// a difference crosses a rounding boundary of the quantiser the change propagates through
/// every later product, so the bound is that measured sensitivity with a quarter's margin. It
/// must stay below the whole quantisation error, or the test could not tell int8 from float32.
fn bound(g: &std::collections::HashMap<String, tch::Tensor>) -> (f64, f64) {
    let reference: Vec<f64> = values(&g["reference_scores"])
        .into_iter()
        .map(f64::from)
        .collect();
    let quantisation = rms(&reference, &values(&g["scores"]));
    let sensitivity = values(&g["last_bit_sensitivity"])[0] as f64;
    let share = 1.25 * sensitivity;
    assert!(
        quantisation > 0.0 && share < 1.0,
        "the golden must hold int8's own scores, and a bound below its quantisation error \
         (sensitivity {sensitivity})"
    );
    (share * quantisation, quantisation)
}

#[test]
fn the_int8_head_reproduces_its_golden_outputs() {
    let g = golden("drivor_int8");
    let want = values(&g["scores"]);
    let (bound, quantisation) = bound(&g);
    let scores = golden_scores("drivor_int8.pt", &g);
    let off = rms(&scores, &want);
    eprintln!(
        "int8: RMS off the golden {off:.3e}, quantisation error's RMS {quantisation:.3e} \
         (ratio {:.3})",
        off / quantisation
    );
    assert!(
        off <= bound,
        "int8 scores off PyTorch's by RMS {off:.4} (bound {bound:.4}, quantisation error \
         {quantisation:.4})"
    );

    // Frames in one call: the multi-frame path gives the golden's per-frame scores too.
    let mut scorer = TorchScorer::load(fixture("drivor_int8.pt")).expect("loads");
    assert!(scorer.supports_frames());
    let (_, scores) = golden_frames_scores(&mut scorer, &g, 3);
    let want = values(&g["frames.scores"]);
    let off = rms(&scores, &want);
    assert!(
        off <= bound,
        "frame scores off PyTorch's by RMS {off:.4} (bound {bound:.4})"
    );
}

#[test]
fn frames_scored_together_score_as_they_do_alone() {
    // The int8 products round each row on a fixed range, so `forward_frames` runs all frames in
    // one pass and they still do not move each other's scores: the golden's three frames in one
    // `score_frames` call against each frame scored alone, to float32's last bits (the
    // quantisation error itself is an RMS of 0.3). With ranges taken per call (the dynamic
    // quantisation this head used before) one pass would move them at the quantisation's
    // scale, which is why that export ran its frames one by one.
    let g = golden("drivor_int8");
    let mut scorer = TorchScorer::load(fixture("drivor_int8.pt")).expect("loads");
    let (features, together) = golden_frames_scores(&mut scorer, &g, 3);
    let traj = poses(&g["frames.trajectories"]);
    let per_frame = traj.len() / 3;
    let mut alone = Vec::new();
    for (frame, poses) in features.iter().zip(traj.chunks(per_frame)) {
        let batch = TrajectoryBatch::new(poses, 8).expect("whole trajectories");
        let mut scores = vec![0.0; batch.len()];
        scorer.score(frame, batch, &mut scores).expect("scores");
        alone.extend(scores);
    }
    let largest = together
        .iter()
        .zip(&alone)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    // Only the float32 parts' summation order may differ with the batch's shape.
    assert!(
        largest <= 1e-5,
        "a frame's scores moved by {largest:e} with the other frames of the call"
    );
}

#[test]
fn the_tolerance_tells_int8_from_float32() {
    // The float32 head's scores are the int8 golden's plus the whole quantisation error: the
    // bound of the golden test must refuse them, or it could not tell the two heads apart.
    let g = golden("drivor_int8");
    let want = values(&g["scores"]);
    let (bound, _) = bound(&g);
    let exact = golden_scores("drivor.pt", &g);
    let off = rms(&exact, &want);
    assert!(
        off > bound,
        "float32 scores sit {off:.4} from the int8 golden, inside its bound {bound:.4}"
    );
}

#[test]
fn the_int8_head_ranks_like_the_float32_head() {
    let g = golden("drivor_int8");
    let exact = golden_scores("drivor.pt", &g);
    let approx = golden_scores("drivor_int8.pt", &g);
    assert_ne!(exact, approx, "the int8 head must actually compute in int8");
    let rho = spearman(&exact, &approx);
    eprintln!("int8: Spearman against float32 {rho:.4}");
    assert!(rho >= 0.99, "Spearman {rho}");
}

#[test]
fn select_fastest_measures_the_int8_export_like_any_other() {
    let g = golden("drivor_int8");
    let load = |file: &str| TorchScorer::load(fixture(file)).expect("loads");
    let variants = || {
        vec![
            Variant::new("float32", load("drivor.pt")),
            Variant::new("int8", load("drivor_int8.pt")),
        ]
    };
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, 8).unwrap();
    let selection = select_fastest(
        variants(),
        &observation(&g, "observation."),
        batch,
        &SelectOptions::default().rounds(3),
    )
    .expect("selects");
    let int8 = &selection.reports[1];
    assert_eq!(int8.name, "int8");
    assert!(int8.agreement >= 0.99 && int8.agreement < 1.0, "{int8:?}");
    assert!(int8.accepted);
    // With the bound above int8's agreement it is refused, whatever its speed.
    let strict = select_fastest(
        variants(),
        &observation(&g, "observation."),
        batch,
        &SelectOptions::default()
            .rounds(3)
            .min_agreement(int8.agreement + 1e-9),
    )
    .expect("selects");
    assert!(!strict.reports[1].accepted);
    assert_eq!(strict.chosen, 0);
}
