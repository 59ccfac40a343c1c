//! Choosing, at load, the fastest of several exports of one head whose ranking agrees with the
//! reference export on this machine (a float32 head against its bf16 or otherwise rewritten
//! variants: which one is fastest depends on the CPU, see docs/performance.md).

use std::time::{Duration, Instant};

use tch::Tensor;
use toad_reward::TrajectoryBatch;

use crate::error::TorchScorerError as Error;
use crate::scorer::{TorchFeatures, TorchScorer};

/// One export of the head, by a name for the report.
pub struct Variant {
    /// How the report names it ("float32", "bf16", …).
    pub name: String,
    /// The loaded module.
    pub scorer: TorchScorer,
}

impl Variant {
    /// A variant named `name`.
    pub fn new(name: impl Into<String>, scorer: TorchScorer) -> Self {
        Self {
            name: name.into(),
            scorer,
        }
    }
}

/// How [`select_fastest`] measures.
#[derive(Debug, Clone, PartialEq)]
pub struct SelectOptions {
    min_agreement: f64,
    rounds: usize,
    frames: usize,
}

impl Default for SelectOptions {
    fn default() -> Self {
        Self {
            min_agreement: 0.99,
            rounds: 15,
            frames: 1,
        }
    }
}

impl SelectOptions {
    /// The least Spearman ρ with the reference's scores a variant needs to be chosen (0.99).
    pub fn min_agreement(mut self, rho: f64) -> Self {
        self.min_agreement = rho;
        self
    }

    /// Timed calls per variant, interleaved round by round (15); the median counts.
    pub fn rounds(mut self, rounds: usize) -> Self {
        self.rounds = rounds;
        self
    }

    /// Frames per timed call (1): with B > 1 each call scores B copies of the frame in one
    /// multi-frame call (`Scorer::score_frames`), as `Optimizer::optimize_frames` does with B
    /// frames in lockstep. Agreement is measured on the single frame either way.
    pub fn frames(mut self, frames: usize) -> Self {
        self.frames = frames;
        self
    }
}

/// What [`select_fastest`] measured of one variant.
#[derive(Debug, Clone, PartialEq)]
pub struct VariantReport {
    /// The variant's name.
    pub name: String,
    /// Median time of one scoring call on the given trajectories (on B copies of the frame
    /// with [`SelectOptions::frames`]).
    pub call: Duration,
    /// Spearman's ρ between its scores and the reference's on the given trajectories (1 for the
    /// reference; NaN when a score is not finite where the reference's is).
    pub agreement: f64,
    /// Whether it could be chosen: agreement ≥ the minimum (the reference always can).
    pub accepted: bool,
}

/// The chosen variant and what was measured of every one.
pub struct Selection {
    /// The fastest accepted variant, ready to score.
    pub scorer: TorchScorer,
    /// Its index in the variants given.
    pub chosen: usize,
    /// One report per variant, in the order given.
    pub reports: Vec<VariantReport>,
}

/// Scores `trajectories` (one frame, its observation `observation`) with every variant, keeps
/// those whose ranking agrees with the first variant's (the reference, e.g. the float32 export)
/// to at least `options`' minimum Spearman ρ, times each variant's scoring call on the same
/// trajectories (interleaved, so that a noisy machine slows them alike) and returns the fastest
/// kept one. Use an observation and trajectories like the search's: a recorded frame and a
/// planner's proposals with CEM-like perturbations, M = the search's samples per iteration.
///
/// Errors: no variant, fewer than 8 trajectories, a minimum outside [−1, 1] or zero rounds
/// ([`Error::Setting`]); whatever a variant's `encode` or scoring call returns.
///
/// ```
/// use toad_kin::Pose;
/// use toad_reward::TrajectoryBatch;
/// use toad_scorer_torch::{SelectOptions, TorchScorer, Variant, select_fastest, tch::Tensor};
///
/// let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scorers");
/// // Two exports of one head (here the same file twice; in practice drivor.pt and
/// // drivor_bf16.pt); the first is the reference the others must rank like.
/// let variants = vec![
///     Variant::new("float32", TorchScorer::load(format!("{dir}/small.pt"))?),
///     Variant::new("copy", TorchScorer::load(format!("{dir}/small.pt"))?),
/// ];
/// let observation = [Tensor::randn([16, 32], tch::kind::FLOAT_CPU), Tensor::randn([11], tch::kind::FLOAT_CPU)];
/// let poses: Vec<Pose> = (0..16 * 8)
///     .map(|i| Pose::new(0.5 * (i % 8 + 1) as f64 * (1.0 + (i / 8) as f64 / 8.0), 0.1 * (i / 8) as f64, 0.0))
///     .collect();
/// let batch = TrajectoryBatch::new(&poses, 8)?;
/// let selection = select_fastest(variants, &observation, batch, &SelectOptions::default())?;
/// for r in &selection.reports {
///     println!("{}: {:?} per call, Spearman {:.4} against the reference", r.name, r.call, r.agreement);
/// }
/// assert!(selection.reports[selection.chosen].accepted);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn select_fastest(
    variants: Vec<Variant>,
    observation: &[Tensor],
    trajectories: TrajectoryBatch<'_>,
    options: &SelectOptions,
) -> Result<Selection, Error> {
    if variants.is_empty() {
        return Err(Error::Setting(
            "select_fastest needs at least one variant (the reference comes first)".into(),
        ));
    }
    if trajectories.len() < 8 {
        return Err(Error::Setting(format!(
            "select_fastest needs at least 8 trajectories to measure ranking agreement, got {}",
            trajectories.len()
        )));
    }
    if !(-1.0..=1.0).contains(&options.min_agreement) {
        return Err(Error::Setting(format!(
            "the minimum agreement is a Spearman ρ in [−1, 1], got {}",
            options.min_agreement
        )));
    }
    if options.rounds == 0 {
        return Err(Error::Setting(
            "select_fastest needs at least one timed round".into(),
        ));
    }
    if options.frames == 0 {
        return Err(Error::Setting(
            "select_fastest needs at least one frame per timed call".into(),
        ));
    }
    let mut variants = variants;
    let mut features = Vec::with_capacity(variants.len());
    for v in &mut variants {
        features.push(v.scorer.encode_observation(observation)?);
    }
    let n = trajectories.len();
    let mut scores = vec![vec![0.0; n]; variants.len()];
    for ((v, f), s) in variants.iter_mut().zip(&features).zip(&mut scores) {
        v.scorer.score_batch(f, trajectories, s)?;
    }
    // B frames per timed call: the frame's trajectories B times, each copy with its own
    // features (as B frames in lockstep have).
    let frames = options.frames;
    let steps = trajectories.steps();
    let repeated: Vec<_> = (0..frames)
        .flat_map(|_| trajectories.poses().iter().copied())
        .collect();
    let repeated = TrajectoryBatch::new(&repeated, steps).map_err(|e| {
        Error::Setting(format!(
            "the trajectories cannot be repeated over {frames} frames: {e}"
        ))
    })?;
    let mut frame_features = Vec::with_capacity(variants.len());
    for v in &mut variants {
        let copies = (1..frames)
            .map(|_| v.scorer.encode_observation(observation))
            .collect::<Result<Vec<_>, _>>()?;
        frame_features.push(copies);
    }
    let mut times = vec![Vec::with_capacity(options.rounds); variants.len()];
    let mut buffer = vec![0.0; n * frames];
    for _ in 0..options.rounds {
        for (((v, f), copies), t) in variants
            .iter_mut()
            .zip(&features)
            .zip(&frame_features)
            .zip(&mut times)
        {
            let refs: Vec<&TorchFeatures> = std::iter::once(f).chain(copies).collect();
            let start = Instant::now();
            if frames == 1 {
                v.scorer.score_batch(f, trajectories, &mut buffer)?;
            } else {
                v.scorer.score_frames_batch(&refs, repeated, &mut buffer)?;
            }
            t.push(start.elapsed());
        }
    }
    let reports: Vec<VariantReport> = variants
        .iter()
        .zip(&scores)
        .zip(&mut times)
        .enumerate()
        .map(|(i, ((v, s), t))| {
            t.sort_unstable();
            let agreement = if i == 0 {
                1.0
            } else {
                agreement(&scores[0], s)
            };
            VariantReport {
                name: v.name.clone(),
                call: t[t.len() / 2],
                agreement,
                accepted: i == 0 || agreement >= options.min_agreement,
            }
        })
        .collect();
    let chosen = (0..reports.len())
        .filter(|&i| reports[i].accepted)
        .min_by_key(|&i| reports[i].call)
        .unwrap_or(0);
    let scorer = variants.swap_remove(chosen).scorer;
    Ok(Selection {
        scorer,
        chosen,
        reports,
    })
}

/// Spearman's ρ of a variant's scores against the reference's: NaN when the variant has a
/// non-finite score where the reference has a finite one (or the other way), or either is
/// constant.
fn agreement(reference: &[f64], variant: &[f64]) -> f64 {
    if reference
        .iter()
        .zip(variant)
        .any(|(x, y)| x.is_finite() != y.is_finite())
    {
        return f64::NAN;
    }
    toad_reward::spearman(reference, variant).unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mismatched_non_finite_score_or_a_constant_variant_has_no_agreement() {
        let a = [0.1, 0.5, 0.2, 0.9, 0.3];
        assert!((agreement(&a, &a) - 1.0).abs() < 1e-12);
        assert!(agreement(&a, &[0.1, f64::NAN, 0.2, 0.9, 0.3]).is_nan());
        assert!(agreement(&a, &[1.0; 5]).is_nan());
        let both = [0.1, f64::NEG_INFINITY, 0.2, 0.9, 0.3];
        assert!(
            agreement(&both, &both).is_finite(),
            "the same pattern ranks alike"
        );
    }
}
