//! The paper's shortest-path baseline (§V-A): an obstacle computes every agent's shortest path,
//! checks whether it blocks one, and if so moves away at random.
//!
//! - Offline, on the obstacle's turn: each agent's shortest 4-connected grid path from start to
//!   goal as if the grid were empty (the path the agent would take if nothing were in the way),
//!   breaking ties between equally short paths towards the one crossing the fewest obstacles.
//!   If the obstacle's cell is on one, it moves to a random free neighbouring cell, preferring
//!   cells on no path.
//! - Online ("an equivalent"): the shortest path in free space is the straight line from the
//!   agent's position to its goal. Every step, an obstacle whose rectangle meets the corridor
//!   around that line (agent radius plus a 0.1 m margin) moves away from the line at full speed,
//!   to the side its centre lies on (a random side when it is centred within 5 cm); otherwise it
//!   stops. It is centralised, as in the paper, and only a reference.

use rand::seq::IndexedRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{controller_rng, Controller, ControllerKind};
use crate::scenarios::grid_path::{shortest_path, Occupied};
use crate::scenarios::{Action, AnyScenario, Cell, GridMove, OfflineGrid, OnlineContinuous, Scenario};
use crate::sim::geometry::capsule_hits_rect;
use crate::sim::Vec2;

/// Extra cost of crossing an obstacle cell, in tenths of a cell (a cell step costs 10). A
/// detour costs at least two cells (20), so this only breaks ties between equally short paths
/// while a shortest path crosses fewer than 20 obstacles — always on the paper's 8×8 grid,
/// whose paths are at most 14 cells long.
const CROSSING_TIE_BREAK: u32 = 1;
/// Corridor margin beyond the agent's radius (m).
pub const CORRIDOR_MARGIN: f64 = 0.1;
/// Offsets below this count as "centred on the path" (m).
const CENTRED: f64 = 0.05;

pub struct HeuristicController {
    rng: ChaCha8Rng,
}

impl Default for HeuristicController {
    fn default() -> Self {
        Self { rng: controller_rng(0) }
    }
}

/// Cells on some agent's obstacle-free shortest path (fewest obstacles among equals).
pub fn cells_on_paths(s: &OfflineGrid) -> Vec<Cell> {
    let occ = s.occupancy();
    let mut out = Vec::new();
    for (&from, &to) in s.starts().iter().zip(s.goals()) {
        if let Some(p) =
            shortest_path(s.config.width, s.config.height, &occ, from, to, Occupied::Penalty(CROSSING_TIE_BREAK))
        {
            out.extend(p);
        }
    }
    out
}

impl HeuristicController {
    fn act_offline(&mut self, s: &OfflineGrid) -> Action {
        let Some(j) = s.current_obstacle() else { return Action::Move(GridMove::Stay) };
        let on_path = cells_on_paths(s);
        let here = s.obstacle_cells()[j];
        if !on_path.contains(&here) {
            return Action::Move(GridMove::Stay);
        }
        let allowed: Vec<GridMove> = GridMove::ALL[1..].iter().copied().filter(|&m| s.move_allowed(j, m)).collect();
        let off_path: Vec<GridMove> = allowed
            .iter()
            .copied()
            .filter(|&m| {
                let (dx, dy) = m.offset();
                let t = ((here.0 as i64 + dx) as usize, (here.1 as i64 + dy) as usize);
                !on_path.contains(&t)
            })
            .collect();
        let pool = if off_path.is_empty() { &allowed } else { &off_path };
        Action::Move(pool.choose(&mut self.rng).copied().unwrap_or(GridMove::Stay))
    }

    fn act_online(&mut self, s: &OnlineContinuous) -> Action {
        let world = s.world();
        let mut out = Vec::with_capacity(world.obstacles.len());
        for o in &world.obstacles {
            let mut away = Vec2::zeros();
            for a in world.agents.iter().filter(|a| !a.arrived()) {
                let line = a.goal - a.position;
                if line.norm() < 1e-9 || !capsule_hits_rect(a.position, a.goal, a.radius + CORRIDOR_MARGIN, &o.rect) {
                    continue;
                }
                let normal = Vec2::new(-line.y, line.x).normalize();
                let offset = (o.rect.center - a.position).dot(&normal);
                let side = if offset.abs() < CENTRED {
                    if self.rng.random::<bool>() {
                        1.0
                    } else {
                        -1.0
                    }
                } else {
                    offset.signum()
                };
                away += side * normal;
            }
            out.push(if away.norm() > 1e-9 { away.normalize() * o.max_speed } else { Vec2::zeros() });
        }
        Action::Velocities(out)
    }
}

impl Controller for HeuristicController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Heuristic
    }

    fn reset(&mut self, _: &AnyScenario, seed: u64) {
        self.rng = controller_rng(seed);
    }

    fn act(&mut self, scenario: &AnyScenario) -> Action {
        match scenario {
            AnyScenario::Offline(s) => self.act_offline(s),
            AnyScenario::Online(s) => self.act_online(s),
        }
    }
}
