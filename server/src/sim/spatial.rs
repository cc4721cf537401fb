//! A uniform-grid spatial index, rebuilt every step (obstacles move).
//!
//! Cells are stored in compressed form (`starts` offsets into `items`), items within a cell in
//! ascending index order, and queries visit cells row by row: results never depend on anything
//! but the positions, so the step stays deterministic. Build and query cost are linear in the
//! number of bodies for bounded density.

use super::geometry::Vec2;

/// At most this many cells per axis; beyond it cells grow instead (sparse, huge worlds).
const MAX_CELLS_PER_AXIS: usize = 2048;
/// At most this many cells per item (plus a small floor): a sparse world gets coarser cells
/// rather than a rebuild cost proportional to its area.
const MAX_CELLS_PER_ITEM: usize = 4;
const MIN_CELL_BUDGET: usize = 256;

#[derive(Clone, Debug, Default)]
pub struct UniformGrid {
    origin: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    starts: Vec<u32>,
    items: Vec<u32>,
    /// For a points index: the points, in the order of `items` (a query reads them
    /// contiguously instead of gathering from the caller's bodies).
    points: Vec<Vec2>,
    // Scratch: per item, its cell range (for boxes) or its single cell (for points).
    scratch: Vec<(u32, u32, u32, u32)>,
    fill: Vec<u32>,
    cursor: Vec<u32>,
}

impl UniformGrid {
    fn layout(&mut self, min: Vec2, max: Vec2, cell: f64, items: usize) {
        let extent = (max - min).map(|e| e.max(1e-9));
        let budget = (items * MAX_CELLS_PER_ITEM).max(MIN_CELL_BUDGET) as f64;
        let cell = cell
            .max(extent.x / MAX_CELLS_PER_AXIS as f64)
            .max(extent.y / MAX_CELLS_PER_AXIS as f64)
            .max((extent.x * extent.y / budget).sqrt());
        self.origin = min;
        self.cell = cell;
        self.nx = ((extent.x / cell).floor() as usize + 1).min(MAX_CELLS_PER_AXIS + 1);
        self.ny = ((extent.y / cell).floor() as usize + 1).min(MAX_CELLS_PER_AXIS + 1);
    }

    #[inline]
    fn coord(&self, v: f64, origin: f64, n: usize) -> usize {
        // Truncation is floor for the non-negative values that reach the cast (and avoids a
        // libm call without SSE4.1).
        let c = (v - origin) / self.cell;
        if c <= 0.0 {
            0
        } else {
            (c as usize).min(n - 1)
        }
    }

    /// Rebuilds the index over axis-aligned boxes `(min, max)`; a box is listed in every cell
    /// it overlaps. `cell` is the desired cell edge length.
    pub fn rebuild_boxes(&mut self, boxes: impl Iterator<Item = (Vec2, Vec2)> + Clone, cell: f64) {
        let mut lo = Vec2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        let mut count = 0usize;
        for (a, b) in boxes.clone() {
            lo = lo.inf(&a);
            hi = hi.sup(&b);
            count += 1;
        }
        if count == 0 {
            lo = Vec2::zeros();
            hi = Vec2::zeros();
        }
        self.layout(lo, hi, cell, count);
        self.scratch.clear();
        let cells = self.nx * self.ny;
        self.starts.clear();
        self.starts.resize(cells + 1, 0);
        for (a, b) in boxes {
            let r = (
                self.coord(a.x, self.origin.x, self.nx) as u32,
                self.coord(b.x, self.origin.x, self.nx) as u32,
                self.coord(a.y, self.origin.y, self.ny) as u32,
                self.coord(b.y, self.origin.y, self.ny) as u32,
            );
            for y in r.2..=r.3 {
                for x in r.0..=r.1 {
                    self.starts[y as usize * self.nx + x as usize + 1] += 1;
                }
            }
            self.scratch.push(r);
        }
        for i in 0..cells {
            self.starts[i + 1] += self.starts[i];
        }
        self.items.clear();
        self.items.resize(self.starts[cells] as usize, 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.starts[..cells]);
        let fill = &mut self.fill;
        for (item, r) in self.scratch.iter().enumerate() {
            for y in r.2..=r.3 {
                for x in r.0..=r.1 {
                    let c = y as usize * self.nx + x as usize;
                    self.items[fill[c] as usize] = item as u32;
                    fill[c] += 1;
                }
            }
        }
    }

    /// Rebuilds the index over points (one cell each; a faster path than boxes).
    pub fn rebuild_points(&mut self, points: impl Iterator<Item = Vec2> + Clone, cell: f64) {
        let mut lo = Vec2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        let mut count = 0usize;
        for p in points.clone() {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
            count += 1;
        }
        if count == 0 {
            lo = Vec2::zeros();
            hi = Vec2::zeros();
        }
        self.layout(lo, hi, cell, count);
        let cells = self.nx * self.ny;
        self.starts.clear();
        self.starts.resize(cells + 1, 0);
        self.fill.clear();
        for p in points.clone() {
            let c =
                (self.coord(p.y, self.origin.y, self.ny) * self.nx + self.coord(p.x, self.origin.x, self.nx)) as u32;
            self.fill.push(c);
            self.starts[c as usize + 1] += 1;
        }
        for i in 0..cells {
            self.starts[i + 1] += self.starts[i];
        }
        self.items.clear();
        self.items.resize(count, 0);
        self.points.clear();
        self.points.resize(count, Vec2::zeros());
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.starts[..cells]);
        for ((item, &c), p) in self.fill.iter().enumerate().zip(points) {
            let cursor = &mut self.cursor[c as usize];
            self.items[*cursor as usize] = item as u32;
            self.points[*cursor as usize] = p;
            *cursor += 1;
        }
    }

    /// For an index built by [`Self::rebuild_points`]: calls `f(item, point)` with every point
    /// in cells overlapping the disc's bounding box, in the order of [`Self::for_each_near`].
    /// The points are read from the index, in cell order, rather than gathered from the
    /// caller's bodies (measured 3–7 % faster on the planner's neighbour search).
    #[inline]
    pub fn for_each_point_near(&self, center: Vec2, radius: f64, mut f: impl FnMut(usize, Vec2)) {
        if self.items.is_empty() {
            return;
        }
        let x0 = self.coord(center.x - radius, self.origin.x, self.nx);
        let x1 = self.coord(center.x + radius, self.origin.x, self.nx);
        let y0 = self.coord(center.y - radius, self.origin.y, self.ny);
        let y1 = self.coord(center.y + radius, self.origin.y, self.ny);
        for y in y0..=y1 {
            let row = y * self.nx;
            let (s, e) = (self.starts[row + x0] as usize, self.starts[row + x1 + 1] as usize);
            for (&item, &p) in self.items[s..e].iter().zip(&self.points[s..e]) {
                f(item as usize, p);
            }
        }
    }

    /// Calls `f` with every item listed in a cell overlapping the box `min`–`max`. Items that
    /// span several cells (boxes) may be reported more than once.
    #[inline]
    pub fn for_each_in_box(&self, min: Vec2, max: Vec2, mut f: impl FnMut(usize)) {
        if self.items.is_empty() {
            return;
        }
        let x0 = self.coord(min.x, self.origin.x, self.nx);
        let x1 = self.coord(max.x, self.origin.x, self.nx);
        let y0 = self.coord(min.y, self.origin.y, self.ny);
        let y1 = self.coord(max.y, self.origin.y, self.ny);
        for y in y0..=y1 {
            let row = y * self.nx;
            let (s, e) = (self.starts[row + x0] as usize, self.starts[row + x1 + 1] as usize);
            for &item in &self.items[s..e] {
                f(item as usize);
            }
        }
    }

    /// Calls `f` with every item in cells overlapping the disc's bounding box.
    #[inline]
    pub fn for_each_near(&self, center: Vec2, radius: f64, f: impl FnMut(usize)) {
        let r = Vec2::new(radius, radius);
        self.for_each_in_box(center - r, center + r, f);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_exactly_the_points_in_range() {
        let pts: Vec<Vec2> = (0..400).map(|i| Vec2::new((i % 20) as f64 * 0.7, (i / 20) as f64 * 0.7)).collect();
        let mut g = UniformGrid::default();
        g.rebuild_points(pts.iter().copied(), 1.0);
        let q = Vec2::new(5.0, 5.0);
        let mut found = Vec::new();
        g.for_each_near(q, 2.0, |i| {
            if (pts[i] - q).norm() < 2.0 {
                found.push(i)
            }
        });
        found.sort();
        let brute: Vec<usize> = (0..pts.len()).filter(|&i| (pts[i] - q).norm() < 2.0).collect();
        assert_eq!(found, brute);
        assert!(!found.is_empty());
    }

    #[test]
    fn point_queries_give_the_items_and_their_points_in_order() {
        // Scattered points (a fixed LCG), so that cells hold several, out of index order.
        let mut x: u64 = 7;
        let mut next = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 * 30.0
        };
        let pts: Vec<Vec2> = (0..500).map(|_| Vec2::new(next(), next())).collect();
        let mut g = UniformGrid::default();
        g.rebuild_points(pts.iter().copied(), 2.0);
        for q in [Vec2::new(3.0, 4.0), Vec2::new(15.0, 15.0), Vec2::new(29.0, 1.0)] {
            let (mut items, mut pairs) = (Vec::new(), Vec::new());
            g.for_each_near(q, 2.5, |i| items.push(i));
            g.for_each_point_near(q, 2.5, |i, p| pairs.push((i, p)));
            assert!(items.len() > 3);
            assert_eq!(pairs.iter().map(|&(i, _)| i).collect::<Vec<_>>(), items);
            assert!(pairs.iter().all(|&(i, p)| p == pts[i]));
        }
    }

    #[test]
    fn boxes_spanning_cells_are_found() {
        let boxes = [(Vec2::new(0.0, 0.0), Vec2::new(5.0, 0.5)), (Vec2::new(8.0, 8.0), Vec2::new(9.0, 9.0))];
        let mut g = UniformGrid::default();
        g.rebuild_boxes(boxes.iter().copied(), 1.0);
        let mut hits = Vec::new();
        g.for_each_near(Vec2::new(4.5, 1.0), 0.6, |i| hits.push(i));
        assert!(hits.contains(&0));
        assert!(!hits.contains(&1));
    }
}
