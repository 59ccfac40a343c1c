//! Planar geometry: points, validated polygons and polylines, oriented boxes, and the intersection
//! tests the metrics need.
//!
//! Conventions: metres, radians counter-clockwise from +x. "Touching" counts as intersecting (as
//! shapely's `intersects`, which nuPlan uses). Point-in-polygon counts the boundary as inside.

use serde::{Deserialize, Serialize};

use crate::SimError;

/// Tolerance for "on the boundary" and for orientation tests, in metres.
pub const GEOM_EPS: f64 = 1e-9;

/// The largest coordinate a map polygon or polyline may have (10 000 km): beyond it squared
/// distances lose all precision, so such input is rejected as degenerate.
pub const MAX_COORD: f64 = 1e7;

/// The largest speed a scene may hold, m/s (ego, its history, agents, lane limits): above any road
/// vehicle, and what bounds the work of one scoring call.
pub const MAX_SPEED: f64 = 100.0;

/// The largest |acceleration| (m/s²) or |yaw rate| (rad/s) a scene may hold, and the largest
/// perception-noise scale.
pub const MAX_RATE: f64 = 100.0;

/// The largest |heading| or |steering angle| a scene may hold, rad (unwrapped, not unbounded).
pub const MAX_HEADING: f64 = 1.0e4;

fn check_range(points: &[Vec2], what: &'static str) -> Result<(), SimError> {
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        return Err(SimError::NonFinite { what, index: i });
    }
    if points
        .iter()
        .any(|p| p.x.abs() > MAX_COORD || p.y.abs() > MAX_COORD)
    {
        return Err(SimError::Degenerate {
            what,
            reason: "a coordinate is beyond 1e7 m",
        });
    }
    Ok(())
}

/// A point or vector in the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec2 {
    /// x (forward in the ego frame at t = 0).
    pub x: f64,
    /// y (left in the ego frame at t = 0).
    pub y: f64,
}

impl Vec2 {
    /// A vector from its coordinates.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    /// The unit vector at angle `a`.
    pub fn from_angle(a: f64) -> Self {
        let (s, c) = a.sin_cos();
        Self::new(c, s)
    }
    /// Dot product.
    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z component of the cross product.
    pub fn cross(self, o: Vec2) -> f64 {
        self.x * o.y - self.y * o.x
    }
    /// Euclidean norm (√(x² + y²); no overflow protection, coordinates are metres).
    pub fn norm(self) -> f64 {
        (self.x * self.x + self.y * self.y).sqrt()
    }
    /// Squared norm.
    pub fn norm2(self) -> f64 {
        self.x * self.x + self.y * self.y
    }
    /// The vector rotated by +90°.
    pub fn perp(self) -> Vec2 {
        Vec2::new(-self.y, self.x)
    }
    /// True when both coordinates are finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl std::ops::Add for Vec2 {
    type Output = Vec2;
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}
impl std::ops::Sub for Vec2 {
    type Output = Vec2;
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}
impl std::ops::Mul<f64> for Vec2 {
    type Output = Vec2;
    fn mul(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
}

/// An axis-aligned bounding box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Lower-left corner.
    pub min: Vec2,
    /// Upper-right corner.
    pub max: Vec2,
}

impl Aabb {
    /// The bounding box of `points` (empty input gives an inverted box that overlaps nothing).
    pub fn of(points: &[Vec2]) -> Self {
        let mut b = Aabb {
            min: Vec2::new(f64::INFINITY, f64::INFINITY),
            max: Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        };
        for p in points {
            b.min.x = b.min.x.min(p.x);
            b.min.y = b.min.y.min(p.y);
            b.max.x = b.max.x.max(p.x);
            b.max.y = b.max.y.max(p.y);
        }
        b
    }
    /// True when the boxes overlap or touch.
    pub fn overlaps(&self, o: &Aabb) -> bool {
        self.min.x <= o.max.x
            && o.min.x <= self.max.x
            && self.min.y <= o.max.y
            && o.min.y <= self.max.y
    }
    /// True when `p` is inside or on the box.
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min.x - GEOM_EPS
            && p.x <= self.max.x + GEOM_EPS
            && p.y >= self.min.y - GEOM_EPS
            && p.y <= self.max.y + GEOM_EPS
    }
}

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

const CHAIN: usize = 8;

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
    /// Cells of at least 0.5 m, at most about 4 096 of them; a cell is "edge" when any edge piece's
    /// (slightly inflated) bounding box overlaps it, else classified by a scanline through its
    /// centre.
    fn build(v: &[Vec2], bb: &Aabb) -> Grid {
        let (w, h) = (bb.max.x - bb.min.x, bb.max.y - bb.min.y);
        let cell = (w * h / 4096.0).sqrt().max(0.5).max(w.max(h) / 1024.0);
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
    /// [`MAX_COORD`], or |area| < 1e-9 m².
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

/// Twice-halved shoelace: the signed area of a ring (positive when counter-clockwise).
pub fn signed_area(ring: &[Vec2]) -> f64 {
    let n = ring.len();
    let mut a = 0.0;
    for i in 0..n {
        a += ring[i].cross(ring[(i + 1) % n]);
    }
    0.5 * a
}

/// Point in ring (even-odd crossing number), boundary counted as inside.
pub fn point_in_ring(ring: &[Vec2], p: Vec2) -> bool {
    let n = ring.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if point_segment_distance2(p, a, b) <= GEOM_EPS * GEOM_EPS {
            return true;
        }
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Distance from `p` to the segment a–b (a degenerate segment is its point).
pub fn point_segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    point_segment_distance2(p, a, b).sqrt()
}

/// Squared distance from `p` to the segment a–b.
pub fn point_segment_distance2(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let d = b - a;
    let len2 = d.dot(d);
    if len2 <= 0.0 {
        return (p - a).norm2();
    }
    let t = ((p - a).dot(d) / len2).clamp(0.0, 1.0);
    (p - (a + d * t)).norm2()
}

fn orient(a: Vec2, b: Vec2, c: Vec2) -> f64 {
    (b - a).cross(c - a)
}

fn on_segment(a: Vec2, b: Vec2, p: Vec2) -> bool {
    p.x >= a.x.min(b.x) - GEOM_EPS
        && p.x <= a.x.max(b.x) + GEOM_EPS
        && p.y >= a.y.min(b.y) - GEOM_EPS
        && p.y <= a.y.max(b.y) + GEOM_EPS
}

/// True when the closed segments p1–p2 and q1–q2 share a point (collinear overlaps included).
pub fn segments_intersect(p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2) -> bool {
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    let eps = GEOM_EPS;
    if ((d1 > eps && d2 < -eps) || (d1 < -eps && d2 > eps))
        && ((d3 > eps && d4 < -eps) || (d3 < -eps && d4 > eps))
    {
        return true;
    }
    (d1.abs() <= eps && on_segment(q1, q2, p1))
        || (d2.abs() <= eps && on_segment(q1, q2, p2))
        || (d3.abs() <= eps && on_segment(p1, p2, q1))
        || (d4.abs() <= eps && on_segment(p1, p2, q2))
}

/// True when two rings (simple polygons, any orientation) overlap or touch: an edge pair crosses,
/// or one contains a vertex of the other.
pub fn rings_intersect(a: &[Vec2], b: &[Vec2]) -> bool {
    if a.is_empty() || b.is_empty() {
        return false;
    }
    for i in 0..a.len() {
        let (a1, a2) = (a[i], a[(i + 1) % a.len()]);
        for j in 0..b.len() {
            if segments_intersect(a1, a2, b[j], b[(j + 1) % b.len()]) {
                return true;
            }
        }
    }
    point_in_ring(a, b[0]) || point_in_ring(b, a[0])
}

/// Separating-axis test for two convex rings (either orientation); touching counts as overlap.
pub fn convex_intersect(a: &[Vec2], b: &[Vec2]) -> bool {
    !has_separating_axis(a, b) && !has_separating_axis(b, a)
}

fn has_separating_axis(a: &[Vec2], b: &[Vec2]) -> bool {
    let n = a.len();
    for i in 0..n {
        let axis = (a[(i + 1) % n] - a[i]).perp();
        if axis.x == 0.0 && axis.y == 0.0 {
            continue;
        }
        let (mut amin, mut amax) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in a {
            let d = axis.dot(*p);
            amin = amin.min(d);
            amax = amax.max(d);
        }
        let (mut bmin, mut bmax) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in b {
            let d = axis.dot(*p);
            bmin = bmin.min(d);
            bmax = bmax.max(d);
        }
        let tol = GEOM_EPS * axis.norm();
        if amax < bmin - tol || bmax < amin - tol {
            return true;
        }
    }
    false
}

/// True when the segment p–q touches the convex ring `poly`.
pub fn segment_intersects_convex(p: Vec2, q: Vec2, poly: &[Vec2]) -> bool {
    if point_in_ring(poly, p) || point_in_ring(poly, q) {
        return true;
    }
    let n = poly.len();
    (0..n).any(|i| segments_intersect(p, q, poly[i], poly[(i + 1) % n]))
}

/// A rectangle of `length` × `width` centred at `center`, its long side along `heading`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrientedBox {
    /// Geometric centre.
    pub center: Vec2,
    /// Heading of the long side (rad).
    pub heading: f64,
    /// Extent along the heading (m).
    pub length: f64,
    /// Extent across the heading (m).
    pub width: f64,
}

impl OrientedBox {
    /// The box from its centre, heading and dimensions.
    pub const fn new(center: Vec2, heading: f64, length: f64, width: f64) -> Self {
        Self {
            center,
            heading,
            length,
            width,
        }
    }

    /// Corners in nuPlan's order: front-left, rear-left, rear-right, front-right (counter-clockwise).
    pub fn corners(&self) -> [Vec2; 4] {
        let f = Vec2::from_angle(self.heading);
        let l = f.perp();
        let (hl, hw) = (0.5 * self.length, 0.5 * self.width);
        let c = self.center;
        [
            c + f * hl + l * hw,
            c - f * hl + l * hw,
            c - f * hl - l * hw,
            c + f * hl - l * hw,
        ]
    }
}

/// Where a point projects onto a [`Polyline`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Arc length of the closest point, clamped to [0, length].
    pub s: f64,
    /// Distance to the closest point.
    pub distance: f64,
    /// Signed lateral offset (positive to the left of the travel direction).
    pub lateral: f64,
    /// Heading of the segment of the closest point.
    pub heading: f64,
}

/// A polyline with at least two distinct points and positive length; consecutive duplicates are
/// removed at construction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<Vec2>", into = "Vec<Vec2>")]
pub struct Polyline {
    points: Vec<Vec2>,
    cumulative: Vec<f64>,
    /// Runs of up to [`CHAIN`] segments with their bounding boxes, for pruning projections.
    chains: Vec<(Aabb, u32, u32)>,
}

impl TryFrom<Vec<Vec2>> for Polyline {
    type Error = SimError;
    fn try_from(v: Vec<Vec2>) -> Result<Self, SimError> {
        Polyline::new(v)
    }
}

impl From<Polyline> for Vec<Vec2> {
    fn from(p: Polyline) -> Self {
        p.points
    }
}

impl Polyline {
    /// A polyline from its points. Errors: a non-finite point or one beyond [`MAX_COORD`],
    /// fewer than 2 distinct points (which includes a zero-length line).
    pub fn new(mut points: Vec<Vec2>) -> Result<Self, SimError> {
        check_range(&points, "polyline point")?;
        points.dedup_by(|a, b| (*a - *b).norm() < 1e-6);
        if points.len() < 2 {
            return Err(SimError::Degenerate {
                what: "polyline",
                reason: "fewer than two distinct points (zero length)",
            });
        }
        let mut cumulative = Vec::with_capacity(points.len());
        let mut s = 0.0;
        cumulative.push(0.0);
        for w in points.windows(2) {
            s += (w[1] - w[0]).norm();
            cumulative.push(s);
        }
        let segs = points.len() - 1;
        let mut chains = Vec::with_capacity(segs.div_ceil(CHAIN));
        let mut start = 0;
        while start < segs {
            let end = (start + CHAIN).min(segs);
            chains.push((Aabb::of(&points[start..=end]), start as u32, end as u32));
            start = end;
        }
        Ok(Self {
            points,
            cumulative,
            chains,
        })
    }

    /// The points.
    pub fn points(&self) -> &[Vec2] {
        &self.points
    }

    /// Total length.
    pub fn length(&self) -> f64 {
        self.cumulative[self.cumulative.len() - 1]
    }

    /// The closest point of the polyline to `p`.
    pub fn project(&self, p: Vec2) -> Projection {
        // Squared distance from p to a chain's box: a lower bound for its segments.
        let lower = |bb: &Aabb| {
            let dx = (bb.min.x - p.x).max(p.x - bb.max.x).max(0.0);
            let dy = (bb.min.y - p.y).max(p.y - bb.max.y).max(0.0);
            dx * dx + dy * dy
        };
        let mut best_d2 = f64::INFINITY;
        let mut best_i = 0;
        let mut best_t = 0.0;
        let mut scan = |i0: usize, i1: usize, best_d2: &mut f64| {
            for i in i0..i1 {
                let (a, b) = (self.points[i], self.points[i + 1]);
                let d = b - a;
                let len = self.cumulative[i + 1] - self.cumulative[i];
                let t = ((p - a).dot(d) / (len * len)).clamp(0.0, 1.0);
                let d2 = (p - (a + d * t)).norm2();
                if d2 < *best_d2 {
                    *best_d2 = d2;
                    best_i = i;
                    best_t = t;
                }
            }
        };
        // Start with the nearest box, then visit the others that could still hold a closer point
        // (ties go to the earlier segment, as a plain scan would give).
        let first = (0..self.chains.len())
            .min_by(|&a, &b| lower(&self.chains[a].0).total_cmp(&lower(&self.chains[b].0)))
            .unwrap_or(0);
        let (_, s0, e0) = self.chains[first];
        scan(s0 as usize, e0 as usize, &mut best_d2);
        for (k, (bb, s, e)) in self.chains.iter().enumerate() {
            if k != first && lower(bb) <= best_d2 {
                scan(*s as usize, *e as usize, &mut best_d2);
            }
        }
        let (a, b) = (self.points[best_i], self.points[best_i + 1]);
        let d = b - a;
        let len = self.cumulative[best_i + 1] - self.cumulative[best_i];
        Projection {
            s: self.cumulative[best_i] + best_t * len,
            distance: best_d2.sqrt(),
            lateral: d.cross(p - a) / len,
            heading: d.y.atan2(d.x),
        }
    }

    /// The point and heading at arc length `s`; beyond the ends it extends the end segments
    /// straight.
    pub fn sample(&self, s: f64) -> (Vec2, f64) {
        let n = self.points.len();
        let i = match self.cumulative.binary_search_by(|c| c.total_cmp(&s)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i.saturating_sub(1).min(n - 2),
        };
        let (a, b) = (self.points[i], self.points[i + 1]);
        let d = b - a;
        let len = self.cumulative[i + 1] - self.cumulative[i];
        let t = (s - self.cumulative[i]) / len;
        (a + d * t, d.y.atan2(d.x))
    }

    /// The polyline shifted by `d` to the left (negative: right), point by point along the
    /// bisector normals with a mitre (capped at 2·|d| at turns sharper than 120°). Valid while
    /// |d| is below the radius of curvature.
    pub fn offset(&self, d: f64) -> Vec<Vec2> {
        let n = self.points.len();
        (0..n)
            .map(|i| {
                let unit = |v: Vec2| v * (1.0 / v.norm());
                let (dir, miter) = if i == 0 {
                    (unit(self.points[1] - self.points[0]), 1.0)
                } else if i == n - 1 {
                    (unit(self.points[n - 1] - self.points[n - 2]), 1.0)
                } else {
                    let a = unit(self.points[i] - self.points[i - 1]);
                    let b = unit(self.points[i + 1] - self.points[i]);
                    let bis = a + b;
                    if bis.norm() < 1e-9 {
                        (a, 1.0)
                    } else {
                        // Mitre: keep the offset edges parallel to both segments (capped at 2×).
                        let bis = unit(bis);
                        (bis, 1.0 / bis.dot(b).max(0.5))
                    }
                };
                self.points[i] + dir.perp() * (d * miter)
            })
            .collect()
    }

    /// The polygon of a strip of total `width` centred on the polyline.
    pub fn buffer(&self, width: f64) -> Result<Polygon, SimError> {
        let mut left = self.offset(0.5 * width);
        let right = self.offset(-0.5 * width);
        left.extend(right.into_iter().rev());
        Polygon::new(left)
    }
}

/// Inserts points so that no segment is longer than `step`.
pub(crate) fn densify(pts: &[Vec2], step: f64) -> Vec<Vec2> {
    let mut out = Vec::with_capacity(pts.len());
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let n = ((b - a).norm() / step).ceil().max(1.0) as usize;
        for i in 0..n {
            out.push(a + (b - a) * (i as f64 / n as f64));
        }
    }
    if let Some(l) = pts.last() {
        out.push(*l);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A seeded stream of uniform numbers in [0, 1) (a 64-bit LCG's top 53 bits).
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn square(c: Vec2, h: f64) -> Vec<Vec2> {
        vec![
            c + Vec2::new(-h, -h),
            c + Vec2::new(h, -h),
            c + Vec2::new(h, h),
            c + Vec2::new(-h, h),
        ]
    }

    #[test]
    fn polygon_rejects_degenerate_input() {
        assert!(matches!(
            Polygon::new(vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0)]),
            Err(SimError::TooFewVertices { .. })
        ));
        let collinear = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(2.0, 0.0),
        ];
        assert!(matches!(
            Polygon::new(collinear),
            Err(SimError::Degenerate { .. })
        ));
        let nan = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(f64::NAN, 0.0),
            Vec2::new(0.0, 1.0),
        ];
        assert!(matches!(
            Polygon::new(nan),
            Err(SimError::NonFinite { index: 1, .. })
        ));
        // A closing duplicate is removed, and clockwise input is reoriented.
        let mut cw = square(Vec2::new(0.0, 0.0), 1.0);
        cw.reverse();
        cw.push(cw[0]);
        let p = Polygon::new(cw).unwrap();
        assert_eq!(p.vertices().len(), 4);
        assert!((p.area() - 4.0).abs() < 1e-12);
    }

    #[test]
    fn point_in_polygon_convex_concave_and_boundary() {
        let sq = Polygon::new(square(Vec2::new(0.0, 0.0), 1.0)).unwrap();
        assert!(sq.contains(Vec2::new(0.0, 0.0)));
        assert!(sq.contains(Vec2::new(1.0, 0.3)), "edge counts as inside");
        assert!(sq.contains(Vec2::new(1.0, 1.0)), "vertex counts as inside");
        assert!(!sq.contains(Vec2::new(1.0 + 1e-6, 0.0)));
        // An L shape: the notch is outside.
        let l = Polygon::new(vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 1.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 2.0),
            Vec2::new(0.0, 2.0),
        ])
        .unwrap();
        assert!(l.contains(Vec2::new(0.5, 1.5)));
        assert!(l.contains(Vec2::new(1.5, 0.5)));
        assert!(!l.contains(Vec2::new(1.5, 1.5)));
        // A ray through a vertex must not double count.
        assert!(l.contains(Vec2::new(0.5, 1.0)));
        assert!(!l.contains(Vec2::new(-0.5, 1.0)));
    }

    #[test]
    fn chained_point_in_polygon_agrees_with_the_plain_ring_test() {
        // A curved strip with many vertices (an annulus sector, 3 m wide).
        let arc = |r: f64| -> Vec<Vec2> {
            (0..=60)
                .map(|i| {
                    let a = i as f64 * 0.05;
                    Vec2::new(r * a.cos(), r * a.sin())
                })
                .collect()
        };
        let mut ring = arc(20.0);
        ring.extend(arc(23.0).into_iter().rev());
        let p = Polygon::new(ring.clone()).unwrap();
        let mut rnd = uniform(12345);
        for _ in 0..4000 {
            let q = Vec2::new(rnd() * 50.0 - 25.0, rnd() * 50.0 - 25.0);
            assert_eq!(p.contains(q), point_in_ring(&ring, q), "{q:?}");
        }
        for v in &ring {
            assert!(p.contains(*v));
        }
    }

    #[test]
    fn pruned_projection_agrees_with_a_plain_scan() {
        let pts: Vec<Vec2> = (0..200)
            .map(|i| {
                let a = i as f64 * 0.04;
                Vec2::new(30.0 * a.cos() + i as f64 * 0.2, 30.0 * a.sin())
            })
            .collect();
        let pl = Polyline::new(pts.clone()).unwrap();
        let mut rnd = uniform(99);
        for _ in 0..2000 {
            let q = Vec2::new(rnd() * 120.0 - 50.0, rnd() * 100.0 - 50.0);
            let got = pl.project(q);
            let brute = pts
                .windows(2)
                .map(|w| point_segment_distance(q, w[0], w[1]))
                .fold(f64::INFINITY, f64::min);
            assert!((got.distance - brute).abs() < 1e-9, "{q:?}");
        }
    }

    #[test]
    fn grid_accelerated_containment_agrees_with_the_ring_test() {
        let ring: Vec<Vec2> = (0..90)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 90.0;
                let r = if i % 2 == 0 { 20.0 } else { 9.0 };
                Vec2::new(r * a.cos(), r * a.sin())
            })
            .collect();
        let p = Polygon::new(ring.clone()).unwrap();
        for i in 0..200 {
            for j in 0..200 {
                let q = Vec2::new(-22.0 + i as f64 * 0.22, -22.0 + j as f64 * 0.22);
                assert_eq!(p.contains(q), point_in_ring(&ring, q), "{q:?}");
            }
        }
    }

    #[test]
    fn oriented_box_corners_are_fl_rl_rr_fr() {
        let b = OrientedBox::new(Vec2::new(1.0, 2.0), std::f64::consts::FRAC_PI_2, 4.0, 2.0);
        let c = b.corners();
        // Heading +y: front is +y, left is −x.
        let expect = [
            Vec2::new(0.0, 4.0),
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 4.0),
        ];
        for (a, e) in c.iter().zip(expect) {
            assert!((*a - e).norm() < 1e-12, "{a:?} vs {e:?}");
        }
        assert!(signed_area(&c) > 0.0, "counter-clockwise");
    }

    #[test]
    fn sat_agrees_with_generic_ring_test() {
        let a = OrientedBox::new(Vec2::new(0.0, 0.0), 0.0, 4.0, 2.0).corners();
        let cases = [
            (OrientedBox::new(Vec2::new(3.9, 0.0), 0.0, 4.0, 2.0), true),
            (OrientedBox::new(Vec2::new(4.0, 0.0), 0.0, 4.0, 2.0), true), // touching
            (OrientedBox::new(Vec2::new(4.01, 0.0), 0.0, 4.0, 2.0), false),
            // Rotated 45° so its corner pokes into a's side.
            (
                OrientedBox::new(Vec2::new(0.0, 1.6), std::f64::consts::FRAC_PI_4, 1.0, 1.0),
                true,
            ),
            (
                OrientedBox::new(Vec2::new(0.0, 1.75), std::f64::consts::FRAC_PI_4, 1.0, 1.0),
                false,
            ),
            (
                OrientedBox::new(Vec2::new(2.6, 1.6), std::f64::consts::FRAC_PI_4, 1.0, 1.0),
                false,
            ),
            // Contained entirely.
            (OrientedBox::new(Vec2::new(0.2, 0.1), 0.3, 0.5, 0.5), true),
        ];
        for (b, expect) in cases {
            let bc = b.corners();
            assert_eq!(convex_intersect(&a, &bc), expect, "{b:?}");
            assert_eq!(rings_intersect(&a, &bc), expect, "{b:?}");
        }
    }

    #[test]
    fn sat_agrees_with_the_generic_test_on_random_boxes() {
        let mut rnd = uniform(4242);
        let mut hits = 0;
        for _ in 0..5000 {
            let mut b = || {
                OrientedBox::new(
                    Vec2::new(rnd() * 10.0 - 5.0, rnd() * 10.0 - 5.0),
                    rnd() * 7.0 - 3.5,
                    0.2 + rnd() * 5.0,
                    0.2 + rnd() * 2.5,
                )
                .corners()
            };
            let (a, c) = (b(), b());
            let sat = convex_intersect(&a, &c);
            assert_eq!(sat, rings_intersect(&a, &c), "{a:?} {c:?}");
            assert_eq!(sat, convex_intersect(&c, &a), "symmetric");
            hits += sat as usize;
        }
        assert!(
            hits > 500 && hits < 4500,
            "both outcomes exercised ({hits})"
        );
    }

    #[test]
    fn segments_and_segment_vs_box() {
        let o = Vec2::new(0.0, 0.0);
        assert!(segments_intersect(
            o,
            Vec2::new(2.0, 2.0),
            Vec2::new(0.0, 2.0),
            Vec2::new(2.0, 0.0)
        ));
        assert!(!segments_intersect(
            o,
            Vec2::new(1.0, 0.0),
            Vec2::new(0.0, 1.0),
            Vec2::new(1.0, 1.0)
        ));
        // Collinear overlap and touching at an endpoint.
        assert!(segments_intersect(
            o,
            Vec2::new(2.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(3.0, 0.0)
        ));
        assert!(segments_intersect(
            o,
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 5.0)
        ));
        assert!(!segments_intersect(
            o,
            Vec2::new(1.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(3.0, 0.0)
        ));
        let b = OrientedBox::new(Vec2::new(5.0, 0.0), 0.0, 2.0, 2.0).corners();
        assert!(segment_intersects_convex(
            Vec2::new(4.0, -3.0),
            Vec2::new(4.0, 3.0),
            &b
        ));
        assert!(!segment_intersects_convex(
            Vec2::new(3.0, -3.0),
            Vec2::new(3.0, 3.0),
            &b
        ));
        assert!(segment_intersects_convex(
            Vec2::new(4.5, 0.0),
            Vec2::new(5.0, 0.0),
            &b
        ));
    }

    #[test]
    fn non_convex_ring_intersection() {
        let u = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(3.0, 0.0),
            Vec2::new(3.0, 3.0),
            Vec2::new(2.0, 3.0),
            Vec2::new(2.0, 1.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 3.0),
            Vec2::new(0.0, 3.0),
        ];
        let p = Polygon::new(u).unwrap();
        assert!(
            !p.intersects_ring(&square(Vec2::new(1.5, 2.2), 0.3)),
            "inside the notch"
        );
        assert!(p.intersects_ring(&square(Vec2::new(1.5, 1.2), 0.3)));
        assert!(
            p.intersects_ring(&square(Vec2::new(0.5, 0.5), 0.1)),
            "fully inside"
        );
        assert!(
            p.intersects_ring(&square(Vec2::new(1.5, 1.5), 5.0)),
            "fully around"
        );
    }

    #[test]
    fn polyline_projection_sampling_and_degenerates() {
        assert!(matches!(
            Polyline::new(vec![Vec2::new(1.0, 1.0), Vec2::new(1.0, 1.0)]),
            Err(SimError::Degenerate { .. })
        ));
        assert!(Polyline::new(vec![Vec2::new(1.0, 1.0)]).is_err());
        let pl = Polyline::new(vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(10.0, 10.0),
        ])
        .unwrap();
        assert_eq!(pl.length(), 20.0);
        let p = pl.project(Vec2::new(5.0, 2.0));
        assert!((p.s - 5.0).abs() < 1e-12 && (p.lateral - 2.0).abs() < 1e-12);
        let p = pl.project(Vec2::new(12.0, 5.0));
        assert!((p.s - 15.0).abs() < 1e-12 && (p.lateral + 2.0).abs() < 1e-12);
        let p = pl.project(Vec2::new(-3.0, 4.0));
        assert!(
            p.s == 0.0 && (p.distance - 5.0).abs() < 1e-12,
            "clamped at the start"
        );
        let (q, h) = pl.sample(15.0);
        assert!((q - Vec2::new(10.0, 5.0)).norm() < 1e-12);
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let (q, _) = pl.sample(-2.0);
        assert!((q - Vec2::new(-2.0, 0.0)).norm() < 1e-12, "extrapolated");
        let strip = pl.buffer(2.0).unwrap();
        assert!(strip.contains(Vec2::new(5.0, 0.9)));
        assert!(!strip.contains(Vec2::new(5.0, 1.1)));
    }
}
