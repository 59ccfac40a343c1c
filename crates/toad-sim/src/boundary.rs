//! The outline of the union of a map's drivable areas (what DAC tests), as polylines with the
//! drivable area on their left.
//!
//! Each area polygon is walked counter-clockwise (interior on the left) in pieces of at most
//! [`BOUNDARY_STEP`]; a piece is dropped when its midpoint, nudged [`NUDGE`] outward, lies inside
//! another area: the piece is then a shared or covered edge, inside the union. Where a polygon's
//! outline changes between kept and dropped, the change is located by bisection, so runs end
//! where the other area begins (not up to a piece later). Consecutive kept pieces form runs,
//! resampled at most [`BOUNDARY_STEP`] apart with the polygon's corners kept.

use crate::geometry::{Aabb, Vec2, point_segment_distance};
use crate::scene::{Area, Map};

/// Largest distance between consecutive boundary points (m).
pub const BOUNDARY_STEP: f64 = 3.0;
/// How far outward a boundary sample is moved to ask whether another area is there (m).
const NUDGE: f64 = 0.3;
/// A run bends at a vertex turning more than this (rad): the vertex is kept when resampling.
const CORNER: f64 = 0.1;
/// Bisection steps locating a change of classification along an edge (2⁻³⁰ of the edge).
const BISECT_STEPS: usize = 30;

/// One piece of an area's outline: edge `edge` from parameter `t0` to `t1`.
#[derive(Debug, Clone, Copy)]
struct Piece {
    edge: usize,
    t0: f64,
    t1: f64,
    keep: bool,
}

impl Map {
    /// The outline of the union of [`Map::areas`]: polylines (each ≥ 2 points, at most
    /// 3 m apart, polygon corners kept) oriented so that the drivable area is on the **left**
    /// of the direction of travel. Edges two areas share, and edges inside another area, are
    /// left out; so is everything farther than `range` metres from the origin (the ego at
    /// t = 0), which also ends a run there. See the module documentation of `boundary.rs` for the
    /// method.
    pub fn drivable_boundary(&self, range: f64) -> Vec<Vec<Vec2>> {
        boundary_runs(&self.areas, range)
    }
}

fn aabb_distance(bb: &Aabb, p: Vec2) -> f64 {
    let dx = (bb.min.x - p.x).max(p.x - bb.max.x).max(0.0);
    let dy = (bb.min.y - p.y).max(p.y - bb.max.y).max(0.0);
    dx.hypot(dy)
}

fn boundary_runs(areas: &[Area], range: f64) -> Vec<Vec<Vec2>> {
    let origin = Vec2::new(0.0, 0.0);
    let mut runs = Vec::new();
    for (ai, area) in areas.iter().enumerate() {
        let bb = area.polygon.aabb();
        // Written so that a NaN range skips every area.
        let near = aabb_distance(bb, origin) <= range;
        if !near {
            continue;
        }
        // Only areas near this one can cover a nudged sample.
        let grown = Aabb {
            min: bb.min - Vec2::new(1.0, 1.0),
            max: bb.max + Vec2::new(1.0, 1.0),
        };
        let others: Vec<&Area> = areas
            .iter()
            .enumerate()
            .filter(|(j, a)| *j != ai && a.polygon.aabb().overlaps(&grown))
            .map(|(_, a)| a)
            .collect();
        runs.extend(polygon_runs(area.polygon.vertices(), &others, range));
    }
    runs
}

/// The kept runs of one counter-clockwise ring against the `others` areas; pieces farther than
/// `range` from the origin are left out unclassified (they would be tokens nobody keeps).
fn polygon_runs(v: &[Vec2], others: &[&Area], range: f64) -> Vec<Vec<Vec2>> {
    let n = v.len();
    if n < 3 {
        return Vec::new();
    }
    let origin = Vec2::new(0.0, 0.0);
    let point = |edge: usize, t: f64| v[edge] + (v[(edge + 1) % n] - v[edge]) * t;
    // Kept: the sample nudged outward (to the right of a counter-clockwise edge) is in no other
    // area.
    let kept = |edge: usize, t: f64| {
        let d = v[(edge + 1) % n] - v[edge];
        let len = d.norm();
        if len <= 0.0 {
            return true;
        }
        let q = point(edge, t) + Vec2::new(d.y, -d.x) * (NUDGE / len);
        !others.iter().any(|a| a.polygon.contains(q))
    };
    // Where along `edge` between `lo` (classified `from`) and `hi` the classification changes.
    let bisect = |edge: usize, mut lo: f64, mut hi: f64, from: bool| {
        for _ in 0..BISECT_STEPS {
            let mid = 0.5 * (lo + hi);
            if kept(edge, mid) == from {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    };
    let mut pieces: Vec<Piece> = Vec::new();
    for edge in 0..n {
        let len = (v[(edge + 1) % n] - v[edge]).norm();
        let k = (len / BOUNDARY_STEP).ceil().clamp(1.0, 1e6) as usize;
        for j in 0..k {
            let (t0, t1) = (j as f64 / k as f64, (j + 1) as f64 / k as f64);
            let near = point_segment_distance(origin, point(edge, t0), point(edge, t1)) <= range;
            pieces.push(Piece {
                edge,
                t0,
                t1,
                keep: near && kept(edge, 0.5 * (t0 + t1)),
            });
        }
    }
    if pieces.iter().all(|p| !p.keep) {
        return Vec::new();
    }
    // Move every change of classification to where it happens.
    let m = pieces.len();
    let mut extra = Vec::new();
    for k in 0..m {
        let (a, b) = (pieces[k], pieces[(k + 1) % m]);
        if a.keep == b.keep {
            continue;
        }
        let (mid_a, mid_b) = (0.5 * (a.t0 + a.t1), 0.5 * (b.t0 + b.t1));
        if a.edge == b.edge {
            let t = bisect(a.edge, mid_a, mid_b, a.keep);
            pieces[k].t1 = t;
            pieces[(k + 1) % m].t0 = t;
            continue;
        }
        // The change is before, at or after the vertex between the two edges.
        let near = |edge: usize| {
            let len = (v[(edge + 1) % n] - v[edge]).norm();
            (1e-3 / len.max(1e-9)).min(0.25)
        };
        let (ea, eb) = (near(a.edge), near(b.edge));
        if kept(a.edge, 1.0 - ea) != a.keep {
            let t = bisect(a.edge, mid_a, 1.0 - ea, a.keep);
            pieces[k].t1 = t;
            extra.push(Piece {
                edge: a.edge,
                t0: t,
                t1: 1.0,
                keep: b.keep,
            });
        } else if kept(b.edge, eb) != b.keep {
            let t = bisect(b.edge, eb, mid_b, a.keep);
            pieces[(k + 1) % m].t0 = t;
            extra.push(Piece {
                edge: b.edge,
                t0: 0.0,
                t1: t,
                keep: a.keep,
            });
        }
    }
    pieces.extend(extra);
    pieces.sort_by(|p, q| p.edge.cmp(&q.edge).then(p.t0.total_cmp(&q.t0)));
    let m = pieces.len();
    // Start a run after a dropped piece (or at vertex 0 when the whole ring is kept).
    let start = (0..m)
        .find(|&k| pieces[k].keep && !pieces[(k + m - 1) % m].keep)
        .unwrap_or(0);
    let mut runs = Vec::new();
    let mut current: Vec<Vec2> = Vec::new();
    for step in 0..m {
        let p = pieces[(start + step) % m];
        if !p.keep {
            if current.len() >= 2 {
                runs.push(resample(&current));
            }
            current.clear();
            continue;
        }
        if current.is_empty() {
            current.push(point(p.edge, p.t0));
        }
        let end = if p.t1 >= 1.0 {
            v[(p.edge + 1) % n]
        } else {
            point(p.edge, p.t1)
        };
        if current.last().is_none_or(|l| (end - *l).norm() > 1e-9) {
            current.push(end);
        }
    }
    if current.len() >= 2 {
        runs.push(resample(&current));
    }
    runs
}

/// `run` resampled at most [`BOUNDARY_STEP`] apart along its length, keeping its end points and
/// the vertices where it turns by more than [`CORNER`].
fn resample(run: &[Vec2]) -> Vec<Vec2> {
    let n = run.len();
    let mut out = vec![run[0]];
    let mut stretch = vec![run[0]];
    for i in 1..n {
        stretch.push(run[i]);
        let corner = i + 1 < n && {
            let (a, b) = (run[i] - run[i - 1], run[i + 1] - run[i]);
            b.cross(a).abs().atan2(a.dot(b)) > CORNER
        };
        if i + 1 == n || corner {
            // The stretch up to here, at equal arc-length steps.
            let mut cum = vec![0.0];
            for w in stretch.windows(2) {
                cum.push(cum[cum.len() - 1] + (w[1] - w[0]).norm());
            }
            let total = cum[cum.len() - 1];
            let k = (total / BOUNDARY_STEP).ceil().clamp(1.0, 1e6) as usize;
            let mut seg = 0;
            for j in 1..k {
                let s = total * j as f64 / k as f64;
                while seg + 2 < cum.len() && cum[seg + 1] < s {
                    seg += 1;
                }
                let len = cum[seg + 1] - cum[seg];
                let t = if len > 0.0 { (s - cum[seg]) / len } else { 0.0 };
                out.push(stretch[seg] + (stretch[seg + 1] - stretch[seg]) * t);
            }
            out.push(run[i]);
            stretch.clear();
            stretch.push(run[i]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Polygon;
    use crate::scene::AreaKind;

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Area {
        Area {
            kind: AreaKind::Roadblock,
            polygon: Polygon::new(vec![
                Vec2::new(x0, y0),
                Vec2::new(x1, y0),
                Vec2::new(x1, y1),
                Vec2::new(x0, y1),
            ])
            .unwrap(),
        }
    }

    #[test]
    fn a_lone_rectangle_is_one_closed_counter_clockwise_run() {
        let runs = boundary_runs(&[rect(0.0, 0.0, 10.0, 4.0)], 100.0);
        assert_eq!(runs.len(), 1);
        let r = &runs[0];
        assert_eq!(r.first(), r.last(), "closed");
        assert!(
            r.windows(2)
                .all(|w| (w[1] - w[0]).norm() <= BOUNDARY_STEP + 1e-9)
        );
        // The corners are points of the run; 10 m edges become 4 pieces of 2.5 m.
        for c in [
            Vec2::new(10.0, 0.0),
            Vec2::new(10.0, 4.0),
            Vec2::new(0.0, 4.0),
        ] {
            assert!(r.iter().any(|p| (*p - c).norm() < 1e-12), "{c:?}");
        }
        assert_eq!(r.len(), 4 + 2 + 4 + 2 + 1);
        assert!(crate::geometry::signed_area(&r[..r.len() - 1]) > 0.0);
    }

    #[test]
    fn shared_and_partly_shared_edges_are_left_out_exactly() {
        // Two strips sharing y = 4, and a square whose west edge half touches the right strip.
        let areas = [
            rect(0.0, 0.0, 20.0, 4.0),
            rect(0.0, 4.0, 20.0, 8.0),
            rect(20.0, -6.0, 30.0, 6.0),
        ];
        let runs = boundary_runs(&areas, 100.0);
        let pts: Vec<Vec2> = runs.iter().flatten().copied().collect();
        // Nothing on the shared line y = 4 strictly inside x ∈ (0, 20).
        assert!(
            !pts.iter()
                .any(|p| (p.y - 4.0).abs() < 1e-9 && p.x > 1e-9 && p.x < 20.0 - 1e-9)
        );
        // The square's west edge is kept only below y = 0 (x = 20, y ∈ [−6, 0]); above y = 6 it
        // is inside neither; between 0 and 6 it is shared with the strips.
        for r in &runs {
            for w in r.windows(2) {
                let mid = (w[0] + w[1]) * 0.5;
                if (mid.x - 20.0).abs() < 1e-9 {
                    assert!(mid.y < 0.0 || mid.y > 6.0, "{w:?}");
                }
            }
        }
        let end = pts
            .iter()
            .filter(|p| (p.x - 20.0).abs() < 1e-9 && p.y <= 0.0)
            .map(|p| p.y)
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(
            end.abs() < 1e-6,
            "the kept part ends where the strip begins ({end})"
        );
        // A far-away area is skipped.
        assert!(boundary_runs(&[rect(500.0, 0.0, 510.0, 4.0)], 200.0).is_empty());
    }
}
