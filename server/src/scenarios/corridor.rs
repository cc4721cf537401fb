//! An agent's corridor: the straight segment from where it is (or starts) to its goal, widened
//! by its radius plus [`CORRIDOR_MARGIN`]. The heuristic controllers move obstacles out of it,
//! the constructive controller relocates the obstacles in it, and the offline shaping reward
//! and corridor plane count the corridors a cell meets: one definition for all of them.

use crate::sim::geometry::capsule_hits_rect;
use crate::sim::{Agent, Rect, Vec2};

/// Corridor margin beyond the agent's radius (m).
pub const CORRIDOR_MARGIN: f64 = 0.1;

/// A straight corridor: the capsule of `half_width` around the segment `from`–`to`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corridor {
    pub from: Vec2,
    pub to: Vec2,
    pub half_width: f64,
}

impl Corridor {
    /// The corridor of an agent of `radius` from `from` to `to`: `radius + CORRIDOR_MARGIN`
    /// either side of the segment.
    pub fn of_agent(from: Vec2, to: Vec2, radius: f64) -> Self {
        Self { from, to, half_width: radius + CORRIDOR_MARGIN }
    }

    /// A travelling agent's corridor, from where it is to its goal; `None` once it has arrived
    /// or stands on its goal (there is no line left to block).
    pub fn ahead_of(a: &Agent) -> Option<Self> {
        (!a.arrived() && (a.goal - a.position).norm() >= 1e-9).then(|| Self::of_agent(a.position, a.goal, a.radius))
    }

    /// Whether the corridor meets `rect`.
    pub fn meets(&self, rect: &Rect) -> bool {
        capsule_hits_rect(self.from, self.to, self.half_width, rect)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agent_corridor_is_its_radius_plus_the_margin() {
        let cell = Rect::new(Vec2::new(0.0, 0.0), Vec2::new(0.5, 0.5));
        // A line 0.8 m from the cell's centre, 0.3 m from its edge: a 0.25 m agent's corridor
        // (0.35 m) meets it; the bare capsule of its radius does not.
        let (from, to) = (Vec2::new(-2.0, 0.8), Vec2::new(2.0, 0.8));
        assert!(Corridor::of_agent(from, to, 0.25).meets(&cell));
        assert!(!Corridor { from, to, half_width: 0.25 }.meets(&cell));
    }

    #[test]
    fn no_corridor_ahead_of_an_agent_on_its_goal() {
        let mut a = Agent::new(Vec2::new(1.0, 1.0), Vec2::new(1.0, 1.0), 0.2, 0.1, 0.05);
        assert_eq!(Corridor::ahead_of(&a), None);
        a.goal = Vec2::new(3.0, 1.0);
        assert_eq!(Corridor::ahead_of(&a).map(|c| c.half_width), Some(0.2 + CORRIDOR_MARGIN));
    }
}
