//! The world's state: its config, bodies, running totals and the indexes the step reuses, and
//! the hash that tells two states apart bit for bit.

use serde::{Deserialize, Serialize};

use super::plan::PlanScratch;
use crate::sim::body::{Agent, Obstacle};
use crate::sim::error::SimError;
use crate::sim::geometry::{Rect, Vec2};
use crate::sim::orca::{ObstacleSet, OrcaParams};
use crate::sim::spatial::UniformGrid;

/// Parameters of the world itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// Integration step (s) (default: 1.0, so speeds read "per step" as in the paper).
    pub time_step: f64,
    /// The world's bounds; nothing leaves them (default: 0..10 × 0..10 m).
    pub bounds: Rect,
    /// The agents' planner (default: see [`OrcaParams`]).
    pub orca: OrcaParams,
    /// Parallel chunks the planner splits the agents into (run on a pool sized to the
    /// machine's cores, and only above 256 agents per chunk); results are identical for any
    /// value (default: 1).
    pub threads: usize,
    /// Whether the bounds act as walls in the planner (default: true).
    pub walls: bool,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            time_step: 1.0,
            bounds: Rect::from_corners(Vec2::zeros(), Vec2::new(10.0, 10.0)),
            orca: OrcaParams::default(),
            threads: 1,
            walls: true,
        }
    }
}

/// What happened in one step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// Per obstacle: its move was stopped this step.
    pub blocked: Vec<bool>,
    /// Per obstacle: agents overlapping it after this step.
    pub obstacle_contacts: Vec<u32>,
    /// Agent pairs overlapping after this step.
    pub agent_agent_overlaps: u32,
    /// Agent–obstacle pairs overlapping after this step.
    pub agent_obstacle_overlaps: u32,
    /// Agents whose 2-D program was infeasible (the 3-D fallback was used).
    pub infeasible_plans: u32,
    /// Agents whose move was stopped by an obstacle.
    pub stopped_agents: u32,
    /// Agents that arrived in this step.
    pub arrived: Vec<usize>,
}

/// Running totals over an episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    pub agent_agent_overlaps: u64,
    pub agent_obstacle_overlaps: u64,
    pub blocked_moves: u64,
    pub infeasible_plans: u64,
}

#[derive(Clone)]
pub struct World {
    pub config: WorldConfig,
    pub agents: Vec<Agent>,
    pub obstacles: Vec<Obstacle>,
    /// Steps taken since the world was built.
    pub step_index: u32,
    pub counters: Counters,
    pub(super) agent_grid: UniformGrid,
    pub(super) obstacle_grid: UniformGrid,
    pub(super) obstacle_set: ObstacleSet,
    /// First vertex of each obstacle's polygon in `obstacle_set` (walls come last).
    pub(super) obstacle_vertex: Vec<usize>,
    pub(super) wall_vertex: Option<usize>,
    pub(super) scratch: Vec<PlanScratch>,
    pub(super) new_velocities: Vec<(Vec2, bool)>,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("agents", &self.agents.len())
            .field("obstacles", &self.obstacles.len())
            .field("step_index", &self.step_index)
            .finish()
    }
}

impl World {
    /// Builds a world; fails with a named field when a body is malformed.
    pub fn new(config: WorldConfig, agents: Vec<Agent>, obstacles: Vec<Obstacle>) -> Result<Self, SimError> {
        validate_world(&config, &agents, &obstacles)?;
        let threads = config.threads;
        Ok(Self {
            config,
            agents,
            obstacles,
            step_index: 0,
            counters: Counters::default(),
            agent_grid: UniformGrid::default(),
            obstacle_grid: UniformGrid::default(),
            obstacle_set: ObstacleSet::default(),
            obstacle_vertex: Vec::new(),
            wall_vertex: None,
            scratch: vec![PlanScratch::default(); threads],
            new_velocities: Vec::new(),
        })
    }

    pub fn all_arrived(&self) -> bool {
        self.agents.iter().all(Agent::arrived)
    }

    /// A 64-bit FNV-1a hash of every body's exact state (bit patterns of all floats), for
    /// determinism checks.
    pub fn state_hash(&self) -> u64 {
        let mut h = StateHasher::default();
        h.u64(self.step_index as u64);
        for a in &self.agents {
            h.vec(a.position);
            h.vec(a.velocity);
            h.f64(a.path_length);
            h.u64(a.arrived_at.map_or(u64::MAX, u64::from));
        }
        for o in &self.obstacles {
            h.vec(o.rect.center);
            h.vec(o.velocity);
            h.f64(o.travel);
        }
        h.0
    }
}

/// FNV-1a over 64-bit words.
pub struct StateHasher(pub u64);

impl Default for StateHasher {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl StateHasher {
    pub fn u64(&mut self, v: u64) {
        for b in v.to_le_bytes() {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    pub fn vec(&mut self, v: Vec2) {
        self.f64(v.x);
        self.f64(v.y);
    }
}

fn validate_world(config: &WorldConfig, agents: &[Agent], obstacles: &[Obstacle]) -> Result<(), SimError> {
    let positive = |field: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(SimError::config(field, format!("must be a positive finite number, got {v}")))
        }
    };
    positive("time_step", config.time_step)?;
    if config.threads == 0 || config.threads > 256 {
        return Err(SimError::config("threads", format!("must lie in 1..=256, got {}", config.threads)));
    }
    positive("orca.neighbor_dist", config.orca.neighbor_dist)?;
    positive("orca.time_horizon", config.orca.time_horizon)?;
    positive("orca.time_horizon_obst", config.orca.time_horizon_obst)?;
    positive("bounds.half_extents.x", config.bounds.half_extents.x)?;
    positive("bounds.half_extents.y", config.bounds.half_extents.y)?;
    for (i, a) in agents.iter().enumerate() {
        positive(&format!("agents[{i}].radius"), a.radius)?;
        positive(&format!("agents[{i}].max_speed"), a.max_speed)?;
        positive(&format!("agents[{i}].pref_speed"), a.pref_speed)?;
        if !(a.goal_tolerance.is_finite() && a.goal_tolerance >= 0.0) {
            return Err(SimError::config(format!("agents[{i}].goal_tolerance"), "must be finite and >= 0"));
        }
        if !config.bounds.contains_disc(a.position, a.radius) {
            return Err(SimError::config(format!("agents[{i}].start"), "agent does not fit inside the bounds"));
        }
    }
    for (j, o) in obstacles.iter().enumerate() {
        positive(&format!("obstacles[{j}].half_extents.x"), o.rect.half_extents.x)?;
        positive(&format!("obstacles[{j}].half_extents.y"), o.rect.half_extents.y)?;
        if !(o.max_speed.is_finite() && o.max_speed >= 0.0 && o.max_accel.is_finite() && o.max_accel >= 0.0) {
            return Err(SimError::config(format!("obstacles[{j}]"), "max_speed and max_accel must be finite and >= 0"));
        }
    }
    Ok(())
}
