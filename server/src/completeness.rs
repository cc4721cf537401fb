//! The completeness conditions of the paper's Theorems 1 and 2 for a configuration.
//!
//! - Theorem 1 (offline): |E \ (Δ ∪ S ∪ D)| ≥ 2 · n · d_max · r̂, with d_max the largest
//!   distance between a point of S and a point of D and r̂ the largest agent radius.
//! - Theorem 2 (online): capacity Δ̇ ≥ 2 · n · r̂ · ‖v̂‖ (and E \ (Δ ∪ S ∪ D) ≠ ∅). The capacity,
//!   the largest obstacle area that can change per unit time, is Σ_j w⊥_j · u_max,j where
//!   w⊥_j = √(w² + h²) is the largest width a rectangle presents across its direction of motion;
//!   ‖v̂‖ is bounded by the agents' speed limit.
//!
//! Areas are exact for disjoint rectangles: obstacle area is clipped to the environment and
//! counted outside S ∪ D only, as the theorems assume Δ ⊂ E \ (S ∪ D).

use serde::{Deserialize, Serialize};

use crate::sim::{Rect, Vec2};

/// The regions a theorem speaks of.
#[derive(Clone, Debug, PartialEq)]
pub struct Regions {
    pub environment: Rect,
    /// The start region S, as a union of disjoint rectangles.
    pub starts: Vec<Rect>,
    /// The destination region D, as a union of disjoint rectangles.
    pub goals: Vec<Rect>,
    /// The obstacle region Δ, as rectangles.
    pub obstacles: Vec<Rect>,
    pub agent_radii: Vec<f64>,
    pub agent_max_speed: f64,
    pub obstacle_max_speed: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Theorem1 {
    pub agents: usize,
    pub max_radius: f64,
    pub d_max: f64,
    pub free_area: f64,
    pub required_area: f64,
    pub holds: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Theorem2 {
    pub agents: usize,
    pub max_radius: f64,
    pub max_agent_speed: f64,
    pub capacity: f64,
    pub required_capacity: f64,
    pub free_space_nonempty: bool,
    pub holds: bool,
}

/// Area of the intersection of two rectangles.
pub fn overlap_area(a: &Rect, b: &Rect) -> f64 {
    let lo = a.min().sup(&b.min());
    let hi = a.max().inf(&b.max());
    let d = hi - lo;
    d.x.max(0.0) * d.y.max(0.0)
}

fn corners(r: &Rect) -> [Vec2; 4] {
    r.corners_ccw()
}

impl Regions {
    pub fn max_radius(&self) -> f64 {
        self.agent_radii.iter().copied().fold(0.0, f64::max)
    }

    /// |Δ| inside E and outside S ∪ D.
    pub fn obstacle_area(&self) -> f64 {
        self.obstacles
            .iter()
            .map(|o| {
                let inside = overlap_area(o, &self.environment);
                let in_sd: f64 = self.starts.iter().chain(&self.goals).map(|r| overlap_area(o, r)).sum();
                (inside - in_sd).max(0.0)
            })
            .sum()
    }

    /// |E \ (Δ ∪ S ∪ D)|.
    pub fn free_area(&self) -> f64 {
        let sd: f64 = self.starts.iter().chain(&self.goals).map(|r| overlap_area(r, &self.environment)).sum();
        self.environment.area() - sd - self.obstacle_area()
    }

    /// The largest distance between a point of S and a point of D (attained at corners).
    pub fn d_max(&self) -> f64 {
        let mut d: f64 = 0.0;
        for s in &self.starts {
            for g in &self.goals {
                for a in corners(s) {
                    for b in corners(g) {
                        d = d.max((a - b).norm());
                    }
                }
            }
        }
        d
    }

    pub fn theorem1(&self) -> Theorem1 {
        let n = self.agent_radii.len();
        let r = self.max_radius();
        let d_max = self.d_max();
        let free_area = self.free_area();
        let required_area = 2.0 * n as f64 * d_max * r;
        Theorem1 { agents: n, max_radius: r, d_max, free_area, required_area, holds: free_area >= required_area }
    }

    pub fn theorem2(&self) -> Theorem2 {
        let n = self.agent_radii.len();
        let r = self.max_radius();
        let capacity: f64 = self.obstacles.iter().map(|o| 2.0 * o.half_extents.norm() * self.obstacle_max_speed).sum();
        let required_capacity = 2.0 * n as f64 * r * self.agent_max_speed;
        let free_space_nonempty = self.free_area() > 0.0;
        Theorem2 {
            agents: n,
            max_radius: r,
            max_agent_speed: self.agent_max_speed,
            capacity,
            required_capacity,
            free_space_nonempty,
            holds: free_space_nonempty && capacity >= required_capacity,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Rect {
        Rect::from_corners(Vec2::new(x0, y0), Vec2::new(x1, y1))
    }

    fn regions(obstacles: Vec<Rect>) -> Regions {
        Regions {
            environment: rect(0.0, 0.0, 10.0, 10.0),
            starts: vec![rect(0.0, 0.0, 10.0, 1.0)],
            goals: vec![rect(0.0, 9.0, 10.0, 10.0)],
            obstacles,
            agent_radii: vec![0.5, 0.25],
            agent_max_speed: 1.0,
            obstacle_max_speed: 0.5,
        }
    }

    #[test]
    fn theorem1_by_hand() {
        // d_max: corner (0,0) to (10,10) = 10√2. Required: 2 · 2 · 10√2 · 0.5 = 20√2 ≈ 28.28.
        // Free: 100 − 10 − 10 − obstacles.
        let t = regions(vec![rect(2.0, 2.0, 8.0, 8.0)]).theorem1();
        assert!((t.d_max - 200f64.sqrt()).abs() < 1e-12);
        assert!((t.required_area - 2.0 * 2.0 * 200f64.sqrt() * 0.5).abs() < 1e-9);
        assert!((t.free_area - 44.0).abs() < 1e-12);
        assert!(t.holds);
        // An obstacle filling 60 of the 80 m² between the regions breaks it (free 20 < 28.28).
        let t = regions(vec![rect(0.0, 1.0, 10.0, 7.0)]).theorem1();
        assert!((t.free_area - 20.0).abs() < 1e-12);
        assert!(!t.holds);
    }

    #[test]
    fn theorem2_by_hand() {
        // One 3×4 obstacle: diagonal 5, speed 0.5 → capacity 2.5. Required 2 · 2 · 0.5 · 1 = 2.
        let t = regions(vec![rect(2.0, 2.0, 5.0, 6.0)]).theorem2();
        assert!((t.capacity - 2.5).abs() < 1e-12);
        assert!((t.required_capacity - 2.0).abs() < 1e-12);
        assert!(t.holds);
        let mut r = regions(vec![rect(2.0, 2.0, 5.0, 6.0)]);
        r.obstacle_max_speed = 0.3;
        assert!(!r.theorem2().holds);
    }
}
