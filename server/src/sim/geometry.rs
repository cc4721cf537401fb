//! Plane geometry shared by the planner, the contact checks and the scenarios.
//!
//! Vectors are `nalgebra::Vector2<f64>`; shapes and overlap queries come from parry2d (f64 build).

use nalgebra::{Isometry2, Vector2};
use parry2d_f64::query;
use parry2d_f64::shape::{Ball, Cuboid};
use serde::{Deserialize, Serialize};

/// A 2-D vector in metres or metres per second.
pub type Vec2 = Vector2<f64>;

/// Tolerance of the planner's geometric predicates (RVO2's `RVO_EPSILON`).
pub const ORCA_EPSILON: f64 = 1e-5;

/// Penetration depth below which two bodies count as touching, not overlapping (metres).
/// Obstacles in the offline grid share cell edges exactly; that is contact, not collision.
pub const CONTACT_TOLERANCE: f64 = 1e-7;

/// The 2-D cross product `a.x * b.y - a.y * b.x`.
#[inline]
pub fn det(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Signed area test: positive when `c` lies left of the directed line `a → b`.
#[inline]
pub fn left_of(a: Vec2, b: Vec2, c: Vec2) -> f64 {
    det(a - c, b - a)
}

/// Squared distance from `c` to the segment `a–b`.
#[inline]
pub fn dist_sq_point_segment(a: Vec2, b: Vec2, c: Vec2) -> f64 {
    let ab = b - a;
    let r = (c - a).dot(&ab) / ab.norm_squared();
    if r < 0.0 {
        (c - a).norm_squared()
    } else if r > 1.0 {
        (c - b).norm_squared()
    } else {
        (c - (a + r * ab)).norm_squared()
    }
}

/// Scales `v` down to length `max_len` if it is longer.
#[inline]
pub fn clamp_norm(v: Vec2, max_len: f64) -> Vec2 {
    let n2 = v.norm_squared();
    if n2 > max_len * max_len {
        v * (max_len / n2.sqrt())
    } else {
        v
    }
}

/// An axis-aligned rectangle given by its centre and half extents.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    pub center: Vec2,
    pub half_extents: Vec2,
}

impl Rect {
    pub fn new(center: Vec2, half_extents: Vec2) -> Self {
        Self { center, half_extents }
    }

    /// The rectangle spanning `min`–`max`.
    pub fn from_corners(min: Vec2, max: Vec2) -> Self {
        Self { center: (min + max) * 0.5, half_extents: (max - min) * 0.5 }
    }

    pub fn min(&self) -> Vec2 {
        self.center - self.half_extents
    }

    pub fn max(&self) -> Vec2 {
        self.center + self.half_extents
    }

    pub fn area(&self) -> f64 {
        4.0 * self.half_extents.x * self.half_extents.y
    }

    pub fn translated(&self, by: Vec2) -> Self {
        Self { center: self.center + by, half_extents: self.half_extents }
    }

    /// Corners in counter-clockwise order, starting bottom-left (RVO2's polygon orientation).
    pub fn corners_ccw(&self) -> [Vec2; 4] {
        let (lo, hi) = (self.min(), self.max());
        [lo, Vec2::new(hi.x, lo.y), hi, Vec2::new(lo.x, hi.y)]
    }

    /// True when `inner` lies within `self` (up to the contact tolerance).
    pub fn contains_rect(&self, inner: &Rect) -> bool {
        let (lo, hi) = (self.min(), self.max());
        let (ilo, ihi) = (inner.min(), inner.max());
        ilo.x >= lo.x - CONTACT_TOLERANCE
            && ilo.y >= lo.y - CONTACT_TOLERANCE
            && ihi.x <= hi.x + CONTACT_TOLERANCE
            && ihi.y <= hi.y + CONTACT_TOLERANCE
    }

    /// True when the disc at `center` with `radius` lies within `self`.
    pub fn contains_disc(&self, center: Vec2, radius: f64) -> bool {
        let r = Vec2::new(radius, radius);
        self.contains_rect(&Rect::new(center, r))
    }

    /// True when the closed rectangles' interiors are closer than `margin` apart
    /// (a cheap axis-aligned pre-test before parry2d's exact query).
    pub fn aabb_near(&self, other: &Rect, margin: f64) -> bool {
        let d = (self.center - other.center).abs();
        let s = self.half_extents + other.half_extents;
        d.x < s.x + margin && d.y < s.y + margin
    }

    /// Squared distance from a point to this rectangle (0 inside).
    pub fn dist_sq_to_point(&self, p: Vec2) -> f64 {
        let d = (p - self.center).abs() - self.half_extents;
        let dx = d.x.max(0.0);
        let dy = d.y.max(0.0);
        dx * dx + dy * dy
    }
}

fn iso(at: Vec2) -> Isometry2<f64> {
    Isometry2::translation(at.x, at.y)
}

/// Penetration depth of a disc into a rectangle (parry2d contact query); `None` when apart
/// or merely touching. A disc whose centre is at least its radius from the rectangle cannot
/// overlap it, and is answered without the query (most pairs a grid query yields are such;
/// the generic query cost half of a Blocks step before this test).
#[inline]
pub fn disc_rect_penetration(center: Vec2, radius: f64, rect: &Rect) -> Option<f64> {
    if rect.dist_sq_to_point(center) >= radius * radius {
        return None;
    }
    let ball = Ball::new(radius);
    let cuboid = Cuboid::new(rect.half_extents);
    match query::contact(&iso(center), &ball, &iso(rect.center), &cuboid, 0.0) {
        Ok(Some(c)) if c.dist < -CONTACT_TOLERANCE => Some(-c.dist),
        _ => None,
    }
}

/// Penetration depth of two rectangles (parry2d contact query); `None` when apart or touching.
pub fn rect_rect_penetration(a: &Rect, b: &Rect) -> Option<f64> {
    if !a.aabb_near(b, 0.0) {
        return None;
    }
    let ca = Cuboid::new(a.half_extents);
    let cb = Cuboid::new(b.half_extents);
    match query::contact(&iso(a.center), &ca, &iso(b.center), &cb, 0.0) {
        Ok(Some(c)) if c.dist < -CONTACT_TOLERANCE => Some(-c.dist),
        _ => None,
    }
}

/// Half the width of the band around [`CONTACT_TOLERANCE`] within which the overlap tests below
/// ask parry2d: outside it the axis-aligned closed form decides, and parry2d's answer (GJK/EPA,
/// whose error on these shapes is rounding, far below this) would be the same.
const DECIDE_BAND: f64 = 0.5 * CONTACT_TOLERANCE;

/// Whether [`disc_rect_penetration`] is `Some`, decided in closed form unless the depth lies
/// within [`DECIDE_BAND`] of the tolerance.
#[inline]
pub fn disc_rect_overlaps(center: Vec2, radius: f64, rect: &Rect) -> bool {
    let d_sq = rect.dist_sq_to_point(center);
    if d_sq >= radius * radius {
        return false;
    }
    // Outside: depth = radius - distance; inside (distance 0): depth ≥ radius.
    let depth = radius - d_sq.sqrt();
    if depth > CONTACT_TOLERANCE + DECIDE_BAND {
        true
    } else if depth < CONTACT_TOLERANCE - DECIDE_BAND && d_sq > 0.0 {
        false
    } else {
        disc_rect_penetration(center, radius, rect).is_some()
    }
}

/// Whether [`rect_rect_penetration`] is `Some`: for axis-aligned rectangles the depth is the
/// smaller axis overlap, decided in closed form unless within [`DECIDE_BAND`] of the tolerance
/// (parry2d's generic query, GJK then EPA, cost half of a crowded online step before this).
#[inline]
pub fn rect_rect_overlaps(a: &Rect, b: &Rect) -> bool {
    let d = (a.center - b.center).abs();
    let s = a.half_extents + b.half_extents;
    let depth = (s.x - d.x).min(s.y - d.y);
    if depth > CONTACT_TOLERANCE + DECIDE_BAND {
        true
    } else if depth < CONTACT_TOLERANCE - DECIDE_BAND {
        false
    } else {
        rect_rect_penetration(a, b).is_some()
    }
}

/// Penetration depth of two discs; `None` when apart or touching.
#[inline]
pub fn disc_disc_penetration(a: Vec2, ra: f64, b: Vec2, rb: f64) -> Option<f64> {
    let depth = ra + rb - (a - b).norm();
    (depth > CONTACT_TOLERANCE).then_some(depth)
}

/// True when the capsule around segment `a–b` with `radius` overlaps the rectangle.
pub fn capsule_hits_rect(a: Vec2, b: Vec2, radius: f64, rect: &Rect) -> bool {
    let seg = parry2d_f64::shape::Segment::new(a.into(), b.into());
    let cuboid = Cuboid::new(rect.half_extents);
    match query::distance(&Isometry2::identity(), &seg, &iso(rect.center), &cuboid) {
        Ok(d) => d < radius - CONTACT_TOLERANCE,
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn touching_cells_are_not_overlapping() {
        let a = Rect::new(Vec2::new(0.5, 0.5), Vec2::new(0.5, 0.5));
        let b = Rect::new(Vec2::new(1.5, 0.5), Vec2::new(0.5, 0.5));
        assert_eq!(rect_rect_penetration(&a, &b), None);
        let c = b.translated(Vec2::new(-0.1, 0.0));
        assert!((rect_rect_penetration(&a, &c).unwrap() - 0.1).abs() < 1e-9);
    }

    #[test]
    fn disc_rect_depth() {
        let r = Rect::new(Vec2::new(0.0, 0.0), Vec2::new(1.0, 1.0));
        assert_eq!(disc_rect_penetration(Vec2::new(1.5, 0.0), 0.5, &r), None);
        let d = disc_rect_penetration(Vec2::new(1.4, 0.0), 0.5, &r).unwrap();
        assert!((d - 0.1).abs() < 1e-9);
    }

    /// The closed-form overlap tests answer as parry2d's queries do, also for depths right at
    /// the tolerance (the band) and for bodies that touch exactly.
    #[test]
    fn closed_form_overlaps_agree_with_parry() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut near, mut hits) = (0, 0);
        for k in 0..20_000 {
            let a = Rect::new(
                Vec2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)),
                Vec2::new(rng.random_range(0.05..1.0), rng.random_range(0.05..1.0)),
            );
            let mut b = Rect::new(
                Vec2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)),
                Vec2::new(rng.random_range(0.05..1.0), rng.random_range(0.05..1.0)),
            );
            if k % 3 == 0 {
                // Place b so that it overlaps a by about the tolerance along x (or touches).
                let depth = CONTACT_TOLERANCE * rng.random_range(0.0..2.0) * f64::from(k % 2 == 0);
                b.center.x = a.center.x + a.half_extents.x + b.half_extents.x - depth;
                b.center.y = a.center.y + rng.random_range(-0.5..0.5) * a.half_extents.y;
                near += 1;
            }
            assert_eq!(rect_rect_overlaps(&a, &b), rect_rect_penetration(&a, &b).is_some(), "{a:?} {b:?}");
            let r = rng.random_range(0.05..1.0);
            let mut p = Vec2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
            if k % 3 == 1 {
                let depth = CONTACT_TOLERANCE * rng.random_range(0.0..2.0);
                p = Vec2::new(a.center.x + a.half_extents.x + r - depth, a.center.y);
            }
            let got = disc_rect_overlaps(p, r, &a);
            assert_eq!(got, disc_rect_penetration(p, r, &a).is_some(), "{p:?} {r} {a:?}");
            hits += usize::from(got);
        }
        assert!(near > 5000 && hits > 1000, "{near} {hits}");
    }

    #[test]
    fn capsule_test() {
        let r = Rect::new(Vec2::new(0.0, 0.0), Vec2::new(0.5, 0.5));
        assert!(capsule_hits_rect(Vec2::new(-2.0, 0.7), Vec2::new(2.0, 0.7), 0.25, &r));
        assert!(!capsule_hits_rect(Vec2::new(-2.0, 0.8), Vec2::new(2.0, 0.8), 0.25, &r));
    }
}
