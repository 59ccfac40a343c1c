//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;

use toad_kin::Pose;
use toad_scorer_torch::TorchScorer;
use toad_scorer_torch::tch::Tensor;

/// `fixtures/scorers/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/scorers")
        .join(name)
}

/// The golden tensors written with a fixture.
pub fn golden(name: &str) -> HashMap<String, Tensor> {
    let path = fixture(&format!("{name}.golden.safetensors"));
    Tensor::read_safetensors(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// The values of a float32 tensor.
pub fn values(t: &Tensor) -> Vec<f32> {
    let n = t.numel();
    let mut out = vec![0.0f32; n];
    t.contiguous().copy_data(&mut out, n);
    out
}

/// Poses of a `[..., 3]` float32 tensor.
pub fn poses(t: &Tensor) -> Vec<Pose> {
    values(t)
        .chunks_exact(3)
        .map(|c| Pose::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2])))
        .collect()
}

/// The observation tensors named `<prefix>0`, `<prefix>1`, … in a golden file.
pub fn observation(g: &HashMap<String, Tensor>, prefix: &str) -> Vec<Tensor> {
    (0..)
        .map_while(|i| g.get(&format!("{prefix}{i}")).map(Tensor::shallow_clone))
        .collect()
}

/// The scores `fixture(file)` gives the golden's single frame (`observation.*`, `trajectories`).
pub fn golden_scores(file: &str, g: &HashMap<String, Tensor>) -> Vec<f64> {
    let mut scorer = TorchScorer::load(fixture(file)).expect("loads");
    score_golden_frame(&mut scorer, g).2
}

/// `scorer`'s features of the golden's single frame, its trajectories' poses and their scores.
pub fn score_golden_frame(
    scorer: &mut TorchScorer,
    g: &HashMap<String, Tensor>,
) -> (
    <TorchScorer as toad_reward::Scorer>::Features,
    Vec<Pose>,
    Vec<f64>,
) {
    use toad_reward::{Scorer, TrajectoryBatch};
    let features = scorer
        .encode(&observation(g, "observation."))
        .expect("encodes");
    let traj = poses(&g["trajectories"]);
    let batch = TrajectoryBatch::new(&traj, scorer.steps()).expect("whole trajectories");
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores).expect("scores");
    (features, traj, scores)
}

/// The golden's multi-frame call, scored with `scorer`: its frames' features (each encoded from
/// `frames.observation.<b>.`) and its scores of `frames.trajectories` in one `score_frames`.
pub fn golden_frames_scores(
    scorer: &mut TorchScorer,
    g: &HashMap<String, Tensor>,
    frames: usize,
) -> (Vec<toad_scorer_torch::TorchFeatures>, Vec<f64>) {
    use toad_reward::{Scorer, TrajectoryBatch};
    let features: Vec<_> = (0..frames)
        .map(|b| {
            scorer
                .encode(&observation(g, &format!("frames.observation.{b}.")))
                .expect("encodes")
        })
        .collect();
    let refs: Vec<_> = features.iter().collect();
    let traj = poses(&g["frames.trajectories"]);
    let batch = TrajectoryBatch::new(&traj, scorer.steps()).expect("whole trajectories");
    let mut scores = vec![0.0; batch.len()];
    scorer
        .score_frames(&refs, batch, &mut scores)
        .expect("scores frames");
    (features, scores)
}

/// Spearman's ρ of two score vectors without ties.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let rank = |v: &[f64]| {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
        let mut r = vec![0.0; v.len()];
        for (pos, &i) in idx.iter().enumerate() {
            r[i] = pos as f64;
        }
        r
    };
    let (ra, rb) = (rank(a), rank(b));
    let n = a.len() as f64;
    let d2: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - y).powi(2)).sum();
    1.0 - 6.0 * d2 / (n * (n * n - 1.0))
}

/// The largest |got − want| / max(1, |want|).
pub fn max_err(got: &[f64], want: &[f32]) -> f64 {
    assert_eq!(got.len(), want.len(), "lengths differ");
    got.iter()
        .zip(want)
        .map(|(g, w)| {
            let w = f64::from(*w);
            (g - w).abs() / w.abs().max(1.0)
        })
        .fold(0.0, f64::max)
}

// --- Tolerances for outputs compared against goldens made on another machine ----------------
//
// A golden was computed by PyTorch at export, on whatever CPU the exporter ran on; this test runs
// the same module through the same libtorch on another CPU, where MKL (float32 GEMM), oneDNN
// (bf16 GEMM, GELU) and ATen's vectorised kernels (everything else) pick other instruction sets,
// so every reduction may be summed in another order. The tolerances below bound that effect from
// the arithmetic; they do not come from the numbers being compared.

/// Unit roundoff of float32 (24-bit significand): 2⁻²⁴.
pub const U_F32: f64 = 5.960_464_477_539_063e-8;
/// Unit roundoff of bfloat16 (8-bit significand): 2⁻⁸.
pub const U_BF16: f64 = 3.906_25e-3;
/// The λ of the probabilistic rounding-error bound (Higham & Mary, SIAM J. Sci. Comput. 2019):
/// two evaluation orders of a length-n accumulation differ by ≤ λ·√n·u relative to the sum of the
/// magnitudes of its terms, with probability ≥ 1 − 2·exp(−λ²/2) per accumulation (λ = 8:
/// 1 − 2.5e-14, so a test over ~10⁵ outputs fails by chance with probability ≲ 1e-8).
pub const LAMBDA: f64 = 8.0;

/// Relative float32 tolerance of an output whose deepest path sums `path_reductions` terms in
/// all (see [`Arch::path_reductions`]): λ·u·√(Σ n).
pub fn fp32_relative(path_reductions: usize) -> f64 {
    LAMBDA * U_F32 * (path_reductions as f64).sqrt()
}

/// The largest |got − want| / (`relative`·max(1, |want|)): ≤ 1 passes.
pub fn max_relative(got: &[f64], want: &[f32], relative: f64) -> f64 {
    worst(got, want, &plain_tolerance(want, relative))
}

/// The shape of a DrivoR-style head, enough to count its reductions.
#[derive(Debug, Clone, Copy)]
pub struct Arch {
    /// Columns of a scene token (the first layer's reduction length).
    pub d_in: usize,
    /// Model width.
    pub d: usize,
    /// Attention heads (a query·key product reduces over d / heads).
    pub heads: usize,
    /// Self-attention blocks over the scene tokens (in `encode`).
    pub scene_blocks: usize,
    /// Trajectory blocks (self-attention among trajectories, cross-attention to the scene).
    pub blocks: usize,
    /// Scene tokens a cross-attention sums over.
    pub scene_tokens: usize,
    /// Trajectories a self-attention sums over.
    pub trajectories: usize,
    /// Values per trajectory fed to the first trajectory layer (n_p · 3, plus any features).
    pub trajectory_in: usize,
    /// Hidden width of the trajectory embedding MLP.
    pub traj_hidden: usize,
    /// Hidden width of a score head.
    pub score_hidden: usize,
    /// MLP width of a block, as a multiple of d.
    pub mlp_ratio: usize,
}

impl Arch {
    /// The sum of the reduction lengths along the deepest path from an input to a score: every
    /// matrix product, softmax-weighted sum and LayerNorm statistic on the way. Rounding
    /// differences of successive reductions are independent, so they add in quadrature and the
    /// path's error grows like the square root of this sum.
    pub fn path_reductions(&self) -> usize {
        let d = self.d;
        let norm = 2 * d; // mean and variance
        let attention = |keys: usize| d + d / self.heads + keys + d; // in-proj, q·k, Σ softmax·v, out-proj
        let mlp = d + self.mlp_ratio * d;
        let scene_block = 2 * norm + attention(self.scene_tokens) + mlp;
        let trajectory_block =
            3 * norm + attention(self.trajectories) + attention(self.scene_tokens) + mlp;
        self.d_in
            + self.scene_blocks * scene_block
            + self.trajectory_in
            + self.traj_hidden
            + self.blocks * trajectory_block
            + d
            + self.score_hidden
    }

    /// Relative tolerance of a float32 output against a float32 golden from another CPU:
    /// λ·u·√(path reductions), relative to the output's magnitude scale (see
    /// [`log_pdms_scale`] for an aggregate, max(1, |y|) otherwise).
    pub fn fp32_relative(&self) -> f64 {
        fp32_relative(self.path_reductions())
    }

    /// Relative tolerance of a head that computes in bfloat16 with float32 accumulation.
    ///
    /// Both machines accumulate in float32 and round each product's output to bfloat16; where
    /// their float32 sums differ (by ~√n·u_f32, n ≤ the widest reduction), the rounding can fall
    /// on either side, which happens for a fraction f = √n·u_f32 / u_bf16 of the elements and
    /// moves each by one bfloat16 unit. The next reduction sums such ±u_bf16 flips at random:
    /// a relative change of √f·u_bf16 per bfloat16 stage; over L stages they add in quadrature,
    /// and λ covers the tail: λ·√(L·f)·u_bf16.
    pub fn bf16_relative(&self, bf16_stages: usize) -> f64 {
        let widest = (self.mlp_ratio * self.d)
            .max(self.traj_hidden)
            .max(self.score_hidden);
        let flips = (widest as f64).sqrt() * U_F32 / U_BF16;
        LAMBDA * (bf16_stages as f64 * flips).sqrt() * U_BF16
    }
}

/// DrivoR's v2 aggregation weights, those the DrivoR-size fixtures were exported with
/// (make_fixtures.py `HEADS`).
pub const WEIGHTS_V2: [f32; 6] = [10.0, 13.0, 6.0, 14.0, 15.0, 2.0];

/// The DrivoR-size head's shape (make_fixtures.py `HEADS["drivor"]`). make_bf16.py and
/// make_folded.py re-parameterise it without changing what it computes; their folding only
/// removes reductions from a path, so this shape's count bounds theirs.
pub const DRIVOR: Arch = Arch {
    d_in: 384,
    d: 256,
    heads: 1,
    scene_blocks: 0,
    blocks: 4,
    scene_tokens: 64,
    trajectories: 64,
    trajectory_in: 8 * 3,
    traj_hidden: 1024,
    score_hidden: 1024,
    mlp_ratio: 4,
};

/// Per trajectory, the tolerance of a DrivoR-size head's log-PDMS scores (weights
/// [`WEIGHTS_V2`]) at `relative` per logit, from the scorer's own sub-scores of `batch` (they
/// give the aggregate's scale; see [`log_pdms_tolerance`]).
pub fn own_log_pdms_tolerance(
    scorer: &mut TorchScorer,
    features: &toad_scorer_torch::TorchFeatures,
    batch: toad_reward::TrajectoryBatch<'_>,
    relative: f64,
) -> Vec<f64> {
    let names = scorer.sub_score_names().expect("sub-score names").to_vec();
    let mut sub = vec![0.0; batch.len() * names.len()];
    scorer
        .sub_scores(features, batch, &mut sub)
        .expect("sub-scores");
    let sub: Vec<f32> = sub.iter().map(|&p| p as f32).collect();
    log_pdms_tolerance(&names, &sub, &WEIGHTS_V2, relative)
}

/// How far a DrivoR-size head's scores sit from its golden, in units of
/// [`own_log_pdms_tolerance`] at `relative`: the worst over the single frame (`observation.*`,
/// `trajectories`) and over the golden's three frames scored in one call (≤ 1 passes).
pub fn drivor_golden_errors(
    scorer: &mut TorchScorer,
    g: &HashMap<String, Tensor>,
    relative: f64,
) -> (f64, f64) {
    use toad_reward::TrajectoryBatch;
    let (features, traj, scores) = score_golden_frame(scorer, g);
    let batch = TrajectoryBatch::new(&traj, scorer.steps()).expect("whole trajectories");
    let tol = own_log_pdms_tolerance(scorer, &features, batch, relative);
    let single = worst(&scores, &values(&g["scores"]), &tol);

    let frame_traj = poses(&g["frames.trajectories"]);
    let (frames, scores) = golden_frames_scores(scorer, g, 3);
    let batch = TrajectoryBatch::new(&frame_traj, scorer.steps()).expect("whole trajectories");
    let m = batch.len() / frames.len();
    let tol: Vec<f64> = frames
        .iter()
        .enumerate()
        .flat_map(|(b, f)| own_log_pdms_tolerance(scorer, f, batch.slice(b * m, m), relative))
        .collect();
    (single, worst(&scores, &values(&g["frames.scores"]), &tol))
}

/// Asserts that `scorer` reproduces the DrivoR-size golden `g` within `relative` (its single
/// frame, and its frames in one call), and prints how close it came under `label`.
pub fn assert_drivor_golden(
    label: &str,
    scorer: &mut TorchScorer,
    g: &HashMap<String, Tensor>,
    relative: f64,
) {
    let (err, frames) = drivor_golden_errors(scorer, g, relative);
    eprintln!("{label}: scores off by {err:.2e} tolerances, frames by {frames:.2e}");
    assert!(err <= 1.0, "{label}: scores off by {err:.3} tolerances");
    assert!(
        frames <= 1.0,
        "{label}: frame scores off by {frames:.3} tolerances"
    );
}

/// Asserts that the re-parameterised float32 export `file` (golden `stem`, which holds
/// `drivor.pt`'s scores on the same inputs as `reference_scores`, computed by PyTorch at
/// export) computes `drivor.pt`'s function: one function in two association orders, each within
/// the cross-CPU tolerance of the exact value, so within twice it of each other; another network
/// all the same (not bit-identical), ranking like it (ρ ≥ 0.999).
pub fn assert_scores_like_drivor(label: &str, file: &str, stem: &str) {
    use toad_reward::Scorer as _;
    let g = golden(stem);
    let mut scorer = TorchScorer::load(fixture(file)).expect("loads");
    let features = scorer.encode(&observation(&g, "observation.")).unwrap();
    let traj = poses(&g["trajectories"]);
    let batch = toad_reward::TrajectoryBatch::new(&traj, scorer.steps()).unwrap();
    let tol = own_log_pdms_tolerance(&mut scorer, &features, batch, 2.0 * DRIVOR.fp32_relative());
    let scores = golden_scores(file, &g);
    let exact = golden_scores("drivor.pt", &g);
    assert_ne!(scores, exact, "the {label} head is another network");
    let err = worst(&scores, &values(&g["reference_scores"]), &tol);
    eprintln!("{label}: off drivor.pt's scores by {err:.2e} tolerances");
    assert!(err <= 1.0, "{label}: off drivor.pt by {err:.3} tolerances");
    let rho = spearman(&exact, &scores);
    assert!(rho >= 0.999, "{label}: Spearman against float32 {rho}");
}

/// The aggregation weights' names, in `set_weights` order (DrivoR's noc, dac, ddc, ttc, ep,
/// comfort), and whether each enters as a log factor (multiplier) or inside the weighted sum.
const WEIGHT_NAMES: [(&str, bool); 6] = [
    ("no_at_fault_collisions", true),
    ("drivable_area_compliance", true),
    ("driving_direction_compliance", true),
    ("time_to_collision_within_bound", false),
    ("ego_progress", false),
    ("comfort", false),
];

/// Per trajectory, the tolerance of a log-PDMS aggregate
/// Σ_mult w_k·log σ(l_k) + log(Σ_add w_k·σ(l_k)) whose logits carry a relative error
/// `relative`, from the golden sub-scores p_k = σ(l_k) (`names` are the module's sub-score
/// columns, `sub` is `[M, names.len()]`).
///
/// First order: a logit error δ_k ≤ ε·max(1, |l_k|) moves w_k·log σ(l_k) by ≤ |w_k|·δ_k (the
/// derivative 1 − σ is ≤ 1) and the log of the weighted sum by ≤ δ_k (its derivative
/// w_k·σ'(l_k) / Σ w·σ is ≤ 1 − σ(l_k) ≤ 1). So the aggregate's error is ≤ ε times
/// Σ_mult |w_k|·max(1, |l_k|) + Σ_add max(1, |l_k|); |l| is recovered stably as
/// max(−ln p, −ln(1 − p)).
pub fn log_pdms_tolerance(
    names: &[String],
    sub: &[f32],
    weights: &[f32],
    relative: f64,
) -> Vec<f64> {
    assert_eq!(weights.len(), WEIGHT_NAMES.len(), "six aggregation weights");
    let k = names.len();
    let column = |name: &str| {
        names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no sub-score column {name}"))
    };
    let terms: Vec<(usize, f64)> = WEIGHT_NAMES
        .iter()
        .zip(weights)
        .map(|((name, mult), w)| {
            let factor = if *mult { f64::from(w.abs()) } else { 1.0 };
            (column(name), factor)
        })
        .collect();
    sub.chunks_exact(k)
        .map(|row| {
            let scale: f64 = terms
                .iter()
                .map(|&(c, factor)| factor * logit_magnitude(f64::from(row[c])))
                .sum();
            relative * scale
        })
        .collect()
}

/// max(1, |l|) for p = σ(l), computed without cancellation.
pub fn logit_magnitude(p: f64) -> f64 {
    let p = p.clamp(1e-12, 1.0 - 1e-12);
    (-p.ln()).max(-(-p).ln_1p()).max(1.0)
}

/// Per probability p = σ(l), the tolerance it inherits from a relative logit error:
/// |Δp| ≤ σ'(l)·δ ≤ δ/4 with δ = `relative`·max(1, |l|).
pub fn sub_score_tolerance(want: &[f32], relative: f64) -> Vec<f64> {
    want.iter()
        .map(|p| 0.25 * relative * logit_magnitude(f64::from(*p)))
        .collect()
}

/// Per element, `relative`·max(1, |y|): the tolerance of a plain float32 output (features, a
/// score that is not an aggregate of sub-scores).
pub fn plain_tolerance(want: &[f32], relative: f64) -> Vec<f64> {
    want.iter()
        .map(|w| relative * f64::from(w.abs()).max(1.0))
        .collect()
}

/// The largest |got − want| / tolerance over the elements: ≤ 1 passes.
pub fn worst(got: &[f64], want: &[f32], tolerance: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len(), "lengths differ");
    assert_eq!(got.len(), tolerance.len(), "one tolerance per element");
    got.iter()
        .zip(want)
        .zip(tolerance)
        .map(|((g, w), t)| (g - f64::from(*w)).abs() / t)
        .fold(0.0, f64::max)
}

/// Multiplies the first trajectory layer's weights of the scorer's module by `factor` in place,
/// in every member of an ensemble (a subtle bug: a mis-scaled input normalisation, a stale
/// checkpoint of one layer).
pub fn perturb_first_trajectory_layer(scorer: &TorchScorer, factor: f64) {
    let params = scorer.module().named_parameters().unwrap();
    let first: Vec<_> = params
        .iter()
        .filter(|(n, t)| {
            t.dim() == 2
                && (n.starts_with("pos_embed.0.")
                    || n == "pos_w1"
                    || n == "pos_in.weight"
                    || n.ends_with("traj_in.0.weight"))
        })
        .collect();
    assert!(!first.is_empty(), "a first trajectory layer");
    for (name, weight) in first {
        toad_scorer_torch::tch::no_grad(|| {
            let _ = weight.shallow_clone().f_mul_scalar_(factor).unwrap();
        });
        eprintln!("perturbed {name} by ×{factor}");
    }
}

/// Products whose outputs are rounded to bfloat16 along the deepest path of make_bf16.py's
/// module: the scene neck, the two trajectory-embedding layers, per block the fused
/// self-attention product, its scores and weighted sum, the cross-attention query, scores and
/// weighted sum and the two MLP layers (8), and the two layers of the fused score heads.
pub const BF16_STAGES: usize = 3 + 8 * 4 + 2;

/// Whether oneDNN can run this head's bf16 inner products here: it needs AVX-512 (emulated bf16
/// on AVX-512F, native with AVX512-BF16 or AMX), so neither a CPU without AVX-512 nor a run with
/// `ONEDNN_MAX_CPU_ISA` capped below it (as `cargo xtask test`'s AVX2 pass does) has them.
pub fn bf16_inner_products_available() -> bool {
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
