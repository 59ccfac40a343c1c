//! [`Polygon`]: a validated simple polygon, with chained edges and a coarse occupancy grid
//! that make point-in-polygon cheap.

use serde::{Deserialize, Serialize};

use super::ring::{point_segment_distance2, rings_intersect, signed_area};
use super::{Aabb, CHAIN, GEOM_EPS, Vec2, check_range};
use crate::SimError;

/// A simple polygon with at least 3 vertices and non-zero area, stored counter-clockwise.
///
/// Containment uses the even-odd rule, so a self-intersecting input (not checked, as that costs
/// O(n²)) is interpreted that way rather than rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<Vec2>", into = "Vec<Vec2>")]
pub struct Polygon {
    vertices: Vec<Vec2>,
    aabb: Aabb,
    /// Runs of up to [`CHAIN`] consecutive edges with their bounding boxes, so that
    /// point-in-polygon skips the runs a horizontal ray cannot cross.
    chains: Vec<(Aabb, u32, u32)>,
    /// A coarse occupancy grid over the bounding box: cells the boundary does not touch are
    /// wholly inside or outside, so most queries need no edge test at all.
    grid: Grid,
}

const CELL_OUT: u8 = 0;
const CELL_IN: u8 = 1;
const CELL_EDGE: u8 = 2;

#[derive(Debug, Clone, PartialEq)]
struct Grid {
    origin: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    state: Vec<u8>,
}

impl Grid {
    /// Cells of at least 0.5 m, at most about 16 384 of them (long curved roads, such as a
    /// closed-loop episode's, need the finer cells); a cell is "edge" when any edge piece's
    /// (slightly inflated) bounding box overlaps it, else classified by a scanline through its
    /// centre.
    fn build(v: &[Vec2], bb: &Aabb) -> Grid {
        let (w, h) = (bb.max.x - bb.min.x, bb.max.y - bb.min.y);
        let cell = (w * h / 16384.0).sqrt().max(0.5).max(w.max(h) / 2048.0);
        let nx = ((w / cell).floor() as usize + 1).max(1);
        let ny = ((h / cell).floor() as usize + 1).max(1);
        let mut state = vec![CELL_OUT; nx * ny];
        let origin = bb.min;
        let n = v.len();
        let pad = 1e-7;
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            let pieces = ((b - a).norm() / (0.5 * cell)).ceil().clamp(1.0, 8192.0) as usize;
            for k in 0..pieces {
                let p = a + (b - a) * (k as f64 / pieces as f64);
                let q = a + (b - a) * ((k + 1) as f64 / pieces as f64);
                let (x0, x1) = (p.x.min(q.x) - pad, p.x.max(q.x) + pad);
                let (y0, y1) = (p.y.min(q.y) - pad, p.y.max(q.y) + pad);
                let ix0 = (((x0 - origin.x) / cell).floor().max(0.0) as usize).min(nx - 1);
                let ix1 = (((x1 - origin.x) / cell).floor().max(0.0) as usize).min(nx - 1);
                let iy0 = (((y0 - origin.y) / cell).floor().max(0.0) as usize).min(ny - 1);
                let iy1 = (((y1 - origin.y) / cell).floor().max(0.0) as usize).min(ny - 1);
                for iy in iy0..=iy1 {
                    for ix in ix0..=ix1 {
                        state[iy * nx + ix] = CELL_EDGE;
                    }
                }
            }
        }
        let mut xs = Vec::new();
        for iy in 0..ny {
            let yc = origin.y + (iy as f64 + 0.5) * cell;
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
                let xc = origin.x + (ix as f64 + 0.5) * cell;
                while left < xs.len() && xs[left] <= xc {
                    left += 1;
                }
                let idx = iy * nx + ix;
                if state[idx] != CELL_EDGE && (xs.len() - left) % 2 == 1 {
                    state[idx] = CELL_IN;
                }
            }
        }
        Grid {
            origin,
            cell,
            nx,
            ny,
            state,
        }
    }

    #[inline]
    fn state(&self, p: Vec2) -> u8 {
        let fx = (p.x - self.origin.x) / self.cell;
        let fy = (p.y - self.origin.y) / self.cell;
        if !(fx >= 0.0 && fy >= 0.0) {
            return CELL_EDGE;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        if ix >= self.nx || iy >= self.ny {
            return CELL_EDGE;
        }
        self.state[iy * self.nx + ix]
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
        let grid = Grid::build(&vertices, &aabb);
        Ok(Self {
            vertices,
            aabb,
            chains,
            grid,
        })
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
        match self.grid.state(p) {
            CELL_IN => true,
            CELL_OUT => false,
            _ => self.contains_exact(p),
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
