//! How well each learned scorer ranks and how well it is calibrated, on three kinds of
//! trajectories and both splits (`cargo xtask scorers`, written to docs/scorers.md).
//!
//! Trajectory sets, per test scene:
//! - **vocabulary**: 64 entries of the standard vocabulary (seeded per scene);
//! - **proposals**: the imitation planner's 16 proposals (what the ablation's planner proposes);
//! - **CEM samples (own search)**: every trajectory a TOAD search (paper defaults, from those
//!   proposals) asks the scorer itself to score — the samples a reward must judge, including the
//!   ones its own errors attract the search to;
//! - **CEM samples (oracle search)**: the same, for a search whose reward is the noisy oracle
//!   (true metric + N(0, 0.05²)): one neutral set of search samples that both scorers are judged
//!   on, free of either scorer's own pull.
//!
//! Measures, per scene then averaged over scenes:
//! - Spearman's ρ between the scorer's `forward` and the true metric (average ranks for ties;
//!   scenes where the true metric is constant over the set are skipped);
//! - top-1 regret: the best true metric in the set minus the true metric of the scorer's pick;
//! - calibration of the scorer's PDMS estimate nc·dac·(5·ttc + 5·ep + 2·c)/12 from its
//!   sub-scores against the true PDMS: expected calibration error over 10 equal-width bins, and
//!   the mean signed error (over all trajectories of all scenes).

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use crate::ablate::frame_problem;
use crate::reference::{ORACLE_NOISE, SUB_METRIC_NAMES};
use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use toad::{Optimizer, Pose, Scorer, ToadConfig, Trajectory, TrajectoryBatch};
use toad_sim::{
    Benchmark, ImitationFlaws, ImitationPlanner, MetricKind, OracleScorer, Planner, SceneEval,
    Split, Subset, Vocabulary,
};

use crate::ablate::{IMITATION_PROPOSALS, PLANNER_SEED, metric_name, metric_of};
use crate::learned::{Learned, PooledRanker, Recording, SceneScorer, ScorerPool, TRAINED_SET_SIZE};

/// Vocabulary entries per scene in the vocabulary set.
const VOCABULARY_PER_SCENE: usize = 64;
/// Calibration bins.
const BINS: usize = 10;

/// The three trajectory sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Set {
    Vocabulary,
    Proposals,
    CemSamples,
    OracleCemSamples,
}

impl Set {
    const ALL: [Set; 4] = [
        Set::Vocabulary,
        Set::Proposals,
        Set::CemSamples,
        Set::OracleCemSamples,
    ];
    fn label(self) -> &'static str {
        match self {
            Set::Vocabulary => "vocabulary",
            Set::Proposals => "planner proposals",
            Set::CemSamples => "CEM samples (own search)",
            Set::OracleCemSamples => "CEM samples (oracle search)",
        }
    }
}

/// One scene's evaluation on one set.
#[derive(Debug, Default)]
pub(crate) struct SceneQuality {
    spearman: Option<f64>,
    regret: f64,
    /// (predicted PDMS, true PDMS) per trajectory.
    calibration: Vec<(f64, f64)>,
    trajectories: usize,
    /// Per head (nc, dac, ttc, ep, c): Σ (predicted probability − target)².
    head_sq_err: [f64; 5],
    /// Per head: Σ (1 − target), i.e. how often the sub-metric fails.
    head_failures: [f64; 5],
}

/// The heads the sub-score table reports, as columns of `sub_scores` (nc, dac, ttc, ep, ddc,
/// comfort).
const HEAD_COLUMNS: [usize; 5] = [0, 1, 2, 3, 5];

/// What each head was trained on (v1-style TTC and EP; NC of 0.5 counts as a failure).
fn head_targets(m: &toad_sim::Metrics) -> [f64; 5] {
    [
        if m.nc > 0.75 { 1.0 } else { 0.0 },
        m.dac,
        m.ttc_v1,
        m.ep_v1,
        m.c,
    ]
}

/// Per trajectory: the score, the PDMS its sub-scores imply, and the reported heads'
/// probabilities.
struct Predictions {
    scores: Vec<f64>,
    pdms: Vec<f64>,
    heads: Vec<[f64; 5]>,
}

/// Scores and sub-scores of `trajectories` (in sets of the training size, in order).
fn predictions(
    scorer: &mut SceneScorer,
    scene: &SceneEval,
    trajectories: &[Pose],
) -> Result<Predictions> {
    let features = scorer.encode(scene)?;
    let batch = TrajectoryBatch::new(trajectories, 8)?;
    let mut scores = vec![0.0; batch.len()];
    scorer.score(&features, batch, &mut scores)?;
    let mut pdms = Vec::with_capacity(batch.len());
    let mut heads = Vec::with_capacity(batch.len());
    let mut sub = vec![0.0; TRAINED_SET_SIZE * 6];
    for (_, part) in batch.groups(TRAINED_SET_SIZE) {
        let sub = &mut sub[..part.len() * 6];
        scorer.torch().sub_scores(&features, part, sub)?;
        // Columns: nc, dac, ttc, ep, ddc, comfort.
        for s in sub.chunks_exact(6) {
            pdms.push(s[0] * s[1] * (5.0 * s[2] + 5.0 * s[3] + 2.0 * s[5]) / 12.0);
            heads.push(HEAD_COLUMNS.map(|c| s[c]));
        }
    }
    Ok(Predictions {
        scores,
        pdms,
        heads,
    })
}

pub(crate) fn evaluate_set(
    scorer: &mut SceneScorer,
    scene: &SceneEval,
    poses: &[Pose],
    metric: MetricKind,
) -> Result<SceneQuality> {
    let Predictions {
        scores,
        pdms: predicted,
        heads,
    } = predictions(scorer, scene, poses)?;
    let mut truth = Vec::with_capacity(scores.len());
    let mut pdms = Vec::with_capacity(scores.len());
    let mut head_sq_err = [0.0; 5];
    let mut head_failures = [0.0; 5];
    for (t, p) in poses.chunks_exact(8).zip(&heads) {
        let m = scene.score(&Trajectory::new(t.to_vec()))?;
        truth.push(metric.of(&m));
        pdms.push(m.pdms());
        for (k, target) in head_targets(&m).into_iter().enumerate() {
            head_sq_err[k] += (p[k] - target).powi(2);
            head_failures[k] += 1.0 - target;
        }
    }
    // The scorer's pick: the highest finite score (non-finite scores never win).
    let pick = scores
        .iter()
        .enumerate()
        .filter(|(_, s)| s.is_finite())
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i);
    let best = truth.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Ok(SceneQuality {
        spearman: toad_reward::spearman(&scores, &truth),
        regret: best - truth[pick],
        calibration: predicted.into_iter().zip(pdms).collect(),
        trajectories: scores.len(),
        head_sq_err,
        head_failures,
    })
}

/// The trajectories of `set` for one scene (the search uses `scorer` as its reward).
fn set_poses(
    set: Set,
    scorer: &mut SceneScorer,
    scene: &SceneEval,
    vocabulary: &Vocabulary,
    proposals: &toad_sim::Proposals,
    metric: MetricKind,
) -> Result<Vec<Pose>> {
    fn searched<S: Scorer<Observation = SceneEval>>(
        scorer: S,
        scene: &SceneEval,
        proposals: &toad_sim::Proposals,
    ) -> Result<Vec<Pose>> {
        let mut recording = Recording::new(scorer);
        let mut optimizer = Optimizer::new(ToadConfig::default())?;
        let features = recording.encode(scene)?;
        let problem = frame_problem(scene, &proposals.trajectories, proposals.base);
        optimizer.optimize(&mut recording, &features, &problem)?;
        Ok(recording.poses)
    }
    Ok(match set {
        Set::Vocabulary => {
            let mut rng = Pcg64Mcg::seed_from_u64(scene.id.seed ^ 0x0CAB);
            (0..VOCABULARY_PER_SCENE)
                .flat_map(|_| {
                    let k = rng.random_range(0..vocabulary.len());
                    vocabulary.trajectories()[k].poses().to_vec()
                })
                .collect()
        }
        Set::Proposals => proposals
            .trajectories
            .iter()
            .flat_map(|t| t.poses().iter().copied())
            .collect(),
        Set::CemSamples => searched(&mut *scorer, scene, proposals)?,
        Set::OracleCemSamples => searched(
            OracleScorer::noisy(metric, ORACLE_NOISE, scene.id.seed),
            scene,
            proposals,
        )?,
    })
}

pub(crate) struct Cell {
    /// Per head: mean squared error of the probability (Brier score) and the failure rate.
    heads: [(f64, f64); 5],
    spearman: f64,
    regret: f64,
    ece: f64,
    bias: f64,
    per_scene: f64,
    scenes: usize,
}

impl Cell {
    /// The figures as JSON: ρ, regret, calibration and per head the Brier score and failure
    /// rate (×100 like the tables).
    pub(crate) fn to_json(&self) -> serde_json::Value {
        let heads: serde_json::Map<String, serde_json::Value> = SUB_METRIC_NAMES
            .iter()
            .zip(&self.heads)
            .map(|(name, (brier, fail))| {
                (
                    (*name).to_string(),
                    serde_json::json!({"brier": 100.0 * brier, "failure_rate": 100.0 * fail}),
                )
            })
            .collect();
        serde_json::json!({
            "spearman": self.spearman,
            "top1_regret": 100.0 * self.regret,
            "ece": 100.0 * self.ece,
            "mean_error": 100.0 * self.bias,
            "trajectories_per_scene": self.per_scene,
            "scenes_in_rho": self.scenes,
            "heads": heads,
        })
    }
}

pub(crate) fn summarise(evals: &[SceneQuality]) -> Cell {
    let rhos: Vec<f64> = evals.iter().filter_map(|e| e.spearman).collect();
    let all: Vec<(f64, f64)> = evals
        .iter()
        .flat_map(|e| e.calibration.iter().copied())
        .collect();
    let mut bins = vec![(0.0, 0.0, 0usize); BINS];
    for &(p, t) in &all {
        let b = ((p * BINS as f64) as usize).min(BINS - 1);
        bins[b].0 += p;
        bins[b].1 += t;
        bins[b].2 += 1;
    }
    let n = all.len().max(1) as f64;
    let ece = bins
        .iter()
        .filter(|b| b.2 > 0)
        .map(|b| (b.0 - b.1).abs() / n)
        .sum();
    let count = evals.iter().map(|e| e.trajectories).sum::<usize>().max(1) as f64;
    let heads = std::array::from_fn(|k| {
        (
            evals.iter().map(|e| e.head_sq_err[k]).sum::<f64>() / count,
            evals.iter().map(|e| e.head_failures[k]).sum::<f64>() / count,
        )
    });
    Cell {
        heads,
        spearman: rhos.iter().sum::<f64>() / rhos.len().max(1) as f64,
        regret: evals.iter().map(|e| e.regret).sum::<f64>() / evals.len().max(1) as f64,
        ece,
        bias: all.iter().map(|(p, t)| p - t).sum::<f64>() / n,
        per_scene: evals.iter().map(|e| e.trajectories).sum::<usize>() as f64
            / evals.len().max(1) as f64,
        scenes: rhos.len(),
    }
}

/// Evaluates both scorers on `scenes` test scenes per split; returns the Markdown report.
pub fn report(root: &Path, scenes: usize, machine: &str) -> Result<String> {
    let start = Instant::now();
    let vocabulary = Vocabulary::standard()?;
    let mut out = String::new();
    writeln!(
        out,
        "# The learned scorers: which one can serve as a reward\n"
    )?;
    writeln!(
        out,
        "Generated by `cargo xtask scorers --scenes {scenes}`; do not edit by hand. The scorers, \
         their training sets and their training are described in `fixtures/learned/manifest.json` \
         and below the tables.\n\n\
         Per test scene and trajectory set: Spearman's ρ between the scorer's output and the true \
         metric (PDMS on the navtest-like split, EPDMS on the navhard-like one; scenes where the \
         metric is constant over the set are left out of ρ), the top-1 regret (best true metric \
         in the set minus that of the scorer's pick, ×100), and the calibration of the PDMS the \
         sub-scores imply, nc·dac·(5·ttc + 5·ep + 2·c)/12, against the true PDMS (ECE over 10 \
         bins and the mean signed error, ×100). Sets: 64 **vocabulary** entries per scene; the \
         imitation planner's {IMITATION_PROPOSALS} **planner proposals**; the **CEM samples** a \
         TOAD search (paper defaults, warm-started from those proposals) asks the scorer itself \
         to score (**own search**: the samples its own errors attract the search to), and those \
         of a search driven by the noisy oracle (true metric + N(0, {ORACLE_NOISE}²); **oracle \
         search**: one neutral set both scorers are judged on).\n"
    )?;
    writeln!(
        out,
        "| split | scorer | set | Spearman ρ | top-1 regret | ECE | mean error | trajectories / scene | scenes in ρ |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|")?;
    let mut neutral = Vec::new();
    let mut head_table = String::new();
    for split in [Split::Navtest, Split::Navhard] {
        let (metric, weights) = metric_of(split);
        let pool = ScorerPool::new(root, weights, PLANNER_SEED);
        let bench = Benchmark::subset(split, Subset::Test, scenes);
        let scene_list = bench
            .generate_all()?
            .into_iter()
            .map(SceneEval::new)
            .collect::<Result<Vec<_>, _>>()?;
        for which in Learned::ALL {
            // One pass per scene over the three sets, in parallel over scenes.
            let per_scene: Vec<[SceneQuality; 4]> = scene_list
                .par_iter()
                .map(|scene| -> Result<[SceneQuality; 4]> {
                    let mut planner = ImitationPlanner {
                        proposals: IMITATION_PROPOSALS,
                        flaws: ImitationFlaws::default(),
                        ranker: Box::new(PooledRanker {
                            pool: Arc::clone(&pool),
                            which: Learned::Generalising,
                        }),
                        seed: PLANNER_SEED,
                    };
                    let proposals = planner.plan(scene)?;
                    pool.with(which, |scorer| -> Result<[SceneQuality; 4]> {
                        let mut evals = Set::ALL.map(|_| SceneQuality::default());
                        for (slot, set) in Set::ALL.into_iter().enumerate() {
                            let poses =
                                set_poses(set, scorer, scene, &vocabulary, &proposals, metric)?;
                            evals[slot] = evaluate_set(scorer, scene, &poses, metric)?;
                        }
                        Ok(evals)
                    })?
                })
                .collect::<Result<_>>()?;
            for (slot, set) in Set::ALL.into_iter().enumerate() {
                let evals: Vec<SceneQuality> = per_scene
                    .iter()
                    .map(|s| SceneQuality {
                        spearman: s[slot].spearman,
                        regret: s[slot].regret,
                        calibration: s[slot].calibration.clone(),
                        trajectories: s[slot].trajectories,
                        head_sq_err: s[slot].head_sq_err,
                        head_failures: s[slot].head_failures,
                    })
                    .collect();
                let c = summarise(&evals);
                if set == Set::OracleCemSamples {
                    neutral.push((split, which, c.spearman, c.regret));
                }
                let heads: Vec<String> = c
                    .heads
                    .iter()
                    .map(|(brier, fail)| format!("{:.1} ({:.0} %)", 100.0 * brier, 100.0 * fail))
                    .collect();
                writeln!(
                    head_table,
                    "| {:?} | {} | {} | {} |",
                    split,
                    which.label(),
                    set.label(),
                    heads.join(" | ")
                )?;
                writeln!(
                    out,
                    "| {:?} ({}) | {} | {} | {:.3} | {:.1} | {:.1} | {:+.1} | {:.0} | {} |",
                    split,
                    metric_name(metric),
                    which.label(),
                    set.label(),
                    c.spearman,
                    100.0 * c.regret,
                    100.0 * c.ece,
                    100.0 * c.bias,
                    c.per_scene,
                    c.scenes
                )?;
                eprintln!(
                    "  {split:?} / {} / {}: ρ {:.3}, regret {:.1}",
                    which.label(),
                    set.label(),
                    c.spearman,
                    100.0 * c.regret
                );
            }
        }
    }
    writeln!(out)?;
    // A computed reading of the one set both scorers are judged on alike.
    writeln!(
        out,
        "On the oracle-driven search's samples (the same samples for both scorers):\n"
    )?;
    for split in [Split::Navtest, Split::Navhard] {
        let cells: Vec<_> = neutral.iter().filter(|c| c.0 == split).collect();
        if let [a, b] = cells.as_slice() {
            let (better, worse) = if a.2 >= b.2 { (a, b) } else { (b, a) };
            writeln!(
                out,
                "- {split:?}-like split: the {} ranks better (ρ {:.3} against {:.3}; top-1 regret \
                 {:.1} against {:.1}).",
                better.1.label(),
                better.2,
                worse.2,
                100.0 * better.3,
                100.0 * worse.3
            )?;
        }
    }
    writeln!(out)?;
    writeln!(out, "## Sub-score heads\n")?;
    writeln!(
        out,
        "Brier score (mean squared error of the head's probability against the sub-metric it \
         was trained on: NC with 0.5 as a failure, DAC, v1 TTC, v1 EP, C; ×100, lower is better) \
         and, in brackets, how often that sub-metric fails among the set's trajectories.\n"
    )?;
    writeln!(
        out,
        "| split | scorer | set | {} |",
        SUB_METRIC_NAMES.join(" | ")
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|")?;
    out.push_str(&head_table);
    writeln!(out)?;
    training_section(root, &mut out)?;
    writeln!(
        out,
        "Machine: {machine}. Wall time of the whole run: {:.0} s.",
        start.elapsed().as_secs_f64()
    )?;
    Ok(out)
}

/// The training facts of both scorers, from the manifest.
fn training_section(root: &Path, out: &mut String) -> Result<()> {
    let text = std::fs::read_to_string(root.join("fixtures/learned/manifest.json"))?;
    let m: serde_json::Value = serde_json::from_str(&text)?;
    writeln!(out, "## Training (from fixtures/learned/manifest.json)\n")?;
    writeln!(
        out,
        "Command: `{}` (observation layout `{}`). Architecture: {}. Training (every round; its steps \
         in the table): {}. Heads learn {} \
         (v1-style TTC and EP, as DrivoR's targets). Round 0 trains every member from scratch on \
         the exported sets; each later round (generalising scorer only) adds the samples TOAD \
         visited with the previous round's scorer on training scenes, labelled with the true \
         sub-metrics, and fine-tunes the members on the union.\n",
        m["command"].as_str().unwrap_or("?"),
        m["layout"].as_str().unwrap_or("?"),
        m["architecture"],
        m["training"],
        m["head_targets"]
    )?;
    writeln!(
        out,
        "| scorer | round | training rows | members × steps | wall time | val BCE (sum of 6, mean over members) | val ρ (PDMS, held-out rows) |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|")?;
    let mut searched = String::new();
    for which in Learned::ALL {
        let s = &m["scorers"][which.stem()];
        let empty = Vec::new();
        for round in s["rounds"].as_array().unwrap_or(&empty) {
            let members = round["members"].as_array().unwrap_or(&empty);
            let n = members.len().max(1) as f64;
            let mean = |f: &dyn Fn(&serde_json::Value) -> Option<f64>| {
                members.iter().filter_map(f).sum::<f64>() / n
            };
            let steps = members
                .first()
                .and_then(|x| x["steps"].as_u64())
                .unwrap_or(0);
            writeln!(
                out,
                "| {} | {} | {} | {} × {} | {:.1} min | {:.4} | {:.3} |",
                which.label(),
                round["round"],
                round["train_rows"],
                members.len(),
                steps,
                round["seconds"].as_f64().unwrap_or(f64::NAN) / 60.0,
                mean(&|x| x["final"]["val"]["bce_sum"].as_f64()),
                mean(&|x| x["final"]["val"]["spearman_pdms"].as_f64()),
            )?;
        }
        for (round, report) in s["search_reports"]
            .as_array()
            .unwrap_or(&empty)
            .iter()
            .enumerate()
        {
            for split in [Split::Navtest, Split::Navhard] {
                let r = &report[format!("{split:?}")];
                let brier: Vec<String> = SUB_METRIC_NAMES
                    .iter()
                    .map(|h| {
                        format!(
                            "{:.1}",
                            r["heads"][*h]["brier"].as_f64().unwrap_or(f64::NAN)
                        )
                    })
                    .collect();
                writeln!(
                    searched,
                    "| {} | {round} | {split:?} | {} | {:.3} | {:.1} | {} |",
                    which.label(),
                    r["scenes_in_rho"],
                    r["spearman"].as_f64().unwrap_or(f64::NAN),
                    r["top1_regret"].as_f64().unwrap_or(f64::NAN),
                    brier.join(" | ")
                )?;
            }
        }
        if let Some(t) = s["total_seconds"].as_f64() {
            writeln!(
                out,
                "| {} | all rounds, with the searches | | | {:.1} min | | |",
                which.label(),
                t / 60.0
            )?;
        }
    }
    if let Some(run) = m["run"].as_object() {
        writeln!(
            out,
            "| both scorers | the whole `cargo xtask train-scorers` (the sets' export, every \
             round, up to the last publish) on {}, {} cores | | | {:.1} min | | |",
            run["cpu"].as_str().unwrap_or("?"),
            run["cores"],
            run["seconds"].as_f64().unwrap_or(f64::NAN) / 60.0
        )?;
    }
    writeln!(
        out,
        "\nEach round's scorer judged on its own search's samples, on **validation** scenes \
         (the recipe, its sizes and its round count were chosen on these; `toad-eval search-data \
         --subset val`): Spearman's ρ with the true metric, top-1 regret and the Brier score of \
         each head (×100). The rounds before the last are judged on fewer scenes \
         (`--round-report-scenes`), as diagnostics.\n"
    )?;
    writeln!(
        out,
        "| scorer | round | split | scenes (in ρ) | ρ | top-1 regret | Brier NC | DAC | TTC | EP | C |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|")?;
    out.push_str(&searched);
    writeln!(out)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{SceneQuality, summarise};

    #[test]
    fn calibration_error_is_zero_when_predictions_are_right_on_average_per_bin() {
        let exact = SceneQuality {
            spearman: Some(1.0),
            regret: 0.0,
            calibration: vec![(0.15, 0.1), (0.15, 0.2), (0.95, 0.95)],
            trajectories: 3,
            head_sq_err: [0.0; 5],
            head_failures: [0.0; 5],
        };
        let c = summarise(&[exact]);
        assert!(c.ece.abs() < 1e-12 && c.bias.abs() < 1e-12);
        let biased = SceneQuality {
            spearman: None,
            regret: 0.2,
            calibration: vec![(0.9, 0.5), (0.8, 0.4)],
            trajectories: 2,
            head_sq_err: [0.5, 0.0, 0.0, 0.0, 0.0],
            head_failures: [1.0, 0.0, 0.0, 0.0, 0.0],
        };
        let c = summarise(&[biased]);
        assert!((c.ece - 0.4).abs() < 1e-12 && (c.bias - 0.4).abs() < 1e-12);
        assert_eq!(c.scenes, 0);
        assert!((c.regret - 0.2).abs() < 1e-12);
        // Per-trajectory means of the head sums.
        assert!((c.heads[0].0 - 0.25).abs() < 1e-12 && (c.heads[0].1 - 0.5).abs() < 1e-12);
    }
}
