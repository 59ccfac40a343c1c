//! Reward quality → TOAD's gain: where a scorer falls on the curve from "as good as the true
//! metric" to "noise" (`cargo xtask scorers` appends it to docs/scorers.md; `cargo xtask scorers
//! --only-reward-quality` writes it alone to docs/results/reward_quality.md).
//!
//! Each reward is run through one procedure, on a fixed set of scenes per split (the val subsets
//! by default):
//! - the imitation planner draws its [`IMITATION_PROPOSALS`] proposals (seed [`PLANNER_SEED`])
//!   and picks τ_base with the reward itself, like a planner whose scorer is that reward; the
//!   single-trajectory planner's one proposal is τ_base without any ranking;
//! - TOAD with the paper's defaults ([`ToadConfig::default`]) searches from those proposals with
//!   the reward, and every trajectory the search asks about is recorded ([`Recording`]);
//! - ρ is the mean per-scene Spearman correlation between the reward and the true metric on those
//!   own-search samples (scenes where either is constant are left out), and TOAD's gain the mean
//!   paired difference, result − τ_base, of the true metric (×100) with its standard error.
//!
//! The rewards are the synthetic ones of [`crate::synthetic`] on a grid of σ, and any list of
//! other scorers the caller passes as [`RewardSource`]s (the learned scorers, ensembles, …).

use std::any::Any;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use rayon::prelude::*;
use toad::{
    Choice, Control, Optimizer, Pose, Problem, RewardError, Scorer, ToadConfig, Trajectory,
    TrajectoryBatch,
};
use toad_sim::{
    Benchmark, ImitationFlaws, MetricKind, Planner, Proposals, Ranker, SceneEval, Split, Subset,
    planners::{SceneRanker, SingleTrajectoryPlanner, imitation_proposals},
};

use crate::ablate::{IMITATION_PROPOSALS, PLANNER_SEED, metric_name, metric_of};
use crate::learned::Recording;
use crate::plot::{Figure, Marker, Panel, PlotFiles, Series, Tag};
use crate::quality::spearman;
use crate::synthetic::{
    ErrorKind, HEADING_LENGTH, SMOOTH_FEATURES, SMOOTH_LENGTH, SyntheticFeatures, SyntheticReward,
};

/// Seed of the synthetic rewards' errors: one error field per kind, scaled by σ, so that the
/// points of a curve differ in σ only.
pub const REWARD_SEED: u64 = 7;

/// A scorer over toad-sim scenes behind one object type, so that rewards of different types
/// (a synthetic reward, a TorchScript module, an ensemble of them) go through one procedure.
pub type DynSceneScorer = dyn Scorer<Observation = SceneEval, Features = Box<dyn Any>> + Send;

/// Adapts a scorer to [`DynSceneScorer`]: its features travel boxed and are unboxed on each call.
struct Erased<S>(S);

impl<S> Scorer for Erased<S>
where
    S: Scorer<Observation = SceneEval>,
    S::Features: 'static,
{
    type Observation = SceneEval;
    type Features = Box<dyn Any>;

    fn encode(&mut self, scene: &SceneEval) -> Result<Box<dyn Any>, RewardError> {
        Ok(Box::new(self.0.encode(scene)?))
    }

    fn score(
        &mut self,
        features: &Box<dyn Any>,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        self.0.score(unbox::<S>(features)?, batch, scores)
    }

    fn score_frames(
        &mut self,
        features: &[&Box<dyn Any>],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        let features = features
            .iter()
            .map(|f| unbox::<S>(f))
            .collect::<Result<Vec<_>, _>>()?;
        self.0.score_frames(&features, batch, scores)
    }
}

fn unbox<S: Scorer>(features: &Box<dyn Any>) -> Result<&S::Features, RewardError>
where
    S::Features: 'static,
{
    features
        .downcast_ref::<S::Features>()
        .ok_or_else(|| RewardError::scorer("features encoded by another scorer"))
}

/// Boxes a scorer as a [`DynSceneScorer`].
pub fn boxed<S>(scorer: S) -> Box<DynSceneScorer>
where
    S: Scorer<Observation = SceneEval> + Send + 'static,
    S::Features: 'static,
{
    Box::new(Erased(scorer))
}

/// What a reward is, for the table and the plot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RewardClass {
    /// The true metric plus σ times an error of a known kind.
    Synthetic {
        /// The error's kind.
        kind: ErrorKind,
        /// σ (metric units).
        sigma: f64,
    },
    /// Any other scorer (a learned one): a labelled point.
    Other,
}

/// Makes a reward's scorer for a split (called once per worker thread and split).
type MakeScorer = dyn Fn(Split) -> Result<Box<DynSceneScorer>> + Send + Sync;

/// A reward to place on the curve: a name and how to make its scorer for a split.
pub struct RewardSource {
    /// The name in the table and on the plot.
    pub name: String,
    /// Synthetic or not.
    pub class: RewardClass,
    make: Box<MakeScorer>,
}

impl std::fmt::Debug for RewardSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RewardSource")
            .field("name", &self.name)
            .field("class", &self.class)
            .finish_non_exhaustive()
    }
}

impl RewardSource {
    /// A scorer made by `make` for each split (for a learned scorer: loading it with the
    /// split's aggregation weights, see [`metric_of`]).
    pub fn new<S, F>(name: impl Into<String>, make: F) -> Self
    where
        S: Scorer<Observation = SceneEval> + Send + 'static,
        S::Features: 'static,
        F: Fn(Split) -> Result<S> + Send + Sync + 'static,
    {
        Self {
            name: name.into(),
            class: RewardClass::Other,
            make: Box::new(move |split| make(split).map(boxed)),
        }
    }

    /// The synthetic reward truth + σ·`kind` with the split's metric.
    pub fn synthetic(kind: ErrorKind, sigma: f64, seed: u64) -> Self {
        Self {
            name: format!("{} σ = {sigma}", kind.label()),
            class: RewardClass::Synthetic { kind, sigma },
            make: Box::new(move |split| {
                let (metric, _) = metric_of(split);
                Ok(boxed(SyntheticReward::new(metric, kind, sigma, seed)))
            }),
        }
    }

    /// This reward's scorer for `split`.
    pub fn make(&self, split: Split) -> Result<Box<DynSceneScorer>> {
        (self.make)(split).with_context(|| format!("making the reward {}", self.name))
    }
}

/// What a run measures.
#[derive(Debug, Clone, PartialEq)]
pub struct QualityConfig {
    /// Scenes per split.
    pub scenes: usize,
    /// Which fixed subset they come from.
    pub subset: Subset,
    /// σ grid of the i.i.d. error.
    pub iid_sigmas: Vec<f64>,
    /// σ grid of the smooth error.
    pub smooth_sigmas: Vec<f64>,
    /// Seed of the synthetic errors.
    pub seed: u64,
    /// The search.
    pub toad: ToadConfig,
}

impl Default for QualityConfig {
    /// 120 val scenes per split; grids spanning ρ from 1 to about 0.2 on own-search samples.
    fn default() -> Self {
        Self {
            scenes: 120,
            subset: Subset::Val,
            iid_sigmas: vec![0.0, 0.02, 0.05, 0.1, 0.2, 0.4, 0.8],
            smooth_sigmas: vec![0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6],
            seed: REWARD_SEED,
            toad: ToadConfig::default(),
        }
    }
}

impl QualityConfig {
    /// The synthetic rewards of the grids, i.i.d. first.
    pub fn synthetic_sources(&self) -> Vec<RewardSource> {
        let iid = self.iid_sigmas.iter().map(|&s| (ErrorKind::Iid, s));
        let smooth = self.smooth_sigmas.iter().map(|&s| (ErrorKind::Smooth, s));
        iid.chain(smooth)
            .map(|(kind, sigma)| RewardSource::synthetic(kind, sigma, self.seed))
            .collect()
    }

    fn validate(&self) -> Result<()> {
        if self.scenes < 2 {
            bail!("at least 2 scenes per split are needed for a standard error");
        }
        for &s in self.iid_sigmas.iter().chain(&self.smooth_sigmas) {
            if !(s.is_finite() && s >= 0.0) {
                bail!("σ must be finite and ≥ 0, got {s}");
            }
        }
        self.toad.validate()?;
        Ok(())
    }
}

/// The two planners a reward serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerKind {
    /// 16 imitation proposals ranked by the reward.
    Imitation,
    /// One imitation proposal, no ranking.
    Single,
}

impl PlannerKind {
    /// Both, in table order.
    pub const ALL: [PlannerKind; 2] = [PlannerKind::Imitation, PlannerKind::Single];

    /// A name for tables.
    pub fn label(self) -> &'static str {
        match self {
            PlannerKind::Imitation => "imitation",
            PlannerKind::Single => "single",
        }
    }
}

/// One scene's search with one reward from one planner's proposals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SceneOutcome {
    /// Spearman's ρ between reward and truth on the search's samples (None: either constant).
    pub rho: Option<f64>,
    /// Standard deviation of reward − truth over the samples (None: fewer than 2 finite).
    pub error_sd: Option<f64>,
    /// The true metric of τ_base.
    pub base: f64,
    /// The true metric of TOAD's result.
    pub result: f64,
    /// Whether TOAD replaced τ_base.
    pub changed: bool,
    /// The optimiser's wall time (ms).
    pub millis: f64,
}

/// Runs TOAD with `scorer` on one scene from `proposals`, recording every sample it scores.
pub(crate) fn search_scene(
    scorer: &mut DynSceneScorer,
    config: &ToadConfig,
    scene: &SceneEval,
    proposals: &Proposals,
    metric: MetricKind,
) -> Result<SceneOutcome> {
    let mut recording = Recording::new(&mut *scorer);
    let features = recording.encode(scene)?;
    let ego = &scene.ego;
    // The model drives forward only; the generator's speeds are ≥ 0 already.
    let problem = Problem::new(&proposals.trajectories, proposals.base, ego.speed.max(0.0))
        .with_last_control(Control::new(ego.accel, ego.yaw_rate));
    let mut optimizer = Optimizer::new(config.clone())?;
    let start = Instant::now();
    let outcome = optimizer.optimize(&mut recording, &features, &problem)?;
    let millis = start.elapsed().as_secs_f64() * 1e3;
    if let Some(e) = &outcome.scorer_error {
        bail!("the reward failed during the search: {e}");
    }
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
    let errors: Vec<f64> = recording
        .scores
        .iter()
        .zip(&truth)
        .map(|(s, t)| s - t)
        .filter(|e| e.is_finite())
        .collect();
    Ok(SceneOutcome {
        rho: spearman(&recording.scores, &truth),
        error_sd: std_dev(&errors),
        base: true_metric(scene, proposals.base_trajectory().poses(), metric)?,
        result: true_metric(scene, outcome.trajectory.poses(), metric)?,
        changed: outcome.choice != Choice::Base,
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
fn imitation_with(scorer: &mut DynSceneScorer, scene: &SceneEval) -> Result<Proposals> {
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

/// One scorer per rayon worker, made on first use (a TorchScript module costs far more to load
/// than to call, so each worker loads it once per split).
pub(crate) struct PerThread {
    slots: Vec<Mutex<Option<Box<DynSceneScorer>>>>,
}

impl PerThread {
    pub(crate) fn new() -> Self {
        Self {
            slots: (0..rayon::current_num_threads().max(1))
                .map(|_| Mutex::new(None))
                .collect(),
        }
    }

    pub(crate) fn with<T>(
        &self,
        make: impl FnOnce() -> Result<Box<DynSceneScorer>>,
        f: impl FnOnce(&mut DynSceneScorer) -> Result<T>,
    ) -> Result<T> {
        let slot = rayon::current_thread_index().unwrap_or(0) % self.slots.len();
        // A worker only takes its own slot; a poisoned lock (a panic mid-call) still holds a
        // usable scorer.
        let mut guard = self.slots[slot]
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if guard.is_none() {
            *guard = Some(make()?);
        }
        match guard.as_deref_mut() {
            Some(scorer) => f(scorer),
            None => bail!("no scorer in this worker's slot"),
        }
    }
}

/// One planner's figures for one reward on one split.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerSummary {
    /// Mean per-scene Spearman ρ on the own-search samples.
    pub rho: f64,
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
        rho_scenes: rhos.len(),
        error_sd: mean_se(&sds).0,
        base: mean_se(&bases).0,
        gain,
        gain_se,
        changed: outcomes.iter().filter(|o| o.changed).count() as f64 / n,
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
                .map(|(scene, single)| {
                    pool.with(
                        || source.make(split),
                        |scorer| -> Result<[SceneOutcome; 2]> {
                            let imitation = imitation_with(scorer, scene)?;
                            Ok([
                                search_scene(scorer, &config.toad, scene, &imitation, metric)?,
                                search_scene(scorer, &config.toad, scene, single, metric)?,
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

/// The curve of one error kind on one split, in σ order: (σ, ρ, gain, s.e.) per point.
fn curve(rq: &RewardQuality, split: Split, kind: ErrorKind, planner: PlannerKind) -> Vec<[f64; 4]> {
    let mut c: Vec<[f64; 4]> = rq
        .points
        .iter()
        .filter(|p| p.split == split)
        .filter_map(|p| match p.class {
            RewardClass::Synthetic { kind: k, sigma } if k == kind => {
                let s = p.planner(planner);
                Some([sigma, s.rho, s.gain, s.gain_se])
            }
            _ => None,
        })
        .collect();
    c.sort_by(|a, b| a[0].total_cmp(&b[0]));
    c
}

/// The gain the curve predicts at `rho`, by linear interpolation between the two neighbouring
/// points in ρ (None outside the curve's ρ range).
fn gain_at(curve: &[[f64; 4]], rho: f64) -> Option<f64> {
    let mut by_rho: Vec<[f64; 4]> = curve.iter().copied().filter(|p| p[1].is_finite()).collect();
    by_rho.sort_by(|a, b| a[1].total_cmp(&b[1]));
    by_rho.windows(2).find_map(|w| {
        let (a, b) = (w[0], w[1]);
        (a[1] <= rho && rho <= b[1]).then(|| {
            if b[1] > a[1] {
                a[2] + (b[2] - a[2]) * (rho - a[1]) / (b[1] - a[1])
            } else {
                0.5 * (a[2] + b[2])
            }
        })
    })
}

/// The ρ at which the curve's gain first falls to `fraction` of its σ = 0 gain, walking up in σ
/// (None if it stays above or the curve has no σ = 0 point with a positive gain).
fn rho_where_gain_falls_to(curve: &[[f64; 4]], fraction: f64) -> Option<f64> {
    let first = curve.first()?;
    if first[0] != 0.0 || first[2] <= 0.0 {
        return None;
    }
    let target = fraction * first[2];
    curve.windows(2).find_map(|w| {
        let (a, b) = (w[0], w[1]);
        (a[2] >= target && b[2] < target)
            .then(|| a[1] + (b[1] - a[1]) * (a[2] - target) / (a[2] - b[2]))
    })
}

/// Links of the section to the plot files (relative to the Markdown file).
#[derive(Debug, Clone)]
pub struct PlotLinks {
    /// The SVG, relative to the Markdown file.
    pub svg: String,
    /// The PNG (None: it was not written).
    pub png: Option<String>,
}

impl RewardQuality {
    /// The figure: x = ρ on own-search samples, y = TOAD's gain (points), one panel per planner,
    /// one curve per error kind and split, other rewards as labelled points.
    pub fn figure(&self) -> Figure {
        let panels = PlannerKind::ALL
            .iter()
            .map(|&planner| {
                let mut series = Vec::new();
                for kind in ErrorKind::ALL {
                    for split in [Split::Navtest, Split::Navhard] {
                        let c = curve(self, split, kind, planner);
                        if c.is_empty() {
                            continue;
                        }
                        series.push(Series {
                            label: format!(
                                "{} error, {}",
                                kind.label(),
                                metric_name(metric_of(split).0)
                            ),
                            tag: Tag { kind, split },
                            points: c
                                .iter()
                                .map(|p| (p[1], 100.0 * p[2], 100.0 * p[3]))
                                .collect(),
                        });
                    }
                }
                let marked = self
                    .points
                    .iter()
                    .filter(|p| p.class == RewardClass::Other)
                    .map(|p| {
                        let s = p.planner(planner);
                        Marker {
                            label: format!("{} ({})", p.name, metric_name(metric_of(p.split).0)),
                            split: p.split,
                            point: (s.rho, 100.0 * s.gain, 100.0 * s.gain_se),
                        }
                    })
                    .collect();
                Panel {
                    title: match planner {
                        PlannerKind::Imitation => format!(
                            "imitation planner ({IMITATION_PROPOSALS} proposals, ranked by the reward)"
                        ),
                        PlannerKind::Single => "single-trajectory planner".to_string(),
                    },
                    series,
                    markers: marked,
                }
            })
            .collect();
        Figure {
            title: format!(
                "Reward quality → TOAD's gain ({} {:?} scenes per split)",
                self.config.scenes, self.config.subset
            ),
            x_label: "Spearman ρ(reward, true metric) on own-search samples".into(),
            y_label: "TOAD's gain (points, ± s.e.)".into(),
            panels,
        }
    }

    /// Writes the figure as `<stem>.svg` and `<stem>.png` (see [`crate::plot::write`]).
    pub fn write_plot(&self, stem: &Path, font: &Path) -> Result<PlotFiles> {
        crate::plot::write(&self.figure(), stem, font)
    }

    /// The Markdown section: `heading` is its title line (e.g. `## Reward quality → TOAD's
    /// gain`), `command` the command that generated it, `machine` the CPU.
    pub fn markdown(
        &self,
        heading: &str,
        command: &str,
        links: &PlotLinks,
        machine: &str,
    ) -> Result<String> {
        let c = &self.config;
        let mut out = String::new();
        writeln!(out, "{heading}\n")?;
        writeln!(
            out,
            "Generated by `{command}`; do not edit by hand. Where does a scorer fall on the curve \
             from \"the true metric\" to \"noise\", and how much does TOAD gain there? Rewards: \
             the true metric (PDMS on the navtest-like split, EPDMS on the navhard-like one) plus \
             σ times a known error, and the scorers passed to the tool as labelled points.\n\n\
             - **i.i.d. error**: σ·z with z ~ N(0, 1) a deterministic function of (seed, scene, \
             the trajectory's bits), the law of `OracleScorer::noisy`'s noise: the same \
             trajectory always gets the same score, but a search cannot climb it.\n\
             - **smooth error**: σ·g(τ), g(τ) = √(2/J)·Σ_j cos(w_j·φ(τ) + b_j) with J = \
             {SMOOTH_FEATURES}, w_j ~ N(0, I/ℓ²), b_j ~ U[0, 2π), drawn per scene; φ(τ) is the \
             8 poses flattened, (x_k, y_k, {HEADING_LENGTH} m·θ_k) / √8 in metres, so that \
             ‖φ(τ) − φ(τ')‖ is the RMS pose distance; ℓ = {SMOOTH_LENGTH} m. g has unit variance \
             at every trajectory and correlation exp(−d²/2ℓ²) between trajectories d apart: \
             nearby trajectories get nearby errors, what a network's error looks like and what a \
             search climbs.\n\n\
             Per reward, on {} {:?} scenes per split: the imitation planner's \
             {IMITATION_PROPOSALS} proposals (seed {PLANNER_SEED:#x}) ranked by the reward \
             itself, and the single-trajectory planner's one proposal, are τ_base; TOAD \
             (paper defaults: K = {}, M = {}, E = {}) searches with the reward, and every sample \
             it scored is recorded. **ρ**: mean per-scene Spearman between the reward and the \
             true metric on those own-search samples; **error s.d.**: mean per-scene s.d. of \
             reward − truth on them (for the smooth error about σ times g's spread within one \
             search, below 1); **gain**: mean paired difference TOAD result − τ_base of the true \
             metric ×100, ± its standard error. The error fields are seeded with {} and are the \
             same at every σ.\n",
            c.scenes, c.subset, c.toad.iterations, c.toad.samples, c.toad.elites, c.seed
        )?;
        match &links.png {
            Some(png) => writeln!(
                out,
                "![reward quality against TOAD's gain]({png}) ([SVG]({}))\n",
                links.svg
            )?,
            None => writeln!(
                out,
                "![reward quality against TOAD's gain]({}) (no PNG: the font was missing)\n",
                links.svg
            )?,
        }
        for split in [Split::Navtest, Split::Navhard] {
            let points: Vec<&Point> = self.points.iter().filter(|p| p.split == split).collect();
            if points.is_empty() {
                continue;
            }
            let metric = metric_name(metric_of(split).0);
            writeln!(out, "**{split:?}-like split ({metric})**\n")?;
            writeln!(
                out,
                "| reward | error | σ | ρ (imitation) | error s.d. | τ_base (imitation) | gain (imitation) | changed | ρ (single) | τ_base (single) | gain (single) | ms / frame |"
            )?;
            writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|")?;
            for p in points {
                let (kind, sigma) = match p.class {
                    RewardClass::Synthetic { kind, sigma } => (kind.label(), format!("{sigma}")),
                    RewardClass::Other => ("learned", "–".into()),
                };
                let (im, si) = (
                    p.planner(PlannerKind::Imitation),
                    p.planner(PlannerKind::Single),
                );
                writeln!(
                    out,
                    "| {} | {kind} | {sigma} | {:.3} | {:.1} | {:.1} | {:+.2} ± {:.2} | {:.0} % | {:.3} | {:.1} | {:+.2} ± {:.2} | {:.1} |",
                    p.name,
                    im.rho,
                    100.0 * im.error_sd,
                    100.0 * im.base,
                    100.0 * im.gain,
                    100.0 * im.gain_se,
                    100.0 * im.changed,
                    si.rho,
                    100.0 * si.base,
                    100.0 * si.gain,
                    100.0 * si.gain_se,
                    0.5 * (im.millis + si.millis),
                )?;
            }
            writeln!(out)?;
        }
        self.reading(&mut out)?;
        if !self.skipped.is_empty() {
            writeln!(out, "Left out (could not be made):\n")?;
            for (name, why) in &self.skipped {
                writeln!(out, "- {name}: {}", why.replace('\n', " "))?;
            }
            writeln!(out)?;
        }
        writeln!(
            out,
            "Machine: {machine}. Wall time of this section: {:.0} s ({} rewards × 2 splits).\n",
            self.seconds,
            self.points.len() / 2
        )?;
        Ok(out)
    }

    /// Computed readings of the curves (imitation planner).
    fn reading(&self, out: &mut String) -> Result<()> {
        writeln!(
            out,
            "Reading the curves (imitation planner, interpolated linearly):\n"
        )?;
        for split in [Split::Navtest, Split::Navhard] {
            let metric = metric_name(metric_of(split).0);
            for kind in ErrorKind::ALL {
                let c = curve(self, split, kind, PlannerKind::Imitation);
                let Some(first) = c.first() else { continue };
                let half = rho_where_gain_falls_to(&c, 0.5)
                    .map_or_else(|| "not on this grid".to_string(), |r| format!("ρ ≈ {r:.2}"));
                let zero = rho_where_gain_falls_to(&c, 0.0)
                    .map_or_else(|| "not on this grid".to_string(), |r| format!("ρ ≈ {r:.2}"));
                writeln!(
                    out,
                    "- {metric}, {} error: gain {:+.2} at σ = {}; half of it at {half}; none at {zero}.",
                    kind.label(),
                    100.0 * first[2],
                    first[0]
                )?;
            }
            for p in self
                .points
                .iter()
                .filter(|p| p.split == split && p.class == RewardClass::Other)
            {
                let s = p.planner(PlannerKind::Imitation);
                let predicted = |kind| {
                    gain_at(&curve(self, split, kind, PlannerKind::Imitation), s.rho).map_or_else(
                        || "outside its ρ range".to_string(),
                        |g| format!("{:+.2}", 100.0 * g),
                    )
                };
                writeln!(
                    out,
                    "- {metric}, {}: ρ {:.3}, gain {:+.2} ± {:.2}; at that ρ the smooth-error curve \
                     gives {} and the i.i.d. one {}.",
                    p.name,
                    s.rho,
                    100.0 * s.gain,
                    100.0 * s.gain_se,
                    predicted(ErrorKind::Smooth),
                    predicted(ErrorKind::Iid)
                )?;
            }
        }
        writeln!(out)?;
        Ok(())
    }
}

/// Where the section's files go under the workspace root.
pub const PLOT_STEM: &str = "docs/results/reward_quality";
/// The standalone page.
pub const PAGE: &str = "docs/results/reward_quality.md";
/// DejaVu Sans, for the PNG's text.
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// The two renderings of one run: the section for docs/scorers.md and the standalone page.
#[derive(Debug, Clone)]
pub struct Rendered {
    /// `## Reward quality → TOAD's gain`, links relative to docs/.
    pub section: String,
    /// `# Reward quality → TOAD's gain`, links relative to docs/results/ ([`PAGE`]).
    pub page: String,
    /// What was measured.
    pub measured: RewardQuality,
}

/// Measures, writes the plot under `root` ([`PLOT_STEM`]) and renders the section and the page;
/// `command` is the command line that ran it, `machine` the CPU.
pub fn run(
    root: &Path,
    config: &QualityConfig,
    others: Vec<RewardSource>,
    command: &str,
    machine: &str,
) -> Result<Rendered> {
    let measured = measure(config, others)?;
    let stem = root.join(PLOT_STEM);
    if let Some(dir) = stem.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let files = measured.write_plot(&stem, Path::new(FONT))?;
    if let Some(w) = &files.warning {
        eprintln!("warning: {w}");
    }
    let links = |from: &Path| PlotLinks {
        svg: relative(from, &files.svg),
        png: files.png.as_ref().map(|p| relative(from, p)),
    };
    let heading = "Reward quality → TOAD's gain";
    let section = measured.markdown(
        &format!("## {heading}"),
        command,
        &links(&root.join("docs")),
        machine,
    )?;
    let page = measured.markdown(
        &format!("# {heading}"),
        command,
        &links(&root.join("docs/results")),
        machine,
    )?;
    Ok(Rendered {
        section,
        page,
        measured,
    })
}

/// `target` relative to the directory `from` when it lies below it, else below its parent
/// (the docs are at most one level apart).
fn relative(from: &Path, target: &Path) -> String {
    if let Ok(rest) = target.strip_prefix(from) {
        return rest.display().to_string();
    }
    if let Some(parent) = from.parent()
        && let Ok(rest) = target.strip_prefix(parent)
    {
        return format!("../{}", rest.display());
    }
    target.display().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(scenes: usize, iid: &[f64], smooth: &[f64]) -> QualityConfig {
        QualityConfig {
            scenes,
            iid_sigmas: iid.to_vec(),
            smooth_sigmas: smooth.to_vec(),
            ..QualityConfig::default()
        }
    }

    #[test]
    fn argmax_takes_the_first_maximum_and_never_nan() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0, 2.0]), 1);
        assert_eq!(argmax(&[f64::NAN, 0.5, f64::NAN]), 1);
        assert_eq!(argmax(&[f64::NAN]), 0);
    }

    #[test]
    fn mean_and_standard_error() {
        let (m, se) = mean_se(&[1.0, 2.0, 3.0, 4.0]);
        assert!((m - 2.5).abs() < 1e-12);
        // s.d. √(5/3), over √4.
        assert!((se - (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert!(mean_se(&[]).0.is_nan());
        assert_eq!(mean_se(&[2.0]), (2.0, 0.0));
    }

    #[test]
    fn interpolation_along_a_curve() {
        // σ, ρ, gain, s.e.
        let c = [
            [0.0, 1.0, 0.04, 0.0],
            [0.1, 0.6, 0.02, 0.0],
            [0.2, 0.2, -0.01, 0.0],
        ];
        assert!((gain_at(&c, 0.8).unwrap() - 0.03).abs() < 1e-12);
        assert!((gain_at(&c, 0.4).unwrap() - 0.005).abs() < 1e-12);
        assert_eq!(gain_at(&c, 0.1), None);
        assert!((rho_where_gain_falls_to(&c, 0.5).unwrap() - 0.6).abs() < 1e-12);
        // 0.02 → −0.01 crosses 0 two thirds of the way from ρ 0.6 to 0.2.
        let zero = rho_where_gain_falls_to(&c, 0.0).unwrap();
        assert!((zero - (0.6 - 0.4 * 2.0 / 3.0)).abs() < 1e-12, "{zero}");
        assert_eq!(rho_where_gain_falls_to(&c[..2], 0.0), None);
    }

    #[test]
    fn a_source_that_does_not_load_is_left_out_and_reported() {
        let failing = RewardSource::new("broken", |_split| -> Result<SyntheticReward> {
            bail!("layout mismatch")
        });
        let rq = measure(&small(2, &[0.0], &[]), vec![failing]).unwrap();
        assert_eq!(rq.skipped.len(), 1);
        assert!(rq.skipped[0].1.contains("layout mismatch"));
        assert!(rq.points.iter().all(|p| p.name != "broken"));
        assert_eq!(rq.points.len(), 2, "one synthetic reward on two splits");
    }

    #[test]
    fn bad_configurations_are_errors() {
        assert!(measure(&small(1, &[0.0], &[]), vec![]).is_err());
        assert!(measure(&small(3, &[-0.1], &[]), vec![]).is_err());
        assert!(measure(&small(3, &[], &[f64::NAN]), vec![]).is_err());
    }

    #[test]
    fn sigma_zero_is_the_oracle_with_rho_one_and_the_oracles_own_gain() {
        let oracle = RewardSource::new("exact oracle", |split| {
            Ok(toad_sim::OracleScorer::exact(metric_of(split).0))
        });
        let rq = measure(&small(3, &[0.0], &[0.0]), vec![oracle]).unwrap();
        for split in [Split::Navtest, Split::Navhard] {
            let of = |name: &str| {
                rq.points
                    .iter()
                    .find(|p| p.split == split && p.name.starts_with(name))
                    .unwrap()
                    .clone()
            };
            let reference = of("exact oracle");
            for name in ["i.i.d. σ = 0", "smooth σ = 0"] {
                let p = of(name);
                for planner in PlannerKind::ALL {
                    let (s, r) = (p.planner(planner), reference.planner(planner));
                    assert!(
                        s.rho_scenes == 0 || (s.rho - 1.0).abs() < 1e-12,
                        "{name}: ρ {}",
                        s.rho
                    );
                    assert_eq!(s.error_sd, 0.0);
                    assert_eq!(
                        (s.gain, s.base, s.rho),
                        (r.gain, r.base, r.rho),
                        "{name} {planner:?} on {split:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn larger_sigma_gives_lower_rho_on_average() {
        let rq = measure(&small(3, &[0.0, 0.05, 0.4], &[0.0, 0.05, 0.4]), vec![]).unwrap();
        for kind in ErrorKind::ALL {
            let mut by_sigma = [0.05, 0.4].map(|sigma| {
                // Mean over splits and planners.
                let rhos: Vec<f64> = rq
                    .points
                    .iter()
                    .filter(|p| p.class == RewardClass::Synthetic { kind, sigma })
                    .flat_map(|p| p.planners.map(|s| s.rho))
                    .collect();
                rhos.iter().sum::<f64>() / rhos.len() as f64
            });
            by_sigma.iter_mut().for_each(|r| assert!(r.is_finite()));
            assert!(
                1.0 > by_sigma[0] && by_sigma[0] > by_sigma[1],
                "{kind:?}: ρ at σ = 0.05, 0.4: {by_sigma:?}"
            );
            assert!(by_sigma[1] < 0.8, "{kind:?}: σ = 0.4 should hurt ρ");
        }
        let figure = rq.figure();
        assert_eq!(figure.panels.len(), 2);
        for panel in &figure.panels {
            // Two kinds × two splits, three σ each, no learned points.
            assert_eq!(panel.series.len(), 4);
            assert!(panel.series.iter().all(|s| s.points.len() == 3));
            assert!(panel.markers.is_empty());
            // The first point of every curve is σ = 0: ρ = 1.
            assert!(
                panel
                    .series
                    .iter()
                    .all(|s| (s.points[0].0 - 1.0).abs() < 1e-9)
            );
        }
    }

    #[test]
    fn the_section_and_the_plot_carry_every_series_and_point() {
        let labelled = RewardSource::new("noisy oracle", |split| {
            Ok(toad_sim::OracleScorer::noisy(metric_of(split).0, 0.1, 3))
        });
        let rq = measure(&small(2, &[0.0, 0.2], &[0.0, 0.1]), vec![labelled]).unwrap();
        let dir = std::env::temp_dir().join(format!("toad-rq-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = rq.write_plot(&dir.join("rq"), Path::new(FONT)).unwrap();
        let svg = std::fs::read_to_string(&files.svg).unwrap();
        for label in [
            "i.i.d. error, PDMS",
            "i.i.d. error, EPDMS",
            "smooth error, PDMS",
            "smooth error, EPDMS",
            "noisy oracle (PDMS)",
            "noisy oracle (EPDMS)",
            "single-trajectory planner",
        ] {
            assert!(svg.contains(label), "the SVG lacks {label}");
        }
        if Path::new(FONT).exists() {
            let png = std::fs::read(files.png.as_ref().expect("font present: PNG")).unwrap();
            assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        }
        let links = PlotLinks {
            svg: "rq.svg".into(),
            png: Some("rq.png".into()),
        };
        let md = rq.markdown("## RQ", "test", &links, "test CPU").unwrap();
        assert!(md.contains("![reward quality against TOAD's gain](rq.png)"));
        assert!(md.contains("Machine: test CPU."));
        // Header, separator and 5 rewards per split.
        for split in ["Navtest", "Navhard"] {
            assert!(md.contains(&format!("**{split}-like split")));
        }
        let rows = md.lines().filter(|l| l.starts_with("| ")).count();
        assert_eq!(rows, 2 * (1 + 5), "{md}");
        assert!(md.contains("| noisy oracle | learned |"));
        assert!(md.contains("- PDMS, noisy oracle: ρ"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn relative_links() {
        let root = Path::new("/r");
        assert_eq!(
            relative(&root.join("docs"), &root.join("docs/results/x.svg")),
            "results/x.svg"
        );
        assert_eq!(
            relative(&root.join("docs/results"), &root.join("docs/results/x.svg")),
            "x.svg"
        );
    }
}
