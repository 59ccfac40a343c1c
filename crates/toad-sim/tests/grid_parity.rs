//! Parity of the grid-indexed `Polygon::contains` with the plain crossing-number test
//! `point_in_ring` (no grid, no edge chains) on random polygons: star-shaped and concave, any
//! size from centimetres to kilometres, far from the origin, with query points spread over the
//! bounding box, on edges, on and near vertices, and just off edges (inside and out, at distances
//! around the boundary tolerance and the grid's edge padding).

use proptest::prelude::*;
use toad_sim::geometry::{Polygon, Vec2, point_in_ring};

/// A star-shaped ring: vertex i at angle 2πi/n (jittered) and radius r_i, around `centre`.
fn ring(centre: Vec2, scale: f64, radii: &[f64], jitter: &[f64]) -> Vec<Vec2> {
    let n = radii.len();
    (0..n)
        .map(|i| {
            let a = (i as f64 + 0.45 * jitter[i]) * std::f64::consts::TAU / n as f64;
            centre + Vec2::from_angle(a) * (scale * radii[i])
        })
        .collect()
}

fn polygon_strategy() -> impl Strategy<Value = (Vec<Vec2>, f64)> {
    (3usize..48).prop_flat_map(|n| {
        (
            -1e5..1e5f64,
            -1e5..1e5f64,
            prop_oneof![Just(0.05), Just(1.0), Just(30.0), 0.01..2000.0f64],
            prop::collection::vec(0.05..1.0f64, n),
            prop::collection::vec(-1.0..1.0f64, n),
        )
            .prop_map(|(cx, cy, scale, radii, jitter)| {
                (ring(Vec2::new(cx, cy), scale, &radii, &jitter), scale)
            })
    })
}

/// Whether `p` lies on the border of the boundary band (distance GEOM_EPS from an edge) up to
/// rounding. Both tests count points within GEOM_EPS of an edge as inside, but they walk the
/// edges in opposite directions, and the computed distance of the same point to a–b and to b–a
/// differs by rounding: about |coordinate|·ε per operation, which at 1e5 m is ~2 % of GEOM_EPS
/// (1e-9 m). Found in CI: 0.998e-9 one way, 1.0008e-9 the other. Such points are skipped; the
/// slack is 16 roundings of the largest coordinate involved.
fn on_the_band_border(ring: &[Vec2], p: Vec2) -> bool {
    use toad_sim::geometry::{GEOM_EPS, point_segment_distance};
    let n = ring.len();
    (0..n).any(|i| {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        let scale = [p.x, p.y, a.x, a.y, b.x, b.y]
            .iter()
            .fold(1.0f64, |m, c| m.max(c.abs()));
        let slack = 16.0 * scale * f64::EPSILON;
        [
            point_segment_distance(p, a, b),
            point_segment_distance(p, b, a),
        ]
        .iter()
        .any(|d| (d - GEOM_EPS).abs() <= slack)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn grid_containment_matches_the_crossing_number_test(
        (raw, scale) in polygon_strategy(),
        uniform in prop::collection::vec((0.0..1.0f64, 0.0..1.0f64), 64),
        on_edge in prop::collection::vec((any::<prop::sample::Index>(), 0.0..=1.0f64), 32),
        near in prop::collection::vec(
            (any::<prop::sample::Index>(), 0.0..1.0f64, -1.0..1.0f64, -12i32..-3),
            64,
        ),
    ) {
        let Ok(poly) = Polygon::new(raw) else {
            return Ok(());
        };
        let v = poly.vertices().to_vec();
        let n = v.len();
        let bb = *poly.aabb();
        let mut points = Vec::new();
        // Spread over the bounding box and a margin around it.
        for (u, w) in uniform {
            let (dx, dy) = (bb.max.x - bb.min.x, bb.max.y - bb.min.y);
            points.push(Vec2::new(
                bb.min.x - 0.1 * dx + 1.2 * dx * u,
                bb.min.y - 0.1 * dy + 1.2 * dy * w,
            ));
        }
        // On edges (up to rounding) and exactly on vertices.
        for (i, t) in on_edge {
            let i = i.index(n);
            let (a, b) = (v[i], v[(i + 1) % n]);
            points.push(a + (b - a) * t);
            points.push(a);
        }
        // Off an edge along its normal by ±10^e (relative to the polygon's size), and near a
        // vertex by the same offsets.
        for (i, t, side, e) in near {
            let i = i.index(n);
            let (a, b) = (v[i], v[(i + 1) % n]);
            let d = b - a;
            let normal = d.perp() * (1.0 / d.norm());
            let off = side * 10f64.powi(e) * scale.max(1.0);
            points.push(a + d * t + normal * off);
            points.push(a + Vec2::new(off, -0.7 * off));
            // Neighbours a few centimetres away: they share an edge cell's sub-cell with the
            // point, whose side the first query there memoises.
            let c = a + d * t + normal * (0.2 * side * scale.min(1.0));
            for (dx, dy) in [(0.0, 0.0), (0.03, 0.01), (-0.02, 0.04), (0.06, -0.05)] {
                points.push(c + Vec2::new(dx, dy) * scale.min(1.0));
            }
        }
        // Twice, the second time in the opposite order (with what the first pass memoised).
        let twice = points.iter().chain(points.iter().rev());
        for &p in twice {
            if on_the_band_border(&v, p) {
                continue;
            }
            prop_assert_eq!(poly.contains(p), point_in_ring(&v, p), "point {:?} of {:?}", p, v);
        }
    }
}

#[test]
fn edges_and_vertices_of_an_axis_aligned_l_count_as_inside() {
    // Horizontal and vertical edges lie along grid rows and columns: the cases a scanline
    // classification gets wrong first.
    let v = vec![
        Vec2::new(0.0, 0.0),
        Vec2::new(4.0, 0.0),
        Vec2::new(4.0, 1.0),
        Vec2::new(1.0, 1.0),
        Vec2::new(1.0, 4.0),
        Vec2::new(0.0, 4.0),
    ];
    let poly = Polygon::new(v.clone()).unwrap();
    // Twice: the second sweep answers from the sub-cells the first one memoised.
    for _ in 0..2 {
        for i in 0..=400 {
            for j in 0..=400 {
                let p = Vec2::new(-0.5 + i as f64 * 0.0125, -0.5 + j as f64 * 0.0125);
                assert_eq!(poly.contains(p), point_in_ring(&v, p), "{p:?}");
            }
        }
    }
}
