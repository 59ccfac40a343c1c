//! Planar geometry: points, validated polygons and polylines, oriented boxes, and the intersection
//! tests the metrics need.
//!
//! Conventions: metres, radians counter-clockwise from +x. "Touching" counts as intersecting (as
//! shapely's `intersects`, which nuPlan uses). Point-in-polygon counts the boundary as inside.
//!
//! This file holds points, boxes and the coordinate bounds scenes obey; the tests on bare rings
//! and segments are in `ring.rs`, [`Polygon`] (with its coarse grid index) in `polygon.rs` and
//! [`Polyline`] in `polyline.rs`, all re-exported here.

use serde::{Deserialize, Serialize};

use crate::SimError;

mod index;
mod polygon;
mod polyline;
mod ring;

pub(crate) use index::PolygonIndex;
pub use polygon::Polygon;
pub(crate) use polyline::densify;
pub use polyline::{Polyline, Projection};
pub use ring::{
    convex_intersect, point_in_ring, point_segment_distance, point_segment_distance2,
    rings_intersect, segment_intersects_convex, segments_intersect, signed_area,
};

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

/// Edges per chain in the pruning indexes of [`Polygon`] and [`Polyline`].
const CHAIN: usize = 8;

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

#[cfg(test)]
mod tests {
    use super::*;

    /// A seeded stream of uniform numbers in [0, 1).
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        move || rng.random_range(0.0..1.0)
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
