//! [`Polygon`]: a validated simple polygon, with chained edges and a coarse occupancy grid
//! that make point-in-polygon cheap.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};

use serde::{Deserialize, Serialize};

use super::ring::{point_segment_distance2, rings_intersect, signed_area};
use super::{Aabb, CHAIN, GEOM_EPS, Vec2, check_range};
use crate::SimError;

/// A simple polygon with at least 3 vertices and non-zero area, stored counter-clockwise.
///
/// Containment uses the even-odd rule, so a self-intersecting input (not checked, as that costs
/// O(n²)) is interpreted that way rather than rejected.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "Vec<Vec2>", into = "Vec<Vec2>")]
pub struct Polygon {
    vertices: Vec<Vec2>,
    aabb: Aabb,
    /// Runs of up to [`CHAIN`] consecutive edges with their bounding boxes, so that
    /// point-in-polygon skips the runs a horizontal ray cannot cross.
    chains: Vec<(Aabb, u32, u32)>,
    /// A coarse occupancy grid over the bounding box: cells the boundary does not touch are
    /// wholly inside or outside, so most queries need no edge test at all. Built by the first
    /// query: a closed-loop frame's map holds the whole route, most of it never asked about.
    grid: OnceLock<Grid>,
}

/// Polygons are equal when their vertices are (the rest is derived from them).
impl PartialEq for Polygon {
    fn eq(&self, o: &Polygon) -> bool {
        self.vertices == o.vertices
    }
}

const CELL_OUT: u8 = 0;
const CELL_IN: u8 = 1;
const CELL_EDGE: u8 = 2;
/// A sub-cell the boundary does not touch whose side no query has found yet.
const CELL_UNKNOWN: u8 = 3;

/// Sub-cells of an edge cell are about this wide (m), at most [`MAX_SUB`] per side.
const SUB_CELL: f64 = 0.125;
const MAX_SUB: usize = 8;
/// Padding of the edge pieces' boxes (m), above [`GEOM_EPS`]: a cell no padded piece touches
/// has every point farther than the boundary tolerance from the boundary.
pub(super) const PAD: f64 = 1e-7;

#[derive(Debug)]
struct Grid {
    origin: Vec2,
    cell: f64,
    /// 1 / `cell`: every point is located by this product, at build and at query alike.
    inv_cell: f64,
    nx: usize,
    ny: usize,
    state: Vec<u8>,
    /// Each edge cell is split into `sub` × `sub` sub-cells: ego corners near a lane's side
    /// fall in edge cells often, and most of an edge cell is still on one side.
    sub: usize,
    /// Per cell: its index among the edge cells (`u32::MAX` for the others); its sub-cells
    /// start at that times `sub`² in `fine`.
    fine_at: Vec<u32>,
    /// Per edge cell: its sub-cells touched by the boundary are marked (`Polygon::refine`).
    refined: Vec<AtomicBool>,
    /// The edge cells' sub-cells: [`CELL_EDGE`] where the boundary touches one, else
    /// [`CELL_UNKNOWN`] until the first query in it has run the exact test, then that answer
    /// (the same for every point of the sub-cell). Atomic so that scoring threads may share a
    /// scene; every writer stores the same value, so the answers never depend on who wrote.
    fine: Vec<AtomicU8>,
}

impl Clone for Grid {
    fn clone(&self) -> Grid {
        Grid {
            origin: self.origin,
            cell: self.cell,
            inv_cell: self.inv_cell,
            nx: self.nx,
            ny: self.ny,
            state: self.state.clone(),
            sub: self.sub,
            fine_at: self.fine_at.clone(),
            refined: self
                .refined
                .iter()
                .map(|c| AtomicBool::new(c.load(Ordering::Acquire)))
                .collect(),
            fine: self
                .fine
                .iter()
                .map(|c| AtomicU8::new(c.load(Ordering::Relaxed)))
                .collect(),
        }
    }
}

/// Grids are equal when built alike (what queries have memoised does not count).
impl PartialEq for Grid {
    fn eq(&self, o: &Grid) -> bool {
        self.origin == o.origin
            && self.cell == o.cell
            && (self.nx, self.ny, self.sub) == (o.nx, o.ny, o.sub)
            && self.state == o.state
    }
}

/// The lower-left corner of the box spanned by `p` and `q`.
pub(super) fn lower(p: Vec2, q: Vec2) -> Vec2 {
    Vec2::new(p.x.min(q.x), p.y.min(q.y))
}

/// The upper-right corner of the box spanned by `p` and `q`.
pub(super) fn upper(p: Vec2, q: Vec2) -> Vec2 {
    Vec2::new(p.x.max(q.x), p.y.max(q.y))
}

/// The cell of a grid at `origin` with cells of 1 / `inv_cell` and `n` = (nx, ny) cells that holds
/// `p + (pad, pad)`, clamped to the grid: the one arithmetic every grid over polygons marks and
/// locates by (crate::geometry::index's too), so that their answers agree bit for bit.
pub(super) fn clamped_cell(
    p: Vec2,
    pad: f64,
    origin: Vec2,
    inv_cell: f64,
    (nx, ny): (usize, usize),
) -> (usize, usize) {
    let i = |x: f64, o: f64, n: usize| {
        ((((x + pad) - o) * inv_cell).floor().max(0.0) as usize).min(n - 1)
    };
    (i(p.x, origin.x, nx), i(p.y, origin.y, ny))
}

/// The parameter range [t0, t1] of segment a–b inside `area` (Liang–Barsky), if any.
fn clip(a: Vec2, b: Vec2, area: &Aabb) -> Option<(f64, f64)> {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-d.x, a.x - area.min.x),
        (d.x, area.max.x - a.x),
        (-d.y, a.y - area.min.y),
        (d.y, area.max.y - a.y),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

/// What the grid knows about a point.
enum Lookup<'a> {
    Inside,
    Outside,
    /// Near the boundary: only the exact test can tell.
    Edge,
    /// On one side of the boundary, not yet known which: the exact test's answer goes here.
    Unknown(&'a AtomicU8),
    /// In edge cell `cell` (an index among the edge cells), not yet refined.
    Unrefined {
        cell: usize,
        ix: usize,
        iy: usize,
    },
}

impl Grid {
    /// Cells of at least 0.5 m, at most about 16 384 of them (long curved roads, such as a
    /// closed-loop episode's, need the finer cells); a cell is "edge" when any edge piece's
    /// (slightly inflated) bounding box overlaps it, else classified by a scanline through its
    /// centre. Edge cells are split the same way into sub-cells of about [`SUB_CELL`].
    fn build(v: &[Vec2], bb: &Aabb) -> Grid {
        let (w, h) = (bb.max.x - bb.min.x, bb.max.y - bb.min.y);
        let cell = (w * h / 16384.0).sqrt().max(0.5).max(w.max(h) / 2048.0);
        let nx = ((w / cell).floor() as usize + 1).max(1);
        let ny = ((h / cell).floor() as usize + 1).max(1);
        let sub = ((cell / SUB_CELL).ceil() as usize).clamp(1, MAX_SUB);
        let mut grid = Grid {
            origin: bb.min,
            cell,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            state: vec![CELL_OUT; nx * ny],
            sub,
            fine_at: Vec::new(),
            refined: Vec::new(),
            fine: Vec::new(),
        };
        let n = v.len();
        // The boundary in pieces of at most half a cell, as (start, end) points.
        let pieces = |f: &mut dyn FnMut(Vec2, Vec2)| {
            for i in 0..n {
                let (a, b) = (v[i], v[(i + 1) % n]);
                let count = ((b - a).norm() / (0.5 * cell)).ceil().clamp(1.0, 8192.0) as usize;
                for k in 0..count {
                    let p = a + (b - a) * (k as f64 / count as f64);
                    let q = a + (b - a) * ((k + 1) as f64 / count as f64);
                    f(p, q);
                }
            }
        };
        pieces(&mut |p, q| {
            let ((ix0, iy0), (ix1, iy1)) = (
                grid.cell_of(lower(p, q), -PAD),
                grid.cell_of(upper(p, q), PAD),
            );
            for iy in iy0..=iy1 {
                for ix in ix0..=ix1 {
                    grid.state[iy * nx + ix] = CELL_EDGE;
                }
            }
        });
        // Sub-cells are refined on the first query in their cell (`Polygon::refine`): a
        // scene's polygons are built for every closed-loop frame, and queries touch few cells.
        let mut next = 0u32;
        grid.fine_at = grid
            .state
            .iter()
            .map(|&c| {
                if c == CELL_EDGE {
                    next += 1;
                    next - 1
                } else {
                    u32::MAX
                }
            })
            .collect();
        let edge_cells = next as usize;
        grid.fine = (0..edge_cells * sub * sub)
            .map(|_| AtomicU8::new(CELL_UNKNOWN))
            .collect();
        grid.refined = (0..edge_cells).map(|_| AtomicBool::new(sub == 1)).collect();
        if sub == 1 {
            grid.fine
                .iter()
                .for_each(|c| c.store(CELL_EDGE, Ordering::Relaxed));
        }
        let mut xs = Vec::new();
        for iy in 0..ny {
            let yc = grid.origin.y + (iy as f64 + 0.5) * cell;
            xs.clear();
            for i in 0..n {
                let (a, b) = (v[i], v[(i + 1) % n]);
                if (a.y > yc) != (b.y > yc) {
                    xs.push(a.x + (yc - a.y) / (b.y - a.y) * (b.x - a.x));
                }
            }
            xs.sort_by(f64::total_cmp);
            let mut left = 0; // crossings at x ≤ xc
            for ix in 0..nx {
                let xc = grid.origin.x + (ix as f64 + 0.5) * cell;
                while left < xs.len() && xs[left] <= xc {
                    left += 1;
                }
                let idx = iy * nx + ix;
                if grid.state[idx] != CELL_EDGE && (xs.len() - left) % 2 == 1 {
                    grid.state[idx] = CELL_IN;
                }
            }
        }
        grid
    }

    /// The cell holding `p + (pad, pad)`, clamped to the grid.
    fn cell_of(&self, p: Vec2, pad: f64) -> (usize, usize) {
        clamped_cell(p, pad, self.origin, self.inv_cell, (self.nx, self.ny))
    }

    /// The sub-cell (in global sub-cell coordinates) holding `p + (pad, pad)`, clamped to the
    /// grid, by the same arithmetic as [`Grid::lookup`].
    fn sub_cell_of(&self, p: Vec2, pad: f64) -> (usize, usize) {
        let i = |x: f64, o: f64, n: usize| {
            let f = ((x + pad) - o) * self.inv_cell;
            if f.is_nan() || f < 0.0 {
                return 0;
            }
            let c = f as usize;
            if c >= n {
                return n * self.sub - 1;
            }
            c * self.sub + (((f - c as f64) * self.sub as f64) as usize).min(self.sub - 1)
        };
        (
            i(p.x, self.origin.x, self.nx),
            i(p.y, self.origin.y, self.ny),
        )
    }

    #[inline]
    fn lookup(&self, p: Vec2) -> Lookup<'_> {
        let fx = (p.x - self.origin.x) * self.inv_cell;
        let fy = (p.y - self.origin.y) * self.inv_cell;
        if !(fx >= 0.0 && fy >= 0.0) {
            return Lookup::Edge;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        if ix >= self.nx || iy >= self.ny {
            return Lookup::Edge;
        }
        let cell = match self.state[iy * self.nx + ix] {
            CELL_IN => return Lookup::Inside,
            CELL_OUT => return Lookup::Outside,
            _ => self.fine_at[iy * self.nx + ix] as usize,
        };
        if !self.refined[cell].load(Ordering::Acquire) {
            return Lookup::Unrefined { cell, ix, iy };
        }
        let sub = self.sub;
        let at = cell * sub * sub;
        let jx = (((fx - ix as f64) * sub as f64) as usize).min(sub - 1);
        let jy = (((fy - iy as f64) * sub as f64) as usize).min(sub - 1);
        let slot = &self.fine[at + jy * sub + jx];
        match slot.load(Ordering::Relaxed) {
            CELL_IN => Lookup::Inside,
            CELL_OUT => Lookup::Outside,
            CELL_EDGE => Lookup::Edge,
            _ => Lookup::Unknown(slot),
        }
    }
}

impl TryFrom<Vec<Vec2>> for Polygon {
    type Error = SimError;
    fn try_from(v: Vec<Vec2>) -> Result<Self, SimError> {
        Polygon::new(v)
    }
}

impl From<Polygon> for Vec<Vec2> {
    fn from(p: Polygon) -> Self {
        p.vertices
    }
}

impl Polygon {
    /// A polygon from its vertices (either orientation; a repeated closing vertex is dropped).
    ///
    /// Errors: fewer than 3 distinct vertices, a non-finite coordinate or one beyond
    /// [`MAX_COORD`](super::MAX_COORD), or |area| < 1e-9 m².
    pub fn new(mut vertices: Vec<Vec2>) -> Result<Self, SimError> {
        check_range(&vertices, "polygon vertex")?;
        vertices.dedup_by(|a, b| (*a - *b).norm() < GEOM_EPS);
        if vertices.len() > 1 && (vertices[0] - vertices[vertices.len() - 1]).norm() < GEOM_EPS {
            vertices.pop();
        }
        if vertices.len() < 3 {
            return Err(SimError::TooFewVertices {
                what: "polygon",
                min: 3,
                got: vertices.len(),
            });
        }
        let area = signed_area(&vertices);
        if area.abs() < 1e-9 {
            return Err(SimError::Degenerate {
                what: "polygon",
                reason: "zero area",
            });
        }
        if area < 0.0 {
            vertices.reverse();
        }
        let aabb = Aabb::of(&vertices);
        let n = vertices.len();
        let mut chains = Vec::with_capacity(n.div_ceil(CHAIN));
        let mut start = 0;
        while start < n {
            let end = (start + CHAIN).min(n);
            let mut pts: Vec<Vec2> = vertices[start..end].to_vec();
            pts.push(vertices[end % n]);
            chains.push((Aabb::of(&pts), start as u32, end as u32));
            start = end;
        }
        Ok(Self {
            vertices,
            aabb,
            chains,
            grid: OnceLock::new(),
        })
    }

    /// The occupancy grid, built on first use.
    fn grid(&self) -> &Grid {
        self.grid
            .get_or_init(|| Grid::build(&self.vertices, &self.aabb))
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Vec2] {
        &self.vertices
    }

    /// The bounding box.
    pub fn aabb(&self) -> &Aabb {
        &self.aabb
    }

    /// The (positive) area.
    pub fn area(&self) -> f64 {
        signed_area(&self.vertices)
    }

    /// True when `p` is inside or on the boundary.
    pub fn contains(&self, p: Vec2) -> bool {
        if !self.aabb.contains(p) {
            return false;
        }
        let grid = self.grid();
        let mut lookup = grid.lookup(p);
        if let Lookup::Unrefined { cell, ix, iy } = lookup {
            self.refine(cell, ix, iy);
            lookup = grid.lookup(p);
        }
        match lookup {
            Lookup::Inside => true,
            Lookup::Outside => false,
            Lookup::Edge => self.contains_exact(p),
            Lookup::Unknown(slot) => {
                let inside = self.contains_exact(p);
                slot.store(if inside { CELL_IN } else { CELL_OUT }, Ordering::Relaxed);
                inside
            }
            Lookup::Unrefined { .. } => self.contains_exact(p),
        }
    }

    /// Marks the sub-cells of edge cell `cell` (at `ix`, `iy`) that the boundary touches: every
    /// edge near the cell, in pieces of at most half a sub-cell, each piece's padded box
    /// located by the arithmetic of the queries. Threads that refine the same cell at once
    /// write the same marks, and only marks (never over a memoised side).
    fn refine(&self, cell: usize, ix: usize, iy: usize) {
        let g = self.grid();
        let sub = g.sub;
        let at = cell * sub * sub;
        // The cell, with a margin well above the padding and the arithmetic's rounding.
        let margin = 0.01 * g.cell + 4.0 * PAD;
        let lo = Vec2::new(
            g.origin.x + ix as f64 * g.cell - margin,
            g.origin.y + iy as f64 * g.cell - margin,
        );
        let hi = Vec2::new(lo.x + g.cell + 2.0 * margin, lo.y + g.cell + 2.0 * margin);
        let area = Aabb { min: lo, max: hi };
        let half_sub = 0.5 * g.cell / sub as f64;
        let v = &self.vertices;
        let n = v.len();
        for (bb, start, end) in &self.chains {
            if !bb.overlaps(&area) {
                continue;
            }
            for i in *start as usize..*end as usize {
                let (a, b) = (v[i], v[(i + 1) % n]);
                let Some((t0, t1)) = clip(a, b, &area) else {
                    continue;
                };
                let len = (b - a).norm();
                // One piece's worth of slack on each side of the clipped range.
                let slack = if len > 0.0 { half_sub / len } else { 1.0 };
                let (t0, t1) = ((t0 - slack).max(0.0), (t1 + slack).min(1.0));
                let count = ((t1 - t0) * len / half_sub).ceil().clamp(1.0, 4096.0) as usize;
                for k in 0..count {
                    let r = a + (b - a) * (t0 + (t1 - t0) * (k as f64 / count as f64));
                    let t = a + (b - a) * (t0 + (t1 - t0) * ((k + 1) as f64 / count as f64));
                    let (gx0, gy0) = g.sub_cell_of(lower(r, t), -PAD);
                    let (gx1, gy1) = g.sub_cell_of(upper(r, t), PAD);
                    for gy in gy0.max(iy * sub)..=gy1.min(iy * sub + sub - 1) {
                        for gx in gx0.max(ix * sub)..=gx1.min(ix * sub + sub - 1) {
                            g.fine[at + (gy % sub) * sub + gx % sub]
                                .store(CELL_EDGE, Ordering::Relaxed);
                        }
                    }
                }
            }
        }
        g.refined[cell].store(true, Ordering::Release);
    }

    /// The boundary's parts within `area`, in pieces of at most `max_len` (plus one piece of
    /// slack at each end of a clipped edge), as (start, end) points: what a grid marks as its
    /// edge cells (crate::geometry::index).
    pub(super) fn pieces_within(&self, area: &Aabb, max_len: f64, f: &mut dyn FnMut(Vec2, Vec2)) {
        let v = &self.vertices;
        let n = v.len();
        for (bb, start, end) in &self.chains {
            if !bb.overlaps(area) {
                continue;
            }
            for i in *start as usize..*end as usize {
                let (a, b) = (v[i], v[(i + 1) % n]);
                let Some((t0, t1)) = clip(a, b, area) else {
                    continue;
                };
                let len = (b - a).norm();
                let slack = if len > 0.0 { max_len / len } else { 1.0 };
                let (t0, t1) = ((t0 - slack).max(0.0), (t1 + slack).min(1.0));
                let count = ((t1 - t0) * len / max_len).ceil().clamp(1.0, 8192.0) as usize;
                for k in 0..count {
                    let r = a + (b - a) * (t0 + (t1 - t0) * (k as f64 / count as f64));
                    let t = a + (b - a) * (t0 + (t1 - t0) * ((k + 1) as f64 / count as f64));
                    f(r, t);
                }
            }
        }
    }

    /// The x of every crossing of the horizontal line at `y` with an edge, by the arithmetic of
    /// the crossing-number test, into `xs` (unsorted).
    pub(super) fn crossings(&self, y: f64, xs: &mut Vec<f64>) {
        xs.clear();
        let v = &self.vertices;
        let n = v.len();
        for (bb, start, end) in &self.chains {
            // A chain's box holds its edges' ends, so one off the line crosses nothing.
            if y < bb.min.y || y > bb.max.y {
                continue;
            }
            for i in *start as usize..*end as usize {
                let (a, b) = (v[i], v[(i + 1) % n]);
                if (a.y > y) != (b.y > y) {
                    xs.push(a.x + (y - a.y) / (b.y - a.y) * (b.x - a.x));
                }
            }
        }
    }

    /// Point in polygon by the chained crossing-number test (no grid).
    fn contains_exact(&self, p: Vec2) -> bool {
        let v = &self.vertices;
        let n = v.len();
        let mut inside = false;
        for (bb, start, end) in &self.chains {
            if p.y < bb.min.y - GEOM_EPS || p.y > bb.max.y + GEOM_EPS || p.x > bb.max.x + GEOM_EPS {
                continue;
            }
            let near = bb.contains(p);
            for i in *start as usize..*end as usize {
                let (a, b) = (v[i], v[(i + 1) % n]);
                if near && point_segment_distance2(p, a, b) <= GEOM_EPS * GEOM_EPS {
                    return true;
                }
                if (a.y > p.y) != (b.y > p.y) {
                    let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
                    if p.x < x {
                        inside = !inside;
                    }
                }
            }
        }
        inside
    }

    /// True when this polygon and `other` (any ring of ≥ 3 points) overlap or touch.
    pub fn intersects_ring(&self, other: &[Vec2]) -> bool {
        if !self.aabb.overlaps(&Aabb::of(other)) {
            return false;
        }
        rings_intersect(&self.vertices, other)
    }
}
