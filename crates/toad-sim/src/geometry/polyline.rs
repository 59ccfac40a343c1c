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
    /// Runs of up to [`GROUP`] chains (indices into `chains`) with the boxes around theirs: a
    /// long route's projection skips most chains a group at a time.
    groups: Vec<(Aabb, u32, u32)>,
}

/// Chains per group of [`Polyline`]'s second level of boxes.
const GROUP: usize = 8;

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
        let groups = (0..chains.len())
            .step_by(GROUP)
            .map(|first| {
                let end = (first + GROUP).min(chains.len());
                // The box of the chains' points: the same minima and maxima as theirs.
                let (from, to) = (chains[first].1 as usize, chains[end - 1].2 as usize);
                (Aabb::of(&points[from..=to]), first as u32, end as u32)
            })
            .collect();
        Ok(Self {
            points,
            cumulative,
            chains,
            groups,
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
        if self.groups.len() <= 1 || !(p.x.is_finite() && p.y.is_finite()) {
            return self.project_by_chains(p);
        }
        // The chain boxes' search of `project_by_chains`, the same chains visited in the same
        // order, with the groups' boxes skipping runs of chains it would skip one by one: a
        // group's box holds its chains' boxes, so its lower bound is at most theirs (the
        // roundings of the bound are monotonic in the box).
        let lower = |bb: &Aabb| box_lower_bound(bb, p);
        // The chain of least bound (the first of equals), from the group of least bound on.
        let nearest_group = (0..self.groups.len())
            .min_by(|&a, &b| lower(&self.groups[a].0).total_cmp(&lower(&self.groups[b].0)))
            .unwrap_or(0);
        let (mut first, mut first_lower) = (usize::MAX, f64::INFINITY);
        let visit = |g: usize, first: &mut usize, first_lower: &mut f64| {
            let (_, c0, c1) = self.groups[g];
            for c in c0 as usize..c1 as usize {
                let l = lower(&self.chains[c].0);
                if l < *first_lower || (l == *first_lower && c < *first) {
                    (*first, *first_lower) = (c, l);
                }
            }
        };
        visit(nearest_group, &mut first, &mut first_lower);
        for g in 0..self.groups.len() {
            // A group whose bound equals the least may hold an earlier chain of that bound.
            if g != nearest_group && lower(&self.groups[g].0) <= first_lower {
                visit(g, &mut first, &mut first_lower);
            }
        }
        let mut best = Nearest::default();
        let (_, s0, e0) = self.chains[first];
        self.scan_segments(p, s0 as usize, e0 as usize, &mut best);
        for (group_box, c0, c1) in &self.groups {
            if lower(group_box) > best.d2 {
                continue;
            }
            for k in *c0 as usize..*c1 as usize {
                let (bb, s, e) = &self.chains[k];
                if k != first && lower(bb) <= best.d2 {
                    self.scan_segments(p, *s as usize, *e as usize, &mut best);
                }
            }
        }
        self.projection_at(p, best)
    }

    /// Segments `i0..i1`'s closest point to `p` where nearer than `best` (the first of equals).
    fn scan_segments(&self, p: Vec2, i0: usize, i1: usize, best: &mut Nearest) {
        for i in i0..i1 {
            let (a, b) = (self.points[i], self.points[i + 1]);
            let d = b - a;
            let len = self.cumulative[i + 1] - self.cumulative[i];
            let t = ((p - a).dot(d) / (len * len)).clamp(0.0, 1.0);
            let d2 = (p - (a + d * t)).norm2();
            if d2 < best.d2 {
                *best = Nearest { d2, segment: i, t };
            }
        }
    }

    /// The projection of `p` at its nearest segment and fraction.
    fn projection_at(&self, p: Vec2, best: Nearest) -> Projection {
        let (best_i, best_t, best_d2) = (best.segment, best.t, best.d2);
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

    /// [`Polyline::project`] from the chains' boxes alone.
    fn project_by_chains(&self, p: Vec2) -> Projection {
        let lower = |bb: &Aabb| box_lower_bound(bb, p);
        // Start with the nearest box, then visit the others that could still hold a closer
        // point, in order (ties go to the nearest box's segment, then the earliest).
        let first = (0..self.chains.len())
            .min_by(|&a, &b| lower(&self.chains[a].0).total_cmp(&lower(&self.chains[b].0)))
            .unwrap_or(0);
        let mut best = Nearest::default();
        let (_, s0, e0) = self.chains[first];
        self.scan_segments(p, s0 as usize, e0 as usize, &mut best);
        for (k, (bb, s, e)) in self.chains.iter().enumerate() {
            if k != first && lower(bb) <= best.d2 {
                self.scan_segments(p, *s as usize, *e as usize, &mut best);
            }
        }
        self.projection_at(p, best)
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

/// The squared distance from `p` to box `bb`: a lower bound for anything inside.
fn box_lower_bound(bb: &Aabb, p: Vec2) -> f64 {
    let dx = (bb.min.x - p.x).max(p.x - bb.max.x).max(0.0);
    let dy = (bb.min.y - p.y).max(p.y - bb.max.y).max(0.0);
    dx * dx + dy * dy
}

/// The nearest segment found so far in a projection.
#[derive(Debug, Clone, Copy)]
struct Nearest {
    /// Squared distance.
    d2: f64,
    segment: usize,
    /// Fraction along the segment.
    t: f64,
}

impl Default for Nearest {
    fn default() -> Self {
        Nearest {
            d2: f64::INFINITY,
            segment: 0,
            t: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn bits(p: Projection) -> [u64; 4] {
        [p.s, p.distance, p.lateral, p.heading].map(f64::to_bits)
    }

    proptest! {
        /// The groups' search is the chains' search, bit for bit: long random walks (many
        /// groups) with sharp turns, and out-and-back routes whose legs are equally far from
        /// points midway (ties between chains of different groups); queries anywhere around,
        /// on vertices and midway between the legs.
        #[test]
        fn the_grouped_projection_is_the_chained_one(
            turns in proptest::collection::vec((-1.5f64..1.5, 0.5f64..6.0), 70..400),
            out_and_back in any::<bool>(),
            queries in proptest::collection::vec((0u8..3, -1.0f64..1.0, -1.0f64..1.0), 32),
        ) {
            let (mut at, mut heading) = (Vec2::new(0.0, 0.0), 0.0);
            let mut points = vec![at];
            if out_and_back {
                // Straight out along x, a turn, and straight back 8 m to the left.
                let n = turns.len() / 2;
                points = (0..=n).map(|i| Vec2::new(3.0 * i as f64, 0.0)).collect();
                points.extend((0..=n).rev().map(|i| Vec2::new(3.0 * i as f64, 8.0)));
            } else {
                for &(turn, step) in &turns {
                    heading += turn;
                    at = at + Vec2::from_angle(heading) * step;
                    points.push(at);
                }
            }
            let line = Polyline::new(points).unwrap();
            prop_assert!(line.groups.len() > 1);
            let bb = Aabb::of(&line.points);
            for (kind, u, v) in queries {
                let p = match kind {
                    0 => Vec2::new(
                        bb.min.x - 20.0 + (u + 1.0) * 0.5 * (bb.max.x - bb.min.x + 40.0),
                        bb.min.y - 20.0 + (v + 1.0) * 0.5 * (bb.max.y - bb.min.y + 40.0),
                    ),
                    1 => line.points[((u + 1.0) * 0.5 * (line.points.len() - 1) as f64) as usize],
                    _ => Vec2::new((u + 1.0) * 0.5 * (bb.max.x - bb.min.x) + bb.min.x, 4.0),
                };
                prop_assert_eq!(bits(line.project(p)), bits(line.project_by_chains(p)), "p = {:?}", p);
            }
        }
    }
}
