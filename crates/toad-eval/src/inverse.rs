//! Which BM⁻¹ TOAD should use by default, measured (`cargo xtask inverse`, written to
//! docs/results/inverse.md).
//!
//! `Inverse::Exact` reproduces every proposal BM can produce, but for proposals it cannot (noisy
//! imitation outputs, vocabulary centroids whose speed does not match v0) its controls are jerky:
//! C_comf(u_base) is inflated and the trust region is centred on a control sequence that
//! oscillates. `Inverse::Smoothed { jerk_weight: ρ }` fits the speeds by least squares with a
//! jerk penalty instead. On validation scenes of both splits, for the imitation, single and
//! vocabulary planners (as the ablation builds them), and for each reward the caller passes,
//! TOAD runs with ρ ∈ {0 (exact), 0.1, 0.3, 1, 3}: the mean true metric, the paired difference
//! against the exact inverse, and the time per frame. Per planner it also reports how jerky the
//! base controls are under each inverse (mean C_comf of BM⁻¹(τ_base)), and what a per-proposal
//! rule ("smoothed when the exact inverse's C_comf(u_base) exceeds X") would give, assembled from
//! the same per-frame results (a frame's result depends only on its own configuration).

use std::fmt::Write as _;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use rayon::prelude::*;
use toad::{Choice, Control, Horizon, Inverse, KinematicModel, Objective, ToadConfig};
use toad_sim::{
    Benchmark, ImitationFlaws, MetricKind, Planner, Proposals, Ranker, SceneEval, Split, Subset,
    Vocabulary,
    planners::{SceneRanker, SingleTrajectoryPlanner, imitation_proposals},
};

use crate::ablate::{IMITATION_PROPOSALS, PLANNER_SEED, metric_name, metric_of};
use crate::ablate::{frame_problem, timed_search};
use crate::reward_quality::{DynSceneScorer, PerThread, RewardSource, argmax, mean_se};

/// What one run measures.
#[derive(Debug, Clone, PartialEq)]
pub struct InverseConfig {
    /// Scenes per split.
    pub scenes: usize,
    /// Which fixed subset they come from.
    pub subset: Subset,
    /// The jerk weights ρ; 0 is the exact inverse (it must come first: the baseline).
    pub jerk_weights: Vec<f64>,
    /// Thresholds X of the per-proposal rule on the exact inverse's C_comf(u_base).
    pub thresholds: Vec<f64>,
    /// The planners, in table order.
    pub planners: Vec<InversePlanner>,
}

impl Default for InverseConfig {
    fn default() -> Self {
        Self {
            scenes: 100,
            subset: Subset::Val,
            jerk_weights: vec![0.0, 0.1, 0.3, 1.0, 3.0],
            thresholds: vec![0.0, 1.0, 10.0],
            planners: InversePlanner::ALL.to_vec(),
        }
    }
}

impl InverseConfig {
    fn validate(&self) -> Result<()> {
        if self.scenes < 2 {
            bail!("at least 2 scenes per split are needed for a standard error");
        }
        if self.jerk_weights.first() != Some(&0.0) {
            bail!("the first jerk weight must be 0 (the exact inverse, the baseline)");
        }
        for &w in &self.jerk_weights {
            if !(w.is_finite() && w >= 0.0) {
                bail!("jerk weights must be finite and ≥ 0, got {w}");
            }
        }
        Ok(())
    }
}

/// The inverse a jerk weight names (0: exact).
pub fn inverse_of(jerk_weight: f64) -> Inverse {
    if jerk_weight == 0.0 {
        Inverse::Exact
    } else {
        Inverse::Smoothed { jerk_weight }
    }
}

fn inverse_label(jerk_weight: f64) -> String {
    if jerk_weight == 0.0 {
        "exact".into()
    } else {
        format!("smoothed ρ = {jerk_weight}")
    }
}

/// How the page names one of toad's inverses, e.g. "smoothed ρ = 0.3".
fn inverse_name(inverse: Inverse) -> String {
    match inverse {
        Inverse::Exact => "the exact inverse".into(),
        Inverse::Smoothed { jerk_weight } => format!("smoothed ρ = {jerk_weight}"),
    }
}

/// C_comf of BM⁻¹(τ) under `inverse` (TOAD's objective weights and limits): how jerky the
/// controls a proposal maps to are. The speeds are those the controls roll out to.
pub fn base_comfort(
    trajectory: &[toad::Pose],
    v0: f64,
    last: Control,
    inverse: Inverse,
) -> Result<f64> {
    let horizon = Horizon::new(trajectory.len(), 0.5)?;
    let model = KinematicModel::new(horizon);
    let mut controls = vec![Control::default(); trajectory.len()];
    match inverse {
        Inverse::Exact => model.invert_into(trajectory, v0, &mut controls)?,
        Inverse::Smoothed { jerk_weight } => {
            model.invert_smoothed_into(trajectory, v0, last.accel, jerk_weight, &mut controls)?
        }
    }
    last.check_finite("last executed control", 0)?;
    // The speeds as TOAD derives them from BM⁻¹'s controls (v_k = max(v_{k−1} + a_k·dt, 0)),
    // so that this is the C_comf(u_base) its final choice charges τ_base.
    let mut v = v0;
    let speeds: Vec<f64> = controls
        .iter()
        .map(|u| {
            v = (v + u.accel * horizon.dt()).max(0.0);
            v
        })
        .collect();
    let mut profile = vec![toad::ComfortStep::default(); controls.len()];
    model.comfort_profile_into(&controls, &speeds, v0, last, &mut profile);
    Ok(Objective::default().comfort_cost(&profile))
}

/// A planner as the ablation builds it, and TOAD's setting for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InversePlanner {
    /// 16 imitation proposals ranked by the imitation ranker; K = 5.
    Imitation,
    /// One imitation proposal; K = 5.
    Single,
    /// The 4 096-entry vocabulary ranked by the vocabulary ranker; `ToadConfig::fixed_vocabulary`.
    Vocabulary,
}

impl InversePlanner {
    /// All, in table order.
    pub const ALL: [InversePlanner; 3] = [
        InversePlanner::Imitation,
        InversePlanner::Single,
        InversePlanner::Vocabulary,
    ];

    fn label(self) -> &'static str {
        match self {
            InversePlanner::Imitation => "imitation",
            InversePlanner::Single => "single",
            InversePlanner::Vocabulary => "vocabulary",
        }
    }

    fn toad(self) -> ToadConfig {
        match self {
            InversePlanner::Vocabulary => ToadConfig::fixed_vocabulary(),
            _ => ToadConfig::default(),
        }
    }
}

/// The rankers the planners pick τ_base with (the ablation's: the generalising scorer for the
/// imitation planner, the fixed-vocabulary scorer for the vocabulary planner).
pub struct Rankers {
    /// Ranks the imitation planner's proposals.
    pub imitation: RewardSource,
    /// Ranks the vocabulary.
    pub vocabulary: RewardSource,
}

/// One frame's result for one configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FrameResult {
    metric: f64,
    changed: bool,
    millis: f64,
}

fn run_frame(
    scorer: &mut DynSceneScorer,
    config: &ToadConfig,
    scene: &SceneEval,
    proposals: &Proposals,
    metric: MetricKind,
) -> Result<FrameResult> {
    let features = scorer.encode(scene)?;
    let problem = frame_problem(scene, &proposals.trajectories, proposals.base);
    let mut scorer = scorer;
    let (outcome, millis) = timed_search(config, &mut scorer, &features, &problem)?;
    Ok(FrameResult {
        metric: metric.of(&scene.score(&outcome.trajectory)?),
        changed: outcome.choice != Choice::Base,
        millis,
    })
}

/// One planner's frames on one split.
struct PlannerFrames {
    planner: InversePlanner,
    /// Per frame, per jerk weight: C_comf(BM⁻¹(τ_base)).
    comfort: Vec<Vec<f64>>,
}

/// One (split, planner, reward) cell: per jerk weight, the per-frame results.
struct Cell {
    split: Split,
    planner: InversePlanner,
    reward: String,
    results: Vec<Vec<FrameResult>>,
}

fn plan(
    split: Split,
    scenes: &[SceneEval],
    rankers: &Rankers,
    vocabulary: &Arc<Vocabulary>,
    planner: InversePlanner,
) -> Result<Vec<Proposals>> {
    let flaws = ImitationFlaws::default();
    let ranker = match planner {
        InversePlanner::Imitation => Some(&rankers.imitation),
        InversePlanner::Vocabulary => Some(&rankers.vocabulary),
        InversePlanner::Single => None,
    };
    let pool = PerThread::new();
    scenes
        .par_iter()
        .map(|scene| -> Result<Proposals> {
            let trajectories = match planner {
                InversePlanner::Single => {
                    return Ok(SingleTrajectoryPlanner {
                        flaws,
                        seed: PLANNER_SEED,
                    }
                    .plan(scene)?);
                }
                InversePlanner::Imitation => {
                    imitation_proposals(scene, IMITATION_PROPOSALS, &flaws, PLANNER_SEED)
                }
                InversePlanner::Vocabulary => vocabulary.trajectories().to_vec(),
            };
            let source = ranker.context("a ranked planner has a ranker")?;
            let scores = pool.with(
                || source.make(split),
                |scorer| {
                    let mut scores = vec![0.0; trajectories.len()];
                    SceneRanker(&mut *scorer).rank(scene, &trajectories, &mut scores)?;
                    Ok(scores)
                },
            )?;
            Ok(Proposals {
                base: argmax(&scores),
                trajectories,
            })
        })
        .collect()
}

/// Everything one run measured, ready to print.
pub struct InverseReport {
    config: InverseConfig,
    frames: Vec<(Split, PlannerFrames)>,
    cells: Vec<Cell>,
    rankers: (String, String),
    skipped: Vec<(String, String)>,
    seconds: f64,
}

/// Runs every planner, reward and jerk weight on both splits.
pub fn measure(
    config: &InverseConfig,
    rankers: Rankers,
    rewards: Vec<RewardSource>,
) -> Result<InverseReport> {
    config.validate()?;
    let start = Instant::now();
    let vocabulary = Arc::new(Vocabulary::standard()?);
    let mut usable = Vec::new();
    let mut skipped = Vec::new();
    for source in rewards {
        let probe = [Split::Navtest, Split::Navhard]
            .into_iter()
            .try_for_each(|split| source.make(split).map(drop));
        match probe {
            Ok(()) => usable.push(source),
            Err(e) => {
                eprintln!("inverse: leaving out {}: {e:#}", source.name);
                skipped.push((source.name.clone(), format!("{e:#}")));
            }
        }
    }
    let mut frames = Vec::new();
    let mut cells = Vec::new();
    for split in [Split::Navtest, Split::Navhard] {
        let (metric, _) = metric_of(split);
        let scenes = Benchmark::subset(split, config.subset, config.scenes)
            .generate_all()?
            .into_iter()
            .map(SceneEval::new)
            .collect::<Result<Vec<_>, _>>()?;
        for &planner in &config.planners {
            let t0 = Instant::now();
            let proposals = plan(split, &scenes, &rankers, &vocabulary, planner)
                .with_context(|| format!("planning with the {} planner", planner.label()))?;
            let comfort = scenes
                .par_iter()
                .zip(&proposals)
                .map(|(scene, p)| {
                    let ego = &scene.ego;
                    let last = Control::new(ego.accel, ego.yaw_rate);
                    config
                        .jerk_weights
                        .iter()
                        .map(|&w| {
                            base_comfort(
                                p.base_trajectory().poses(),
                                ego.speed.max(0.0),
                                last,
                                inverse_of(w),
                            )
                        })
                        .collect::<Result<Vec<f64>>>()
                })
                .collect::<Result<Vec<_>>>()?;
            eprintln!(
                "  inverse / {split:?} / {}: planned in {:.0} s",
                planner.label(),
                t0.elapsed().as_secs_f64()
            );
            for source in &usable {
                let pool = PerThread::new();
                let mut results = Vec::new();
                for &w in &config.jerk_weights {
                    let t1 = Instant::now();
                    let toad = ToadConfig {
                        inverse: inverse_of(w),
                        ..planner.toad()
                    };
                    let r = scenes
                        .par_iter()
                        .zip(&proposals)
                        .map(|(scene, p)| {
                            pool.with(
                                || source.make(split),
                                |scorer| run_frame(scorer, &toad, scene, p, metric),
                            )
                        })
                        .collect::<Result<Vec<_>>>()
                        .with_context(|| {
                            format!("{} with {} on {split:?}", source.name, inverse_label(w))
                        })?;
                    eprintln!(
                        "  inverse / {split:?} / {} / {} / {}: {:.2} ({:.0} s)",
                        planner.label(),
                        source.name,
                        inverse_label(w),
                        100.0 * r.iter().map(|f| f.metric).sum::<f64>() / r.len() as f64,
                        t1.elapsed().as_secs_f64()
                    );
                    results.push(r);
                }
                cells.push(Cell {
                    split,
                    planner,
                    reward: source.name.clone(),
                    results,
                });
            }
            frames.push((split, PlannerFrames { planner, comfort }));
        }
    }
    Ok(InverseReport {
        config: config.clone(),
        frames,
        cells,
        rankers: (rankers.imitation.name, rankers.vocabulary.name),
        skipped,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Mean and s.e. of the paired differences a − b.
fn paired(a: &[FrameResult], b: &[FrameResult]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x.metric - y.metric).collect();
    mean_se(&d)
}

impl InverseReport {
    fn comfort_of(&self, split: Split, planner: InversePlanner) -> Option<&PlannerFrames> {
        self.frames
            .iter()
            .find(|(s, f)| *s == split && f.planner == planner)
            .map(|(_, f)| f)
    }

    /// Per cell and jerk weight: (mean, s.e., paired Δ vs exact, its s.e.).
    fn figures(cell: &Cell) -> Vec<[f64; 4]> {
        let exact = &cell.results[0];
        cell.results
            .iter()
            .map(|r| {
                let values: Vec<f64> = r.iter().map(|f| f.metric).collect();
                let (m, se) = mean_se(&values);
                let (d, dse) = paired(r, exact);
                [m, se, d, dse]
            })
            .collect()
    }

    /// The rule "smoothed with weight `w` when the exact C_comf(u_base) > `x`, exact otherwise",
    /// per frame from the cell's results: (share smoothed, paired Δ vs exact, s.e.).
    fn rule(&self, cell: &Cell, weight_index: usize, x: f64) -> Option<(f64, f64, f64)> {
        let frames = self.comfort_of(cell.split, cell.planner)?;
        let exact = &cell.results[0];
        let smoothed = &cell.results[weight_index];
        let mut picked = 0usize;
        let d: Vec<f64> = frames
            .comfort
            .iter()
            .zip(exact.iter().zip(smoothed))
            .map(|(c, (e, s))| {
                if c[0] > x {
                    picked += 1;
                    s.metric - e.metric
                } else {
                    0.0
                }
            })
            .collect();
        let (m, se) = mean_se(&d);
        Some((picked as f64 / d.len().max(1) as f64, m, se))
    }

    /// The Markdown page.
    pub fn markdown(&self, command: &str, machine: &str) -> Result<String> {
        let c = &self.config;
        let weights = &c.jerk_weights;
        let mut out = String::new();
        writeln!(out, "# BM⁻¹: exact or smoothed\n")?;
        writeln!(
            out,
            "Generated by `{command}`; do not edit by hand.\n\n\
             TOAD maps the proposals to controls with BM⁻¹ before it searches: `Inverse::Exact` \
             reproduces every trajectory BM can drive, `Inverse::Smoothed {{ jerk_weight: ρ }}` \
             fits the speeds by least squares with a jerk penalty of weight ρ. Read from these \
             tables, toad's defaults are {} in `ToadConfig::default()` and {} in \
             `ToadConfig::fixed_vocabulary()`. \
             On {} {:?} scenes per split, for the imitation planner ({IMITATION_PROPOSALS} \
             proposals, τ_base picked by the {}), the single-trajectory planner and the \
             vocabulary planner (4 096 entries, τ_base picked by the {}), TOAD runs with each \
             reward below and ρ ∈ {{{}}} (ρ = 0 is the exact inverse); K = 5 for the first two, \
             K = {} for the vocabulary (`ToadConfig::fixed_vocabulary()`), other settings the \
             paper's. Figures: the mean true \
             metric ×100 (PDMS on the navtest-like split, EPDMS on the navhard-like one) ± its \
             standard error, the paired difference against the exact inverse on the same frames \
             ± its standard error (▲/▼: more than one s.e. from 0), the share of frames where TOAD \
             replaced τ_base, and the optimiser's wall time per frame with the reward (one \
             thread per frame, two frames at a time).\n",
            inverse_name(ToadConfig::default().inverse),
            inverse_name(ToadConfig::fixed_vocabulary().inverse),
            c.scenes,
            c.subset,
            self.rankers.0,
            self.rankers.1,
            weights
                .iter()
                .map(|w| w.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            ToadConfig::fixed_vocabulary().iterations,
        )?;
        writeln!(out, "## How jerky the base controls are\n")?;
        writeln!(
            out,
            "Mean C_comf of BM⁻¹(τ_base) (TOAD's comfort cost: squared violations of the comfort \
             limits, summed over the 8 steps) under each inverse, and the share of frames where \
             the exact inverse's C_comf(u_base) exceeds 0 and each rule threshold X.\n"
        )?;
        let header: Vec<String> = weights.iter().map(|&w| inverse_label(w)).collect();
        let over: Vec<String> = c
            .thresholds
            .iter()
            .map(|x| format!("exact > {x}"))
            .collect();
        writeln!(
            out,
            "| split | planner | {} | {} |",
            header.join(" | "),
            over.join(" | ")
        )?;
        writeln!(
            out,
            "|---|---|{}",
            "---|".repeat(weights.len() + c.thresholds.len())
        )?;
        for (split, f) in &self.frames {
            let n = f.comfort.len().max(1) as f64;
            let means: Vec<String> = (0..weights.len())
                .map(|k| format!("{:.2}", f.comfort.iter().map(|c| c[k]).sum::<f64>() / n))
                .collect();
            let shares: Vec<String> = c
                .thresholds
                .iter()
                .map(|&x| {
                    let k = f.comfort.iter().filter(|c| c[0] > x).count();
                    format!("{:.0} %", 100.0 * k as f64 / n)
                })
                .collect();
            writeln!(
                out,
                "| {split:?} | {} | {} | {} |",
                f.planner.label(),
                means.join(" | "),
                shares.join(" | ")
            )?;
        }
        writeln!(out)?;
        for split in [Split::Navtest, Split::Navhard] {
            let metric = metric_name(metric_of(split).0);
            writeln!(out, "## {metric}: {split:?}-like split\n")?;
            writeln!(
                out,
                "| planner | reward | BM⁻¹ | {metric} (×100) | Δ vs exact (paired) | changed | ms / frame |"
            )?;
            writeln!(out, "|---|---|---|---|---|---|---|")?;
            for cell in self.cells.iter().filter(|c| c.split == split) {
                for (k, f) in Self::figures(cell).iter().enumerate() {
                    let r = &cell.results[k];
                    let n = r.len().max(1) as f64;
                    let mark = if f[3] > 0.0 && f[2] > f[3] {
                        " ▲"
                    } else if f[3] > 0.0 && f[2] < -f[3] {
                        " ▼"
                    } else {
                        ""
                    };
                    let diff = if k == 0 {
                        "–".to_string()
                    } else {
                        format!("{:+.2} ± {:.2}{mark}", 100.0 * f[2], 100.0 * f[3])
                    };
                    writeln!(
                        out,
                        "| {} | {} | {} | {:.2} ± {:.2} | {diff} | {:.0} % | {:.1} |",
                        cell.planner.label(),
                        cell.reward,
                        inverse_label(weights[k]),
                        100.0 * f[0],
                        100.0 * f[1],
                        100.0 * r.iter().filter(|x| x.changed).count() as f64 / n,
                        r.iter().map(|x| x.millis).sum::<f64>() / n,
                    )?;
                }
            }
            writeln!(out)?;
            writeln!(
                out,
                "Per-proposal rule \"smoothed with weight ρ when the exact inverse's \
                 C_comf(u_base) > X, exact otherwise\": share of frames smoothed, and the paired \
                 difference against the exact inverse for each ρ (assembled from the per-frame \
                 results above).\n"
            )?;
            let smoothed: Vec<usize> = (1..weights.len()).collect();
            writeln!(
                out,
                "| planner | reward | X | smoothed | {} |",
                smoothed
                    .iter()
                    .map(|&k| format!("Δ, ρ = {}", weights[k]))
                    .collect::<Vec<_>>()
                    .join(" | ")
            )?;
            writeln!(out, "|---|---|---|---|{}", "---|".repeat(smoothed.len()))?;
            for cell in self.cells.iter().filter(|c| c.split == split) {
                for &x in &c.thresholds {
                    let rules: Vec<(f64, f64, f64)> = smoothed
                        .iter()
                        .filter_map(|&k| self.rule(cell, k, x))
                        .collect();
                    let share = rules.first().map_or(0.0, |r| r.0);
                    writeln!(
                        out,
                        "| {} | {} | {x} | {:.0} % | {} |",
                        cell.planner.label(),
                        cell.reward,
                        100.0 * share,
                        rules
                            .iter()
                            .map(|r| format!("{:+.2} ± {:.2}", 100.0 * r.1, 100.0 * r.2))
                            .collect::<Vec<_>>()
                            .join(" | ")
                    )?;
                }
            }
            writeln!(out)?;
        }
        writeln!(out, "## Reading\n")?;
        writeln!(
            out,
            "Per planner and reward, the inverse with the highest mean (paired against the exact \
             one, both splits):\n"
        )?;
        for &planner in &c.planners {
            let rewards: Vec<&str> = self
                .cells
                .iter()
                .filter(|c| c.planner == planner && c.split == Split::Navtest)
                .map(|c| c.reward.as_str())
                .collect();
            for reward in rewards {
                let mut parts = Vec::new();
                for cell in self
                    .cells
                    .iter()
                    .filter(|c| c.planner == planner && c.reward == reward)
                {
                    let f = Self::figures(cell);
                    // The first strictly best: the exact inverse wins ties.
                    let best = (1..f.len()).fold(0, |b, k| if f[k][2] > f[b][2] { k } else { b });
                    parts.push(format!(
                        "{:?}: {} ({:+.2} ± {:.2})",
                        cell.split,
                        inverse_label(weights[best]),
                        100.0 * f[best][2],
                        100.0 * f[best][3]
                    ));
                }
                writeln!(
                    out,
                    "- {} planner, {reward}: {}.",
                    planner.label(),
                    parts.join("; ")
                )?;
            }
        }
        writeln!(out)?;
        if !self.skipped.is_empty() {
            writeln!(out, "Left out (could not be made):\n")?;
            for (name, why) in &self.skipped {
                writeln!(out, "- {name}: {}", why.replace('\n', " "))?;
            }
            writeln!(out)?;
        }
        writeln!(
            out,
            "Machine: {machine}. Wall time of the whole run: {:.0} s.",
            self.seconds
        )?;
        Ok(out)
    }
}

/// The noisy oracle TOAD's reference rows use (σ = 0.05, seed 7), as a reward source.
pub fn noisy_oracle(name: &str) -> RewardSource {
    RewardSource::new(name, |split| {
        Ok(crate::reference::noisy_oracle(metric_of(split).0))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use toad::Pose;

    #[test]
    fn the_page_names_the_defaults_toad_actually_uses() {
        assert_eq!(inverse_name(Inverse::Exact), "the exact inverse");
        assert_eq!(
            inverse_name(Inverse::Smoothed { jerk_weight: 0.3 }),
            "smoothed ρ = 0.3"
        );
        assert_eq!(
            inverse_name(ToadConfig::fixed_vocabulary().inverse),
            "smoothed ρ = 0.3"
        );
    }

    #[test]
    fn a_trajectory_bm_can_drive_has_the_same_comfort_under_both_inverses_at_rho_zero() {
        let model = KinematicModel::new(Horizon::NAVSIM);
        let controls: Vec<Control> = (0..8)
            .map(|k| Control::new(0.3 * (k as f64 * 0.7).sin(), 0.02))
            .collect();
        let rollout = model.rollout(&controls, 8.0).unwrap();
        let last = Control::new(0.0, 0.02);
        let exact = base_comfort(rollout.poses(), 8.0, last, Inverse::Exact).unwrap();
        let smoothed = base_comfort(
            rollout.poses(),
            8.0,
            last,
            Inverse::Smoothed { jerk_weight: 0.0 },
        )
        .unwrap();
        assert!((exact - smoothed).abs() < 1e-9, "{exact} vs {smoothed}");
    }

    #[test]
    fn smoothing_lowers_the_comfort_cost_of_a_noisy_proposal() {
        // A straight line at 10 m/s with ±0.3 m of alternating longitudinal noise: the exact
        // inverse's speeds alternate by ±1.2 m/s per step, far over the jerk limit.
        let poses: Vec<Pose> = (1..=8)
            .map(|k| {
                let noise = if k % 2 == 0 { 0.3 } else { -0.3 };
                Pose::new(5.0 * k as f64 + noise, 0.0, 0.0)
            })
            .collect();
        let last = Control::default();
        let exact = base_comfort(&poses, 10.0, last, Inverse::Exact).unwrap();
        let smoothed =
            base_comfort(&poses, 10.0, last, Inverse::Smoothed { jerk_weight: 3.0 }).unwrap();
        assert!(exact > 1.0, "exact C_comf {exact}");
        assert!(
            smoothed < 0.5 * exact,
            "smoothed {smoothed} vs exact {exact}"
        );
    }

    #[test]
    fn bad_input_is_an_error() {
        let poses = vec![Pose::new(f64::NAN, 0.0, 0.0); 8];
        assert!(base_comfort(&poses, 5.0, Control::default(), Inverse::Exact).is_err());
        assert!(base_comfort(&poses[..0], 5.0, Control::default(), Inverse::Exact).is_err());
        let config = InverseConfig {
            jerk_weights: vec![1.0, 0.0],
            ..InverseConfig::default()
        };
        assert!(config.validate().is_err(), "ρ = 0 must come first");
        let config = InverseConfig {
            jerk_weights: vec![0.0, -1.0],
            ..InverseConfig::default()
        };
        assert!(config.validate().is_err());
    }

    #[test]
    fn a_small_run_reports_every_planner_and_weight_and_exact_rows_have_no_difference() {
        let config = InverseConfig {
            scenes: 2,
            jerk_weights: vec![0.0, 1.0],
            thresholds: vec![0.0],
            // The vocabulary planner (4 096 entries ranked, K = 20) is too slow for a debug test.
            planners: vec![InversePlanner::Imitation, InversePlanner::Single],
            ..InverseConfig::default()
        };
        let rankers = Rankers {
            imitation: noisy_oracle("noisy oracle"),
            vocabulary: noisy_oracle("noisy oracle"),
        };
        let report = measure(&config, rankers, vec![noisy_oracle("noisy oracle")]).unwrap();
        // 2 splits × 2 planners, one reward.
        assert_eq!(report.cells.len(), 4);
        for cell in &report.cells {
            let f = InverseReport::figures(cell);
            assert_eq!(f.len(), 2);
            assert_eq!((f[0][2], f[0][3]), (0.0, 0.0), "exact vs itself");
            // The rule with X = −∞ would be the smoothed row; X = 0 smooths a subset only, so
            // its difference is the smoothed row's restricted to those frames.
            let (share, d, _) = report.rule(cell, 1, f64::NEG_INFINITY).unwrap();
            assert_eq!(share, 1.0);
            assert!((d - f[1][2]).abs() < 1e-12);
        }
        let md = report.markdown("test", "test CPU").unwrap();
        for needle in [
            "| Navtest | imitation |",
            "| Navhard | single |",
            "| single | noisy oracle | smoothed ρ = 1 |",
            "Machine: test CPU.",
        ] {
            assert!(md.contains(needle), "missing {needle}:\n{md}");
        }
    }
}
