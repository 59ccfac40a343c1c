//! The CEM-evolution figure (like the paper's visualisation): for a few scenes of the
//! navhard-like imitation table, TOAD's search redrawn iteration by iteration over the map and
//! the agents.
//!
//! One row per scene, one column per stage: the planner's proposals and τ_base, then each CEM
//! iteration's M samples (light), its E elites (dark) and where the refit moved the mean μ, and
//! in the last column the returned τ*. The scenes are chosen from the run's records (the two
//! largest paired gains of TOAD over vanilla and the largest loss, so the figure shows where
//! the search goes wrong too) and searched again with the same planner, reward, configuration
//! and seed as the table ([`toad::Optimizer::optimize_traced`] returns the same outcome as the
//! table's call); a rerun whose true metric differs from the record's is reported as a
//! warning rather than drawn as if it were the table's.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use toad::{Choice, Optimizer, Scorer, SearchTrace, ToadConfig, Trajectory};
use toad_sim::geometry::{OrientedBox, Vec2};
use toad_sim::scene::AgentClass;
use toad_sim::{Benchmark, Planner, SceneEval, Split, Subset};

use super::records::SceneRecord;
use super::{GAIN, TOAD_ROW, imitation_planner, metric_of};
use crate::PLANNER_SEED;
use crate::ablate::frame_problem;
use crate::learned::{Learned, ScorerPool};
use crate::plot::{Drawing, PlotFiles, drawing, text_style, write_drawing};
use crate::reward_quality::FONT;

/// File stem of the figure (next to the page).
pub const EVOLUTION_STEM: &str = "cem_evolution";
/// Scenes in the figure.
const SCENES: usize = 3;
/// One panel's size in pixels, and the heights of the figure's title and of a row's caption.
const PANEL: (u32, u32) = (270, 210);
const TITLE: u32 = 40;
const CAPTION: u32 = 24;

/// A scene the figure shows: where it is in the records and what the table measured there.
#[derive(Debug, Clone, PartialEq)]
pub struct Pick {
    /// The scene's index in its subset.
    pub scene_index: u64,
    /// The run's `--scenes` (to regenerate the same subset).
    pub scenes: u64,
    /// `Test` or `Val`.
    pub subset: String,
    /// The true metric of τ_base (vanilla) and of TOAD's result, from the records.
    pub vanilla: f64,
    pub toad: f64,
}

/// Whether `r` is of the table the figure's scenes come from (the navhard-like split's gain
/// table on the imitation planner).
pub(crate) fn is_drawn_from(r: &SceneRecord) -> bool {
    r.table == GAIN && r.planner == "imitation" && r.split == format!("{:?}", Split::Navhard)
}

/// The scenes of the navhard-like imitation table to draw: the two largest gains of the TOAD
/// row over vanilla and the largest loss (another gain when nothing was lost), ties to the
/// lower scene index. Empty without that table's vanilla and TOAD rows.
pub fn pick_scenes(records: &[SceneRecord]) -> Vec<Pick> {
    let table = |r: &&SceneRecord| is_drawn_from(r);
    let vanilla: BTreeMap<u64, &SceneRecord> = records
        .iter()
        .filter(table)
        .filter(|r| r.variant == "vanilla")
        .map(|r| (r.scene_index, r))
        .collect();
    let mut paired: Vec<Pick> = records
        .iter()
        .filter(table)
        .filter(|r| r.variant == TOAD_ROW)
        .filter_map(|r| {
            let v = vanilla.get(&r.scene_index)?;
            Some(Pick {
                scene_index: r.scene_index,
                scenes: r.scenes,
                subset: r.subset.clone(),
                vanilla: v.score,
                toad: r.score,
            })
        })
        .filter(|p| p.vanilla.is_finite() && p.toad.is_finite())
        .collect();
    // Largest gain first; equal gains by scene index.
    paired.sort_by(|a, b| {
        (b.toad - b.vanilla)
            .total_cmp(&(a.toad - a.vanilla))
            .then(a.scene_index.cmp(&b.scene_index))
    });
    let mut picks: Vec<Pick> = paired.iter().take(SCENES - 1).cloned().collect();
    let worst = paired
        .iter()
        .rev()
        .find(|p| p.toad < p.vanilla && !picks.contains(p));
    match worst {
        Some(p) => picks.push(p.clone()),
        None => picks.extend(paired.get(SCENES - 1).cloned()),
    }
    picks
}

/// One searched scene, ready to draw.
struct Searched {
    caption: String,
    scene: SceneEval,
    proposals: Vec<Trajectory>,
    base: Trajectory,
    trace: SearchTrace,
    result: Trajectory,
    choice: Choice,
}

/// Searches the picked scenes again and writes `cem_evolution.{svg,png}` into `dir`; with the
/// warnings of reruns that did not reproduce the table. None when the records hold no
/// navhard-like imitation table.
pub fn cem_evolution(
    root: &Path,
    records: &[SceneRecord],
    dir: &Path,
) -> Result<(Option<PlotFiles>, Vec<String>)> {
    cem_evolution_with_font(root, records, dir, Path::new(FONT))
}

pub(crate) fn cem_evolution_with_font(
    root: &Path,
    records: &[SceneRecord],
    dir: &Path,
    font: &Path,
) -> Result<(Option<PlotFiles>, Vec<String>)> {
    let picks = pick_scenes(records);
    if picks.is_empty() {
        return Ok((None, Vec::new()));
    }
    let split = Split::Navhard;
    let (metric, weights) = metric_of(split);
    let pool = ScorerPool::new(root, weights, PLANNER_SEED);
    let mut warnings = Vec::new();
    let mut searched = Vec::new();
    for pick in &picks {
        let subset = if pick.subset == "Val" {
            Subset::Val
        } else {
            Subset::Test
        };
        let benchmark = Benchmark::subset(split, subset, pick.scenes as usize);
        let scene = SceneEval::new(benchmark.scene(pick.scene_index as usize)?)?;
        let proposals = imitation_planner(&pool).plan(&scene)?;
        let problem = frame_problem(&scene, &proposals.trajectories, proposals.base);
        let (outcome, trace) = pool.with(Learned::Generalising, |scorer| -> Result<_> {
            let features = scorer.encode(&scene)?;
            Ok(Optimizer::new(ToadConfig::default())?
                .optimize_traced(scorer, &features, &problem)?)
        })??;
        let score = metric.of(&scene.score(&outcome.trajectory)?);
        if (score - pick.toad).abs() > 1e-9 {
            warnings.push(format!(
                "CEM-evolution figure: scene {} searched again scores {score:.4}, the table's \
                 record {:.4}; the figure shows the rerun",
                pick.scene_index, pick.toad
            ));
        }
        let choice = match outcome.choice {
            Choice::Mean => "τ* = τ_mean",
            _ => "τ* = τ_base",
        };
        searched.push(Searched {
            caption: format!(
                "{} scene {} ({:?}): {} {:.1} → {:.1}, {choice}",
                pick.subset,
                pick.scene_index,
                scene.family,
                super::metric_name(metric),
                100.0 * pick.vanilla,
                100.0 * score,
            ),
            base: proposals.base_trajectory().clone(),
            proposals: proposals.trajectories,
            scene,
            trace,
            result: outcome.trajectory,
            choice: outcome.choice,
        });
    }
    std::fs::create_dir_all(dir)?;
    let files = write_drawing(&Evolution(&searched), &dir.join(EVOLUTION_STEM), font)?;
    Ok((Some(files), warnings))
}

struct Evolution<'a>(&'a [Searched]);

impl Evolution<'_> {
    fn columns(&self) -> u32 {
        let k = self
            .0
            .iter()
            .map(|s| s.trace.iterations.len())
            .max()
            .unwrap_or(0);
        1 + k as u32
    }
}

const PROPOSAL: RGBColor = RGBColor(120, 120, 120);
const BASE: RGBColor = RGBColor(30, 80, 200);
const SAMPLE: RGBColor = RGBColor(240, 150, 60);
const ELITE: RGBColor = RGBColor(200, 80, 0);
const MEAN: RGBColor = RGBColor(200, 0, 40);
const RESULT: RGBColor = RGBColor(0, 140, 60);

impl Drawing for Evolution<'_> {
    fn size(&self) -> (u32, u32) {
        let rows = self.0.len() as u32;
        (
            self.columns() * PANEL.0,
            TITLE + rows * (CAPTION + PANEL.1) + 30,
        )
    }

    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        root.fill(&WHITE).map_err(drawing)?;
        root.draw(&Text::new(
            "TOAD's search, iteration by iteration (navhard-like, imitation planner, generalising \
             scorer, K = 5, M = 64, E = 8)",
            (12, 10),
            text_style(20),
        ))
        .map_err(drawing)?;
        let legend = "grey: proposals · blue: τ_base · orange: samples (dark: elites) · red: μ \
                      after the refit · green: τ* · boxes: agents at t = 0, outlines at 4 s";
        let (_, h) = self.size();
        root.draw(&Text::new(legend, (12, h as i32 - 24), text_style(15)))
            .map_err(drawing)?;
        let columns = self.columns();
        for (row, searched) in self.0.iter().enumerate() {
            let top = TITLE + row as u32 * (CAPTION + PANEL.1);
            root.draw(&Text::new(
                searched.caption.clone(),
                (12, top as i32 + 4),
                text_style(16),
            ))
            .map_err(drawing)?;
            let view = View::around(searched);
            for column in 0..columns {
                let x = column * PANEL.0;
                let y = top + CAPTION;
                let panel = root.clone().shrink((x, y), PANEL);
                draw_panel(&panel, searched, &view, column as usize)?;
            }
        }
        Ok(())
    }
}

/// The part of the world a row's panels show: every proposal, mean and elite, and τ*, with a
/// margin, widened to the panels' aspect ratio (metres per pixel the same on both axes).
struct View {
    x: (f64, f64),
    y: (f64, f64),
}

impl View {
    fn around(s: &Searched) -> Self {
        let elites = s.trace.iterations.iter().flat_map(|it| {
            it.elites
                .iter()
                .map(|&i| &it.samples[i])
                .chain(std::iter::once(&it.mean))
        });
        let points = s
            .proposals
            .iter()
            .chain([&s.base, &s.result])
            .chain(elites)
            .flat_map(|t| t.poses().iter().map(|p| (p.x, p.y)))
            .chain([(0.0, 0.0)])
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (x, y) in points {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        let margin = 8.0;
        let (mut x0, mut x1, mut y0, mut y1) = (x0 - margin, x1 + margin, y0 - margin, y1 + margin);
        let aspect = f64::from(PANEL.0) / f64::from(PANEL.1);
        let (w, h) = (x1 - x0, y1 - y0);
        if w / h < aspect {
            let grow = (h * aspect - w) / 2.0;
            x0 -= grow;
            x1 += grow;
        } else {
            let grow = (w / aspect - h) / 2.0;
            y0 -= grow;
            y1 += grow;
        }
        Self {
            x: (x0, x1),
            y: (y0, y1),
        }
    }

    /// The visible runs of a polyline: each segment clipped to the view (Liang–Barsky).
    fn clip_path(&self, points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
        let mut current: Vec<(f64, f64)> = Vec::new();
        for pair in points.windows(2) {
            match self.clip_segment(pair[0], pair[1]) {
                Some((a, b)) => {
                    if current.last() != Some(&a) {
                        if current.len() > 1 {
                            runs.push(std::mem::take(&mut current));
                        }
                        current = vec![a];
                    }
                    current.push(b);
                }
                None => {
                    if current.len() > 1 {
                        runs.push(std::mem::take(&mut current));
                    }
                    current.clear();
                }
            }
        }
        if current.len() > 1 {
            runs.push(current);
        }
        runs
    }

    fn clip_segment(&self, a: (f64, f64), b: (f64, f64)) -> Option<((f64, f64), (f64, f64))> {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        for (p, q) in [
            (-dx, a.0 - self.x.0),
            (dx, self.x.1 - a.0),
            (-dy, a.1 - self.y.0),
            (dy, self.y.1 - a.1),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
        // Unclipped ends stay exact, so consecutive segments join into one run.
        let at = |t: f64| match t {
            0.0 => a,
            1.0 => b,
            t => (a.0 + t * dx, a.1 + t * dy),
        };
        (t0 <= t1).then(|| (at(t0), at(t1)))
    }

    /// A polygon clipped to the view (Sutherland–Hodgman; the view is convex).
    fn clip_polygon(&self, points: &[(f64, f64)]) -> Vec<(f64, f64)> {
        type Inside = fn(&View, (f64, f64)) -> bool;
        type Cross = fn(&View, (f64, f64), (f64, f64)) -> (f64, f64);
        let edges: [(Inside, Cross); 4] = [
            (|v, p| p.0 >= v.x.0, |v, a, b| at_x(v.x.0, a, b)),
            (|v, p| p.0 <= v.x.1, |v, a, b| at_x(v.x.1, a, b)),
            (|v, p| p.1 >= v.y.0, |v, a, b| at_y(v.y.0, a, b)),
            (|v, p| p.1 <= v.y.1, |v, a, b| at_y(v.y.1, a, b)),
        ];
        let mut out: Vec<(f64, f64)> = points.to_vec();
        for (inside, cross) in edges {
            let input = std::mem::take(&mut out);
            for (i, &current) in input.iter().enumerate() {
                let previous = input[(i + input.len() - 1) % input.len()];
                match (inside(self, current), inside(self, previous)) {
                    (true, true) => out.push(current),
                    (true, false) => {
                        out.push(cross(self, previous, current));
                        out.push(current);
                    }
                    (false, true) => out.push(cross(self, previous, current)),
                    (false, false) => {}
                }
            }
        }
        out
    }
}

/// The point of segment a–b at abscissa `x` (or, below, ordinate `y`).
fn at_x(x: f64, a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    let t = (x - a.0) / (b.0 - a.0);
    (x, a.1 + t * (b.1 - a.1))
}

fn at_y(y: f64, a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    let t = (y - a.1) / (b.1 - a.1);
    (a.0 + t * (b.0 - a.0), y)
}

/// A trajectory as drawn: from the ego's rear axle at the origin through its poses.
fn path(t: &Trajectory) -> Vec<(f64, f64)> {
    std::iter::once((0.0, 0.0))
        .chain(t.poses().iter().map(|p| (p.x, p.y)))
        .collect()
}

fn corners(b: &OrientedBox) -> Vec<(f64, f64)> {
    b.corners().iter().map(|c| (c.x, c.y)).collect()
}

/// One panel: the map, the agents and the ego, then the stage's trajectories. Column 0 shows
/// the proposals; column k the k-th iteration (the last one also τ*).
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &Searched,
    view: &View,
    column: usize,
) -> Result<()> {
    let title = if column == 0 {
        "proposals, τ_base".to_string()
    } else {
        format!("iteration {column}")
    };
    // The title as a plain text element (a chart caption would measure it with a font).
    area.draw(&Text::new(title, (6, 2), text_style(14)))
        .map_err(drawing)?;
    let mut chart = ChartBuilder::on(&area.margin(18, 3, 3, 3))
        .build_cartesian_2d(view.x.0..view.x.1, view.y.0..view.y.1)
        .map_err(drawing)?;
    chart
        .plotting_area()
        .fill(&RGBColor(244, 241, 232))
        .map_err(drawing)?;
    let polygon = |points: &[(f64, f64)], style: ShapeStyle| {
        let clipped = view.clip_polygon(points);
        (clipped.len() >= 3).then(|| Polygon::new(clipped, style))
    };
    let lines = |points: &[(f64, f64)], style: ShapeStyle| {
        view.clip_path(points)
            .into_iter()
            .map(move |run| PathElement::new(run, style))
    };
    let v2 = |p: &[Vec2]| p.iter().map(|v| (v.x, v.y)).collect::<Vec<_>>();

    // The map: drivable areas, their outline, lane centrelines.
    let road = RGBColor(207, 207, 214).filled();
    let areas: Vec<_> = s
        .scene
        .map
        .areas
        .iter()
        .filter_map(|a| polygon(&v2(a.polygon.vertices()), road))
        .collect();
    chart.draw_series(areas).map_err(drawing)?;
    let outline = RGBColor(74, 74, 87).stroke_width(1);
    for run in s.scene.drivable_boundary() {
        chart
            .draw_series(lines(&v2(run), outline))
            .map_err(drawing)?;
    }
    let centre = RGBColor(250, 250, 250).stroke_width(1);
    for lane in &s.scene.map.lanes {
        chart
            .draw_series(lines(&v2(lane.centerline.points()), centre))
            .map_err(drawing)?;
    }
    // The agents at t = 0 (filled) and at 4 s (outline), the ego.
    for agent in &s.scene.agents {
        let colour = match agent.class {
            AgentClass::Vehicle => RGBColor(216, 100, 58),
            AgentClass::Cyclist => RGBColor(176, 58, 216),
            AgentClass::Pedestrian => RGBColor(216, 178, 58),
            AgentClass::Static => RGBColor(85, 85, 85),
        };
        let at = |t: usize| {
            let st = agent.states[t.min(agent.states.len().saturating_sub(1))];
            OrientedBox::new(Vec2::new(st.x, st.y), st.heading, agent.length, agent.width)
        };
        if agent.states.is_empty() {
            continue;
        }
        let later = corners(&at(40));
        let mut closed = later.clone();
        closed.push(later[0]);
        chart
            .draw_series(lines(&closed, colour.stroke_width(1)))
            .map_err(drawing)?;
        chart
            .draw_series(polygon(&corners(&at(0)), colour.filled()))
            .map_err(drawing)?;
    }
    let vehicle = s.scene.vehicle;
    let ego = OrientedBox::new(
        Vec2::new(vehicle.rear_axle_to_center(), 0.0),
        0.0,
        vehicle.length(),
        vehicle.width,
    );
    chart
        .draw_series(polygon(&corners(&ego), RGBColor(42, 157, 92).filled()))
        .map_err(drawing)?;

    // The stage's trajectories: τ_base under the search's, over the proposals.
    let base = |chart: &mut ChartContext<'_, DB, _>| -> Result<()> {
        chart
            .draw_series(lines(&path(&s.base), BASE.stroke_width(2)))
            .map_err(drawing)?;
        Ok(())
    };
    if column == 0 {
        for p in &s.proposals {
            chart
                .draw_series(lines(&path(p), PROPOSAL.stroke_width(1)))
                .map_err(drawing)?;
        }
        base(&mut chart)?;
    } else if let Some(it) = s.trace.iterations.get(column - 1) {
        base(&mut chart)?;
        let light = SAMPLE.mix(0.35).stroke_width(1);
        for sample in &it.samples {
            chart
                .draw_series(lines(&path(sample), light))
                .map_err(drawing)?;
        }
        for &e in &it.elites {
            chart
                .draw_series(lines(&path(&it.samples[e]), ELITE.stroke_width(1)))
                .map_err(drawing)?;
        }
        chart
            .draw_series(lines(&path(&it.mean), MEAN.stroke_width(2)))
            .map_err(drawing)?;
    }
    if column == s.trace.iterations.len() && column > 0 {
        let width = if s.choice == Choice::Mean { 3 } else { 2 };
        chart
            .draw_series(lines(&path(&s.result), RESULT.stroke_width(width)))
            .map_err(drawing)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use toad::{FnScorer, Pose, Problem};
    use toad_sim::{ImitationFlaws, planners::imitation_proposals};

    fn record(variant: &str, scene: u64, score: f64) -> SceneRecord {
        SceneRecord {
            table_no: 0,
            table: GAIN.into(),
            split: "Navhard".into(),
            metric: "EPDMS".into(),
            planner: "imitation".into(),
            row_no: usize::from(variant != "vanilla"),
            variant: variant.into(),
            subset: "Test".into(),
            scene_index: scene,
            scenes: 6,
            scene_seed: scene,
            family: "CutIn".into(),
            score,
            nc: 1.0,
            dac: 1.0,
            ttc: 1.0,
            ep: 1.0,
            c: 1.0,
            mean_score: None,
            base_score: None,
            choice: "mean".into(),
            proposal: None,
            changed: true,
            millis: 1.0,
        }
    }

    #[test]
    fn the_figure_shows_the_two_largest_gains_and_the_largest_loss() {
        // Gains per scene: +0.1, +0.4, −0.2, +0.4, −0.5, 0.
        let gains = [0.1, 0.4, -0.2, 0.4, -0.5, 0.0];
        let mut records = Vec::new();
        for (k, g) in gains.iter().enumerate() {
            records.push(record("vanilla", k as u64, 0.5));
            records.push(record(TOAD_ROW, k as u64, 0.5 + g));
            // Another row and another split's table are not looked at.
            records.push(record("+ smoothing (BM)", k as u64, 0.0));
            records.push(SceneRecord {
                split: "Navtest".into(),
                ..record(TOAD_ROW, k as u64, 1.0)
            });
        }
        let picks: Vec<u64> = pick_scenes(&records)
            .iter()
            .map(|p| p.scene_index)
            .collect();
        // The tie between scenes 1 and 3 goes to the lower index.
        assert_eq!(picks, [1, 3, 4]);

        // Nothing lost: the third largest gain instead.
        let no_loss: Vec<SceneRecord> = records
            .iter()
            .filter(|r| r.scene_index != 2 && r.scene_index != 4)
            .cloned()
            .collect();
        let picks: Vec<u64> = pick_scenes(&no_loss)
            .iter()
            .map(|p| p.scene_index)
            .collect();
        assert_eq!(picks, [1, 3, 0]);

        // No such table: no figure.
        let other: Vec<SceneRecord> = records
            .iter()
            .filter(|r| r.split == "Navtest")
            .cloned()
            .collect();
        assert!(pick_scenes(&other).is_empty());
    }

    #[test]
    fn clipping_keeps_what_is_inside_the_view() {
        let view = View {
            x: (0.0, 10.0),
            y: (0.0, 5.0),
        };
        // A segment crossing the view is cut at its edges; one outside disappears.
        let runs = view.clip_path(&[(-5.0, 2.5), (15.0, 2.5), (15.0, 20.0)]);
        assert_eq!(runs, vec![vec![(0.0, 2.5), (10.0, 2.5)]]);
        assert!(view.clip_path(&[(-5.0, -1.0), (20.0, -1.0)]).is_empty());
        // Leaving and re-entering gives two runs.
        let runs = view.clip_path(&[(1.0, 1.0), (1.0, 9.0), (2.0, 9.0), (2.0, 1.0)]);
        assert_eq!(
            runs,
            vec![vec![(1.0, 1.0), (1.0, 5.0)], vec![(2.0, 5.0), (2.0, 1.0)]]
        );
        // A square over the view's corner keeps the overlap: area 2 × 2.
        let clipped = view.clip_polygon(&[(-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0)]);
        let area = clipped
            .iter()
            .zip(clipped.iter().cycle().skip(1))
            .map(|(a, b)| a.0 * b.1 - b.0 * a.1)
            .sum::<f64>()
            / 2.0;
        assert!((area.abs() - 4.0).abs() < 1e-12, "area {area}");
        assert!(
            view.clip_polygon(&[(20.0, 20.0), (30.0, 20.0), (30.0, 30.0)])
                .is_empty()
        );
    }

    /// The SVG's paths in `colour` (plotters writes `stroke="#RRGGBB"`).
    fn paths_in(svg: &str, colour: RGBColor) -> usize {
        let hex = format!(
            "stroke=\"#{:02X}{:02X}{:02X}\"",
            colour.0, colour.1, colour.2
        );
        svg.lines()
            .filter(|l| l.starts_with("<polyline") && l.contains(&hex))
            .count()
    }

    #[test]
    fn every_iteration_is_drawn_with_its_elites_and_mean() {
        let scene = SceneEval::new(
            Benchmark::subset(Split::Navhard, Subset::Val, 2)
                .scene(1)
                .unwrap(),
        )
        .unwrap();
        let proposals = imitation_proposals(&scene, 6, &ImitationFlaws::default(), 3);
        // A reward that wants the end 1 m left of where the first proposal ends.
        let goal = proposals[0].poses()[7];
        let mut scorer = FnScorer::new(move |p: &[Pose]| {
            -(p[7].x - goal.x).powi(2) - (p[7].y - goal.y - 1.0).powi(2)
        });
        scorer.encode(&()).unwrap();
        let ego = &scene.ego;
        let problem = Problem::new(&proposals, 0, ego.speed.max(0.0));
        let config = ToadConfig::default();
        let (outcome, trace) = Optimizer::new(config.clone())
            .unwrap()
            .optimize_traced(&mut scorer, &(), &problem)
            .unwrap();
        let searched = Searched {
            caption: "a caption to find".into(),
            base: proposals[0].clone(),
            proposals,
            scene,
            trace,
            result: outcome.trajectory,
            choice: outcome.choice,
        };
        let dir = std::env::temp_dir().join(format!("toad-evolution-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = write_drawing(
            &Evolution(std::slice::from_ref(&searched)),
            &dir.join(EVOLUTION_STEM),
            Path::new("/no/such/font.ttf"),
        )
        .unwrap();
        let svg = std::fs::read_to_string(&files.svg).unwrap();
        assert!(svg.contains("a caption to find"));
        for k in 1..=config.iterations {
            assert!(
                svg.contains(&format!("iteration {k}")),
                "no panel for iteration {k}"
            );
        }
        // The elites, the means and τ* lie inside the view, so each is one path.
        assert_eq!(paths_in(&svg, ELITE), config.iterations * config.elites);
        assert_eq!(paths_in(&svg, MEAN), config.iterations);
        assert_eq!(paths_in(&svg, RESULT), 1);
        // τ_base in every panel, the proposals in the first.
        assert_eq!(paths_in(&svg, BASE), config.iterations + 1);
        assert_eq!(paths_in(&svg, PROPOSAL), searched.proposals.len());
        assert!(files.png.is_none() && files.warning.is_some());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
