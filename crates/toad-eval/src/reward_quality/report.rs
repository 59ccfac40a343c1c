//! Rendering a run: the curves read off the points, the figure (SVG and PNG), the Markdown
//! section and page with their tables and readings, and [`run`], which measures and writes them.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use toad_sim::Split;

use super::{PlannerKind, Point, QualityConfig, RewardClass, RewardQuality, RewardSource, measure};
use crate::ablate::{IMITATION_PROPOSALS, PLANNER_SEED, metric_name, metric_of};
use crate::plot::{Figure, Marker, Panel, PlotFiles, Series, Tag};
use crate::synthetic::{ErrorKind, HEADING_LENGTH, SMOOTH_FEATURES, SMOOTH_LENGTH};

/// The curve of one error kind on one split, in σ order: (σ, ρ, gain, s.e.) per point.
pub(super) fn curve(
    rq: &RewardQuality,
    split: Split,
    kind: ErrorKind,
    planner: PlannerKind,
) -> Vec<[f64; 4]> {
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
pub(super) fn gain_at(curve: &[[f64; 4]], rho: f64) -> Option<f64> {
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
pub(super) fn rho_where_gain_falls_to(curve: &[[f64; 4]], fraction: f64) -> Option<f64> {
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
                    .filter(|p| p.class.is_labelled())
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
             search, below 1); **ρ with the perceived world**: the same, against the exact metric \
             with the agents the observation shows moved at constant velocity (the perceived \
             world, below), and \
             **perceived world's ρ**: that metric's own ρ with the truth on the same samples, the \
             ranking the observation determines there; **distinct scores**: the mean per-scene share of distinct values among \
             the reward's scores of those samples (a step-like reward, such as the exact metric \
             with its 0/1 terms, scores many alike); **gain**: mean paired difference TOAD result − τ_base of the true \
             metric ×100, ± its standard error. The error fields are seeded with {} and are the \
             same at every σ.\n",
            c.scenes, c.subset, c.toad.iterations, c.toad.samples, c.toad.elites, c.seed
        )?;
        writeln!(
            out,
            "The **perceived world** (the two ρ columns, and the rows \"perceived agents at …\" \
             where the run has them) is an oracle of what the observation allows: the exact \
             metric, computed on the scene with its agents replaced by the perceived ones (the \
             boxes the learned scorers see, noise and misses included, perceived with the \
             planners' seed) moving by a simple motion model, and replayed whatever the ego does. \
             Its only error is the agents' prediction, so its ρ estimates the ranking a scorer \
             that reads only the observation can reach with that model (a network may learn \
             better priors; it also reads the metric's own rules and the expert, so it is a \
             reference, not a scorer). See `toad_eval::predicted`.\n"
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
                "| reward | error | σ | ρ (imitation) | ρ with the perceived world | perceived world's ρ | error s.d. | distinct scores | τ_base (imitation) | gain (imitation) | changed | ρ (single) | τ_base (single) | gain (single) | ms / frame |"
            )?;
            writeln!(
                out,
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
            )?;
            for p in points {
                let (kind, sigma) = match p.class {
                    RewardClass::Synthetic { kind, sigma } => (kind.label(), format!("{sigma}")),
                    RewardClass::Other => ("learned", "–".into()),
                    RewardClass::Predicted => ("perceived world", "–".into()),
                };
                let (im, si) = (
                    p.planner(PlannerKind::Imitation),
                    p.planner(PlannerKind::Single),
                );
                writeln!(
                    out,
                    "| {} | {kind} | {sigma} | {:.3} | {:.3} | {:.3} | {:.1} | {:.0} % | {:.1} | {:+.2} ± {:.2} | {:.0} % | {:.3} | {:.1} | {:+.2} ± {:.2} | {:.1} |",
                    p.name,
                    im.rho,
                    im.rho_world,
                    im.world_truth,
                    100.0 * im.error_sd,
                    100.0 * im.distinct,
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
                .filter(|p| p.split == split && p.class.is_labelled())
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
            self.world_reading(out, split)?;
            self.step_reading(out, split)?;
        }
        writeln!(out)?;
        Ok(())
    }

    /// Per learned reward (imitation planner): its ρ with the truth and with the perceived world
    /// on its own samples, against the ρ the perceived world itself reaches there.
    fn world_reading(&self, out: &mut String, split: Split) -> Result<()> {
        let metric = metric_name(metric_of(split).0);
        for p in self
            .points
            .iter()
            .filter(|p| p.split == split && p.class == RewardClass::Other)
        {
            let s = p.planner(PlannerKind::Imitation);
            let verdict = if s.world_truth > s.rho && s.rho_world < s.world_truth {
                "the observation determines more of the ranking than the scorer reads from it"
            } else {
                "the scorer reads about as much of the ranking as the observation determines"
            };
            writeln!(
                out,
                "- {metric}, {}: on its own search's samples it ranks at ρ {:.3} with the truth \
                 and {:.3} with the perceived world, which itself ranks them at {:.3}: {verdict}.",
                p.name, s.rho, s.rho_world, s.world_truth
            )?;
        }
        Ok(())
    }

    /// Readings about a step-like reward (imitation planner): whether a small smooth error
    /// gained more than the exact metric (whose samples mostly tie), and how the perceived
    /// world's ρ and gain compare with the learned scorers'.
    fn step_reading(&self, out: &mut String, split: Split) -> Result<()> {
        let metric = metric_name(metric_of(split).0);
        let smooth = curve(self, split, ErrorKind::Smooth, PlannerKind::Imitation);
        if let (Some(exact), Some(best)) = (
            smooth.first().filter(|p| p[0] == 0.0),
            smooth.iter().skip(1).max_by(|a, b| a[2].total_cmp(&b[2])),
        ) && best[2] > exact[2]
        {
            let exact_distinct = self
                .points
                .iter()
                .find(|p| {
                    p.split == split
                        && p.class
                            == RewardClass::Synthetic {
                                kind: ErrorKind::Smooth,
                                sigma: 0.0,
                            }
                })
                .map_or(f64::NAN, |p| p.planner(PlannerKind::Imitation).distinct);
            writeln!(
                out,
                "- {metric}: the smooth error's best gain, {:+.2} at σ = {} (ρ {:.3}), is above \
                 the exact metric's {:+.2}. The exact metric gives only {:.0} % of its own \
                 search's samples distinct scores, so the elites are largely ties and their mean \
                 has little to follow; a small smooth error orders them.",
                100.0 * best[2],
                best[0],
                best[1],
                100.0 * exact[2],
                100.0 * exact_distinct
            )?;
        }
        let learned: Vec<&Point> = self
            .points
            .iter()
            .filter(|p| p.split == split && p.class == RewardClass::Other)
            .collect();
        let best_learned = learned.iter().max_by(|a, b| {
            let (a, b) = (
                a.planner(PlannerKind::Imitation),
                b.planner(PlannerKind::Imitation),
            );
            a.gain.total_cmp(&b.gain)
        });
        for p in self
            .points
            .iter()
            .filter(|p| p.split == split && p.class == RewardClass::Predicted)
        {
            let Some(q) = best_learned else { continue };
            let (s, t) = (
                p.planner(PlannerKind::Imitation),
                q.planner(PlannerKind::Imitation),
            );
            let verdict = if s.rho > t.rho && s.gain < t.gain {
                "a higher ρ on own-search samples did not give a higher gain"
            } else if s.rho > t.rho {
                "the higher ρ came with the higher gain"
            } else {
                "the learned scorer ranks at least as well"
            };
            writeln!(
                out,
                "- {metric}: {} ranks at ρ {:.3} and gains {:+.2} ± {:.2} ({:.0} % distinct \
                 scores); {} (the learned reward with the largest gain) ranks at {:.3} and gains \
                 {:+.2} ± {:.2}: {verdict}.",
                p.name,
                s.rho,
                100.0 * s.gain,
                100.0 * s.gain_se,
                100.0 * s.distinct,
                q.name,
                t.rho,
                100.0 * t.gain,
                100.0 * t.gain_se
            )?;
        }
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
pub(super) fn relative(from: &Path, target: &Path) -> String {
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
