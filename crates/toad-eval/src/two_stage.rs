//! Two-stage EPDMS with EC, and what the frame-to-frame warm start does to it (`cargo xtask
//! two-stage`, written to docs/results/two_stage.md).
//!
//! NAVSIM v2's extended comfort (EC) compares the plans of two consecutive frames. On the
//! navhard-like split, each scene comes with its previous frame 0.5 s earlier
//! (`Benchmark::scene_pair`); the imitation planner plans on both, its pick ranked by the
//! generalising scorer, and every method plans both frames:
//!
//! * vanilla: τ_base of each frame;
//! * TOAD: the search on each frame (paper defaults, K = 5);
//! * TOAD with a warm start: the previous frame's TOAD result, shifted onto the current frame
//!   (`Problem::shift_previous`, from the ego's pose now in the previous frame), enters the
//!   current frame's search as `WarmStart::Proposal`, `Mean` or `Both`.
//!
//! Per method: the current frame's EPDMS with its real EC (`two_frame_comfort` of the two
//! frames' simulations), the mean EC, the single-stage EPDMS (EC = 1), and paired differences.

use std::fmt::Write as _;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use rayon::prelude::*;
use toad::{Pose, Problem, WarmStart};
use toad_sim::{
    Benchmark, MetricKind, Proposals, SceneEval, Split, Subset, metrics::two_frame_comfort,
    scene::HISTORY_STEPS,
};

use crate::ablate::IMITATION_PROPOSALS;
use crate::reward_quality::{
    DynSceneScorer, PerThread, RewardSource, imitation_with, mark, mean_se, search_frame,
};

/// What one run measures.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoStageConfig {
    /// Scene pairs of the navhard-like split.
    pub scenes: usize,
    /// Which fixed subset they come from.
    pub subset: Subset,
}

impl Default for TwoStageConfig {
    fn default() -> Self {
        Self {
            scenes: 140,
            subset: Subset::Val,
        }
    }
}

/// The methods, in table order: None is vanilla (τ_base), Some(mode) TOAD with that warm start.
const METHODS: [Option<WarmStart>; 5] = [
    None,
    Some(WarmStart::Off),
    Some(WarmStart::Proposal),
    Some(WarmStart::Mean),
    Some(WarmStart::Both),
];

fn method_label(method: Option<WarmStart>) -> &'static str {
    match method {
        None => "vanilla (τ_base of each frame)",
        Some(WarmStart::Off) => "+ TOAD",
        Some(WarmStart::Proposal) => "+ TOAD, warm start in σ0's spread",
        Some(WarmStart::Mean) => "+ TOAD, warm start as μ0",
        Some(WarmStart::Both) => "+ TOAD, warm start as μ0 and in the spread",
    }
}

/// One scene pair's result for one method.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PairResult {
    two_stage: f64,
    single_stage: f64,
    ec: f64,
    comfort: f64,
    millis: f64,
}

/// The ego's pose now (the origin of the current frame) in the previous frame's ego frame: the
/// inverse of the previous frame's origin seen from now, the ego's history pose 0.5 s ago.
fn ego_now_in_previous(current: &SceneEval) -> Pose {
    let then = current.ego.history[HISTORY_STEPS - 1 - 5].pose;
    let (sin, cos) = then.heading.sin_cos();
    Pose::new(
        -(cos * then.x + sin * then.y),
        sin * then.x - cos * then.y,
        -then.heading,
    )
}

/// Every method on one scene pair.
fn run_pair(
    previous: &SceneEval,
    current: &SceneEval,
    ranker: &mut DynSceneScorer,
    reward: &mut DynSceneScorer,
) -> Result<Vec<PairResult>> {
    let Proposals {
        trajectories: prev_proposals,
        base: prev_base,
    } = imitation_with(ranker, previous)?;
    let Proposals {
        trajectories: proposals,
        base,
    } = imitation_with(ranker, current)?;
    // The previous frame's TOAD result (no warm start of its own), shifted onto this frame.
    let (prev_toad, _) = search_frame(
        reward,
        previous,
        &prev_proposals,
        prev_base,
        WarmStart::Off,
        None,
    )?;
    let shifted = Problem::shift_previous(&prev_toad, ego_now_in_previous(current), 1)?;
    METHODS
        .iter()
        .map(|&method| {
            let (prev_plan, (plan, millis)) = match method {
                None => (
                    prev_proposals[prev_base].clone(),
                    (proposals[base].clone(), 0.0),
                ),
                Some(mode) => (
                    prev_toad.clone(),
                    search_frame(reward, current, &proposals, base, mode, Some(&shifted))?,
                ),
            };
            let (_, prev_sim) = previous.score_with_simulation(prev_plan.poses())?;
            let (mut metrics, sim) = current.score_with_simulation(plan.poses())?;
            let single_stage = MetricKind::Epdms.of(&metrics);
            let ec = two_frame_comfort(&prev_sim, &sim, &mut metrics);
            Ok(PairResult {
                two_stage: MetricKind::Epdms.of(&metrics),
                single_stage,
                ec,
                comfort: metrics.c,
                millis,
            })
        })
        .collect()
}

/// Everything one run measured, ready to print.
pub struct TwoStageReport {
    config: TwoStageConfig,
    ranker: String,
    /// Per reward: its name and, per method, the per-pair results.
    cells: Vec<(String, Vec<Vec<PairResult>>)>,
    seconds: f64,
}

/// Runs every method with every reward on the navhard-like split's scene pairs.
pub fn measure(
    config: &TwoStageConfig,
    ranker: RewardSource,
    rewards: Vec<RewardSource>,
) -> Result<TwoStageReport> {
    if config.scenes == 0 {
        bail!("two-stage needs at least one scene pair");
    }
    let start = Instant::now();
    let split = Split::Navhard;
    let bench = Benchmark::subset(split, config.subset, config.scenes);
    let pairs = (0..config.scenes)
        .into_par_iter()
        .map(|i| -> Result<(SceneEval, SceneEval)> {
            let (previous, current) = bench.scene_pair(i)?;
            Ok((SceneEval::new(previous)?, SceneEval::new(current)?))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut cells = Vec::new();
    for source in rewards {
        let rankers = PerThread::new();
        let searchers = PerThread::new();
        let per_pair = pairs
            .par_iter()
            .map(|(previous, current)| {
                rankers.with(
                    || ranker.make(split),
                    |r| {
                        searchers.with(|| source.make(split), |s| run_pair(previous, current, r, s))
                    },
                )
            })
            .collect::<Result<Vec<_>>>()
            .with_context(|| format!("two-stage with {}", source.name))?;
        let by_method = (0..METHODS.len())
            .map(|m| per_pair.iter().map(|p| p[m]).collect())
            .collect();
        eprintln!("two-stage: {} done", source.name);
        cells.push((source.name.clone(), by_method));
    }
    Ok(TwoStageReport {
        config: config.clone(),
        ranker: ranker.name.clone(),
        cells,
        seconds: start.elapsed().as_secs_f64(),
    })
}

impl TwoStageReport {
    /// The Markdown page.
    pub fn markdown(&self, command: &str, machine: &str) -> Result<String> {
        let mut out = String::new();
        writeln!(
            out,
            "# Two-stage EPDMS with EC, and the frame-to-frame warm start\n"
        )?;
        writeln!(
            out,
            "Generated by `{command}`; do not edit by hand.\n\n\
             On {} {:?} scene pairs of the navhard-like split (each scene and its previous \
             frame 0.5 s earlier, `Benchmark::scene_pair`), the imitation planner \
             ({IMITATION_PROPOSALS} proposals, τ_base picked by the {}) plans on both frames and \
             each method below plans both. **Two-stage EPDMS**: the current frame's EPDMS with its \
             real EC, NAVSIM v2's extended comfort between the two frames' simulated plans \
             (`two_frame_comfort`); **single stage**: the same frame with EC = 1, as \
             docs/results/ablation.md scores it. The warm-started rows feed the previous frame's \
             TOAD result, shifted onto the current frame (`Problem::shift_previous` from the ego's \
             pose now), into the current frame's search (`ToadConfig::warm_start`); the previous \
             frame itself is searched without one. Figures ×100, ± their standard error; Δ are \
             paired on the same pairs (▲/▼: more than one s.e. from 0); ms: the current frame's \
             search (one thread per pair, two pairs at a time). TOAD's paper defaults \
             (K = 5, M = 64, E = 8) throughout.\n",
            self.config.scenes, self.config.subset, self.ranker
        )?;
        for (reward, by_method) in &self.cells {
            writeln!(out, "## Reward: {reward}\n")?;
            writeln!(
                out,
                "| method | two-stage EPDMS | Δ vs vanilla | Δ vs TOAD | EC | C | single-stage EPDMS | ms / frame |"
            )?;
            writeln!(out, "|---|---|---|---|---|---|---|---|")?;
            let column = |m: usize, f: fn(&PairResult) -> f64| -> Vec<f64> {
                by_method[m].iter().map(f).collect()
            };
            let two = |r: &PairResult| r.two_stage;
            for (m, &method) in METHODS.iter().enumerate() {
                let (mean, se) = mean_se(&column(m, two));
                let paired = |against: usize| {
                    let d: Vec<f64> = by_method[m]
                        .iter()
                        .zip(&by_method[against])
                        .map(|(a, b)| a.two_stage - b.two_stage)
                        .collect();
                    let (dm, ds) = mean_se(&d);
                    format!("{:+.2} ± {:.2}{}", 100.0 * dm, 100.0 * ds, mark(dm, ds))
                };
                let vs_vanilla = if m == 0 { "–".into() } else { paired(0) };
                let vs_toad = if m <= 1 { "–".into() } else { paired(1) };
                let (ec, _) = mean_se(&column(m, |r| r.ec));
                let (c, _) = mean_se(&column(m, |r| r.comfort));
                let (single, single_se) = mean_se(&column(m, |r| r.single_stage));
                let (ms, _) = mean_se(&column(m, |r| r.millis));
                writeln!(
                    out,
                    "| {} | {:.2} ± {:.2} | {vs_vanilla} | {vs_toad} | {:.1} | {:.1} | {:.2} ± {:.2} | {} |",
                    method_label(method),
                    100.0 * mean,
                    100.0 * se,
                    100.0 * ec,
                    100.0 * c,
                    100.0 * single,
                    100.0 * single_se,
                    if method.is_none() {
                        "–".to_string()
                    } else {
                        format!("{ms:.1}")
                    },
                )?;
            }
            writeln!(out)?;
            for m in 2..METHODS.len() {
                let same = by_method[m]
                    .iter()
                    .zip(&by_method[1])
                    .all(|(a, b)| a.two_stage.to_bits() == b.two_stage.to_bits());
                if same {
                    writeln!(
                        out,
                        "\"{}\" gives TOAD's result on every pair, consistent with σ0 held at \
                         the floor ε with and without u_prev (β·std of these proposals is below \
                         ε).\n",
                        method_label(METHODS[m])
                    )?;
                }
            }
        }
        writeln!(
            out,
            "Machine: {machine}. Wall time of the whole run: {:.0} s.",
            self.seconds
        )?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(two_stage: f64, ec: f64) -> PairResult {
        PairResult {
            two_stage,
            single_stage: two_stage + 0.1,
            ec,
            comfort: 1.0,
            millis: 2.0,
        }
    }

    #[test]
    fn the_page_pairs_each_method_with_vanilla_and_toad_and_says_when_a_row_is_toads() {
        // Two pairs; TOAD +0.2 and +0.4 over vanilla (mean +0.3, s.e. 0.1); the spread row is
        // TOAD's on both pairs; μ0 +0.1 over TOAD on both (s.e. 0).
        let vanilla = vec![pair(0.5, 1.0), pair(0.6, 0.0)];
        let toad = vec![pair(0.7, 1.0), pair(1.0, 1.0)];
        let mean = vec![pair(0.8, 0.0), pair(1.1, 0.0)];
        let report = TwoStageReport {
            config: TwoStageConfig {
                scenes: 2,
                subset: Subset::Val,
            },
            ranker: "a ranker".into(),
            cells: vec![(
                "a reward".into(),
                vec![vanilla, toad.clone(), toad, mean.clone(), mean],
            )],
            seconds: 1.0,
        };
        let page = report.markdown("cmd", "a machine").unwrap();
        assert!(page.contains("Generated by `cmd`") && page.contains("Machine: a machine."));
        assert!(
            page.contains("| + TOAD | 85.00 ± 15.00 | +30.00 ± 10.00 ▲ | – | 100.0 | 100.0 | 95.00 ± 15.00 | 2.0 |"),
            "{page}"
        );
        assert!(
            page.contains("| + TOAD, warm start as μ0 | 95.00 ± 15.00 | +40.00 ± 10.00 ▲ | +10.00 ± 0.00 ▲ | 0.0 |"),
            "{page}"
        );
        assert!(page.contains("\"+ TOAD, warm start in σ0's spread\" gives TOAD's result"));
        assert!(!page.contains("\"+ TOAD, warm start as μ0\" gives"));
    }

    #[test]
    fn the_ego_now_in_the_previous_frame_inverts_the_history_pose() {
        // A pair from the generator: the previous frame's origin, seen from now, is the
        // history pose 0.5 s ago; composing it with its inverse gives the identity.
        let (_, current) = Benchmark::subset(Split::Navhard, Subset::Val, 1)
            .scene_pair(0)
            .unwrap();
        let current = SceneEval::new(current).unwrap();
        let then = current.ego.history[HISTORY_STEPS - 1 - 5].pose;
        let now = ego_now_in_previous(&current);
        // `now` mapped into the current frame by `then` is the origin.
        let (sin, cos) = then.heading.sin_cos();
        let x = then.x + cos * now.x - sin * now.y;
        let y = then.y + sin * now.x + cos * now.y;
        assert!(x.abs() < 1e-9 && y.abs() < 1e-9, "{x} {y}");
        assert!((then.heading + now.heading).abs() < 1e-12);
        // The ego moved forward in those 0.5 s.
        assert!(now.x >= 0.0, "{now:?}");
    }
}
