//! Seeded random placement of bodies without overlap (rejection sampling with a bounded number
//! of attempts, so an impossible request fails with an error instead of looping).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::sim::{Rect, SimError, Vec2};

/// Attempts per body before giving up.
const ATTEMPTS_PER_BODY: usize = 2_000;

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
    let margin = radius + clearance;
    let inner_half = region.half_extents - Vec2::new(margin, margin);
    if inner_half.x < 0.0 || inner_half.y < 0.0 {
        return Err(SimError::config(field, format!("region is too small for agents of radius {radius}")));
    }
    let inner = Rect::new(region.center, inner_half);
    let mut out: Vec<Vec2> = Vec::new();
    for _ in 0..count {
        let mut placed = false;
        for _ in 0..ATTEMPTS_PER_BODY {
            let p = uniform_in(rng, &inner);
            if out.iter().all(|q| (p - *q).norm() >= spacing) {
                out.push(p);
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(SimError::config(
                field,
                format!("could not place {count} agents {spacing} m apart in the region"),
            ));
        }
    }
    Ok(out)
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
    let inner_half = region.half_extents - half_extents;
    if inner_half.x < 0.0 || inner_half.y < 0.0 {
        return Err(SimError::config(field, "obstacles are larger than their region"));
    }
    let inner = Rect::new(region.center, inner_half);
    let mut out: Vec<Rect> = Vec::new();
    for k in 0..count {
        let mut placed = false;
        for _ in 0..ATTEMPTS_PER_BODY {
            let r = Rect::new(uniform_in(rng, &inner), half_extents);
            if out.iter().chain(avoid).all(|q| !r.aabb_near(q, gap)) {
                out.push(r);
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(SimError::config(
                field,
                format!("could not place obstacle {} of {count} without overlap: too many for the region", k + 1),
            ));
        }
    }
    Ok(out)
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
