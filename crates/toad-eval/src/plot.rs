//! The reward-quality figure (and the helpers the ablation's figures share) with plotters: an SVG always, a PNG when DejaVu Sans can be loaded.
//!
//! Text is placed without measuring it (titles, the legend and the point labels are plain text
//! elements; tick labels fall back to no measurement), so the SVG needs no font file: its viewer
//! renders the text. The PNG rasterises glyphs and needs the font, loaded at run time; without
//! it the PNG is skipped with a warning.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};
use toad_sim::Split;

use crate::synthetic::ErrorKind;

/// The font family the figure's text uses (registered from the font file for the PNG).
pub(crate) const FAMILY: &str = "sans-serif";
/// Figure size in pixels.
const SIZE: (u32, u32) = (1500, 620);
/// Width of the legend column.
const LEGEND_WIDTH: u32 = 300;

/// Which curve a series is (its colour and marker).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tag {
    /// The error kind.
    pub kind: ErrorKind,
    /// The split.
    pub split: Split,
}

/// One curve: (x, y, standard error of y) per point, in drawing order.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The legend entry.
    pub label: String,
    /// Colour and marker.
    pub tag: Tag,
    /// The points.
    pub points: Vec<(f64, f64, f64)>,
}

/// A labelled point (a learned scorer).
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Its label on the plot.
    pub label: String,
    /// Its split (the colour).
    pub split: Split,
    /// (x, y, standard error of y).
    pub point: (f64, f64, f64),
}

/// One panel: curves and labelled points on shared axes.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// The panel's title.
    pub title: String,
    /// The curves.
    pub series: Vec<Series>,
    /// The labelled points.
    pub markers: Vec<Marker>,
}

/// The figure: panels side by side with one legend.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// The title.
    pub title: String,
    /// The x axis (shared).
    pub x_label: String,
    /// The y axis (shared).
    pub y_label: String,
    /// The panels, left to right.
    pub panels: Vec<Panel>,
}

/// The files [`write()`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotFiles {
    /// The SVG.
    pub svg: PathBuf,
    /// The PNG (None when the font could not be loaded).
    pub png: Option<PathBuf>,
    /// Why the PNG is missing.
    pub warning: Option<String>,
}

fn colour(tag: Tag) -> RGBColor {
    match (tag.split, tag.kind) {
        (Split::Navtest, ErrorKind::Iid) => RGBColor(120, 170, 225),
        (Split::Navtest, ErrorKind::Smooth) => RGBColor(20, 70, 160),
        (Split::Navhard, ErrorKind::Iid) => RGBColor(240, 160, 90),
        (Split::Navhard, ErrorKind::Smooth) => RGBColor(190, 50, 30),
    }
}

fn marker_colour(split: Split) -> RGBColor {
    match split {
        Split::Navtest => RGBColor(10, 110, 60),
        Split::Navhard => RGBColor(120, 30, 140),
    }
}

/// Registers the font file once per path (plotters keeps fonts as `'static` bytes, so each
/// distinct file is read and kept for the process's life once).
fn load_font(path: &Path) -> Result<(), String> {
    static LOADED: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);
    let mut loaded = LOADED
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let set = loaded.get_or_insert_with(HashSet::new);
    if set.contains(path) {
        return Ok(());
    }
    let bytes = std::fs::read(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    register_font(FAMILY, FontStyle::Normal, bytes)
        .map_err(|_| format!("{} is not a font plotters can read", path.display()))?;
    set.insert(path.to_path_buf());
    Ok(())
}

/// Something drawn onto a plotters area of a fixed size (a figure of this crate).
pub trait Drawing {
    /// The picture's size in pixels.
    fn size(&self) -> (u32, u32);
    /// Draws it onto `root` (either backend).
    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

impl Drawing for Figure {
    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        draw(self, root)
    }
}

/// Writes `<stem>.svg` and, when `font` loads, `<stem>.png`. A missing or unreadable font is
/// a warning in the result, not an error.
pub fn write(figure: &Figure, stem: &Path, font: &Path) -> Result<PlotFiles> {
    write_drawing(figure, stem, font)
}

/// [`write()`] for any [`Drawing`]: the SVG always, the PNG when `font` loads.
pub fn write_drawing<D: Drawing>(picture: &D, stem: &Path, font: &Path) -> Result<PlotFiles> {
    let size = picture.size();
    let svg = stem.with_extension("svg");
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        picture.draw_on(&root)?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e}", svg.display()))?;
    }
    let (png, warning) = match load_font(font) {
        Ok(()) => {
            let png = stem.with_extension("png");
            {
                let root = BitMapBackend::new(&png, size).into_drawing_area();
                picture.draw_on(&root)?;
                root.present()
                    .map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
            }
            (Some(png), None)
        }
        Err(e) => (None, Some(format!("PNG skipped: {e}"))),
    };
    Ok(PlotFiles { svg, png, warning })
}

/// A drawing error as anyhow (plotters' error types are generic over the backend).
pub(crate) fn drawing<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing the figure: {e:?}")
}

/// The axis ranges covering every point with its error bar, 0 on y, and ρ up to 1.
fn ranges(figure: &Figure) -> ((f64, f64), (f64, f64)) {
    let points = figure.panels.iter().flat_map(|p| {
        p.series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .chain(p.markers.iter().map(|m| m.point))
    });
    let (mut x0, mut x1, mut y0, mut y1) = (0.9_f64, 1.0_f64, 0.0_f64, 0.0_f64);
    for (x, y, se) in points.filter(|p| p.0.is_finite() && p.1.is_finite()) {
        let se = if se.is_finite() { se } else { 0.0 };
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y - se);
        y1 = y1.max(y + se);
    }
    let (dx, dy) = (0.05 * (x1 - x0).max(0.1), 0.08 * (y1 - y0).max(0.5));
    ((x0 - dx, x1 + dx), (y0 - dy, y1 + dy))
}

/// Black text of `size` pixels in the figures' family.
pub(crate) fn text_style(size: u32) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size).into_font()).color(&BLACK)
}

fn draw<DB: DrawingBackend>(figure: &Figure, root: &DrawingArea<DB, Shift>) -> Result<()> {
    root.fill(&WHITE).map_err(drawing)?;
    let text = text_style;
    root.draw(&Text::new(figure.title.clone(), (20, 12), text(22)))
        .map_err(drawing)?;
    let body = root.margin(44, 10, 10, 10);
    let (plots, legend) = body.split_horizontally(SIZE.0 - 20 - LEGEND_WIDTH);
    let ((x0, x1), (y0, y1)) = ranges(figure);
    let n = figure.panels.len().max(1);
    for (panel, area) in figure.panels.iter().zip(plots.split_evenly((1, n))) {
        area.draw(&Text::new(panel.title.clone(), (60, 0), text(16)))
            .map_err(drawing)?;
        let area = area.margin(24, 0, 0, 10);
        let mut chart = ChartBuilder::on(&area)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .margin_right(10)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(drawing)?;
        chart
            .configure_mesh()
            .x_desc(figure.x_label.clone())
            .y_desc(figure.y_label.clone())
            .label_style(text(13))
            .axis_desc_style(text(14))
            .x_label_formatter(&|x| format!("{x:.1}"))
            .y_label_formatter(&|y| format!("{y:+.1}"))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(drawing)?;
        chart
            .draw_series(LineSeries::new(
                [(x0, 0.0), (x1, 0.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(drawing)?;
        for s in &panel.series {
            let c = colour(s.tag);
            let xy: Vec<(f64, f64)> = s.points.iter().map(|p| (p.0, p.1)).collect();
            match s.tag.kind {
                ErrorKind::Smooth => chart
                    .draw_series(LineSeries::new(xy.clone(), c.stroke_width(2)))
                    .map(drop),
                ErrorKind::Iid => chart
                    .draw_series(DashedLineSeries::new(xy.clone(), 8, 5, c.stroke_width(2)))
                    .map(drop),
            }
            .map_err(drawing)?;
            chart
                .draw_series(s.points.iter().map(|&(x, y, se)| {
                    ErrorBar::new_vertical(x, y - se, y, y + se, c.stroke_width(1), 8)
                }))
                .map_err(drawing)?;
            match s.tag.kind {
                ErrorKind::Iid => chart
                    .draw_series(xy.iter().map(|&p| Circle::new(p, 4, c.filled())))
                    .map(drop),
                ErrorKind::Smooth => chart
                    .draw_series(xy.iter().map(|&p| TriangleMarker::new(p, 6, c.filled())))
                    .map(drop),
            }
            .map_err(drawing)?;
        }
        for m in &panel.markers {
            let (x, y, se) = m.point;
            let c = marker_colour(m.split);
            chart
                .draw_series([ErrorBar::new_vertical(
                    x,
                    y - se,
                    y,
                    y + se,
                    c.stroke_width(1),
                    8,
                )])
                .map_err(drawing)?;
            chart
                .draw_series([Cross::new((x, y), 7, c.stroke_width(3))])
                .map_err(drawing)?;
            chart
                .draw_series([Text::new(
                    m.label.clone(),
                    (x, y),
                    text(12).color(&c).pos(Pos::new(HPos::Left, VPos::Bottom)),
                )])
                .map_err(drawing)?;
        }
    }
    // The legend: one line per curve kind, then the labelled points' meaning.
    let mut row = 40;
    let series: Vec<&Series> = figure
        .panels
        .first()
        .map(|p| p.series.iter().collect())
        .unwrap_or_default();
    for s in series {
        let c = colour(s.tag);
        let (a, b) = ((10, row), (50, row));
        match s.tag.kind {
            ErrorKind::Smooth => legend
                .draw(&PathElement::new([a, b], c.stroke_width(2)))
                .map_err(drawing)?,
            ErrorKind::Iid => legend
                .draw(&PathElement::new([a, (22, row)], c.stroke_width(2)))
                .and_then(|()| legend.draw(&PathElement::new([(38, row), b], c.stroke_width(2))))
                .map_err(drawing)?,
        }
        match s.tag.kind {
            ErrorKind::Iid => legend.draw(&Circle::new((30, row), 4, c.filled())),
            ErrorKind::Smooth => legend.draw(&TriangleMarker::new((30, row), 6, c.filled())),
        }
        .map_err(drawing)?;
        legend
            .draw(&Text::new(
                s.label.clone(),
                (60, row),
                text(14).pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(drawing)?;
        row += 26;
    }
    for (split, what) in [
        (Split::Navtest, "learned scorer, navtest-like"),
        (Split::Navhard, "learned scorer, navhard-like"),
    ] {
        let c = marker_colour(split);
        legend
            .draw(&Cross::new((30, row), 7, c.stroke_width(3)))
            .map_err(drawing)?;
        legend
            .draw(&Text::new(
                what,
                (60, row),
                text(14).pos(Pos::new(HPos::Left, VPos::Center)),
            ))
            .map_err(drawing)?;
        row += 26;
    }
    legend
        .draw(&Text::new(
            "bars: ± 1 standard error",
            (10, row + 10),
            text(13),
        ))
        .map_err(drawing)?;
    Ok(())
}
