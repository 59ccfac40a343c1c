//! Search-in-the-loop training data (`toad-eval search-data`, run by `cargo xtask
//! train-scorers` between training rounds).
//!
//! TOAD runs with the scorer being trained as its reward on training (or validation) scenes,
//! from the proposals of the planners it will serve; every trajectory the search asked the
//! scorer about is a place where the scorer's errors steer the search, so those samples are
//! labelled with the true sub-metrics and added to the scorer's training set. Per scene the file
//! keeps the search's result, the samples the scorer rated highest (the ones an optimistic error
//! attracts the search to) and a uniform draw of the rest. On validation scenes the same run
//! reports how well the scorer judged its own search's samples (Spearman's ρ, top-1 regret and
//! the Brier score of each sub-score head) and what the search did to the true metric (TOAD's
//! paired gain over τ_base, by planner): the figures a recipe is chosen by.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use toad::{Optimizer, Pose, Scorer, ToadConfig, Trajectory, TrajectoryBatch};
use toad_sim::{
    Benchmark, ImitationFlaws, Planner, Proposals, Ranker, SceneEval, Split, Subset, Vocabulary,
    export::{SceneRows, write_dataset},
    planners::{SceneRanker, SingleTrajectoryPlanner, imitation_proposals},
};

use crate::ablate::frame_problem;
use crate::ablate::{IMITATION_PROPOSALS, metric_of};
use crate::learned::{PerWorker, Recording, SceneScorer};
use crate::quality::{SceneQuality, evaluate_set, summarise};
use crate::reward_quality::mean_se;

/// Rows per scene in the written file (the training script's set size).
pub const ROWS_PER_SCENE: usize = 64;
/// Of those, the samples the scorer rated highest.
const TOP_ROWS: usize = 23;
/// On vocabulary scenes, also the vocabulary entries the scorer rates best: the trajectories
/// re-scoring the vocabulary with it would pick, and where a fixed-vocabulary planner's search
/// starts (its optimistic errors there cost the most).
const VOCABULARY_TOP_ROWS: usize = 8;
/// Row sources in the written file (toad-sim's export uses 0–7).
const SOURCE_TOP: i64 = 8;
const SOURCE_RANDOM: i64 = 9;
const SOURCE_RESULT: i64 = 10;
const SOURCE_VOCABULARY_TOP: i64 = 11;

/// What one `search-data` run does.
#[derive(Debug, Clone)]
pub struct SearchData {
    /// The scorer module (an export of fixtures/learned/train.py).
    pub module: PathBuf,
    /// The splits whose scenes are searched.
    pub splits: Vec<Split>,
    /// Train or validation scenes.
    pub subset: Subset,
    /// Scenes per split.
    pub scenes: usize,
    /// Perception seed of the tokens (the training set's).
    pub perception_seed: u64,
    /// Seed of the imitation planner (the training set's).
    pub planner_seed: u64,
    /// Where the labelled rows go (one file per split: `<stem>.<split>.safetensors`).
    pub out: Option<PathBuf>,
    /// Where the JSON report goes.
    pub report: Option<PathBuf>,
}

/// Which planner's proposals a scene's search starts from: half the scenes the on-the-fly
/// imitation planner's (the generalising scorer's main job), a quarter the single-trajectory
/// planner's, a quarter the 64 vocabulary entries the scorer itself rates best.
fn planner_of(index: usize) -> &'static str {
    match index % 4 {
        0 | 1 => "imitation",
        2 => "single",
        _ => "vocabulary",
    }
}

/// One scene's search: every trajectory scored, with its score, and the result.
struct Searched {
    samples: Vec<Trajectory>,
    scores: Vec<f64>,
    result: Trajectory,
}

/// Where a scene's search starts, and the planner-side rows kept besides its samples.
struct Start {
    proposals: Proposals,
    /// The vocabulary entries the scorer rates best (vocabulary scenes only), best first.
    vocabulary_top: Vec<Trajectory>,
}

fn search(
    scorer: &mut SceneScorer,
    scene: &SceneEval,
    proposals: &Proposals,
    iterations: usize,
) -> Result<Searched> {
    let mut recording = Recording::new(scorer);
    let features = recording.encode(scene)?;
    let problem = frame_problem(scene, &proposals.trajectories, proposals.base);
    let mut optimizer = Optimizer::new(ToadConfig {
        iterations,
        ..ToadConfig::default()
    })?;
    let outcome = optimizer.optimize(&mut recording, &features, &problem)?;
    if let Some(e) = &outcome.scorer_error {
        anyhow::bail!("the scorer failed during the search: {e}");
    }
    let samples = recording
        .poses
        .chunks_exact(8)
        .map(|p| Trajectory::new(p.to_vec()))
        .collect();
    Ok(Searched {
        samples,
        scores: recording.scores,
        result: outcome.trajectory,
    })
}

fn proposals_for(
    index: usize,
    scorer: &mut SceneScorer,
    scene: &SceneEval,
    vocabulary: &Vocabulary,
    planner_seed: u64,
) -> Result<Start> {
    let flaws = ImitationFlaws::default();
    let mut vocabulary_top = Vec::new();
    let proposals = match planner_of(index) {
        "imitation" => {
            // The imitation planner's proposals, ranked by the scorer being trained (as the
            // ablation's planner ranks with the generalising scorer).
            let trajectories =
                imitation_proposals(scene, IMITATION_PROPOSALS, &flaws, planner_seed);
            let mut scores = vec![0.0; trajectories.len()];
            SceneRanker(&mut *scorer).rank(scene, &trajectories, &mut scores)?;
            let base = (0..scores.len())
                .filter(|&i| scores[i].is_finite())
                .max_by(|&a, &b| scores[a].total_cmp(&scores[b]))
                .unwrap_or(0);
            Proposals { trajectories, base }
        }
        "single" => SingleTrajectoryPlanner {
            flaws,
            seed: planner_seed,
        }
        .plan(scene)?,
        _ => {
            // The vocabulary's 64 entries the scorer rates best, ranked by it.
            let poses: Vec<Pose> = vocabulary
                .trajectories()
                .iter()
                .flat_map(|t| t.poses().iter().copied())
                .collect();
            let features = scorer.encode(scene)?;
            let mut scores = vec![0.0; vocabulary.len()];
            scorer.score(&features, TrajectoryBatch::new(&poses, 8)?, &mut scores)?;
            let mut order: Vec<usize> = (0..scores.len()).collect();
            order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
            vocabulary_top = order[..VOCABULARY_TOP_ROWS]
                .iter()
                .map(|&i| vocabulary.trajectories()[i].clone())
                .collect();
            Proposals {
                trajectories: order[..ROWS_PER_SCENE]
                    .iter()
                    .map(|&i| vocabulary.trajectories()[i].clone())
                    .collect(),
                base: 0,
            }
        }
    };
    Ok(Start {
        proposals,
        vocabulary_top,
    })
}

/// The rows kept of one search: its result, the vocabulary entries rated best (if any), the
/// top-rated samples, a uniform draw of the rest.
fn pick_rows(
    searched: &Searched,
    vocabulary_top: &[Trajectory],
    seed: u64,
) -> Vec<(i64, Trajectory)> {
    let mut order: Vec<usize> = (0..searched.samples.len()).collect();
    // Highest score first; non-finite scores last.
    order.sort_by(|&a, &b| {
        let (x, y) = (searched.scores[a], searched.scores[b]);
        match (x.is_finite(), y.is_finite()) {
            (true, true) => y.total_cmp(&x),
            (a_fin, b_fin) => b_fin.cmp(&a_fin),
        }
    });
    let mut rows = vec![(SOURCE_RESULT, searched.result.clone())];
    rows.extend(
        vocabulary_top
            .iter()
            .map(|t| (SOURCE_VOCABULARY_TOP, t.clone())),
    );
    let top = TOP_ROWS.min(order.len());
    rows.extend(
        order[..top]
            .iter()
            .map(|&i| (SOURCE_TOP, searched.samples[i].clone())),
    );
    let mut rest: Vec<usize> = order[top..].to_vec();
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    rest.shuffle(&mut rng);
    let mut k = 0;
    while rows.len() < ROWS_PER_SCENE {
        // With fewer samples than rows (tiny searches), draw again with replacement.
        let i = if k < rest.len() {
            rest[k]
        } else {
            order[rng.random_range(0..order.len())]
        };
        rows.push((SOURCE_RANDOM, searched.samples[i].clone()));
        k += 1;
    }
    rows
}

/// What TOAD's search with the scorer did to one scene's true metric: the planner its search
/// started from, τ_base's metric and the result's.
struct SceneGain {
    planner: &'static str,
    base: f64,
    result: f64,
}

/// Per split: the rows, and each scene's evaluation of the scorer on its own search's samples
/// with the search's gain.
type SplitResult = (Vec<SceneRows>, Vec<(SceneQuality, SceneGain)>);

fn run_split(cfg: &SearchData, split: Split, vocabulary: &Arc<Vocabulary>) -> Result<SplitResult> {
    let (metric, weights) = metric_of(split);
    let scenes = Benchmark::subset(split, cfg.subset, cfg.scenes)
        .generate_all()?
        .into_iter()
        .map(SceneEval::new)
        .collect::<Result<Vec<_>, _>>()?;
    let evaluate = cfg.report.is_some();
    // One scorer per worker for the whole split: loading a module, its dry run and the JIT's
    // first calls cost more than a scene's search.
    let scorers = PerWorker::new();
    let load = || SceneScorer::load(&cfg.module, None, weights, cfg.perception_seed);
    let per_scene = scenes
        .par_iter()
        .enumerate()
        .map(|(i, scene)| {
            scorers.with(
                load,
                |scorer| -> Result<(SceneRows, Option<(SceneQuality, SceneGain)>)> {
                    let start = proposals_for(i, scorer, scene, vocabulary, cfg.planner_seed)?;
                    let iterations = if planner_of(i) == "vocabulary" { 10 } else { 5 };
                    let searched = search(scorer, scene, &start.proposals, iterations)?;
                    let rows = pick_rows(&searched, &start.vocabulary_top, scene.id.seed ^ 0x5EA4);
                    let labelled = SceneRows::label(scene, cfg.perception_seed, &rows)?;
                    let eval = if evaluate {
                        let poses: Vec<Pose> = searched
                            .samples
                            .iter()
                            .flat_map(|t| t.poses().iter().copied())
                            .collect();
                        let quality = evaluate_set(scorer, scene, &poses, metric)?;
                        let base = &start.proposals.trajectories[start.proposals.base];
                        let gain = SceneGain {
                            planner: planner_of(i),
                            base: metric.of(&scene.score(base)?),
                            result: metric.of(&scene.score(&searched.result)?),
                        };
                        Some((quality, gain))
                    } else {
                        None
                    };
                    Ok((labelled, eval))
                },
            )
        })
        .collect::<Result<Vec<_>>>()?;
    let (rows, evals): (Vec<_>, Vec<_>) = per_scene.into_iter().unzip();
    Ok((rows, evals.into_iter().flatten().collect()))
}

/// Runs the searches, writes the rows and the report.
pub fn search_data(cfg: &SearchData) -> Result<()> {
    // Every worker's scorer meets a handful of batch shapes a few hundred times each: profiling
    // them costs time and changes no score (see `set_jit_profiling`).
    toad_scorer_torch::set_jit_profiling(false)?;
    let vocabulary = Arc::new(Vocabulary::standard()?);
    let mut report = serde_json::Map::new();
    report.insert("module".into(), cfg.module.display().to_string().into());
    report.insert("subset".into(), format!("{:?}", cfg.subset).into());
    for &split in &cfg.splits {
        let (rows, evals) = run_split(cfg, split, &vocabulary)?;
        if let Some(stem) = &cfg.out {
            let path = split_path(stem, split);
            let mut meta = serde_json::Map::new();
            meta.insert("source".into(), "toad-eval search-data".into());
            meta.insert("module".into(), cfg.module.display().to_string().into());
            meta.insert("split".into(), format!("{split:?}").into());
            meta.insert("subset".into(), format!("{:?}", cfg.subset).into());
            meta.insert(
                "rows".into(),
                format!(
                    "per scene: the search's result (source {SOURCE_RESULT}), on vocabulary \
                     scenes the {VOCABULARY_TOP_ROWS} vocabulary entries the scorer rates best \
                     (source {SOURCE_VOCABULARY_TOP}), the {TOP_ROWS} samples the scorer rated \
                     highest (source {SOURCE_TOP}), a uniform draw of the rest (source \
                     {SOURCE_RANDOM}); planners by scene index mod 4: imitation, imitation, \
                     single, vocabulary top-64"
                )
                .into(),
            );
            let n = write_dataset(&path, &rows, meta)
                .with_context(|| format!("writing {}", path.display()))?;
            eprintln!("search-data: {n} rows → {}", path.display());
        }
        if cfg.report.is_some() {
            let (qualities, gains): (Vec<_>, Vec<_>) = evals.into_iter().unzip();
            let mut cell = summarise(&qualities).to_json();
            if let serde_json::Value::Object(fields) = &mut cell {
                fields.insert("toad_gain".into(), gain_summary(&gains));
            }
            report.insert(format!("{split:?}"), cell);
        }
    }
    if let Some(path) = &cfg.report {
        let text = serde_json::to_string_pretty(&serde_json::Value::Object(report))?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        eprintln!("search-data: report → {}", path.display());
    }
    Ok(())
}

/// TOAD's paired gain (result − τ_base, true metric ×100) by the planner the search started
/// from, and over all scenes: mean, standard error and scene count, with the mean metric of τ_base
/// and of the result. This is what a recipe is for; ρ on the search's own samples also depends
/// on where the search went. Compare scorers by the result (τ_base is the scorer's own pick).
fn gain_summary(gains: &[SceneGain]) -> serde_json::Value {
    let stats = |rows: Vec<&SceneGain>| {
        let n = rows.len();
        // An empty set reports means of 0, and one scene no standard error.
        let mean = |values: Vec<f64>| {
            if n == 0 {
                (0.0, f64::NAN)
            } else {
                mean_se(&values)
            }
        };
        let (gain, se) = mean(rows.iter().map(|g| g.result - g.base).collect());
        let se = if n > 1 { se } else { f64::NAN };
        serde_json::json!({
            "mean": 100.0 * gain, "se": 100.0 * se, "scenes": n,
            "base": 100.0 * mean(rows.iter().map(|g| g.base).collect()).0,
            "result": 100.0 * mean(rows.iter().map(|g| g.result).collect()).0,
        })
    };
    let mut out = serde_json::Map::new();
    out.insert("all".into(), stats(gains.iter().collect()));
    for planner in ["imitation", "single", "vocabulary"] {
        out.insert(
            planner.into(),
            stats(gains.iter().filter(|g| g.planner == planner).collect()),
        );
    }
    serde_json::Value::Object(out)
}

/// `<stem>.<split>.safetensors`.
pub fn split_path(stem: &Path, split: Split) -> PathBuf {
    let name = format!(
        "{}.{}.safetensors",
        stem.file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        format!("{split:?}").to_lowercase()
    );
    stem.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::{SceneGain, gain_summary};

    #[test]
    fn the_gain_summary_is_the_paired_mean_with_its_standard_error_per_planner() {
        let gains = [
            ("imitation", 0.02),
            ("imitation", 0.04),
            ("single", -0.01),
            ("vocabulary", 0.0),
            ("imitation", 0.06),
        ]
        .map(|(planner, gain)| SceneGain {
            planner,
            base: 0.5,
            result: 0.5 + gain,
        });
        let s = gain_summary(&gains);
        let close = |v: &serde_json::Value, x: f64| (v.as_f64().unwrap() - x).abs() < 1e-9;
        // Imitation: 2, 4, 6 points: mean 4, s.d. 2, s.e. 2/√3.
        assert!(close(&s["imitation"]["mean"], 4.0));
        assert!(close(&s["imitation"]["se"], 2.0 / 3f64.sqrt()));
        assert_eq!(s["imitation"]["scenes"], 3);
        // All five: mean 2.2 points.
        assert!(close(&s["all"]["mean"], 2.2));
        assert_eq!(s["all"]["scenes"], 5);
        // One scene has no standard error (JSON has no NaN: null).
        assert!(close(&s["single"]["mean"], -1.0));
        assert!(s["single"]["se"].is_null());
        assert!(close(&s["all"]["base"], 50.0));
        assert!(close(&s["all"]["result"], 52.2));
    }
}
