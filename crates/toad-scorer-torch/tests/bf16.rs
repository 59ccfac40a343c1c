//! The bfloat16 DrivoR-size head (fixtures/scorers/make_bf16.py): it loads under the unchanged
//! float32 contract, reproduces PyTorch's export-time outputs, and ranks like the float32 head.

mod common;

use common::{
    DRIVOR, drivor_golden_errors, fixture, golden, golden_scores, observation,
    own_log_pdms_tolerance, perturb_first_trajectory_layer, poses, spearman, values, worst,
};
use toad_reward::{Scorer, TrajectoryBatch};
use toad_scorer_torch::{TorchFeatures, TorchScorer, TorchScorerError};

/// Products whose outputs are rounded to bfloat16 along the deepest path of make_bf16.py's
/// module: the scene neck, the two trajectory-embedding layers, per block the fused
/// self-attention product, its scores and weighted sum, the cross-attention query, scores and
/// weighted sum and the two MLP layers (8), and the two layers of the fused score heads.
const BF16_STAGES: usize = 3 + 8 * 4 + 2;

/// Whether oneDNN can run this head's bf16 inner products here: it needs AVX-512 (emulated bf16
/// on AVX-512F, native with AVX512-BF16 or AMX), so neither a CPU without AVX-512 nor a run with
/// `ONEDNN_MAX_CPU_ISA` capped below it (as `cargo xtask test`'s AVX2 pass does) has them.
fn bf16_inner_products_available() -> bool {
    let capped = std::env::var("ONEDNN_MAX_CPU_ISA").is_ok_and(|isa| {
        let isa = isa.to_ascii_uppercase();
        isa.starts_with("SSE") || isa.starts_with("AVX2") || isa == "AVX"
    });
    #[cfg(target_arch = "x86_64")]
    let avx512 = std::arch::is_x86_feature_detected!("avx512f");
    #[cfg(not(target_arch = "x86_64"))]
    let avx512 = false;
    avx512 && !capped
}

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
    let (err, frames) = drivor_golden_errors(&mut scorer, &g, DRIVOR.bf16_relative(BF16_STAGES));
    eprintln!("bf16: scores off by {err:.2e} tolerances");
    assert!(err <= 1.0, "scores off by {err:.3} tolerances");
    assert!(frames <= 1.0, "frame scores off by {frames:.3} tolerances");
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
