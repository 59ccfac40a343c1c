//! [`PolygonIndex`]: one grid over a region that says, per cell, which polygons of a set touch
//! it and which hold it wholly, so that "which of these polygons contain p" costs one cell
//! lookup plus an exact test only for the polygons whose boundary passes through p's cell.
//!
//! A scene's lanes and drivable areas are long curved strips whose bounding boxes overlap
//! everywhere, and each of the ego's 41 poses per scored trajectory asks about all of them:
//! per polygon, its own grid ([`Polygon::contains`]) is cheap, but the queries are many. The
//! answers are those of [`Polygon::contains`], bit for bit: a cell is "inside" only when no
//! boundary comes within the padding of it and its centre is inside, and every other polygon
//! the cell lists is asked exactly.

use super::polygon::{PAD, clamped_cell, lower, upper};
use super::{Aabb, Polygon, Vec2};

/// One polygon touching a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Entry {
    /// Its position in the set the index was built from.
    pub(crate) polygon: u32,
    /// The whole cell is inside it (no exact test needed).
    pub(crate) inside: bool,
}

/// Which polygons of a set may contain a point of a region (see the module doc).
#[derive(Debug, Clone, Default)]
pub(crate) struct PolygonIndex {
    origin: Vec2,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// Per cell, where its entries start in `entries` (and one more: the end).
    starts: Vec<u32>,
    entries: Vec<Entry>,
}

impl PolygonIndex {
    /// The index of `polygons` over `region`, in square cells of at least `min_cell` metres
    /// and at most `max_cells` of them.
    pub(crate) fn new<'a>(
        polygons: impl IntoIterator<Item = &'a Polygon>,
        region: &Aabb,
        min_cell: f64,
        max_cells: usize,
    ) -> PolygonIndex {
        let (w, h) = (region.max.x - region.min.x, region.max.y - region.min.y);
        let cell = (w * h / max_cells.max(1) as f64)
            .sqrt()
            .max(min_cell)
            .max(1e-3);
        let nx = ((w / cell).floor() as usize + 1).max(1);
        let ny = ((h / cell).floor() as usize + 1).max(1);
        let mut index = PolygonIndex {
            origin: region.min,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            starts: Vec::new(),
            entries: Vec::new(),
        };
        // (cell, entry) pairs, then grouped by cell. `edge` marks one polygon's edge cells
        // (and is cleared through `marked` after it), so only the cells near a polygon are
        // visited, never its whole bounding box.
        let mut found: Vec<(u32, Entry)> = Vec::new();
        let mut edge = vec![false; nx * ny];
        let mut marked: Vec<u32> = Vec::new();
        let mut xs = Vec::new();
        let margin = cell + 4.0 * PAD;
        let area = Aabb {
            min: Vec2::new(region.min.x - margin, region.min.y - margin),
            max: Vec2::new(region.max.x + margin, region.max.y + margin),
        };
        for (i, polygon) in polygons.into_iter().enumerate() {
            let bb = polygon.aabb();
            if !bb.overlaps(&area) {
                continue;
            }
            let polygon_index = i as u32;
            // Edge cells: every cell a padded piece of the boundary (clipped to the region with
            // a cell's margin) overlaps.
            polygon.pieces_within(&area, 0.5 * cell, &mut |p, q| {
                let ((jx0, jy0), (jx1, jy1)) = (
                    index.cell_of(lower(p, q), -PAD),
                    index.cell_of(upper(p, q), PAD),
                );
                for iy in jy0..=jy1 {
                    for ix in jx0..=jx1 {
                        let c = iy * nx + ix;
                        if !edge[c] {
                            edge[c] = true;
                            marked.push(c as u32);
                        }
                    }
                }
            });
            for &c in &marked {
                let entry = Entry {
                    polygon: polygon_index,
                    inside: false,
                };
                found.push((c, entry));
            }
            // The other cells by the crossing parity at their centre, as Polygon's own grid:
            // inside when an odd number of crossings lie at or left of it, that is, between
            // the sorted crossings 2j and 2j + 1 (a closed ring crosses a line an even number
            // of times).
            let (_, iy0) = index.cell_of(bb.min, -PAD);
            let (_, iy1) = index.cell_of(bb.max, PAD);
            for iy in iy0..=iy1 {
                let yc = index.origin.y + (iy as f64 + 0.5) * cell;
                polygon.crossings(yc, &mut xs);
                xs.sort_by(f64::total_cmp);
                for span in xs.chunks_exact(2) {
                    let centre = |ix: usize| index.origin.x + (ix as f64 + 0.5) * cell;
                    // From a cell at or before the span's start, the first centre in it.
                    let (mut ix, _) = index.cell_of(Vec2::new(span[0], yc), -cell);
                    while ix < nx && centre(ix) < span[0] {
                        ix += 1;
                    }
                    while ix < nx && centre(ix) < span[1] {
                        let c = iy * nx + ix;
                        if !edge[c] {
                            let entry = Entry {
                                polygon: polygon_index,
                                inside: true,
                            };
                            found.push((c as u32, entry));
                        }
                        ix += 1;
                    }
                }
            }
            for &c in &marked {
                edge[c as usize] = false;
            }
            marked.clear();
        }
        // Group by cell (stable: each cell's polygons stay in set order).
        let cells = nx * ny;
        let mut starts = vec![0u32; cells + 1];
        for (c, _) in &found {
            starts[*c as usize + 1] += 1;
        }
        for c in 0..cells {
            starts[c + 1] += starts[c];
        }
        let mut next = starts.clone();
        let mut entries = vec![
            Entry {
                polygon: 0,
                inside: false
            };
            found.len()
        ];
        for (c, e) in found {
            let at = &mut next[c as usize];
            entries[*at as usize] = e;
            *at += 1;
        }
        index.starts = starts;
        index.entries = entries;
        index
    }

    /// The cell holding `p + (pad, pad)`, clamped to the grid (Polygon's grid arithmetic).
    fn cell_of(&self, p: Vec2, pad: f64) -> (usize, usize) {
        clamped_cell(p, pad, self.origin, self.inv_cell, (self.nx, self.ny))
    }

    /// The polygons that may contain `p`, in set order: the others certainly do not. `None`
    /// when `p` is outside the region, where the index knows nothing.
    #[inline]
    pub(crate) fn candidates(&self, p: Vec2) -> Option<&[Entry]> {
        let fx = (p.x - self.origin.x) * self.inv_cell;
        let fy = (p.y - self.origin.y) * self.inv_cell;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        if ix >= self.nx || iy >= self.ny {
            return None;
        }
        let c = iy * self.nx + ix;
        Some(&self.entries[self.starts[c] as usize..self.starts[c + 1] as usize])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A curved strip (a lane) of width `width` around an arc of radius `radius`.
    fn strip(radius: f64, width: f64, sweep: f64, offset: Vec2) -> Polygon {
        let n = 40;
        let at = |r: f64, k: usize| {
            let t = sweep * k as f64 / n as f64;
            offset + Vec2::new(r * t.sin(), radius - r * t.cos())
        };
        let mut v: Vec<Vec2> = (0..=n).map(|k| at(radius - 0.5 * width, k)).collect();
        v.extend((0..=n).rev().map(|k| at(radius + 0.5 * width, k)));
        Polygon::new(v).unwrap()
    }

    fn polygons() -> Vec<Polygon> {
        vec![
            strip(80.0, 3.5, 1.2, Vec2::new(-10.0, -1.75)),
            strip(83.5, 3.5, 1.2, Vec2::new(-10.0, -1.75)),
            strip(81.75, 7.0, 1.1, Vec2::new(-12.0, -1.75)),
            Polygon::new(vec![
                Vec2::new(-5.0, -5.0),
                Vec2::new(5.0, -5.0),
                Vec2::new(5.0, 5.0),
                Vec2::new(-5.0, 5.0),
            ])
            .unwrap(),
            // Reaches far outside the region.
            strip(400.0, 4.0, 2.0, Vec2::new(-300.0, 20.0)),
        ]
    }

    fn exact(polygons: &[Polygon], p: Vec2) -> Vec<usize> {
        (0..polygons.len())
            .filter(|&i| polygons[i].contains(p))
            .collect()
    }

    fn indexed(index: &PolygonIndex, polygons: &[Polygon], p: Vec2) -> Option<Vec<usize>> {
        let entries = index.candidates(p)?;
        Some(
            entries
                .iter()
                .filter(|e| e.inside || polygons[e.polygon as usize].contains(p))
                .map(|e| e.polygon as usize)
                .collect(),
        )
    }

    fn region() -> Aabb {
        Aabb {
            min: Vec2::new(-60.0, -60.0),
            max: Vec2::new(60.0, 60.0),
        }
    }

    proptest! {
        /// Anywhere in the region, the polygons the index finds are exactly those that
        /// contain the point, whatever the cell size; outside it the index says so.
        #[test]
        fn finds_exactly_the_containing_polygons(
            x in -80.0f64..80.0,
            y in -80.0f64..80.0,
            min_cell in prop::sample::select(vec![0.3, 1.0, 2.5]),
        ) {
            let polygons = polygons();
            let index = PolygonIndex::new(&polygons, &region(), min_cell, 1 << 14);
            let p = Vec2::new(x, y);
            match indexed(&index, &polygons, p) {
                Some(found) => prop_assert_eq!(found, exact(&polygons, p)),
                None => prop_assert!(!(-60.0..=60.0).contains(&x) || !(-60.0..=60.0).contains(&y)),
            }
        }

        /// Points on and within a hair of the boundaries (where the padding matters): the
        /// same answers as the exact test.
        #[test]
        fn boundaries_are_answered_exactly(
            edge in 0usize..80,
            t in 0.0f64..1.0,
            nudge in prop::sample::select(vec![0.0, 1e-12, -1e-12, 5e-10, -5e-10, 2e-9, -2e-9]),
            which in 0usize..5,
        ) {
            let polygons = polygons();
            let index = PolygonIndex::new(&polygons, &region(), 1.0, 1 << 14);
            let v = polygons[which].vertices();
            let (a, b) = (v[edge % v.len()], v[(edge + 1) % v.len()]);
            let normal = (b - a).perp() * (1.0 / (b - a).norm());
            let p = a + (b - a) * t + normal * nudge;
            if let Some(found) = indexed(&index, &polygons, p) {
                prop_assert_eq!(found, exact(&polygons, p));
            }
        }
    }

    /// Wholly inside cells exist (the shortcut is taken) and lists stay short.
    #[test]
    fn most_queries_need_no_exact_test() {
        let polygons = polygons();
        let index = PolygonIndex::new(&polygons, &region(), 1.0, 1 << 14);
        let inside = index.entries.iter().filter(|e| e.inside).count();
        assert!(
            inside > index.entries.len() / 3,
            "{inside} of {}",
            index.entries.len()
        );
        let longest = index.starts.windows(2).map(|w| w[1] - w[0]).max().unwrap();
        assert!(longest <= 4, "{longest}");
    }
}
