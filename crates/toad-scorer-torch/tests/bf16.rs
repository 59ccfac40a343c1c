//! The bfloat16 DrivoR-size head (fixtures/scorers/make_bf16.py): it loads under the unchanged
//! float32 contract, reproduces PyTorch's export-time outputs, and ranks like the float32 head.

mod common;

use common::{fixture, golden, max_err, observation, poses, values};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::TorchScorer;

/// bf16 kernels accumulate in float32; with the same libtorch and inputs they give PyTorch's
/// numbers up to the last bits of float32 summation order.
const TOL: f64 = 1e-4;

#[test]
fn the_bf16_head_reproduces_its_golden_outputs() {
    let g = golden("drivor_bf16");
    let mut scorer = TorchScorer::load(fixture("drivor_bf16.pt")).expect("loads");
    assert!(scorer.supports_frames());
    let features = scorer
        .encode(&observation(&g, "observation."))
        .expect("encodes");
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, scorer.steps()).unwrap();
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).expect("scores");
    let want = values(&g["scores"]);
    let scale = want.iter().fold(1.0_f64, |m, v| m.max(f64::from(v.abs())));
    let err = max_err(&scores, &want);
    assert!(
        err <= TOL * scale,
        "scores differ by {err:e} (scale {scale})"
    );

    let frame_traj = poses(&g["frames.trajectories"]);
    let frames: Vec<_> = (0..3)
        .map(|b| {
            scorer
                .encode(&observation(&g, &format!("frames.observation.{b}.")))
                .unwrap()
        })
        .collect();
    let refs: Vec<_> = frames.iter().collect();
    let batch = TrajectoryBatch::new(&frame_traj, scorer.steps()).unwrap();
    let mut scores = vec![0.0; batch.len()];
    scorer
        .score_frames(&refs, batch, &mut scores)
        .expect("scores frames");
    let err = max_err(&scores, &values(&g["frames.scores"]));
    assert!(err <= TOL * scale, "frame scores differ by {err:e}");
}

#[test]
fn the_bf16_head_ranks_like_the_float32_head() {
    // Same seed, same weights: on the bf16 head's golden inputs the two heads' scores must
    // agree in order (Spearman's rank correlation computed here, independently of the export).
    let g = golden("drivor_bf16");
    let obs = observation(&g, "observation.");
    let traj = poses(&g["trajectories"]);
    let rate = |name: &str| {
        let mut scorer = TorchScorer::load(fixture(name)).expect("loads");
        let features = scorer.encode(&obs).expect("encodes");
        let batch = TrajectoryBatch::new(&traj, scorer.steps()).unwrap();
        let mut scores = vec![0.0; batch.len()];
        scorer.score(&features, batch, &mut scores).unwrap();
        scores
    };
    let (exact, approx) = (rate("drivor.pt"), rate("drivor_bf16.pt"));
    let rank = |v: &[f64]| {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        for (pos, &i) in idx.iter().enumerate() {
            r[i] = pos as f64;
        }
        r
    };
    let (ra, rb) = (rank(&exact), rank(&approx));
    let n = ra.len() as f64;
    let d2: f64 = ra.iter().zip(&rb).map(|(a, b)| (a - b).powi(2)).sum();
    let spearman = 1.0 - 6.0 * d2 / (n * (n * n - 1.0));
    assert!(spearman > 0.95, "Spearman {spearman}");
    assert_ne!(exact, approx, "the bf16 head must actually compute in bf16");
}

#[test]
fn the_bf16_sub_scores_match_the_float32_heads_column_by_column() {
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
