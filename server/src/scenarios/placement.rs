//! Seeded random placement of bodies without overlap (rejection sampling with a bounded number
//! of attempts, so an impossible request fails with an error instead of looping).
//!
//! Bodies placed one after another can jam: the first ones leave no room for the last although
//! the region holds them all (18 obstacles in the online region did so for one episode seed of
//! a training run, which stopped at that reset, 24 December 2026). A call that jams starts its own
//! bodies again, drawing on from the same generator, up to [`RESTARTS`] times, so a seed that
//! placed everything at the first pass keeps its layout bit for bit, and a jammed seed gets a
//! layout of its own, the same every time.

use std::collections::HashMap;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::sim::{Rect, SimError, Vec2};

/// Attempts per body before the pass counts as jammed.
const ATTEMPTS_PER_BODY: usize = 2_000;

/// Passes of one call after the first before giving up (each draws on from the generator).
pub const RESTARTS: usize = 20;

/// A uniform point in `region`.
pub fn uniform_in(rng: &mut ChaCha8Rng, region: &Rect) -> Vec2 {
    let lo = region.min();
    let hi = region.max();
    Vec2::new(rng.random_range(lo.x..=hi.x), rng.random_range(lo.y..=hi.y))
}

/// `count` disc centres inside `region` (each disc of `radius` at least `clearance` from the
/// region's boundary) with centres at least `spacing` apart.
pub fn discs_in_region(
    rng: &mut ChaCha8Rng,
    region: &Rect,
    count: usize,
    radius: f64,
    clearance: f64,
    spacing: f64,
    field: &str,
) -> Result<Vec<Vec2>, SimError> {
    let mut placed = PlacedDiscs::new(spacing);
    placed.add_in_region(rng, region, count, radius, clearance, field)?;
    Ok(placed.centres)
}

/// `count` rectangles of `half_extents` inside `region`, at least `gap` apart from each other
/// and from every rectangle in `avoid`.
pub fn rects_in_region(
    rng: &mut ChaCha8Rng,
    region: &Rect,
    count: usize,
    half_extents: Vec2,
    gap: f64,
    avoid: &[Rect],
    field: &str,
) -> Result<Vec<Rect>, SimError> {
    let mut placed = PlacedRects::new(half_extents, gap);
    placed.add_in_region(rng, region, count, avoid, field)?;
    Ok(placed.rects)
}

/// Disc centres placed so far, at least `spacing` apart: each candidate is tested against the
/// centres in its own and the 8 neighbouring cells only (cells are a little larger than
/// `spacing`), so placing `n` discs costs O(n) tests rather than O(n²). Whether a candidate is
/// accepted is exactly what testing it against every centre would say, so the random draws,
/// and the layout, are the same as with that test.
pub struct PlacedDiscs {
    pub centres: Vec<Vec2>,
    spacing: f64,
    index: CellIndex,
}

impl PlacedDiscs {
    pub fn new(spacing: f64) -> Self {
        Self { centres: Vec::new(), spacing, index: CellIndex::new(spacing) }
    }

    /// Adds `count` discs of `radius` inside `region`, each at least `clearance` from its
    /// boundary and `spacing` from every disc placed before (in this call or an earlier one).
    pub fn add_in_region(
        &mut self,
        rng: &mut ChaCha8Rng,
        region: &Rect,
        count: usize,
        radius: f64,
        clearance: f64,
        field: &str,
    ) -> Result<(), SimError> {
        let margin = radius + clearance;
        let inner_half = region.half_extents - Vec2::new(margin, margin);
        if inner_half.x < 0.0 || inner_half.y < 0.0 {
            return Err(SimError::config(field, format!("region is too small for agents of radius {radius}")));
        }
        let inner = Rect::new(region.center, inner_half);
        let before = self.centres.len();
        for _ in 0..=RESTARTS {
            if self.pass(rng, &inner, count) {
                return Ok(());
            }
            self.truncate(before);
        }
        Err(SimError::config(
            field,
            format!(
                "could not place {count} agents {} m apart in the region ({} passes jammed)",
                self.spacing,
                RESTARTS + 1
            ),
        ))
    }

    /// One pass: `count` discs in turn, each with up to [`ATTEMPTS_PER_BODY`] draws; false if one found no room.
    fn pass(&mut self, rng: &mut ChaCha8Rng, inner: &Rect, count: usize) -> bool {
        let spacing = self.spacing;
        for _ in 0..count {
            let mut placed = false;
            for _ in 0..ATTEMPTS_PER_BODY {
                let p = uniform_in(rng, inner);
                let centres = &self.centres;
                if !self.index.any_near(p, |k| (p - centres[k]).norm() < spacing) {
                    self.index.insert(p, self.centres.len());
                    self.centres.push(p);
                    placed = true;
                    break;
                }
            }
            if !placed {
                return false;
            }
        }
        true
    }

    /// Keeps the first `len` discs (a jammed pass's are dropped).
    fn truncate(&mut self, len: usize) {
        self.centres.truncate(len);
        self.index = CellIndex::new(self.spacing);
        for (k, &p) in self.centres.iter().enumerate() {
            self.index.insert(p, k);
        }
    }
}

/// Rectangles of one size placed so far, at least `gap` apart (indexed like [`PlacedDiscs`]).
pub struct PlacedRects {
    pub rects: Vec<Rect>,
    half_extents: Vec2,
    gap: f64,
    index: CellIndex,
}

impl PlacedRects {
    pub fn new(half_extents: Vec2, gap: f64) -> Self {
        let mut placed = Self { rects: Vec::new(), half_extents, gap, index: CellIndex::new(0.0) };
        placed.index = CellIndex::new(placed.reach());
        placed
    }

    /// Adds `count` rectangles inside `region`, at least `gap` from every rectangle placed
    /// before (in this call or an earlier one) and from every rectangle in `avoid`.
    pub fn add_in_region(
        &mut self,
        rng: &mut ChaCha8Rng,
        region: &Rect,
        count: usize,
        avoid: &[Rect],
        field: &str,
    ) -> Result<(), SimError> {
        let half_extents = self.half_extents;
        let inner_half = region.half_extents - half_extents;
        if inner_half.x < 0.0 || inner_half.y < 0.0 {
            return Err(SimError::config(field, "obstacles are larger than their region"));
        }
        let inner = Rect::new(region.center, inner_half);
        let before = self.rects.len();
        let mut most = 0;
        for _ in 0..=RESTARTS {
            let placed = self.pass(rng, &inner, count, avoid);
            if placed == count {
                return Ok(());
            }
            most = most.max(placed);
            self.truncate(before);
        }
        Err(SimError::config(
            field,
            format!(
                "could not place obstacle {} of {count} without overlap: too many for the region ({} passes jammed)",
                most + 1,
                RESTARTS + 1
            ),
        ))
    }

    /// One pass: `count` rectangles in turn, each with up to [`ATTEMPTS_PER_BODY`] draws; how
    /// many it placed before one found no room (`count`: all).
    fn pass(&mut self, rng: &mut ChaCha8Rng, inner: &Rect, count: usize, avoid: &[Rect]) -> usize {
        let (half_extents, gap) = (self.half_extents, self.gap);
        for k in 0..count {
            let mut placed = false;
            for _ in 0..ATTEMPTS_PER_BODY {
                let r = Rect::new(uniform_in(rng, inner), half_extents);
                let rects = &self.rects;
                if !avoid.iter().any(|q| r.aabb_near(q, gap))
                    && !self.index.any_near(r.center, |i| r.aabb_near(&rects[i], gap))
                {
                    self.index.insert(r.center, self.rects.len());
                    self.rects.push(r);
                    placed = true;
                    break;
                }
            }
            if !placed {
                return k;
            }
        }
        count
    }

    /// Keeps the first `len` rectangles (a jammed pass's are dropped).
    fn truncate(&mut self, len: usize) {
        self.rects.truncate(len);
        self.index = CellIndex::new(self.reach());
        for (k, r) in self.rects.iter().enumerate() {
            self.index.insert(r.center, k);
        }
    }

    /// Two rectangles closer than `gap` have centres within this on each axis.
    fn reach(&self) -> f64 {
        2.0 * self.half_extents.x.max(self.half_extents.y) + self.gap
    }
}

/// Points hashed into square cells of at least `reach`: every point within `reach` of a query
/// (on each axis) lies in the query's cell or one of its 8 neighbours. Unbounded (a map of the
/// occupied cells), so a sparse region costs nothing; the map's order is never observed.
struct CellIndex {
    cell: f64,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl CellIndex {
    fn new(reach: f64) -> Self {
        // 0.1 % larger than the reach, so that rounding in the division cannot push a point
        // within reach two cells away; the floor keeps a zero reach finite.
        Self { cell: (reach * 1.001).max(1e-9), cells: HashMap::new() }
    }

    fn key(&self, p: Vec2) -> (i64, i64) {
        // `as` saturates: far-out coordinates share an edge cell, which stays correct.
        ((p.x / self.cell).floor() as i64, (p.y / self.cell).floor() as i64)
    }

    fn insert(&mut self, p: Vec2, item: usize) {
        let key = self.key(p);
        self.cells.entry(key).or_default().push(item);
    }

    /// Whether `hit` holds for any item in the cells around `p`.
    fn any_near(&self, p: Vec2, mut hit: impl FnMut(usize) -> bool) -> bool {
        let (cx, cy) = self.key(p);
        for y in cy.saturating_sub(1)..=cy.saturating_add(1) {
            for x in cx.saturating_sub(1)..=cx.saturating_add(1) {
                if self.cells.get(&(x, y)).is_some_and(|items| items.iter().any(|&k| hit(k))) {
                    return true;
                }
            }
        }
        false
    }
}

/// An axis-aligned region in config files: `{ min = [x, y], max = [x, y] }`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Region {
    pub const fn new(min: [f64; 2], max: [f64; 2]) -> Self {
        Self { min, max }
    }

    pub fn rect(&self) -> Rect {
        Rect::from_corners(Vec2::new(self.min[0], self.min[1]), Vec2::new(self.max[0], self.max[1]))
    }

    /// Fails unless the region is finite and non-empty.
    pub fn validate(&self, field: &str) -> Result<(), SimError> {
        let ok = self.min.iter().chain(&self.max).all(|v| v.is_finite() && v.abs() <= super::checks::MAX_COORDINATE)
            && self.max[0] > self.min[0]
            && self.max[1] > self.min[1];
        if ok {
            Ok(())
        } else {
            Err(SimError::config(
                field,
                format!(
                    "needs min < max with |coordinates| <= {:e}, got min {:?} max {:?}",
                    super::checks::MAX_COORDINATE,
                    self.min,
                    self.max
                ),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    /// Two unit squares in a 2.5 × 1 strip: the second fits unless the first lands in the middle
    /// third of its range, so one pass jams for about a third of the seeds.
    fn two_in_a_strip(seed: u64) -> Result<Vec<Rect>, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let region = Rect::from_corners(Vec2::new(0.0, 0.0), Vec2::new(2.5, 1.0));
        rects_in_region(&mut rng, &region, 2, Vec2::new(0.5, 0.5), 0.0, &[], "test")
    }

    #[test]
    fn a_jammed_pass_starts_again_and_every_seed_places_its_bodies() {
        let mut jammed_at_first = 0;
        for seed in 0..300 {
            let rects = two_in_a_strip(seed).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            assert_eq!(rects.len(), 2);
            assert!(!rects[0].aabb_near(&rects[1], 0.0), "seed {seed}: {rects:?} overlap");
            // One pass alone, as the placement before restarts did.
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let inner = Rect::new(Vec2::new(1.25, 0.5), Vec2::new(0.75, 0.0));
            jammed_at_first +=
                usize::from(PlacedRects::new(Vec2::new(0.5, 0.5), 0.0).pass(&mut rng, &inner, 2, &[]) < 2);
        }
        assert!((60..=140).contains(&jammed_at_first), "{jammed_at_first} of 300 first passes jammed");
        assert_eq!(two_in_a_strip(7).unwrap(), two_in_a_strip(7).unwrap(), "the same seed, the same layout");
    }

    #[test]
    fn an_impossible_request_still_fails_with_the_passes_named() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let region = Rect::from_corners(Vec2::new(0.0, 0.0), Vec2::new(2.5, 1.0));
        let e = rects_in_region(&mut rng, &region, 3, Vec2::new(0.5, 0.5), 0.0, &[], "test").unwrap_err();
        assert!(
            e.to_string().contains("could not place obstacle 3 of 3") && e.to_string().contains("passes jammed"),
            "{e}"
        );
        let e = discs_in_region(&mut rng, &region, 50, 0.1, 0.0, 1.0, "test").unwrap_err();
        assert!(e.to_string().contains("could not place 50 agents"), "{e}");
    }
}
