//! The measurement loop: each reward's own search on each scene from both planners'
//! proposals, the per-scene outcomes (ρ, error s.d., gain) and their summaries per planner.

use std::time::Instant;

use anyhow::{Context, Result};
use rayon::prelude::*;
use toad::{Choice, Pose, Scorer, ToadConfig, Trajectory, WarmStart};
use toad_sim::{
    Benchmark, ImitationFlaws, MetricKind, Planner, Proposals, Ranker, SceneEval, Split,
    planners::{SceneRanker, SingleTrajectoryPlanner, imitation_proposals},
};

use super::{DynSceneScorer, PlannerKind, QualityConfig, RewardClass, RewardSource};
use crate::ablate::{IMITATION_PROPOSALS, PLANNER_SEED, metric_of};
use crate::ablate::{frame_problem, timed_search};
use crate::learned::{PerWorker, Recording};
use crate::predicted::{Motion, PredictedOracle};
use crate::synthetic::SyntheticFeatures;
use toad_reward::spearman;

/// One scene's search with one reward from one planner's proposals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SceneOutcome {
    /// Spearman's ρ between reward and truth on the search's samples (None: either constant).
    pub rho: Option<f64>,
    /// Spearman's ρ between the reward and the perceived world's metric on them.
    pub rho_world: Option<f64>,
    /// Spearman's ρ between the perceived world's metric and the truth on them.
    pub world_truth: Option<f64>,
    /// Standard deviation of reward − truth over the samples (None: fewer than 2 finite).
    pub error_sd: Option<f64>,
    /// The true metric of τ_base.
    pub base: f64,
    /// The true metric of TOAD's result.
    pub result: f64,
    /// Whether TOAD replaced τ_base.
    pub changed: bool,
    /// Share of distinct reward values among the search's samples (a step-like reward scores
    /// many samples alike).
    pub distinct: f64,
    /// The optimiser's wall time (ms).
    pub millis: f64,
}

/// The share of distinct values in `scores` (bit patterns; 1 for an empty list).
pub(crate) fn distinct_share(scores: &[f64]) -> f64 {
    if scores.is_empty() {
        return 1.0;
    }
    let mut bits: Vec<u64> = scores.iter().map(|s| s.to_bits()).collect();
    bits.sort_unstable();
    bits.dedup();
    bits.len() as f64 / scores.len() as f64
}

/// Runs TOAD with `scorer` on one scene from `proposals`, recording every sample it scores;
/// `world` is the scene as perception predicts it ([`crate::predicted`], constant velocity),
/// where each sample is scored too.
pub(crate) fn search_scene(
    scorer: &mut DynSceneScorer,
    config: &ToadConfig,
    scene: &SceneEval,
    world: &SceneEval,
    proposals: &Proposals,
    metric: MetricKind,
) -> Result<SceneOutcome> {
    let mut recording = Recording::new(&mut *scorer);
    let features = recording.encode(scene)?;
    let problem = frame_problem(scene, &proposals.trajectories, proposals.base);
    let (outcome, millis) = timed_search(config, &mut recording, &features, &problem)?;
    // A synthetic reward computed the truth of every sample already (in the order the
    // recording kept them); any other reward's samples are scored here.
    let truth = match features.downcast_ref::<SyntheticFeatures>() {
        Some(f) if f.truths().len() == recording.scores.len() => f.truths(),
        _ => recording
            .poses
            .chunks_exact(8)
            .map(|p| true_metric(scene, p, metric))
            .collect::<Result<Vec<f64>>>()?,
    };
    let world_metric = recording
        .poses
        .chunks_exact(8)
        .map(|p| true_metric(world, p, metric))
        .collect::<Result<Vec<f64>>>()?;
    let errors: Vec<f64> = recording
        .scores
        .iter()
        .zip(&truth)
        .map(|(s, t)| s - t)
        .filter(|e| e.is_finite())
        .collect();
    Ok(SceneOutcome {
        rho: spearman(&recording.scores, &truth),
        rho_world: spearman(&recording.scores, &world_metric),
        world_truth: spearman(&world_metric, &truth),
        error_sd: std_dev(&errors),
        base: true_metric(scene, proposals.base_trajectory().poses(), metric)?,
        result: true_metric(scene, outcome.trajectory.poses(), metric)?,
        changed: outcome.choice != Choice::Base,
        distinct: distinct_share(&recording.scores),
        millis,
    })
}

fn true_metric(scene: &SceneEval, poses: &[Pose], metric: MetricKind) -> Result<f64> {
    Ok(metric.of(&scene.score(&Trajectory::new(poses.to_vec()))?))
}

fn std_dev(values: &[f64]) -> Option<f64> {
    let n = values.len();
    if n < 2 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    Some(var.sqrt())
}

/// Mean and standard error of `values` (NaN for an empty list; s.e. 0 for one value).
pub(crate) fn mean_se(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let se = std_dev(values).map_or(0.0, |sd| sd / (n as f64).sqrt());
    (mean, se)
}

/// The table mark of a paired difference `m` with standard error `se`: ▲ / ▼ when it is more
/// than one standard error above / below 0.
pub(crate) fn mark(m: f64, se: f64) -> &'static str {
    if m > se {
        " ▲"
    } else if m < -se {
        " ▼"
    } else {
        ""
    }
}

/// The index of the highest score, the first of equals; NaN never wins (as toad-sim's planners
/// pick).
pub(crate) fn argmax(scores: &[f64]) -> usize {
    let mut best = 0;
    for (i, s) in scores.iter().enumerate() {
        if s.total_cmp(&scores[best]).is_gt() && !s.is_nan() || scores[best].is_nan() {
            best = i;
        }
    }
    best
}

/// The imitation planner's proposals for `scene`, τ_base picked by `scorer`.
pub(crate) fn imitation_with(scorer: &mut DynSceneScorer, scene: &SceneEval) -> Result<Proposals> {
    let trajectories = imitation_proposals(
        scene,
        IMITATION_PROPOSALS,
        &ImitationFlaws::default(),
        PLANNER_SEED,
    );
    let mut scores = vec![0.0; trajectories.len()];
    SceneRanker(&mut *scorer).rank(scene, &trajectories, &mut scores)?;
    Ok(Proposals {
        base: argmax(&scores),
        trajectories,
    })
}

/// TOAD (paper defaults, with `warm_start`) on one frame with `reward`; `previous` is the
/// previous frame's plan already shifted onto this frame (`Problem::shift_previous`). Returns
/// the result and the search's wall time (ms).
pub(crate) fn search_frame(
    reward: &mut DynSceneScorer,
    scene: &SceneEval,
    proposals: &[Trajectory],
    base: usize,
    warm_start: WarmStart,
    previous: Option<&Trajectory>,
) -> Result<(Trajectory, f64)> {
    let config = ToadConfig {
        warm_start,
        ..ToadConfig::default()
    };
    let features = reward.encode(scene)?;
    let mut problem = frame_problem(scene, proposals, base);
    if let Some(previous) = previous {
        problem = problem.with_previous(previous);
    }
    let mut reward = reward;
    let (outcome, millis) = timed_search(&config, &mut reward, &features, &problem)?;
    Ok((outcome.trajectory, millis))
}

/// One scorer per rayon worker, made on first use (a TorchScript module costs far more to load
/// than to call, so each worker loads it once per split).
pub(crate) struct PerThread(PerWorker<Box<DynSceneScorer>>);

impl PerThread {
    pub(crate) fn new() -> Self {
        Self(PerWorker::new())
    }

    pub(crate) fn with<T>(
        &self,
        make: impl FnOnce() -> Result<Box<DynSceneScorer>>,
        f: impl FnOnce(&mut DynSceneScorer) -> Result<T>,
    ) -> Result<T> {
        self.0.with(make, |scorer| f(scorer.as_mut()))
    }
}

/// One planner's figures for one reward on one split.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerSummary {
    /// Mean per-scene Spearman ρ on the own-search samples.
    pub rho: f64,
    /// Mean per-scene Spearman ρ between the reward and the perceived world's metric (constant
    /// velocity) on the same samples.
    pub rho_world: f64,
    /// Mean per-scene Spearman ρ between the perceived world's metric and the truth on them:
    /// how much of the ranking the observation determines there.
    pub world_truth: f64,
    /// Scenes that entered ρ.
    pub rho_scenes: usize,
    /// Mean per-scene s.d. of reward − truth on those samples (metric units).
    pub error_sd: f64,
    /// Mean true metric of τ_base.
    pub base: f64,
    /// TOAD's gain: mean of result − τ_base (metric units).
    pub gain: f64,
    /// Its standard error.
    pub gain_se: f64,
    /// Share of scenes where TOAD replaced τ_base.
    pub changed: f64,
    /// Mean per-scene share of distinct reward values among the own-search samples.
    pub distinct: f64,
    /// Mean optimiser time (ms / frame).
    pub millis: f64,
}

pub(crate) fn summarise(outcomes: &[SceneOutcome]) -> PlannerSummary {
    let rhos: Vec<f64> = outcomes.iter().filter_map(|o| o.rho).collect();
    let sds: Vec<f64> = outcomes.iter().filter_map(|o| o.error_sd).collect();
    let gains: Vec<f64> = outcomes.iter().map(|o| o.result - o.base).collect();
    let bases: Vec<f64> = outcomes.iter().map(|o| o.base).collect();
    let (gain, gain_se) = mean_se(&gains);
    let n = outcomes.len().max(1) as f64;
    PlannerSummary {
        rho: mean_se(&rhos).0,
        rho_world: mean_se(
            &outcomes
                .iter()
                .filter_map(|o| o.rho_world)
                .collect::<Vec<_>>(),
        )
        .0,
        world_truth: mean_se(
            &outcomes
                .iter()
                .filter_map(|o| o.world_truth)
                .collect::<Vec<_>>(),
        )
        .0,
        rho_scenes: rhos.len(),
        error_sd: mean_se(&sds).0,
        base: mean_se(&bases).0,
        gain,
        gain_se,
        changed: outcomes.iter().filter(|o| o.changed).count() as f64 / n,
        distinct: outcomes.iter().map(|o| o.distinct).sum::<f64>() / n,
        millis: outcomes.iter().map(|o| o.millis).sum::<f64>() / n,
    }
}

/// One reward on one split.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// The reward's name.
    pub name: String,
    /// Synthetic or not.
    pub class: RewardClass,
    /// The split.
    pub split: Split,
    /// Per planner, in [`PlannerKind::ALL`] order.
    pub planners: [PlannerSummary; 2],
    /// Wall time of this point (s).
    pub seconds: f64,
}

impl Point {
    /// The summary for `planner`.
    pub fn planner(&self, planner: PlannerKind) -> &PlannerSummary {
        &self.planners[planner as usize]
    }
}

/// Everything one run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardQuality {
    /// What was run.
    pub config: QualityConfig,
    /// Every reward on every split, splits in the order run.
    pub points: Vec<Point>,
    /// Rewards that could not be made (name, why), left out of the run.
    pub skipped: Vec<(String, String)>,
    /// Wall time of the run (s).
    pub seconds: f64,
}

/// Runs every synthetic reward of `config`'s grids and every source of `others` (a source that
/// cannot be made for a split is listed in [`RewardQuality::skipped`], not run).
pub fn measure(config: &QualityConfig, others: Vec<RewardSource>) -> Result<RewardQuality> {
    config.validate()?;
    let start = Instant::now();
    let mut sources = config.synthetic_sources();
    let mut skipped = Vec::new();
    for source in others {
        // Made once here so that a scorer that does not load is reported, not fatal.
        let probe = [Split::Navtest, Split::Navhard]
            .into_iter()
            .try_for_each(|split| source.make(split).map(drop));
        match probe {
            Ok(()) => sources.push(source),
            Err(e) => {
                eprintln!("reward quality: leaving out {}: {e:#}", source.name);
                skipped.push((source.name.clone(), format!("{e:#}")));
            }
        }
    }
    let mut points = Vec::new();
    for split in [Split::Navtest, Split::Navhard] {
        let (metric, _) = metric_of(split);
        let scenes = Benchmark::subset(split, config.subset, config.scenes)
            .generate_all()?
            .into_iter()
            .map(SceneEval::new)
            .collect::<Result<Vec<_>, _>>()?;
        // Each scene as perception predicts it, for every reward's samples.
        let worlds = scenes
            .par_iter()
            .map(|scene| {
                PredictedOracle::new(metric, Motion::ConstantVelocity, PLANNER_SEED)
                    .predicted_scene(scene)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let single = scenes
            .par_iter()
            .map(|scene| {
                SingleTrajectoryPlanner {
                    flaws: ImitationFlaws::default(),
                    seed: PLANNER_SEED,
                }
                .plan(scene)
            })
            .collect::<Result<Vec<_>, _>>()?;
        for source in &sources {
            let t0 = Instant::now();
            let pool = PerThread::new();
            let per_scene = scenes
                .par_iter()
                .zip(&single)
                .zip(&worlds)
                .map(|((scene, single), world)| {
                    pool.with(
                        || source.make(split),
                        |scorer| -> Result<[SceneOutcome; 2]> {
                            let imitation = imitation_with(scorer, scene)?;
                            Ok([
                                search_scene(
                                    scorer,
                                    &config.toad,
                                    scene,
                                    world,
                                    &imitation,
                                    metric,
                                )?,
                                search_scene(scorer, &config.toad, scene, world, single, metric)?,
                            ])
                        },
                    )
                })
                .collect::<Result<Vec<_>>>()
                .with_context(|| format!("{} on the {split:?}-like split", source.name))?;
            let planners = [0, 1].map(|p| {
                let outcomes: Vec<SceneOutcome> = per_scene.iter().map(|s| s[p]).collect();
                summarise(&outcomes)
            });
            let point = Point {
                name: source.name.clone(),
                class: source.class,
                split,
                planners,
                seconds: t0.elapsed().as_secs_f64(),
            };
            let im = point.planner(PlannerKind::Imitation);
            eprintln!(
                "  reward quality / {split:?} / {}: ρ {:.3}, gain {:+.2} ± {:.2} ({:.0} s)",
                point.name,
                im.rho,
                100.0 * im.gain,
                100.0 * im.gain_se,
                point.seconds
            );
            points.push(point);
        }
    }
    Ok(RewardQuality {
        config: config.clone(),
        points,
        skipped,
        seconds: start.elapsed().as_secs_f64(),
    })
}
