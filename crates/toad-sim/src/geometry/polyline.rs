//! [`Polyline`]: a validated polyline with arc length, projection, sampling, offsets and
//! buffering, and the densifying helper.

use serde::{Deserialize, Serialize};

use super::polygon::Polygon;
use super::{Aabb, CHAIN, Vec2, check_range};
use crate::SimError;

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
    /// A polyline from its points. Errors: a non-finite point or one beyond
    /// [`MAX_COORD`](super::MAX_COORD), fewer than 2 distinct points (which includes a
    /// zero-length line).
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
