//! Tests on bare rings and segments (vertex slices): signed area, point in ring, distances,
//! crossings and the separating-axis test.

use super::{GEOM_EPS, Vec2};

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
