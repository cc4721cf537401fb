//! Parameters of the offline scenario ([`OfflineGrid`](super::OfflineGrid)), their defaults and
//! their checks.

use serde::{Deserialize, Serialize};

use super::checks::{count_in_range, non_negative, positive, MAX_BODIES, MAX_THREADS};
use crate::sim::{OrcaParams, SimError};

/// Upper bound on design rounds.
pub const MAX_ROUNDS: usize = 10_000;

/// How the agents are guided through the final layout.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Guidance {
    /// Along an A* path over the final layout (8-connected, no corner cutting): agents route
    /// around most bad layouts, so the unmodified environment seldom deadlocks.
    #[default]
    Astar,
    /// Straight at the goal, ORCA alone avoiding the obstacles, as online: an obstacle across an
    /// agent's line can hold it in front of it until the episode ends (the deadlocks of the
    /// paper's Fig. 1), which only a redesigned layout resolves.
    Straight,
}

/// Parameters of the offline scenario. The paper fixes the grid (8×8), the counts (10 obstacles,
/// 4 agents), the speed limit (0.1 per step) and the episode length (500 steps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OfflineConfig {
    /// Grid columns (default: 8).
    pub width: usize,
    /// Grid rows (default: 8).
    pub height: usize,
    /// Cell edge length (m); an obstacle fills one cell (default: 1.0).
    pub cell_size: f64,
    /// Number of agents (default: 4).
    pub agents: usize,
    /// Number of obstacles (default: 10).
    pub obstacles: usize,
    /// Design rounds; one round is one move per obstacle (default: 2, up to 10 000).
    pub rounds: usize,
    /// How the agents navigate the final layout: `astar` or `straight` (default: astar).
    pub guidance: Guidance,
    /// Minimum Manhattan distance between an agent's start and goal cells (default: 4).
    pub min_start_goal_distance: usize,
    /// Agent radius (m) (default: 0.25).
    pub agent_radius: f64,
    /// Agent speed limit (m/s) (default: 0.1 = 0.1 per step, as in the paper).
    pub agent_max_speed: f64,
    /// Agent preferred speed (m/s) (default: 0.1).
    pub agent_pref_speed: f64,
    /// Arrival distance (m) (default: 0.05).
    pub goal_tolerance: f64,
    /// Obstacle speed limit (m/s), used for Theorem 2's capacity (default: 0.1).
    pub obstacle_max_speed: f64,
    /// Navigation length in steps (default: 500).
    pub max_steps: u32,
    /// Integration step (s) (default: 1.0).
    pub time_step: f64,
    /// The agents' planner (default: neighbour distance 2, 10 neighbours, horizons 5 s / 2 s).
    pub orca: OrcaParams,
    /// Planner threads; results are identical for any value (default: 1).
    pub threads: usize,
    /// Fixed start cells `[column, row]` instead of random ones (default: none).
    pub starts: Option<Vec<[usize; 2]>>,
    /// Fixed goal cells (default: none).
    pub goals: Option<Vec<[usize; 2]>>,
    /// Fixed obstacle cells (default: none).
    pub obstacle_cells: Option<Vec<[usize; 2]>>,
    /// Weight of the design-phase shaping reward (ours, not the paper's; default 0: none). A
    /// design move pays its obstacle `shaping × (contacts before − contacts after)`, where an
    /// obstacle's contacts are the agents whose corridor its cell meets: the straight segment
    /// from the agent's start to its goal, widened by its radius plus 0.1 m (the online
    /// heuristic's corridor). Summed over the design phase it is `shaping × (Φ(final) −
    /// Φ(initial))` with Φ = −(all obstacle–corridor contacts): a bonus for a final layout that
    /// clears the agents' lines, paid on the move that earned it.
    pub shaping: f64,
    /// One more observation plane, the last (ours; default false): each cell's corridor
    /// contacts, the number of agents whose corridor (as for `shaping`) meets it.
    pub corridor_plane: bool,
}

impl Default for OfflineConfig {
    fn default() -> Self {
        Self {
            width: 8,
            height: 8,
            cell_size: 1.0,
            agents: 4,
            obstacles: 10,
            rounds: 2,
            guidance: Guidance::Astar,
            min_start_goal_distance: 4,
            agent_radius: 0.25,
            agent_max_speed: 0.1,
            agent_pref_speed: 0.1,
            goal_tolerance: 0.05,
            obstacle_max_speed: 0.1,
            max_steps: 500,
            time_step: 1.0,
            orca: OrcaParams { neighbor_dist: 2.0, max_neighbors: 10, time_horizon: 5.0, time_horizon_obst: 2.0 },
            threads: 1,
            starts: None,
            goals: None,
            obstacle_cells: None,
            shaping: 0.0,
            corridor_plane: false,
        }
    }
}

impl OfflineConfig {
    /// Planes of the design observation: obstacles, starts, goals, the mover, then a start and a
    /// goal plane per agent, then with `corridor_plane` the corridor contacts
    /// ([`OfflineGrid::grid_observation`](super::OfflineGrid::grid_observation)).
    pub fn planes(&self) -> usize {
        4 + 2 * self.agents + usize::from(self.corridor_plane)
    }

    pub fn validate(&self) -> Result<(), SimError> {
        if self.width == 0 || self.height == 0 || self.width > 1024 || self.height > 1024 {
            return Err(SimError::config("offline.width/height", "must be between 1 and 1024"));
        }
        count_in_range("offline.agents", self.agents, false, MAX_BODIES)?;
        count_in_range("offline.obstacles", self.obstacles, true, MAX_BODIES)?;
        count_in_range("offline.threads", self.threads, false, MAX_THREADS)?;
        count_in_range("offline.rounds", self.rounds, true, MAX_ROUNDS)?;
        positive("offline.cell_size", self.cell_size)?;
        positive("offline.agent_radius", self.agent_radius)?;
        if self.agent_radius * 2.0 > self.cell_size {
            return Err(SimError::config(
                "offline.agent_radius",
                format!("an agent of radius {} does not fit in a cell of {}", self.agent_radius, self.cell_size),
            ));
        }
        positive("offline.agent_max_speed", self.agent_max_speed)?;
        positive("offline.agent_pref_speed", self.agent_pref_speed)?;
        non_negative("offline.goal_tolerance", self.goal_tolerance)?;
        non_negative("offline.obstacle_max_speed", self.obstacle_max_speed)?;
        non_negative("offline.shaping", self.shaping)?;
        positive("offline.time_step", self.time_step)?;
        positive("offline.orca.neighbor_dist", self.orca.neighbor_dist)?;
        positive("offline.orca.time_horizon", self.orca.time_horizon)?;
        positive("offline.orca.time_horizon_obst", self.orca.time_horizon_obst)?;
        if self.max_steps == 0 {
            return Err(SimError::config("offline.max_steps", "must be at least 1"));
        }
        let cells = self.width * self.height;
        if self.obstacles + 2 * self.agents > cells {
            // (No overflow: both counts are at most MAX_BODIES.)
            return Err(SimError::config(
                "offline.obstacles",
                format!(
                    "{} obstacles and {} start/goal cells do not fit in {} free cells",
                    self.obstacles,
                    2 * self.agents,
                    cells
                ),
            ));
        }
        let check = |field: &str, list: &Option<Vec<[usize; 2]>>, count: usize| -> Result<(), SimError> {
            if let Some(l) = list {
                if l.len() != count {
                    return Err(SimError::config(field, format!("lists {} cells for {count} bodies", l.len())));
                }
                for (i, c) in l.iter().enumerate() {
                    if c[0] >= self.width || c[1] >= self.height {
                        return Err(SimError::config(
                            format!("{field}[{i}]"),
                            format!("cell {c:?} is outside the {}×{} grid", self.width, self.height),
                        ));
                    }
                    if l[..i].contains(c) {
                        return Err(SimError::config(
                            format!("{field}[{i}]"),
                            format!("cell {c:?} is listed twice (overlapping bodies)"),
                        ));
                    }
                }
            }
            Ok(())
        };
        check("offline.starts", &self.starts, self.agents)?;
        check("offline.goals", &self.goals, self.agents)?;
        check("offline.obstacle_cells", &self.obstacle_cells, self.obstacles)?;
        Ok(())
    }
}
