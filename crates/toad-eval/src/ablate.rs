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

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use rayon::prelude::*;
use toad::{
    Choice, Control, Ensemble, Init, Inverse, Objective, Optimizer, Problem, Scorer, SearchSpace,
    ToadConfig,
};

use toad_sim::{
    Benchmark, ImitationFlaws, ImitationPlanner, MetricKind, Metrics, Planner, Proposals,
    SceneEval, Split, Subset, Vocabulary, VocabularyPlanner, planners::SingleTrajectoryPlanner,
};

use crate::learned::{Learned, PooledRanker, ScorerPool, WEIGHTS_V1, WEIGHTS_V2};
use crate::reference::{ORACLE_NOISE, SUB_METRIC_NAMES, noisy_oracle};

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
        row(
            "**+ TOAD (search w/ generalising scorer)**",
            toad.clone(),
            GENERALISING,
        ),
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

/// Scenes of a split with one planner's proposals for each.
struct Frames {
    split: Split,
    metric: MetricKind,
    planner: String,
    scenes: Vec<SceneEval>,
    proposals: Vec<Proposals>,
}

/// Plans every scene in parallel.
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
        split,
        metric,
        planner: name,
        scenes: scenes.to_vec(),
        proposals,
    })
}

#[derive(Clone)]
struct RowResult {
    /// The true metric of every frame, in frame order (for paired differences).
    per_frame: Vec<f64>,
    mean: f64,
    stderr: f64,
    changed: f64,
    millis: f64,
    /// Means of the sub-metrics in [`SUB_METRIC_NAMES`] order.
    sub: [f64; 5],
}

/// Mean and standard error of the per-frame differences `a − b` (same frames, same order).
fn paired_difference(a: &[f64], b: &[f64]) -> (f64, f64) {
    let n = a.len().min(b.len());
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let mean = d.iter().sum::<f64>() / n as f64;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0).max(1.0);
    (mean, (var / n as f64).sqrt())
}

fn sub_metrics(metric: MetricKind, m: &Metrics) -> [f64; 5] {
    match metric {
        MetricKind::Pdms => [m.nc, m.dac, m.ttc_v1, m.ep_v1, m.c],
        MetricKind::Epdms => [m.nc, m.dac, m.ttc, m.ep, m.c],
    }
}

/// One frame's result: the aggregate, its sub-metrics, whether τ_base was replaced, and the
/// optimiser's wall time in ms.
type FrameResult = (f64, [f64; 5], bool, f64);

/// Runs `method` with `scorer` on one frame and scores the chosen trajectory.
fn run_frame<S: Scorer<Observation = SceneEval>>(
    method: &Method,
    scorer: &mut S,
    scene: &SceneEval,
    proposals: &Proposals,
    metric: MetricKind,
) -> Result<FrameResult> {
    let features = scorer.encode(scene)?;
    let ego = &scene.ego;
    // The model drives forward only; the generator's speeds are ≥ 0 already.
    let problem = Problem::new(&proposals.trajectories, proposals.base, ego.speed.max(0.0))
        .with_last_control(Control::new(ego.accel, ego.yaw_rate));
    let start = Instant::now();
    let outcome = match method {
        Method::Search(config) => {
            Optimizer::new(config.clone())?.optimize(scorer, &features, &problem)?
        }
        Method::Smoothing(config) => toad::smooth(config, &problem)?,
        Method::Rescoring => toad::rescore(scorer, &features, &problem)?,
        Method::Vanilla => unreachable!("vanilla rows are scored without a method"),
    };
    let millis = start.elapsed().as_secs_f64() * 1e3;
    if let Some(e) = &outcome.scorer_error {
        anyhow::bail!("the scorer failed during the search: {e}");
    }
    let m = scene.score(&outcome.trajectory)?;
    Ok((
        metric.of(&m),
        sub_metrics(metric, &m),
        outcome.choice != Choice::Base,
        millis,
    ))
}

/// Runs one variant over all frames (in parallel) and scores the result with the true metric;
/// `bar` advances by one per frame.
fn evaluate(
    pool: &ScorerPool,
    frames: &Frames,
    variant: &Variant,
    bar: &ProgressBar,
) -> Result<RowResult> {
    let per_frame = frames
        .scenes
        .par_iter()
        .zip(&frames.proposals)
        .map(|(scene, proposals)| -> Result<FrameResult> {
            let _tick = Tick(bar);
            let config = &variant.method;
            if let Method::Vanilla = config {
                let m = scene.score(proposals.base_trajectory())?;
                return Ok((
                    frames.metric.of(&m),
                    sub_metrics(frames.metric, &m),
                    false,
                    0.0,
                ));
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
        .collect::<Result<Vec<_>>>()?;
    let n = per_frame.len() as f64;
    let mean = per_frame.iter().map(|r| r.0).sum::<f64>() / n;
    let var = per_frame.iter().map(|r| (r.0 - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let mut sub = [0.0; 5];
    for r in &per_frame {
        for (acc, v) in sub.iter_mut().zip(r.1) {
            *acc += v / n;
        }
    }
    Ok(RowResult {
        per_frame: per_frame.iter().map(|r| r.0).collect(),
        mean,
        stderr: (var / n).sqrt(),
        changed: per_frame.iter().filter(|r| r.2).count() as f64 / n,
        millis: per_frame.iter().map(|r| r.3).sum::<f64>() / n,
        sub,
    })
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

fn table(
    out: &mut String,
    pool: &ScorerPool,
    progress: &Progress,
    title: &str,
    frames: &Frames,
    variants: &[Variant],
) -> Result<()> {
    let metric = metric_name(frames.metric);
    writeln!(out, "### {title}\n")?;
    writeln!(
        out,
        "Planner: {}, split: {:?}-like (test subset), {} scenes.\n",
        frames.planner,
        frames.split,
        frames.scenes.len()
    )?;
    writeln!(
        out,
        "| variant | {metric} (×100) | ± s.e. | Δ vs vanilla (paired) | vs vanilla | {} | frames changed | ms / frame |",
        SUB_METRIC_NAMES.join(" | ")
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    let mut vanilla: Option<RowResult> = None;
    let bar = progress.table(title, &frames.planner, variants.len() * frames.scenes.len());
    for v in variants {
        let r = evaluate(pool, frames, v, &bar)?;
        let base = vanilla.get_or_insert_with(|| r.clone());
        let rel = if base.mean > 0.0 {
            100.0 * (r.mean - base.mean) / base.mean
        } else {
            f64::NAN
        };
        let (diff, diff_se) = paired_difference(&r.per_frame, &base.per_frame);
        // "▲"/"▼": the paired difference is more than one standard error from 0.
        let mark = if diff_se > 0.0 && diff > diff_se {
            " ▲"
        } else if diff_se > 0.0 && diff < -diff_se {
            " ▼"
        } else {
            ""
        };
        let sub: Vec<String> = r.sub.iter().map(|v| format!("{:.1}", 100.0 * v)).collect();
        writeln!(
            out,
            "| {} | {:.1} | {:.1} | {:+.1} ± {:.1}{mark} | {:+.1} % | {} | {:.0} % | {:.1} |",
            v.name,
            100.0 * r.mean,
            100.0 * r.stderr,
            100.0 * diff,
            100.0 * diff_se,
            rel,
            sub.join(" | "),
            100.0 * r.changed,
            r.millis
        )?;
        progress.row(format!(
            "  {title} / {} / {}: {:.2}",
            frames.planner,
            v.name,
            100.0 * r.mean
        ));
    }
    bar.finish_and_clear();
    writeln!(out)?;
    Ok(())
}

/// Runs every table on `scenes` test scenes per split; returns the Markdown report.
pub fn ablate(root: &Path, scenes: usize, machine: &str) -> Result<String> {
    let start = Instant::now();
    let mut out = String::new();
    writeln!(out, "# Ablations on the synthetic benchmark\n")?;
    writeln!(
        out,
        "Generated by `cargo xtask ablate --scenes {scenes}`; do not edit by hand.\n\n\
         Rewards are the two learned scorers of `fixtures/learned/` (see docs/scorers.md), loaded \
         through toad-scorer-torch: the **generalising** scorer (trained on the imitation \
         planner's proposals, free perturbations and hard negatives around them, then on the \
         samples its own search visits, round by round, like DrivoR's recipe with search in the \
         loop) and the **fixed-vocabulary** scorer (trained on vocabulary trajectories only, \
         like GTRS's); each is an ensemble whose score is its members' mean, and the \
         \"one member\" row searches with the generalising ensemble's first member alone. The \
         imitation planner ranks its {IMITATION_PROPOSALS} proposals with the generalising \
         scorer, the vocabulary planner ranks its 4 096 entries with the fixed-vocabulary one; as \
         in the paper, one scorer (the generalising one) is TOAD's reward for every planner. \
         Scorer weights: NAVSIM v1 (1, 1, 0, 5, 5, 2) on the navtest-like split, DrivoR's v2 \
         (10, 13, 6, 14, 15, 2) on the navhard-like one. The oracle reference reward is the true \
         metric plus seeded noise of σ = {ORACLE_NOISE}. TOAD runs with the paper's defaults \
         (K = 5, M = 64, E = 8, β = 0.5, λa = 0.5, λc = 0.05) and K = 100 for the \
         fixed-vocabulary planner, and with toad's default BM⁻¹, chosen by measurement on \
         validation scenes (docs/results/inverse.md): least squares with a jerk penalty \
         (toad::Inverse::Smoothed, ρ = 1) for the paper's setting, the exact inverse for the \
         fixed-vocabulary one; the \"exact BM⁻¹\" / \"smoothed BM⁻¹\" row swaps it. \
         Scenes are the fixed test subsets; means of the true metric ×100 with their standard \
         error, and the paired difference from vanilla over the same frames with its standard \
         error (▲ / ▼: more than one standard error above / below 0); \"ms / frame\" is the \
         optimiser's wall time with the scorer (one intra-op thread, two frames at a time), \
         the cost of the reward included.\n"
    )?;
    let vocabulary = Arc::new(Vocabulary::standard()?);
    // Rows of every table, for the overall bar: three gain tables per split, and the component
    // and M/K/E tables on the navhard-like split.
    let gain_tables = 2
        * (2 * gain_rows(&ToadConfig::default(), true).len()
            + gain_rows(&ToadConfig::default(), false).len());
    let progress = Progress::new(gain_tables + component_rows().len() + grid_rows().len());
    for split in [Split::Navhard, Split::Navtest] {
        let (metric, weights) = metric_of(split);
        let pool = ScorerPool::new(root, weights, PLANNER_SEED);
        let ranker = |which| {
            Box::new(PooledRanker {
                pool: Arc::clone(&pool),
                which,
            })
        };
        let scenes = Benchmark::subset(split, Subset::Test, scenes)
            .generate_all()?
            .into_iter()
            .map(SceneEval::new)
            .collect::<Result<Vec<_>, _>>()?;
        let flaws = ImitationFlaws::default();
        let imitation = plan_all(split, &scenes, || ImitationPlanner {
            proposals: IMITATION_PROPOSALS,
            flaws,
            ranker: ranker(Learned::Generalising),
            seed: PLANNER_SEED,
        })?;
        let vocab = plan_all(split, &scenes, || VocabularyPlanner {
            vocabulary: Arc::clone(&vocabulary),
            ranker: ranker(Learned::Vocabulary),
        })?;
        let single = plan_all(split, &scenes, || SingleTrajectoryPlanner {
            flaws,
            seed: PLANNER_SEED,
        })?;
        let pool = pool.as_ref();
        writeln!(out, "## {}: {:?}-like split\n", metric_name(metric), split)?;
        let gain = "What drives the gain (Tab. 2)";
        table(
            &mut out,
            pool,
            &progress,
            gain,
            &imitation,
            &gain_rows(&ToadConfig::default(), true),
        )?;
        table(
            &mut out,
            pool,
            &progress,
            gain,
            &vocab,
            &gain_rows(&ToadConfig::fixed_vocabulary(), true),
        )?;
        table(
            &mut out,
            pool,
            &progress,
            gain,
            &single,
            &gain_rows(&ToadConfig::default(), false),
        )?;
        if split == Split::Navhard {
            table(
                &mut out,
                pool,
                &progress,
                "Component ablation (Tab. 3)",
                &imitation,
                &component_rows(),
            )?;
            table(
                &mut out,
                pool,
                &progress,
                "M, K and E (Fig. 3)",
                &imitation,
                &grid_rows(),
            )?;
        }
    }
    progress.overall.finish_and_clear();
    writeln!(
        out,
        "Machine: {machine}. Wall time of the whole run: {:.0} s.",
        start.elapsed().as_secs_f64()
    )?;
    Ok(out)
}
