//! Point in polygon with the coarse occupancy grid (`Polygon::contains`: grid cell first, the
//! chained crossing-number test only in cells the boundary touches) next to the plain
//! crossing-number test without any index (`point_in_ring`), on a concave star (90 vertices)
//! and a long winding corridor (the shape of a drivable area, 402 vertices). 4 096 query points
//! spread over the bounding box per iteration; one run, so the ratios compare.
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use toad_sim::geometry::{Polygon, Vec2, point_in_ring};

fn star() -> Vec<Vec2> {
    (0..90)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 90.0;
            let r = if i % 2 == 0 { 20.0 } else { 9.0 };
            Vec2::new(r * a.cos(), r * a.sin())
        })
        .collect()
}

/// A 4 m-wide band around a sine-shaped centreline 200 m long.
fn corridor() -> Vec<Vec2> {
    let centre = |s: f64| Vec2::new(s, 15.0 * (s / 25.0).sin());
    let n = 200;
    let side = |k: usize, sign: f64| {
        let s = k as f64;
        let t = centre(s + 0.5) - centre(s - 0.5);
        let normal = Vec2::new(-t.y, t.x) * (1.0 / t.norm());
        centre(s) + normal * (2.0 * sign)
    };
    let mut ring: Vec<Vec2> = (0..=n).map(|k| side(k, -1.0)).collect();
    ring.extend((0..=n).rev().map(|k| side(k, 1.0)));
    ring
}

fn bench(c: &mut Criterion) {
    for (name, ring) in [("star_90", star()), ("corridor_402", corridor())] {
        let poly = Polygon::new(ring.clone()).expect("polygon");
        let bb = *poly.aabb();
        let (w, h) = (bb.max.x - bb.min.x, bb.max.y - bb.min.y);
        // A 64 × 64 lattice, offset so that no point sits exactly on a cell border.
        let points: Vec<Vec2> = (0..64 * 64)
            .map(|i| {
                let (ix, iy) = ((i % 64) as f64 + 0.37, (i / 64) as f64 + 0.61);
                Vec2::new(bb.min.x + w * ix / 64.0, bb.min.y + h * iy / 64.0)
            })
            .collect();
        let mut group = c.benchmark_group(format!("point_in_polygon_{name}_4096"));
        group.bench_function("grid", |b| {
            b.iter(|| {
                points
                    .iter()
                    .filter(|&&p| poly.contains(black_box(p)))
                    .count()
            })
        });
        group.bench_function("no_index", |b| {
            b.iter(|| {
                points
                    .iter()
                    .filter(|&&p| point_in_ring(black_box(&ring), p))
                    .count()
            })
        });
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
