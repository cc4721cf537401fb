//! The bodies of the world: disc agents and rectangular obstacles.

use serde::{Deserialize, Serialize};

use super::geometry::{Rect, Vec2};

/// A navigating agent: a disc steered by ORCA towards its goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    pub position: Vec2,
    pub velocity: Vec2,
    pub radius: f64,
    /// Upper bound on speed (m/s).
    pub max_speed: f64,
    /// Speed the agent would like to travel at when unobstructed (m/s); RVO2's examples use a
    /// preferred speed below the maximum so that agents have room to speed up and avoid.
    pub pref_speed: f64,
    pub start: Vec2,
    pub goal: Vec2,
    /// The agent has arrived once its centre is this close to the goal (m).
    pub goal_tolerance: f64,
    /// Intermediate targets before the goal (offline scenario: a grid path); empty means
    /// "head straight for the goal".
    pub waypoints: Vec<Vec2>,
    /// Index of the waypoint being headed for.
    pub next_waypoint: usize,
    /// Step at which the agent arrived, if it has.
    pub arrived_at: Option<u32>,
    /// Distance travelled so far (m), for SPL.
    pub path_length: f64,
}

impl Agent {
    pub fn new(start: Vec2, goal: Vec2, radius: f64, max_speed: f64, goal_tolerance: f64) -> Self {
        Self {
            position: start,
            velocity: Vec2::zeros(),
            radius,
            max_speed,
            pref_speed: max_speed,
            start,
            goal,
            goal_tolerance,
            waypoints: Vec::new(),
            next_waypoint: 0,
            arrived_at: None,
            path_length: 0.0,
        }
    }

    pub fn arrived(&self) -> bool {
        self.arrived_at.is_some()
    }

    /// The point currently headed for.
    pub fn target(&self) -> Vec2 {
        self.waypoints.get(self.next_waypoint).copied().unwrap_or(self.goal)
    }

    /// Preferred velocity: towards the target at the preferred speed, slowing so as to stop
    /// on the goal rather than overshoot it.
    pub fn preferred_velocity(&self, time_step: f64) -> Vec2 {
        if self.arrived() {
            // Hold position at the goal (still making way for others).
            return clamp_to_goal(self.goal - self.position, self.pref_speed, time_step);
        }
        let to = self.target() - self.position;
        let dist = to.norm();
        if dist < 1e-12 {
            return Vec2::zeros();
        }
        let final_leg = self.next_waypoint >= self.waypoints.len();
        let speed = if final_leg { self.pref_speed.min(dist / time_step) } else { self.pref_speed };
        to * (speed / dist)
    }
}

/// The velocity that reaches `offset` in one step, at most `speed`.
fn clamp_to_goal(offset: Vec2, speed: f64, time_step: f64) -> Vec2 {
    super::geometry::clamp_norm(offset / time_step, speed)
}

/// A movable rectangular obstacle (axis-aligned; it translates, never rotates).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    pub rect: Rect,
    pub velocity: Vec2,
    /// Upper bound on speed (m/s).
    pub max_speed: f64,
    /// Upper bound on the change of velocity per second (m/s²).
    pub max_accel: f64,
    /// Distance travelled so far (m).
    pub travel: f64,
    /// Moves stopped because they would have overlapped another body or left the world.
    pub blocked_moves: u32,
}

impl Obstacle {
    pub fn new(rect: Rect, max_speed: f64, max_accel: f64) -> Self {
        Self { rect, velocity: Vec2::zeros(), max_speed, max_accel, travel: 0.0, blocked_moves: 0 }
    }

    /// The velocity the actuator reaches this step when asked for `desired`: the change is
    /// limited by `max_accel * time_step`, the result by `max_speed`.
    pub fn actuate(&self, desired: Vec2, time_step: f64) -> Vec2 {
        use super::geometry::clamp_norm;
        let desired = clamp_norm(desired, self.max_speed);
        clamp_norm(self.velocity + clamp_norm(desired - self.velocity, self.max_accel * time_step), self.max_speed)
    }
}
