//! `cargo xtask ablate`: the paper's tables on the synthetic benchmark (toad-sim).
//!
//! - "What drives the gain" (paper Tab. 2): vanilla, smoothing, re-scoring and TOAD on top of an
//!   on-the-fly imitation planner, a fixed-vocabulary planner and a single-trajectory planner,
//!   scored by EPDMS on the navhard-like split and by PDMS on the navtest-like one.
//! - Component ablation (paper Tab. 3) and the M / K / E grid (paper Fig. 3), on the imitation
//!   planner and the navhard-like split.
//!
//! The reward TOAD searches is the benchmark's oracle with seeded per-trajectory noise, standing in
//! for a learned scorer until the trained ones exist; the same scorer serves every planner, as in
//! the paper. Results are written to docs/results/ablation.md and printed.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use rayon::prelude::*;
use toad::{
    Choice, Control, Init, Inverse, Mode, Objective, Optimizer, Problem, Scorer, SearchSpace,
    ToadConfig,
};
use toad_sim::{
    Benchmark, ImitationFlaws, ImitationPlanner, MetricKind, OracleScorer, Planner, Proposals,
    Scene, SingleTrajectoryPlanner, Split, Vocabulary, VocabularyPlanner,
};

/// Noise of the oracle standing in for a learned scorer (metric units, i.e. score points / 100).
const SCORER_NOISE: f64 = 0.05;
/// Seed of that noise.
const SCORER_SEED: u64 = 7;
/// Trajectories in the fixed vocabulary.
const VOCABULARY: usize = 4096;
/// Proposals of the on-the-fly planner.
const IMITATION_PROPOSALS: usize = 16;

/// One row of a table: a name and the configuration it runs (`None`: the planner's τ_base).
pub struct Variant {
    name: String,
    config: Option<ToadConfig>,
}

fn row(name: &str, config: ToadConfig) -> Variant {
    Variant {
        name: name.to_string(),
        config: Some(config),
    }
}

fn vanilla() -> Variant {
    Variant {
        name: "vanilla".into(),
        config: None,
    }
}

/// Tab. 2's rows for a planner whose TOAD setting is `toad`.
fn gain_rows(toad: &ToadConfig) -> Vec<Variant> {
    let smoothed = ToadConfig {
        inverse: Inverse::Smoothed { jerk_weight: 1.0 },
        ..toad.clone()
    };
    vec![
        vanilla(),
        row(
            "+ smoothing (BM)",
            ToadConfig {
                mode: Mode::Smoothing,
                ..toad.clone()
            },
        ),
        row(
            "+ re-scoring",
            ToadConfig {
                mode: Mode::Rescoring,
                ..toad.clone()
            },
        ),
        row("+ TOAD", toad.clone()),
        row(
            "+ smoothing, smoothed BM⁻¹ (ρ = 1)",
            ToadConfig {
                mode: Mode::Smoothing,
                ..smoothed.clone()
            },
        ),
        row("+ TOAD, smoothed BM⁻¹ (ρ = 1)", smoothed),
    ]
}

/// Tab. 3's rows.
fn component_rows() -> Vec<Variant> {
    let base = ToadConfig::default();
    let objective = base.objective;
    vec![
        vanilla(),
        row(
            "normal init.",
            ToadConfig {
                init: Init::Normal { std: 1.0 },
                ..base.clone()
            },
        ),
        row(
            "traj. space",
            ToadConfig {
                space: SearchSpace::POSES,
                ..base.clone()
            },
        ),
        row(
            "w/o scorer reward",
            ToadConfig {
                objective: Objective {
                    use_scorer: false,
                    ..objective
                },
                ..base.clone()
            },
        ),
        row(
            "w/o comfort reward",
            ToadConfig {
                objective: Objective {
                    use_comfort: false,
                    ..objective
                },
                ..base.clone()
            },
        ),
        row(
            "w/o anchor reward",
            ToadConfig {
                objective: Objective {
                    use_anchor: false,
                    ..objective
                },
                ..base.clone()
            },
        ),
        row("TOAD", base),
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
        ));
    }
    for k in [1, 2, 5, 10, 20] {
        rows.push(row(
            &format!("K = {k}"),
            ToadConfig {
                iterations: k,
                ..base.clone()
            },
        ));
    }
    for e in [1, 2, 4, 8, 16, 32] {
        rows.push(row(
            &format!("E = {e}"),
            ToadConfig {
                elites: e,
                ..base.clone()
            },
        ));
    }
    rows
}

/// Scenes of a split with one planner's proposals for each.
struct Frames {
    split: Split,
    metric: MetricKind,
    planner: String,
    scenes: Vec<Scene>,
    proposals: Vec<Proposals>,
}

fn metric_of(split: Split) -> MetricKind {
    match split {
        Split::Navtest => MetricKind::Pdms,
        Split::Navhard => MetricKind::Epdms,
    }
}

fn metric_name(metric: MetricKind) -> &'static str {
    match metric {
        MetricKind::Pdms => "PDMS",
        MetricKind::Epdms => "EPDMS",
    }
}

fn plan_all<P, F>(split: Split, scenes: &[Scene], make: F) -> Result<Frames>
where
    P: Planner,
    F: Fn(usize) -> P + Sync,
{
    let metric = metric_of(split);
    let name = make(0).name().to_string();
    let proposals = scenes
        .par_iter()
        .enumerate()
        .map(|(i, scene)| make(i).plan(scene))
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

/// The planners' own ranker: the noisy oracle (the learned scorers arrive with issue 5).
fn ranker(metric: MetricKind, seed: u64) -> Box<OracleScorer> {
    Box::new(OracleScorer::noisy(metric, SCORER_NOISE, seed))
}

struct RowResult {
    mean: f64,
    stderr: f64,
    changed: f64,
    micros: f64,
}

/// Runs one variant over all frames (in parallel) and scores the result with the true metric.
fn evaluate(frames: &Frames, variant: &Variant) -> Result<RowResult> {
    let per_frame = frames
        .scenes
        .par_iter()
        .zip(&frames.proposals)
        .map(|(scene, proposals)| -> Result<(f64, bool, f64)> {
            let Some(config) = &variant.config else {
                let m = scene.score(proposals.base_trajectory())?;
                return Ok((frames.metric.of(&m), false, 0.0));
            };
            let mut optimizer = Optimizer::new(config.clone())?;
            let mut scorer = OracleScorer::noisy(frames.metric, SCORER_NOISE, SCORER_SEED);
            let features: Arc<Scene> = scorer.encode(scene)?;
            let ego = &scene.ego;
            // The model drives forward only; the generator's speeds are ≥ 0 already.
            let problem = Problem::new(&proposals.trajectories, proposals.base, ego.speed.max(0.0))
                .with_last_control(Control::new(ego.accel, ego.yaw_rate));
            let start = Instant::now();
            let outcome = optimizer.optimize(&mut scorer, &features, &problem)?;
            let micros = start.elapsed().as_secs_f64() * 1e6;
            let m = scene.score(&outcome.trajectory)?;
            Ok((frames.metric.of(&m), outcome.choice != Choice::Base, micros))
        })
        .collect::<Result<Vec<_>>>()?;
    let n = per_frame.len() as f64;
    let mean = per_frame.iter().map(|r| r.0).sum::<f64>() / n;
    let var = per_frame.iter().map(|r| (r.0 - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    Ok(RowResult {
        mean,
        stderr: (var / n).sqrt(),
        changed: per_frame.iter().filter(|r| r.1).count() as f64 / n,
        micros: per_frame.iter().map(|r| r.2).sum::<f64>() / n,
    })
}

fn table(out: &mut String, title: &str, frames: &Frames, variants: &[Variant]) -> Result<()> {
    let metric = metric_name(frames.metric);
    writeln!(out, "### {title}\n")?;
    writeln!(
        out,
        "Planner: {}, split: {:?}-like, {} scenes.\n",
        frames.planner,
        frames.split,
        frames.scenes.len()
    )?;
    writeln!(
        out,
        "| variant | {metric} (×100) | ± s.e. | vs vanilla | frames changed | µs / frame |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|")?;
    let mut vanilla_mean = None;
    for v in variants {
        let r = evaluate(frames, v)?;
        let base = *vanilla_mean.get_or_insert(r.mean);
        let rel = if base > 0.0 {
            100.0 * (r.mean - base) / base
        } else {
            f64::NAN
        };
        writeln!(
            out,
            "| {} | {:.1} | {:.1} | {:+.1} % | {:.0} % | {:.0} |",
            v.name,
            100.0 * r.mean,
            100.0 * r.stderr,
            rel,
            100.0 * r.changed,
            r.micros
        )?;
        eprintln!("  {title} / {}: {:.2}", v.name, 100.0 * r.mean);
    }
    writeln!(out)?;
    Ok(())
}

/// Runs every table on `scenes` scenes per split and writes docs/results/ablation.md.
pub fn ablate(root: &Path, scenes: usize, seed: u64) -> Result<()> {
    let start = Instant::now();
    let mut out = String::new();
    writeln!(out, "# Ablations on the synthetic benchmark\n")?;
    writeln!(
        out,
        "Generated by `cargo xtask ablate --scenes {scenes} --seed {seed}`; do not edit by hand.\n\n\
         The reward TOAD searches is toad-sim's oracle (the true metric of the simulated trajectory) \
         plus seeded Gaussian noise of σ = {SCORER_NOISE} per trajectory, a stand-in for a learned \
         scorer; the planners rank their own proposals with an oracle of the same noise and another \
         seed. TOAD runs with the paper's defaults (K = 5, M = 64, E = 8, β = 0.5, λa = 0.5, \
         λc = 0.05) and K = 100 for the fixed-vocabulary planner; the \
         \"smoothed BM⁻¹\" rows map proposals to controls by least squares with a jerk penalty \
         (toad::Inverse::Smoothed) instead of the exact inverse. Means over scenes of the true \
         metric, ×100, with their standard error.\n"
    )?;
    let vocabulary = Arc::new(Vocabulary::cluster(VOCABULARY, 10, seed)?);
    for split in [Split::Navhard, Split::Navtest] {
        let metric = metric_of(split);
        let scenes = Benchmark::new(split, scenes, seed).generate_all()?;
        let flaws = ImitationFlaws::default();
        let imitation = plan_all(split, &scenes, |i| ImitationPlanner {
            proposals: IMITATION_PROPOSALS,
            flaws,
            ranker: ranker(metric, 1000 + i as u64),
            seed: seed ^ 0x1111,
        })?;
        let vocab = plan_all(split, &scenes, |i| VocabularyPlanner {
            vocabulary: Arc::clone(&vocabulary),
            ranker: ranker(metric, 2000 + i as u64),
        })?;
        let single = plan_all(split, &scenes, |_| SingleTrajectoryPlanner {
            flaws,
            seed: seed ^ 0x2222,
        })?;
        writeln!(out, "## {}: {:?}-like split\n", metric_name(metric), split)?;
        table(
            &mut out,
            "What drives the gain (Tab. 2)",
            &imitation,
            &gain_rows(&ToadConfig::default()),
        )?;
        table(
            &mut out,
            "What drives the gain (Tab. 2)",
            &vocab,
            &gain_rows(&ToadConfig::fixed_vocabulary()),
        )?;
        table(
            &mut out,
            "What drives the gain (Tab. 2)",
            &single,
            &gain_rows(&ToadConfig::default()),
        )?;
        if split == Split::Navhard {
            table(
                &mut out,
                "Component ablation (Tab. 3)",
                &imitation,
                &component_rows(),
            )?;
            table(&mut out, "M, K and E (Fig. 3)", &imitation, &grid_rows())?;
        }
    }
    writeln!(
        out,
        "Machine: {}. Wall time of the whole run: {:.0} s.",
        crate::bench_latency::machine_description(),
        start.elapsed().as_secs_f64()
    )?;
    let dir = root.join("docs/results");
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join("ablation.md"), &out)?;
    print!("{out}");
    Ok(())
}
