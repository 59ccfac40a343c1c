//! The figures of the M, K and E table (paper Fig. 3), from the per-scene records alone:
//!
//! - `ablation_sweeps.{svg,png}`: one panel per swept knob (M with E = max(1, M/8), K, E), the
//!   row's mean metric ×100 against the knob's value (log scale) with ± one standard error,
//!   vanilla as a dashed line;
//! - `ablation_cost.{svg,png}`: every TOAD row's mean metric against its mean ms / frame (log
//!   scale), both with ± one standard error, coloured by sweep, vanilla as a dashed line.
//!
//! Drawn and written with [`crate::plot`]'s helpers (an SVG always, a PNG when the font loads).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::records::SceneRecord;
use super::stats::mean_stderr;
use crate::plot::{Drawing, PlotFiles, drawing, text_style, write_drawing};
use crate::reward_quality::FONT;

/// The title of the table the figures are drawn from.
pub const SWEEP_TABLE: &str = "M, K and E (Fig. 3)";
/// File stem of the sweeps figure (next to the page).
pub const SWEEPS_STEM: &str = "ablation_sweeps";
/// File stem of the cost figure (next to the page).
pub const COST_STEM: &str = "ablation_cost";

/// The knob a row of the table sweeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Knob {
    M,
    K,
    E,
}

impl Knob {
    const ALL: [Knob; 3] = [Knob::M, Knob::K, Knob::E];

    /// The panel's title and x axis.
    fn describe(self) -> (&'static str, &'static str) {
        match self {
            Knob::M => ("M (samples), E = max(1, M/8)", "M (log scale)"),
            Knob::K => ("K (iterations)", "K (log scale)"),
            Knob::E => ("E (elites), M = 64", "E (log scale)"),
        }
    }

    fn colour(self) -> RGBColor {
        match self {
            Knob::M => RGBColor(20, 70, 160),
            Knob::K => RGBColor(190, 50, 30),
            Knob::E => RGBColor(10, 120, 60),
        }
    }
}

/// A row's variant as (knob, value): "M = 8, E = 1" → (M, 8), "K = 5" → (K, 5). None for
/// vanilla or anything else.
fn parse_variant(variant: &str) -> Option<(Knob, f64)> {
    let first = variant.split(',').next()?;
    let (name, value) = first.split_once('=')?;
    let knob = match name.trim() {
        "M" => Knob::M,
        "K" => Knob::K,
        "E" => Knob::E,
        _ => return None,
    };
    let value: f64 = value.trim().parse().ok()?;
    (value.is_finite() && value > 0.0).then_some((knob, value))
}

/// One row of the table, summarised: (mean, s.e.) of the metric ×100 and of ms / frame.
#[derive(Debug, Clone, PartialEq)]
struct RowPoint {
    variant: String,
    /// The knob and its value (none for vanilla).
    knob: Option<(Knob, f64)>,
    score: (f64, f64),
    millis: (f64, f64),
}

/// The table's rows (its first planner's table when several share the title).
#[derive(Debug, Clone, PartialEq, Default)]
struct SweepData {
    vanilla: Option<RowPoint>,
    rows: Vec<RowPoint>,
}

impl SweepData {
    fn from_records(records: &[SceneRecord]) -> Self {
        let Some(table_no) = records
            .iter()
            .filter(|r| r.table == SWEEP_TABLE)
            .map(|r| r.table_no)
            .min()
        else {
            return Self::default();
        };
        let mut rows: BTreeMap<usize, Vec<&SceneRecord>> = BTreeMap::new();
        for r in records.iter().filter(|r| r.table_no == table_no) {
            rows.entry(r.row_no).or_default().push(r);
        }
        let mut data = Self::default();
        for rs in rows.values() {
            let Some(first) = rs.first() else { continue };
            let scores: Vec<f64> = rs.iter().map(|r| 100.0 * r.score).collect();
            let millis: Vec<f64> = rs.iter().map(|r| r.millis).collect();
            let point = RowPoint {
                variant: first.variant.clone(),
                knob: parse_variant(&first.variant),
                score: mean_stderr(&scores),
                millis: mean_stderr(&millis),
            };
            if !(point.score.0.is_finite() && point.score.1.is_finite()) {
                continue;
            }
            if first.variant == "vanilla" {
                data.vanilla = Some(point);
            } else if point.knob.is_some() {
                data.rows.push(point);
            }
        }
        data
    }

    fn of(&self, knob: Knob) -> impl Iterator<Item = (f64, &RowPoint)> {
        self.rows
            .iter()
            .filter_map(move |p| p.knob.filter(|k| k.0 == knob).map(|k| (k.1, p)))
    }

    /// The rows the cost figure can place (a positive, finite mean time).
    fn timed(&self) -> impl Iterator<Item = &RowPoint> {
        self.rows
            .iter()
            .filter(|p| p.millis.0.is_finite() && p.millis.0 > 0.0 && p.millis.1.is_finite())
    }

    /// The y range covering every point with its bar and vanilla, padded.
    fn y_range(&self) -> (f64, f64) {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in self.rows.iter().chain(&self.vanilla) {
            lo = lo.min(p.score.0 - p.score.1);
            hi = hi.max(p.score.0 + p.score.1);
        }
        if !(lo.is_finite() && hi.is_finite()) {
            return (0.0, 100.0);
        }
        let pad = 0.08 * (hi - lo).max(1.0);
        (lo - pad, hi + pad)
    }
}

/// The x range (log₂ of the positive values), padded.
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v.log2());
        hi = hi.max(v.log2());
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 4.0);
    }
    (lo - 0.5, hi + 0.5)
}

/// A tick at log₂ position `x`: its value at whole powers of two, nothing between.
fn power_of_two(x: &f64) -> String {
    if (x - x.round()).abs() > 1e-6 {
        return String::new();
    }
    let v = x.round().exp2();
    if v >= 1.0 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

/// The files [`ablation_figures`] wrote (none where there was nothing to draw).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AblationFigures {
    /// `ablation_sweeps.{svg,png}`.
    pub sweeps: Option<PlotFiles>,
    /// `ablation_cost.{svg,png}`.
    pub cost: Option<PlotFiles>,
    /// `cem_evolution.{svg,png}` (drawn by searching again, [`super::cem_evolution`]).
    pub evolution: Option<PlotFiles>,
    /// What drawing the figures noticed (a rerun that did not reproduce its record).
    pub notes: Vec<String>,
}

impl AblationFigures {
    /// The Markdown image links (relative to the page, which is in the figures' directory),
    /// one paragraph per written figure; empty when none was written.
    pub fn markdown(&self) -> String {
        links([
            (&self.sweeps, "metric against M, K and E"),
            (&self.cost, "metric against ms / frame"),
        ])
    }

    /// The CEM-evolution figure's link with a line on what it shows; empty when not drawn.
    pub fn evolution_markdown(&self) -> String {
        if self.evolution.is_none() {
            return String::new();
        }
        format!(
            "TOAD's search on three scenes of this table (the two largest gains and the largest \
             loss), searched again with the table's planner, reward and seed: the proposals, \
             then per iteration the samples, the elites and where the mean moved, and τ*.\n\n{}",
            links([(&self.evolution, "the CEM's evolution on three scenes")])
        )
    }

    /// Why a PNG is missing, per figure written without one, and the figures' notes.
    pub fn warnings(&self) -> Vec<&str> {
        [&self.sweeps, &self.cost, &self.evolution]
            .into_iter()
            .flatten()
            .filter_map(|f| f.warning.as_deref())
            .chain(self.notes.iter().map(String::as_str))
            .collect()
    }
}

/// Markdown image links (relative to the page), one paragraph per written figure.
fn links<const N: usize>(figures: [(&Option<PlotFiles>, &str); N]) -> String {
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let mut out = String::new();
    for (files, alt) in figures {
        let Some(files) = files else { continue };
        let svg = name(&files.svg);
        match &files.png {
            Some(png) => out.push_str(&format!("![{alt}]({}) ([SVG]({svg}))\n\n", name(png))),
            None => out.push_str(&format!("![{alt}]({svg})\n\n")),
        }
    }
    out
}

/// Writes the M/K/E figures of `records` into `dir` (the page's directory): the sweeps figure
/// when the table has swept rows, the cost figure when they have a wall time. No records of
/// the table → no figure, no error.
pub fn ablation_figures(records: &[SceneRecord], dir: &Path) -> Result<AblationFigures> {
    figures_with_font(records, dir, Path::new(FONT))
}

/// [`ablation_figures`] with the PNG's font file.
pub(crate) fn figures_with_font(
    records: &[SceneRecord],
    dir: &Path,
    font: &Path,
) -> Result<AblationFigures> {
    let data = SweepData::from_records(records);
    let mut figures = AblationFigures::default();
    if data.rows.is_empty() {
        return Ok(figures);
    }
    std::fs::create_dir_all(dir)?;
    figures.sweeps = Some(write_drawing(&Sweeps(&data), &dir.join(SWEEPS_STEM), font)?);
    if data.timed().next().is_some() {
        figures.cost = Some(write_drawing(&Cost(&data), &dir.join(COST_STEM), font)?);
    }
    Ok(figures)
}

/// The dashed vanilla line and its label across a chart's x range.
fn vanilla_line<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    vanilla: Option<&RowPoint>,
    (x0, x1): (f64, f64),
) -> Result<()> {
    let Some(v) = vanilla else { return Ok(()) };
    let grey = RGBColor(90, 90, 90);
    chart
        .draw_series(DashedLineSeries::new(
            [(x0, v.score.0), (x1, v.score.0)],
            8,
            5,
            grey.stroke_width(2),
        ))
        .map_err(drawing)?;
    chart
        .draw_series([Text::new(
            format!("vanilla {:.1}", v.score.0),
            (x0 + 0.05, v.score.0),
            text_style(13)
                .color(&grey)
                .pos(Pos::new(HPos::Left, VPos::Bottom)),
        )])
        .map_err(drawing)?;
    Ok(())
}

/// A point with its vertical bar (and horizontal one when `x_se` is given), as a circle.
fn point<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    (value, x_se): (f64, Option<f64>),
    (y, y_se): (f64, f64),
    c: RGBColor,
) -> Result<()> {
    let x = value.log2();
    chart
        .draw_series([ErrorBar::new_vertical(
            x,
            y - y_se,
            y,
            y + y_se,
            c.stroke_width(1),
            8,
        )])
        .map_err(drawing)?;
    if let Some(se) = x_se.filter(|se| *se > 0.0) {
        // Clipped at a positive left end (the axis is logarithmic).
        let lo = (value - se).max(value * 0.01).log2();
        chart
            .draw_series([ErrorBar::new_horizontal(
                y,
                lo,
                x,
                (value + se).log2(),
                c.stroke_width(1),
                8,
            )])
            .map_err(drawing)?;
    }
    chart
        .draw_series([Circle::new((x, y), 5, c.filled())])
        .map_err(drawing)?;
    Ok(())
}

/// The three sweep panels.
struct Sweeps<'a>(&'a SweepData);

impl Drawing for Sweeps<'_> {
    fn size(&self) -> (u32, u32) {
        (1500, 520)
    }

    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let data = self.0;
        root.fill(&WHITE).map_err(drawing)?;
        root.draw(&Text::new(
            format!("{SWEEP_TABLE}: mean metric ×100 (bars: ± 1 standard error)"),
            (20, 12),
            text_style(22),
        ))
        .map_err(drawing)?;
        let body = root.margin(44, 10, 10, 10);
        let knobs: Vec<Knob> = Knob::ALL
            .into_iter()
            .filter(|k| data.of(*k).next().is_some())
            .collect();
        let (y0, y1) = data.y_range();
        for (knob, area) in knobs.iter().zip(body.split_evenly((1, knobs.len().max(1)))) {
            let (title, x_desc) = knob.describe();
            area.draw(&Text::new(title, (70, 0), text_style(16)))
                .map_err(drawing)?;
            let area = area.margin(24, 0, 0, 10);
            let (x0, x1) = log_range(data.of(*knob).map(|(x, _)| x));
            let mut chart = ChartBuilder::on(&area)
                .x_label_area_size(48)
                .y_label_area_size(64)
                .margin_right(14)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(drawing)?;
            chart
                .configure_mesh()
                .x_desc(x_desc)
                .y_desc("metric ×100")
                .label_style(text_style(13))
                .axis_desc_style(text_style(14))
                .x_labels(((x1 - x0).ceil() as usize + 1).max(2))
                .x_label_formatter(&power_of_two)
                .y_label_formatter(&|y| format!("{y:.1}"))
                .light_line_style(WHITE)
                .draw()
                .map_err(drawing)?;
            vanilla_line(&mut chart, data.vanilla.as_ref(), (x0, x1))?;
            let c = knob.colour();
            let mut points: Vec<(f64, &RowPoint)> = data.of(*knob).collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|(x, p)| (x.log2(), p.score.0)),
                    c.stroke_width(2),
                ))
                .map_err(drawing)?;
            for (x, p) in points {
                point(&mut chart, (x, None), p.score, c)?;
            }
        }
        Ok(())
    }
}

/// Metric against wall time, one point per TOAD row.
struct Cost<'a>(&'a SweepData);

impl Drawing for Cost<'_> {
    fn size(&self) -> (u32, u32) {
        (1100, 700)
    }

    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let data = self.0;
        root.fill(&WHITE).map_err(drawing)?;
        root.draw(&Text::new(
            format!("{SWEEP_TABLE}: mean metric ×100 against ms / frame (bars: ± 1 s.e.)"),
            (20, 12),
            text_style(20),
        ))
        .map_err(drawing)?;
        let body = root.margin(44, 10, 10, 10);
        let (x0, x1) = log_range(data.timed().map(|p| p.millis.0 + p.millis.1));
        let (y0, y1) = data.y_range();
        let mut chart = ChartBuilder::on(&body)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .margin_right(20)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(drawing)?;
        chart
            .configure_mesh()
            .x_desc("ms / frame (log scale)")
            .y_desc("metric ×100")
            .label_style(text_style(13))
            .axis_desc_style(text_style(14))
            .x_labels(((x1 - x0).ceil() as usize + 1).max(2))
            .x_label_formatter(&power_of_two)
            .y_label_formatter(&|y| format!("{y:.1}"))
            .light_line_style(WHITE)
            .draw()
            .map_err(drawing)?;
        vanilla_line(&mut chart, data.vanilla.as_ref(), (x0, x1))?;
        for p in data.timed() {
            let c = p.knob.map_or(BLACK, |k| k.0.colour());
            point(&mut chart, (p.millis.0, Some(p.millis.1)), p.score, c)?;
            chart
                .draw_series([Text::new(
                    p.variant.clone(),
                    (p.millis.0.log2() + 0.04, p.score.0),
                    text_style(12)
                        .color(&c)
                        .pos(Pos::new(HPos::Left, VPos::Bottom)),
                )])
                .map_err(drawing)?;
        }
        // The legend: a square per sweep (not a circle: the points are the only circles).
        let mut row = 60;
        for knob in Knob::ALL {
            if data.of(knob).next().is_none() {
                continue;
            }
            let c = knob.colour();
            body.draw(&Rectangle::new([(90, row - 5), (100, row + 5)], c.filled()))
                .map_err(drawing)?;
            body.draw(&Text::new(
                knob.describe().0,
                (108, row),
                text_style(14).pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(drawing)?;
            row += 22;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_parse_to_their_knob() {
        assert_eq!(parse_variant("M = 8, E = 1"), Some((Knob::M, 8.0)));
        assert_eq!(parse_variant("K = 5"), Some((Knob::K, 5.0)));
        assert_eq!(parse_variant("E = 32"), Some((Knob::E, 32.0)));
        assert_eq!(parse_variant("vanilla"), None);
        assert_eq!(parse_variant("K = x"), None);
        assert_eq!(parse_variant("K = 0"), None);
        assert_eq!(parse_variant("β = 0.5"), None);
    }

    #[test]
    fn no_records_no_figures() {
        let dir = std::env::temp_dir().join(format!("toad-ablate-nofig-{}", std::process::id()));
        let figures = ablation_figures(&[], &dir).unwrap();
        assert_eq!(figures, AblationFigures::default());
        assert_eq!(figures.markdown(), "");
        assert!(!dir.join("ablation_sweeps.svg").exists());
    }
}
