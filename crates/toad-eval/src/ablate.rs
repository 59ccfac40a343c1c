//! The paper's tables on toad-sim with the learned scorers (`cargo xtask ablate`).
//!
//! - "What drives the gain" (paper Tab. 2): on top of the on-the-fly imitation planner (iPad /
//!   DrivoR-like, ranking its proposals with the generalising scorer), the fixed-vocabulary
//!   planner (Hydra-MDP / GTRS-like, ranking the vocabulary with the fixed-vocabulary scorer) and
//!   a single-trajectory planner: smoothing, re-scoring with either scorer, search with either
//!   scorer as the reward, and a noisy oracle as a reference reward.
//! - Component ablation (paper Tab. 3) and the M / K / E grid (paper Fig. 3), on the imitation
//!   planner and the navhard-like split, with the generalising scorer as the reward.
//!
//! Scenes are the test subsets (the scorers trained on the train subsets of both splits, their
//! recipe chosen on the val subsets).
//!
//! A run yields one [`SceneRecord`] per (table, row, scene) ([`ablate_records`]); the page is
//! computed from those records alone ([`markdown`]), with the paired statistics of
//! [`stats`]. A run can be split into shards of the scenes ([`Shard`]: scene k in shard
//! k mod n), whose records [`merge`] combines into the whole run's.

mod evolution;
mod figures;
mod records;
mod render;
mod stats;

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use rayon::prelude::*;
use toad::{
    Choice, Control, Ensemble, Init, Inverse, Objective, Optimizer, Problem, Scorer, SearchSpace,
    ToadConfig, Trajectory,
};

use toad_sim::{
    Benchmark, ImitationFlaws, ImitationPlanner, MetricKind, Metrics, Planner, Proposals,
    SceneEval, Split, Subset, Vocabulary, VocabularyPlanner, planners::SingleTrajectoryPlanner,
};

use crate::learned::{Learned, PooledRanker, ScorerPool, WEIGHTS_V1, WEIGHTS_V2};
use crate::reference::noisy_oracle;

pub use evolution::{cem_evolution, pick_scenes};
pub use figures::{AblationFigures, SWEEP_TABLE, ablation_figures};
pub use records::{
    SceneRecord, Shard, ShardError, finite, merge, read_records, write_csv, write_jsonl,
};
pub use render::markdown;
pub use stats::{BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, bootstrap_interval};

/// Proposals of the on-the-fly planner (as in its scorer's training set).
pub const IMITATION_PROPOSALS: usize = 16;
/// Seed of the planners' perception and policy noise; the scorers perceive with it too, so a
/// planner and its scorer see one world.
pub const PLANNER_SEED: u64 = 0x1111;

/// The reward a row searches (or re-scores) with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reward {
    /// A learned scorer.
    Learned(Learned),
    /// A learned ensemble ranking by its members' mean − κ·std (a pessimistic reward).
    Pessimistic(Learned, f64),
    /// The true metric plus seeded noise (privileged reference).
    NoisyOracle,
}

/// What a row does with the planner's frame.
#[derive(Debug, Clone)]
enum Method {
    /// Nothing: the planner's τ_base.
    Vanilla,
    /// TOAD's search with this configuration.
    Search(ToadConfig),
    /// Tab. 2's smoothing baseline with this configuration's BM⁻¹ and clamp.
    Smoothing(ToadConfig),
    /// Tab. 2's re-scoring baseline.
    Rescoring,
}

/// One row of a table: a name, what it runs and its reward.
pub struct Variant {
    name: String,
    method: Method,
    reward: Reward,
}

fn row(name: &str, config: ToadConfig, reward: Reward) -> Variant {
    method_row(name, Method::Search(config), reward)
}

fn method_row(name: &str, method: Method, reward: Reward) -> Variant {
    Variant {
        name: name.to_string(),
        method,
        reward,
    }
}

fn vanilla() -> Variant {
    method_row("vanilla", Method::Vanilla, GENERALISING)
}

const GENERALISING: Reward = Reward::Learned(Learned::Generalising);
/// The name of a gain table's TOAD row (the paper's setting, the generalising scorer).
pub(crate) const TOAD_ROW: &str = "**+ TOAD (search w/ generalising scorer)**";
const VOCABULARY: Reward = Reward::Learned(Learned::Vocabulary);

/// Tab. 2's rows for a planner whose TOAD setting is `toad`.
fn gain_rows(toad: &ToadConfig, with_rescoring: bool) -> Vec<Variant> {
    // The other BM⁻¹ than the setting's own (toad's measured defaults, docs/results/inverse.md).
    let (other_inverse, other_name) = match toad.inverse {
        Inverse::Exact => (
            Inverse::Smoothed { jerk_weight: 1.0 },
            "+ TOAD, smoothed BM⁻¹ (ρ = 1)",
        ),
        Inverse::Smoothed { .. } => (Inverse::Exact, "+ TOAD, exact BM⁻¹"),
    };
    let other_inverse = ToadConfig {
        inverse: other_inverse,
        ..toad.clone()
    };
    let mut rows = vec![
        vanilla(),
        method_row(
            "+ smoothing (BM)",
            Method::Smoothing(toad.clone()),
            GENERALISING,
        ),
    ];
    if with_rescoring {
        rows.push(method_row(
            "+ re-scoring w/ generalising",
            Method::Rescoring,
            GENERALISING,
        ));
        rows.push(method_row(
            "+ re-scoring w/ fixed-vocabulary",
            Method::Rescoring,
            VOCABULARY,
        ));
    }
    rows.extend([
        row(
            "+ search w/ fixed-vocabulary scorer",
            toad.clone(),
            VOCABULARY,
        ),
        row(TOAD_ROW, toad.clone(), GENERALISING),
        row(
            "+ TOAD, one member of the ensemble (N = 1)",
            toad.clone(),
            Reward::Learned(Learned::GeneralisingSingle),
        ),
        row(
            "+ TOAD, ensemble mean − κ·std (κ = 1)",
            toad.clone(),
            Reward::Pessimistic(Learned::Generalising, 1.0),
        ),
        row(other_name, other_inverse, GENERALISING),
        row(
            "+ search w/ noisy oracle (reference)",
            toad.clone(),
            Reward::NoisyOracle,
        ),
    ]);
    rows
}

/// Tab. 3's rows.
fn component_rows() -> Vec<Variant> {
    let base = ToadConfig::default();
    let objective = base.objective;
    let with_objective = |name: &str, objective| {
        row(
            name,
            ToadConfig {
                objective,
                ..base.clone()
            },
            GENERALISING,
        )
    };
    vec![
        vanilla(),
        row(
            "normal init.",
            ToadConfig {
                init: Init::Normal { std: 1.0 },
                ..base.clone()
            },
            GENERALISING,
        ),
        row(
            "traj. space",
            ToadConfig {
                space: SearchSpace::POSES,
                ..base.clone()
            },
            GENERALISING,
        ),
        with_objective(
            "w/o scorer reward",
            Objective {
                use_scorer: false,
                ..objective
            },
        ),
        with_objective(
            "w/o comfort reward",
            Objective {
                use_comfort: false,
                ..objective
            },
        ),
        with_objective(
            "w/o anchor reward",
            Objective {
                use_anchor: false,
                ..objective
            },
        ),
        row("TOAD", base, GENERALISING),
    ]
}

/// Fig. 3's grid: M (with E = max(1, M/8)), K and E around the defaults.
fn grid_rows() -> Vec<Variant> {
    let base = ToadConfig::default();
    let mut rows = vec![vanilla()];
    for m in [2, 8, 16, 32, 64, 128] {
        rows.push(row(
            &format!("M = {m}, E = {}", (m / 8).max(1)),
            ToadConfig {
                samples: m,
                elites: (m / 8).max(1),
                ..base.clone()
            },
            GENERALISING,
        ));
    }
    for k in [1, 2, 5, 10, 20] {
        rows.push(row(
            &format!("K = {k}"),
            ToadConfig {
                iterations: k,
                ..base.clone()
            },
            GENERALISING,
        ));
    }
    for e in [1, 2, 4, 8, 16, 32] {
        rows.push(row(
            &format!("E = {e}"),
            ToadConfig {
                elites: e,
                ..base.clone()
            },
            GENERALISING,
        ));
    }
    rows
}

/// One TOAD call and its wall time in ms; a reward that failed during the search is an error
/// (a measurement must not count the base the optimiser falls back to as TOAD's result).
pub(crate) fn timed_search<S: Scorer>(
    config: &ToadConfig,
    scorer: &mut S,
    features: &S::Features,
    problem: &Problem<'_>,
) -> Result<(toad::Outcome, f64)> {
    let mut optimizer = Optimizer::new(config.clone())?;
    let start = Instant::now();
    let outcome = optimizer.optimize(scorer, features, problem)?;
    let millis = start.elapsed().as_secs_f64() * 1e3;
    if let Some(e) = &outcome.scorer_error {
        bail!("the reward failed during the search: {e}");
    }
    Ok((outcome, millis))
}

/// TOAD's problem for `scene`'s frame: the planner's proposals and pick, the ego's speed (the
/// model drives forward only; the generator's speeds are ≥ 0 already) and its last control.
pub(crate) fn frame_problem<'a>(
    scene: &SceneEval,
    proposals: &'a [Trajectory],
    base: usize,
) -> Problem<'a> {
    let ego = &scene.ego;
    Problem::new(proposals, base, ego.speed.max(0.0))
        .with_last_control(Control::new(ego.accel, ego.yaw_rate))
}

/// The metric and scorer weights of a split: PDMS with v1 weights on the navtest-like split,
/// EPDMS with DrivoR's v2 weights on the navhard-like one.
pub fn metric_of(split: Split) -> (MetricKind, &'static [f32; 6]) {
    match split {
        Split::Navtest => (MetricKind::Pdms, &WEIGHTS_V1),
        Split::Navhard => (MetricKind::Epdms, &WEIGHTS_V2),
    }
}

/// A metric's name for tables.
pub fn metric_name(metric: MetricKind) -> &'static str {
    match metric {
        MetricKind::Pdms => "PDMS",
        MetricKind::Epdms => "EPDMS",
    }
}

/// The planners the tables run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PlannerKind {
    /// iPad / DrivoR-like, its proposals ranked by the generalising scorer.
    Imitation,
    /// Hydra-MDP / GTRS-like, the standard vocabulary ranked by the fixed-vocabulary scorer.
    Vocabulary,
    /// One trajectory, no ranking.
    Single,
}

/// Which part of the run to do: the scenes' subset and the planners' tables. The page's run
/// is [`Selection::PAGE`] (every table, test scenes); settings are chosen on `Val` scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Selection {
    /// Where the scenes come from.
    pub subset: Subset,
    /// Tables on the imitation planner (the gain tables, the component table, the M/K/E grid).
    pub imitation: bool,
    /// The fixed-vocabulary planner's gain tables.
    pub vocabulary: bool,
    /// The single-trajectory planner's gain tables.
    pub single: bool,
    /// The vocabulary planner's tables are [`VOCABULARY_SETTINGS_TABLE`] (its preset against
    /// other K and λa) instead of its gain tables.
    pub vocabulary_settings: bool,
}

impl Selection {
    /// The whole page on the test subsets.
    pub const PAGE: Self = Self {
        subset: Subset::Test,
        imitation: true,
        vocabulary: true,
        single: true,
        vocabulary_settings: false,
    };

    /// [`VOCABULARY_SETTINGS_TABLE`] on the validation subsets (where settings are chosen).
    pub const VOCABULARY_SETTINGS: Self = Self {
        subset: Subset::Val,
        imitation: false,
        vocabulary: true,
        single: false,
        vocabulary_settings: true,
    };

    /// Only these planners' tables (`imitation`, `vocabulary`, `single`), on `subset`.
    pub fn planners(subset: Subset, names: &[String]) -> Result<Self> {
        let mut selection = Self {
            subset,
            imitation: names.is_empty(),
            vocabulary: names.is_empty(),
            single: names.is_empty(),
            vocabulary_settings: false,
        };
        for name in names {
            match name.as_str() {
                "imitation" => selection.imitation = true,
                "vocabulary" => selection.vocabulary = true,
                "single" => selection.single = true,
                other => anyhow::bail!(
                    "unknown planner {other:?}: expected imitation, vocabulary or single"
                ),
            }
        }
        Ok(selection)
    }

    fn has(&self, planner: PlannerKind) -> bool {
        match planner {
            PlannerKind::Imitation => self.imitation,
            PlannerKind::Vocabulary => self.vocabulary,
            PlannerKind::Single => self.single,
        }
    }
}

/// One table of the page: a title, a split, a planner and its rows.
struct TableSpec {
    title: &'static str,
    split: Split,
    planner: PlannerKind,
    variants: Vec<Variant>,
}

const GAIN: &str = "What drives the gain (Tab. 2)";

/// The title of the vocabulary preset's table: [`ToadConfig::fixed_vocabulary`] against the
/// same with another K or λa, all with the generalising scorer as reward.
pub const VOCABULARY_SETTINGS_TABLE: &str = "The fixed-vocabulary preset against other K and λa";

/// The rows of [`VOCABULARY_SETTINGS_TABLE`]: vanilla, the preset, then the preset with one of
/// K ∈ {5, 20, 100} or λa ∈ {2, 8} changed (the preset's own values left out).
fn vocabulary_settings_rows() -> Vec<Variant> {
    let preset = ToadConfig::fixed_vocabulary();
    let mut rows = vec![
        vanilla(),
        row(
            &format!(
                "**preset: K = {}, λa = {}**",
                preset.iterations, preset.objective.anchor_weight
            ),
            preset.clone(),
            GENERALISING,
        ),
    ];
    for k in [5, 20, 100] {
        if k != preset.iterations {
            let config = ToadConfig {
                iterations: k,
                ..preset.clone()
            };
            rows.push(row(&format!("K = {k}"), config, GENERALISING));
        }
    }
    for anchor_weight in [2.0, 8.0] {
        if anchor_weight != preset.objective.anchor_weight {
            let mut config = preset.clone();
            config.objective.anchor_weight = anchor_weight;
            rows.push(row(&format!("λa = {anchor_weight}"), config, GENERALISING));
        }
    }
    rows
}

/// Every table of `cargo xtask ablate`, in the page's order: three gain tables per split, and
/// the component and M/K/E tables on the navhard-like split.
fn full_plan(selection: &Selection) -> Vec<TableSpec> {
    let mut plan = Vec::new();
    for split in [Split::Navhard, Split::Navtest] {
        let spec = |title, planner, variants| TableSpec {
            title,
            split,
            planner,
            variants,
        };
        plan.push(spec(
            GAIN,
            PlannerKind::Imitation,
            gain_rows(&ToadConfig::default(), true),
        ));
        plan.push(if selection.vocabulary_settings {
            spec(
                VOCABULARY_SETTINGS_TABLE,
                PlannerKind::Vocabulary,
                vocabulary_settings_rows(),
            )
        } else {
            spec(
                GAIN,
                PlannerKind::Vocabulary,
                gain_rows(&ToadConfig::fixed_vocabulary(), true),
            )
        });
        plan.push(spec(
            GAIN,
            PlannerKind::Single,
            gain_rows(&ToadConfig::default(), false),
        ));
        if split == Split::Navhard {
            plan.push(spec(
                "Component ablation (Tab. 3)",
                PlannerKind::Imitation,
                component_rows(),
            ));
            plan.push(spec(SWEEP_TABLE, PlannerKind::Imitation, grid_rows()));
        }
    }
    plan
}

/// The tables' imitation planner: its proposals ranked by the generalising scorer of `pool`.
fn imitation_planner(pool: &Arc<ScorerPool>) -> ImitationPlanner {
    ImitationPlanner {
        proposals: IMITATION_PROPOSALS,
        flaws: ImitationFlaws::default(),
        ranker: Box::new(PooledRanker {
            pool: Arc::clone(pool),
            which: Learned::Generalising,
        }),
        seed: PLANNER_SEED,
    }
}

/// Scenes of a split with one planner's proposals for each.
struct Frames {
    metric: MetricKind,
    planner: String,
    scenes: Vec<SceneEval>,
    proposals: Vec<Proposals>,
}

/// Plans every scene in parallel (each scene's proposals depend on that scene alone: the
/// planners' noise is seeded per scene, the rankers' scorers are stateless).
fn plan_all<P, F>(split: Split, scenes: &[SceneEval], make: F) -> Result<Frames>
where
    P: Planner,
    F: Fn() -> P + Sync,
{
    let (metric, _) = metric_of(split);
    let name = make().name().to_string();
    let proposals = scenes
        .par_iter()
        .map_init(&make, |planner, scene| planner.plan(scene))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("planner {name} failed"))?;
    Ok(Frames {
        metric,
        planner: name,
        scenes: scenes.to_vec(),
        proposals,
    })
}

fn sub_metrics(metric: MetricKind, m: &Metrics) -> [f64; 5] {
    match metric {
        MetricKind::Pdms => [m.nc, m.dac, m.ttc_v1, m.ep_v1, m.c],
        MetricKind::Epdms => [m.nc, m.dac, m.ttc, m.ep, m.c],
    }
}

/// One frame's result: the true aggregate and its sub-metrics of the returned trajectory,
/// what the reward said, what won, and the optimiser's wall time in ms.
struct FrameResult {
    score: f64,
    sub: [f64; 5],
    mean_score: Option<f64>,
    base_score: Option<f64>,
    choice: &'static str,
    proposal: Option<usize>,
    changed: bool,
    millis: f64,
}

impl FrameResult {
    fn of(metric: MetricKind, m: &Metrics) -> Self {
        Self {
            score: metric.of(m),
            sub: sub_metrics(metric, m),
            mean_score: None,
            base_score: None,
            choice: "vanilla",
            proposal: None,
            changed: false,
            millis: 0.0,
        }
    }
}

/// Runs `method` with `scorer` on one frame and scores the chosen trajectory.
fn run_frame<S: Scorer<Observation = SceneEval>>(
    method: &Method,
    scorer: &mut S,
    scene: &SceneEval,
    proposals: &Proposals,
    metric: MetricKind,
) -> Result<FrameResult> {
    let features = scorer.encode(scene)?;
    let problem = frame_problem(scene, &proposals.trajectories, proposals.base);
    let start = Instant::now();
    let outcome = match method {
        Method::Search(config) => {
            Optimizer::new(config.clone())?.optimize(scorer, &features, &problem)?
        }
        Method::Smoothing(config) => toad::smooth(config, &problem)?,
        Method::Rescoring => toad::rescore(scorer, &features, &problem)?,
        Method::Vanilla => anyhow::bail!("vanilla rows are scored without a method"),
    };
    let millis = start.elapsed().as_secs_f64() * 1e3;
    if let Some(e) = &outcome.scorer_error {
        anyhow::bail!("the scorer failed during the search: {e}");
    }
    let m = scene.score(&outcome.trajectory)?;
    let (choice, proposal) = match outcome.choice {
        Choice::Base => ("base", None),
        Choice::Mean => ("mean", None),
        Choice::Smoothed => ("smoothed", None),
        Choice::Proposal(i) => ("proposal", Some(i)),
    };
    Ok(FrameResult {
        mean_score: finite(outcome.mean_score),
        base_score: finite(outcome.base_score),
        choice,
        proposal,
        changed: outcome.choice != Choice::Base,
        millis,
        ..FrameResult::of(metric, &m)
    })
}

/// Runs one variant over all frames (in parallel; each frame's result depends on that frame
/// alone) and scores the result with the true metric; `bar` advances by one per frame.
fn evaluate(
    pool: &ScorerPool,
    frames: &Frames,
    variant: &Variant,
    bar: &ProgressBar,
) -> Result<Vec<FrameResult>> {
    frames
        .scenes
        .par_iter()
        .zip(&frames.proposals)
        .map(|(scene, proposals)| -> Result<FrameResult> {
            let _tick = Tick(bar);
            let config = &variant.method;
            if let Method::Vanilla = config {
                let m = scene.score(proposals.base_trajectory())?;
                return Ok(FrameResult::of(frames.metric, &m));
            }
            match variant.reward {
                Reward::NoisyOracle => {
                    let mut oracle = noisy_oracle(frames.metric);
                    run_frame(config, &mut oracle, scene, proposals, frames.metric)
                }
                Reward::Learned(which) => pool.with(which, |scorer| {
                    run_frame(config, scorer, scene, proposals, frames.metric)
                })?,
                Reward::Pessimistic(which, kappa) => {
                    pool.with(which, |scorer| -> Result<FrameResult> {
                        let mut reward = Ensemble::new(&mut *scorer, kappa)?;
                        run_frame(config, &mut reward, scene, proposals, frames.metric)
                    })?
                }
            }
        })
        .collect()
}

/// Advances a progress bar by one when dropped (a frame counts whether it succeeded or not).
struct Tick<'a>(&'a ProgressBar);

impl Drop for Tick<'_> {
    fn drop(&mut self) {
        self.0.inc(1);
    }
}

/// The run's progress bars: one for the whole run (in rows), one per table (in frames). Both
/// are hidden when stderr is not a terminal, where the finished rows are printed one per line.
struct Progress {
    multi: MultiProgress,
    overall: ProgressBar,
}

impl Progress {
    fn new(rows: usize) -> Self {
        let multi = MultiProgress::new();
        let overall = multi.add(ProgressBar::new(rows as u64));
        overall.set_style(
            ProgressStyle::with_template("all tables [{bar:30}] {pos}/{len} rows, ETA {eta}")
                .expect("a valid template"),
        );
        Self { multi, overall }
    }

    fn table(&self, title: &str, planner: &str, frames: usize) -> ProgressBar {
        let bar = self.multi.add(ProgressBar::new(frames as u64));
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} frames, ETA {eta}")
                .expect("a valid template"),
        );
        bar.set_message(format!("{title} / {planner}"));
        bar
    }

    /// A finished row: above the bars on a terminal, a plain line otherwise.
    fn row(&self, line: String) {
        if self.multi.is_hidden() {
            eprintln!("{line}");
        } else {
            let _ = self.multi.println(line);
        }
        self.overall.inc(1);
    }
}

/// One split's scenes and the planners' frames on them, each planned on first use.
struct SplitRun<'a> {
    split: Split,
    pool: Arc<ScorerPool>,
    scenes: Vec<SceneEval>,
    vocabulary: &'a mut Option<Arc<Vocabulary>>,
    planned: Vec<(PlannerKind, Frames)>,
}

impl<'a> SplitRun<'a> {
    /// The scenes of `shard` among the first `scenes` of the split's `subset`.
    fn new(
        root: &Path,
        split: Split,
        subset: Subset,
        scenes: usize,
        shard: Shard,
        vocabulary: &'a mut Option<Arc<Vocabulary>>,
    ) -> Result<Self> {
        let (_, weights) = metric_of(split);
        let benchmark = Benchmark::subset(split, subset, scenes);
        let scenes = shard
            .scenes(scenes)
            .into_par_iter()
            .map(|k| -> Result<SceneEval> { Ok(SceneEval::new(benchmark.scene(k)?)?) })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            split,
            pool: ScorerPool::new(root, weights, PLANNER_SEED),
            scenes,
            vocabulary,
            planned: Vec::new(),
        })
    }

    fn frames(&mut self, kind: PlannerKind) -> Result<&Frames> {
        if let Some(i) = self.planned.iter().position(|(k, _)| *k == kind) {
            return Ok(&self.planned[i].1);
        }
        let ranker = |which| {
            Box::new(PooledRanker {
                pool: Arc::clone(&self.pool),
                which,
            })
        };
        let flaws = ImitationFlaws::default();
        let (split, scenes) = (self.split, &self.scenes);
        let frames = match kind {
            PlannerKind::Imitation => plan_all(split, scenes, || imitation_planner(&self.pool))?,
            PlannerKind::Vocabulary => {
                let vocabulary = match self.vocabulary {
                    Some(v) => Arc::clone(v),
                    None => Arc::clone(self.vocabulary.insert(Arc::new(Vocabulary::standard()?))),
                };
                plan_all(split, scenes, || VocabularyPlanner {
                    vocabulary: Arc::clone(&vocabulary),
                    ranker: ranker(Learned::Vocabulary),
                })?
            }
            PlannerKind::Single => plan_all(split, scenes, || SingleTrajectoryPlanner {
                flaws,
                seed: PLANNER_SEED,
            })?,
        };
        self.planned.push((kind, frames));
        Ok(&self.planned.last().expect("pushed above").1)
    }
}

/// Runs `plan` on the scenes of `shard` among the first `scenes` test scenes of each split and
/// returns one record per (table, row, scene), in that order. A scene's records are the same
/// whichever other scenes run with it, so the shards' records merged are the whole run's.
fn run_plan(
    root: &Path,
    plan: &[&TableSpec],
    scenes: usize,
    shard: Shard,
    subset: Subset,
) -> Result<Vec<SceneRecord>> {
    let progress = Progress::new(plan.iter().map(|t| t.variants.len()).sum());
    let mut vocabulary = None;
    let mut records = Vec::new();
    let mut current: Option<SplitRun<'_>> = None;
    for (table_no, spec) in plan.iter().enumerate() {
        if current.as_ref().is_none_or(|run| run.split != spec.split) {
            // One split at a time (the tables of a split are next to each other in the plan).
            drop(current.take());
            current = Some(SplitRun::new(
                root,
                spec.split,
                subset,
                scenes,
                shard,
                &mut vocabulary,
            )?);
        }
        let run = current.as_mut().expect("set above");
        let pool = Arc::clone(&run.pool);
        let frames = run.frames(spec.planner)?;
        let bar = progress.table(
            spec.title,
            &frames.planner,
            spec.variants.len() * frames.scenes.len(),
        );
        for (row_no, variant) in spec.variants.iter().enumerate() {
            let results = evaluate(&pool, frames, variant, &bar)?;
            let mean = results.iter().map(|r| r.score).sum::<f64>() / results.len().max(1) as f64;
            for (scene, r) in frames.scenes.iter().zip(results) {
                records.push(SceneRecord {
                    table_no,
                    table: spec.title.to_string(),
                    split: format!("{:?}", spec.split),
                    metric: metric_name(frames.metric).to_string(),
                    planner: frames.planner.clone(),
                    row_no,
                    variant: variant.name.clone(),
                    subset: format!("{subset:?}"),
                    scene_index: scene.id.index,
                    scenes: scenes as u64,
                    scene_seed: scene.id.seed,
                    family: format!("{:?}", scene.family),
                    score: r.score,
                    nc: r.sub[0],
                    dac: r.sub[1],
                    ttc: r.sub[2],
                    ep: r.sub[3],
                    c: r.sub[4],
                    mean_score: r.mean_score,
                    base_score: r.base_score,
                    choice: r.choice.to_string(),
                    proposal: r.proposal,
                    changed: r.changed,
                    millis: r.millis,
                });
            }
            progress.row(format!(
                "  {} / {} / {}: {:.2}",
                spec.title,
                frames.planner,
                variant.name,
                100.0 * mean
            ));
        }
        bar.finish_and_clear();
    }
    progress.overall.finish_and_clear();
    Ok(records)
}

/// Runs the selected tables of the page on the scenes of `shard` among the first `scenes` of
/// each split's subset; returns the per-scene records (table, row, scene order; a table keeps
/// its number in the whole page). [`markdown`] turns them into the page; [`merge`] combines
/// the records of several shards first.
pub fn ablate_records(
    root: &Path,
    scenes: usize,
    shard: Shard,
    selection: Selection,
) -> Result<Vec<SceneRecord>> {
    let plan: Vec<(usize, TableSpec)> = full_plan(&selection)
        .into_iter()
        .enumerate()
        .filter(|(_, t)| selection.has(t.planner))
        .collect();
    let mut records = run_plan(
        root,
        &plan.iter().map(|(_, t)| t).collect::<Vec<_>>(),
        scenes,
        shard,
        selection.subset,
    )?;
    for r in &mut records {
        r.table_no = plan[r.table_no].0;
    }
    Ok(records)
}

/// Runs every table on `scenes` test scenes per split, writes the M/K/E figures into `dir`
/// (the page's directory, [`ablation_figures`]); returns the records and the Markdown page
/// made from them (linking the figures written).
pub fn ablate(
    root: &Path,
    scenes: usize,
    machine: &str,
    dir: &Path,
) -> Result<(Vec<SceneRecord>, String)> {
    let start = Instant::now();
    let records = ablate_records(root, scenes, Shard::WHOLE, Selection::PAGE)?;
    let footer = format!(
        "Machine: {machine}. Wall time of the whole run: {:.0} s.",
        start.elapsed().as_secs_f64()
    );
    let mut figures = ablation_figures(&records, dir)?;
    (figures.evolution, figures.notes) = cem_evolution(root, &records, dir)?;
    for w in figures.warnings() {
        eprintln!("warning: {w}");
    }
    let page = markdown(&records, &footer, &figures)?;
    Ok((records, page))
}

/// [`VOCABULARY_SETTINGS_TABLE`] on `scenes` validation scenes per split: the records and the
/// page (docs/results/vocabulary_settings.md) made from them; `command` is the command line
/// the page names.
pub fn vocabulary_settings(
    root: &Path,
    scenes: usize,
    machine: &str,
    command: &str,
) -> Result<(Vec<SceneRecord>, String)> {
    let start = Instant::now();
    let records = ablate_records(root, scenes, Shard::WHOLE, Selection::VOCABULARY_SETTINGS)?;
    let preset = ToadConfig::fixed_vocabulary();
    let header = format!(
        "# The fixed-vocabulary preset, chosen on validation scenes\n\n\
         Generated by `{command}`; do not edit by hand.\n\n\
         `ToadConfig::fixed_vocabulary()` (K = {k}, λa = {la}, the other settings the paper's, \
         BM⁻¹ as in docs/results/inverse.md) against the same with one of K ∈ {{5, 20, 100}} or \
         λa ∈ {{2, 8}} changed, for the vocabulary planner (4 096 entries ranked by the \
         fixed-vocabulary scorer) with the generalising scorer as TOAD's reward, on the first \
         {scenes} validation scenes of each split (the ablation page's test scenes are not used \
         to choose). The paper uses K = 100 for fixed vocabularies; with a learned reward more \
         iterations climb its errors further (the paper's Fig. 3 shows the same for iPad). \
         Columns as in docs/results/ablation.md: the true metric ×100, its standard error, and \
         the paired difference from vanilla over the same scenes with its bootstrap interval; \
         \"ms / frame\" is the optimiser's wall time with the reward.\n\n",
        k = preset.iterations,
        la = preset.objective.anchor_weight,
    );
    let footer = format!(
        "Machine: {machine}. Wall time of the whole run: {:.0} s.",
        start.elapsed().as_secs_f64()
    );
    let page = format!("{header}{}", render::tables_markdown(&records, &footer)?);
    Ok((records, page))
}

#[cfg(test)]
mod tests;
