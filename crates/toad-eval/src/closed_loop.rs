//! The closed-loop table (`cargo xtask closed-loop`, docs/results/closed_loop.md), like the
//! paper's Tab. 4 on HUGSIM: each base planner drives toad-sim's episodes with and without
//! TOAD, and with TOAD warm-started from the previous frame, scored by HUGSIM's NC, DAC, TTC,
//! COM, route completion and HD-Score (`toad_sim::closed_loop`), per family and overall.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use rayon::prelude::*;
use toad::{Problem, Trajectory, WarmStart};
use toad_sim::closed_loop::{Driver, EpisodeEnd, EpisodeRun, FrameInput, run_episode};
use toad_sim::export::render_episode_svg;
use toad_sim::planners::imitation_proposals;
use toad_sim::{Episode, Episodes, Family, ImitationFlaws, Proposals, SimError, Split, Subset};

use crate::ablate::{IMITATION_PROPOSALS, PLANNER_SEED};
use crate::reward_quality::{
    DynSceneScorer, PerThread, RewardSource, imitation_with, mark, mean_se, search_frame,
};

/// What one run measures.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopConfig {
    /// Episodes per split (episode i has family `Family::ALL[i % 9]`).
    pub episodes: usize,
    /// Duration of each episode (s).
    pub seconds: f64,
    /// Which fixed subset the episodes extend.
    pub subset: Subset,
}

impl Default for ClosedLoopConfig {
    fn default() -> Self {
        Self {
            episodes: 27,
            seconds: 20.0,
            subset: Subset::Test,
        }
    }
}

/// The two base planners.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Base {
    /// 16 imitation proposals, τ_base picked by the ranker.
    Imitation,
    /// One imitation proposal.
    Single,
}

impl Base {
    fn label(self) -> &'static str {
        match self {
            Base::Imitation => "imitation",
            Base::Single => "single",
        }
    }
}

/// A row's method: vanilla, or TOAD with reward `reward` (an index into the run's rewards) and
/// a warm start.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Method {
    reward: Option<usize>,
    warm_start: WarmStart,
}

/// The warm start the table measures besides TOAD's default (off): the previous frame's
/// result as μ0, the best mode of docs/results/two_stage.md on validation pairs.
const WARM_START: WarmStart = WarmStart::Mean;

/// A base planner, optionally refined by TOAD, as a closed-loop driver.
struct EvalDriver<'a> {
    base: Base,
    ranker: &'a mut DynSceneScorer,
    reward: Option<&'a mut DynSceneScorer>,
    warm_start: WarmStart,
    millis: Vec<f64>,
}

fn sim_err(e: anyhow::Error) -> SimError {
    SimError::InvalidArgument(format!("{e:#}"))
}

impl Driver for EvalDriver<'_> {
    fn name(&self) -> String {
        self.base.label().into()
    }

    fn drive(&mut self, input: &FrameInput) -> Result<Trajectory, SimError> {
        let scene = input.scene;
        let Proposals { trajectories, base } = match self.base {
            Base::Imitation => imitation_with(&mut *self.ranker, scene).map_err(sim_err)?,
            Base::Single => Proposals {
                trajectories: imitation_proposals(
                    scene,
                    1,
                    &ImitationFlaws::default(),
                    PLANNER_SEED,
                ),
                base: 0,
            },
        };
        let Some(reward) = self.reward.as_deref_mut() else {
            return Ok(trajectories[base].clone());
        };
        let shifted = match input.previous {
            Some((previous, ego_now)) if self.warm_start != WarmStart::Off => Some(
                Problem::shift_previous(previous, ego_now, 1)
                    .map_err(|e| SimError::InvalidArgument(format!("warm start: {e}")))?,
            ),
            _ => None,
        };
        let (trajectory, millis) = search_frame(
            reward,
            scene,
            &trajectories,
            base,
            self.warm_start,
            shifted.as_ref(),
        )
        .map_err(sim_err)?;
        self.millis.push(millis);
        Ok(trajectory)
    }
}

/// One episode's result for one row.
#[derive(Debug, Clone, Copy, PartialEq)]
struct EpisodeResult {
    family: Family,
    hd_score: f64,
    score: f64,
    rc: f64,
    nc: f64,
    dac: f64,
    ttc: f64,
    com: f64,
    ec: f64,
    collided: bool,
    off_road: bool,
    /// Mean search time per frame (ms; 0 for vanilla).
    millis: f64,
}

impl EpisodeResult {
    fn of(episode: &Episode, run: &EpisodeRun, millis: &[f64]) -> Self {
        let m = &run.metrics;
        EpisodeResult {
            family: episode.family,
            hd_score: m.hd_score(),
            score: m.score(),
            rc: m.rc,
            nc: m.nc(),
            dac: m.dac(),
            ttc: m.ttc(),
            com: m.com(),
            ec: m.ec.unwrap_or(1.0),
            collided: matches!(run.end, EpisodeEnd::Collision { .. }),
            off_road: matches!(run.end, EpisodeEnd::OffRoad { .. }),
            millis: if millis.is_empty() {
                0.0
            } else {
                millis.iter().sum::<f64>() / millis.len() as f64
            },
        }
    }
}

/// One table row: a base planner, a method and one result per episode.
type Row = (Base, Method, Vec<EpisodeResult>);

/// Everything one run measured, ready to print.
pub struct ClosedLoopReport {
    config: ClosedLoopConfig,
    ranker: String,
    rewards: Vec<String>,
    /// Per split: its rows.
    splits: Vec<(Split, Vec<Row>)>,
    seconds: f64,
}

fn rows(rewards: usize) -> Vec<(Base, Method)> {
    let mut out = Vec::new();
    for base in [Base::Imitation, Base::Single] {
        out.push((
            base,
            Method {
                reward: None,
                warm_start: WarmStart::Off,
            },
        ));
        for r in 0..rewards {
            for warm_start in [WarmStart::Off, WARM_START] {
                out.push((
                    base,
                    Method {
                        reward: Some(r),
                        warm_start,
                    },
                ));
            }
        }
    }
    out
}

/// Runs every row on the episodes of both splits; `replays`, when given, receives a replay
/// picture (SVG) of the first TOAD row's run and its vanilla counterpart on a few episodes.
pub fn measure(
    config: &ClosedLoopConfig,
    ranker: RewardSource,
    rewards: Vec<RewardSource>,
    replays: Option<&Path>,
) -> Result<ClosedLoopReport> {
    if config.episodes < 2 {
        bail!("the closed loop needs at least 2 episodes per split for a standard error");
    }
    let start = Instant::now();
    let mut splits = Vec::new();
    let table_rows = rows(rewards.len());
    for split in [Split::Navtest, Split::Navhard] {
        let set = Episodes::subset(split, config.subset, config.episodes, config.seconds);
        let episodes = (0..config.episodes)
            .into_par_iter()
            .map(|i| set.episode(i).map_err(anyhow::Error::from))
            .collect::<Result<Vec<_>>>()?;
        let rankers = PerThread::new();
        let searchers: Vec<PerThread> = rewards.iter().map(|_| PerThread::new()).collect();
        let mut by_row = Vec::new();
        for &(base, method) in &table_rows {
            let runs = episodes
                .par_iter()
                .map(|episode| -> Result<(EpisodeResult, Option<EpisodeRun>)> {
                    rankers.with(
                        || ranker.make(split),
                        |r| {
                            let mut run_with = |reward: Option<&mut DynSceneScorer>| {
                                let mut driver = EvalDriver {
                                    base,
                                    ranker: r,
                                    reward,
                                    warm_start: method.warm_start,
                                    millis: Vec::new(),
                                };
                                let run = run_episode(episode, &mut driver)?;
                                Ok((EpisodeResult::of(episode, &run, &driver.millis), Some(run)))
                            };
                            match method.reward {
                                None => run_with(None),
                                Some(k) => searchers[k]
                                    .with(|| rewards[k].make(split), |s| run_with(Some(s))),
                            }
                        },
                    )
                })
                .collect::<Result<Vec<_>>>()
                .with_context(|| format!("closed loop, {split:?}, {}", base.label()))?;
            if let Some(dir) = replays
                && base == Base::Imitation
                && method.warm_start == WarmStart::Off
                && method.reward.is_none_or(|r| r == 0)
            {
                let tag = if method.reward.is_some() {
                    "toad"
                } else {
                    "vanilla"
                };
                for (i, (_, run)) in runs.iter().enumerate().take(REPLAY_EPISODES) {
                    if let Some(run) = run {
                        let path = dir.join(replay_name(split, i, tag));
                        std::fs::write(&path, render_episode_svg(&episodes[i], run))
                            .with_context(|| format!("writing {}", path.display()))?;
                    }
                }
            }
            eprintln!(
                "closed loop: {split:?} {} {:?} done",
                base.label(),
                method.reward.map(|r| rewards[r].name.as_str())
            );
            by_row.push((base, method, runs.into_iter().map(|(r, _)| r).collect()));
        }
        splits.push((split, by_row));
    }
    Ok(ClosedLoopReport {
        config: config.clone(),
        ranker: ranker.name.clone(),
        rewards: rewards.iter().map(|r| r.name.clone()).collect(),
        splits,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Replay pictures are drawn for the first this many episodes of each split (one per family).
const REPLAY_EPISODES: usize = 9;

fn replay_name(split: Split, episode: usize, tag: &str) -> String {
    format!("closed_loop_{split:?}_{episode}_{tag}.svg").to_lowercase()
}

impl ClosedLoopReport {
    fn method_label(&self, method: Method) -> String {
        match (method.reward, method.warm_start) {
            (None, _) => "vanilla".into(),
            (Some(r), WarmStart::Off) => format!("+ TOAD ({})", self.rewards[r]),
            (Some(r), w) => format!("+ TOAD ({}), warm start {w:?}", self.rewards[r]),
        }
    }

    /// The Markdown page; `replays` names the directory (relative to the page) whose replay
    /// pictures it links, when they were drawn.
    pub fn markdown(&self, command: &str, machine: &str, replays: Option<&str>) -> Result<String> {
        let mut out = String::new();
        writeln!(
            out,
            "# Closed loop (HUGSIM-style), TOAD and the warm start\n"
        )?;
        writeln!(
            out,
            "Generated by `{command}`; do not edit by hand.\n\n\
             {} episodes of {:.0} s per split ({:?} subset: episode i extends the subset's scene \
             i, family i mod 9), driven in closed loop by toad-sim's runner \
             (`toad_sim::closed_loop::run_episode`): every 0.5 s the planner plans on the scene \
             the ego is in, TOAD optionally refines (paper defaults K = 5, M = 64, E = 8; \
             the warm-started rows feed the previous frame's plan, shifted by 0.5 s, in as μ0), the \
             ego executes 0.5 s of the plan through the LQR tracker and bicycle model at 10 Hz, \
             and the IDM-reactive agents answer. An episode ends at its duration, at an at-fault \
             collision or when the ego leaves the drivable area. Scores are HUGSIM's \
             (docs/benchmark.md): per key frame NC, DAC, TTC, COM and NC·DAC·(5·TTC + 2·COM)/7, \
             averaged over the episode's frames; Rc the route completion; HD-Score = mean frame \
             score × Rc. Where ours depart from HUGSIM's: no point clouds (DAC tests the \
             footprint's cells against the drivable polygons, NC has no background-points test), \
             COM computes the lateral acceleration (HUGSIM sets it to 0), and an episode ends on \
             an at-fault collision (NAVSIM's rules), not on any contact. EC is NAVSIM v2's \
             extended comfort between consecutive plans (not a HUGSIM term). The imitation planner ranks its {IMITATION_PROPOSALS} proposals with \
             the {}. Figures ×100 ± standard error over episodes; Δ is paired against the same \
             planner's vanilla row on the same episodes (▲/▼: more than one s.e. from 0); \
             \"ends\" counts collisions / off-road ends; ms: TOAD's search per frame (one thread \
             per episode, two at a time).\n",
            self.config.episodes, self.config.seconds, self.config.subset, self.ranker
        )?;
        for (split, rows) in &self.splits {
            writeln!(out, "## {split:?}-like split\n")?;
            writeln!(
                out,
                "| planner | method | HD-Score | Δ vs vanilla | Rc | frame score | NC | DAC | TTC | COM | EC | ends (coll. / off) | ms / frame |"
            )?;
            writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|---|")?;
            for (base, method, results) in rows {
                let col =
                    |f: fn(&EpisodeResult) -> f64| -> Vec<f64> { results.iter().map(f).collect() };
                let (hd, hd_se) = mean_se(&col(|r| r.hd_score));
                let vanilla = rows
                    .iter()
                    .find(|(b, m, _)| b == base && m.reward.is_none())
                    .map(|(_, _, v)| v);
                let delta = match (method.reward, vanilla) {
                    (Some(_), Some(v)) => {
                        let d: Vec<f64> = results
                            .iter()
                            .zip(v)
                            .map(|(a, b)| a.hd_score - b.hd_score)
                            .collect();
                        let (dm, ds) = mean_se(&d);
                        format!("{:+.1} ± {:.1}{}", 100.0 * dm, 100.0 * ds, mark(dm, ds))
                    }
                    _ => "–".into(),
                };
                let m = |f: fn(&EpisodeResult) -> f64| 100.0 * mean_se(&col(f)).0;
                let collided = results.iter().filter(|r| r.collided).count();
                let off = results.iter().filter(|r| r.off_road).count();
                let ms = if method.reward.is_some() {
                    format!("{:.1}", mean_se(&col(|r| r.millis)).0)
                } else {
                    "–".into()
                };
                writeln!(
                    out,
                    "| {} | {} | {:.1} ± {:.1} | {delta} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {collided} / {off} | {ms} |",
                    base.label(),
                    self.method_label(*method),
                    100.0 * hd,
                    100.0 * hd_se,
                    m(|r| r.rc),
                    m(|r| r.score),
                    m(|r| r.nc),
                    m(|r| r.dac),
                    m(|r| r.ttc),
                    m(|r| r.com),
                    m(|r| r.ec),
                )?;
            }
            writeln!(out, "\nHD-Score (×100) per family:\n")?;
            let families: Vec<Family> = Family::ALL
                .iter()
                .copied()
                .filter(|f| rows[0].2.iter().any(|r| r.family == *f))
                .collect();
            write!(out, "| planner | method |")?;
            for f in &families {
                write!(out, " {} |", f.name())?;
            }
            writeln!(out)?;
            writeln!(out, "|---|---|{}", "---|".repeat(families.len()))?;
            for (base, method, results) in rows {
                write!(out, "| {} | {} |", base.label(), self.method_label(*method))?;
                for f in &families {
                    let v: Vec<f64> = results
                        .iter()
                        .filter(|r| r.family == *f)
                        .map(|r| r.hd_score)
                        .collect();
                    write!(out, " {:.1} |", 100.0 * mean_se(&v).0)?;
                }
                writeln!(out)?;
            }
            writeln!(out)?;
            if let Some(dir) = replays {
                writeln!(
                    out,
                    "Replays (imitation planner, the first reward's TOAD and vanilla; plans \
                     blue → orange over time, the executed path black, red: where it failed):\n"
                )?;
                for i in 0..REPLAY_EPISODES.min(self.config.episodes) {
                    let family = Family::ALL[i % Family::ALL.len()].name();
                    writeln!(
                        out,
                        "- {family}: [TOAD]({dir}/{}) · [vanilla]({dir}/{})",
                        replay_name(*split, i, "toad"),
                        replay_name(*split, i, "vanilla")
                    )?;
                }
                writeln!(out)?;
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

    fn result(family: Family, hd_score: f64, collided: bool) -> EpisodeResult {
        EpisodeResult {
            family,
            hd_score,
            score: hd_score,
            rc: 1.0,
            nc: 1.0,
            dac: 1.0,
            ttc: 1.0,
            com: 1.0,
            ec: 0.5,
            collided,
            off_road: false,
            millis: 4.0,
        }
    }

    #[test]
    fn the_page_pairs_each_toad_row_with_its_planners_vanilla_row() {
        // Two episodes; TOAD +0.2 and +0.4 over vanilla (mean +0.3, s.e. 0.1).
        let vanilla = vec![
            result(Family::FreeRoad, 0.5, true),
            result(Family::LeadBraking, 0.2, false),
        ];
        let toad = vec![
            result(Family::FreeRoad, 0.7, false),
            result(Family::LeadBraking, 0.6, false),
        ];
        let off = Method {
            reward: None,
            warm_start: WarmStart::Off,
        };
        let searched = Method {
            reward: Some(0),
            warm_start: WarmStart::Off,
        };
        let report = ClosedLoopReport {
            config: ClosedLoopConfig {
                episodes: 2,
                seconds: 15.0,
                subset: Subset::Test,
            },
            ranker: "a ranker".into(),
            rewards: vec!["a reward".into()],
            splits: vec![(
                Split::Navtest,
                vec![
                    (Base::Imitation, off, vanilla),
                    (Base::Imitation, searched, toad),
                ],
            )],
            seconds: 3.0,
        };
        let page = report.markdown("cmd", "a machine", Some("pics")).unwrap();
        assert!(page.contains("Generated by `cmd`") && page.contains("Machine: a machine."));
        assert!(
            page.contains("| imitation | vanilla | 35.0 ± 15.0 | – | 100.0 | 35.0 |"),
            "{page}"
        );
        assert!(
            page.contains("| imitation | + TOAD (a reward) | 65.0 ± 5.0 | +30.0 ± 10.0 ▲ |"),
            "{page}"
        );
        // Ends: one collision in the vanilla row, none with TOAD; the search's time.
        assert!(page.contains("| 50.0 | 1 / 0 | – |"), "{page}");
        assert!(page.contains("| 50.0 | 0 / 0 | 4.0 |"), "{page}");
        // Per family, the two episodes' families only.
        assert!(
            page.contains("| planner | method | free_road | lead_braking |\n"),
            "{page}"
        );
        assert!(
            page.contains("| imitation | + TOAD (a reward) | 70.0 | 60.0 |"),
            "{page}"
        );
        assert!(page.contains("[TOAD](pics/closed_loop_navtest_0_toad.svg)"));
    }
}
