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
//!
//! Both are stronger than the paper's words: they move *off* the paths (offline, to a cell on no
//! path when there is one; online, perpendicular to the line). [`PaperHeuristicController`]
//! (`heuristic_paper`) is the literal reading, "moves away randomly":
//! - offline, an obstacle on a path moves to a random free neighbouring cell, on a path or not;
//! - online, an obstacle that starts blocking a corridor draws a random direction (uniform on
//!   the circle) and moves that way at full speed for as long as it blocks one, then stops; it
//!   draws again when its last move was stopped by contact (it did not move), and a new blocking
//!   episode draws a new direction.

use rand::seq::IndexedRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::controller::{controller_rng, Controller};
use super::kind::ControllerKind;
use crate::scenarios::corridor::Corridor;
use crate::scenarios::grid_path::{shortest_path, Occupied};
use crate::scenarios::{Action, AnyScenario, Cell, GridMove, OfflineGrid, OnlineContinuous, Scenario};
use crate::sim::Vec2;

/// Extra cost of crossing an obstacle cell, in tenths of a cell (a cell step costs 10). A
/// detour costs at least two cells (20), so this only breaks ties between equally short paths
/// while a shortest path crosses fewer than 20 obstacles — always on the paper's 8×8 grid,
/// whose paths are at most 14 cells long.
const CROSSING_TIE_BREAK: u32 = 1;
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
    /// The controller's seeded stream (reset with the episode).
    pub(crate) fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }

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
            for a in &world.agents {
                if !Corridor::ahead_of(a).is_some_and(|c| c.meets(&o.rect)) {
                    continue;
                }
                let line = a.goal - a.position;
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

/// Whether obstacle rectangle `rect` meets some travelling agent's straight-line corridor.
fn blocks_a_corridor(world: &crate::sim::World, rect: &crate::sim::Rect) -> bool {
    world.agents.iter().filter_map(Corridor::ahead_of).any(|c| c.meets(rect))
}

/// The paper's heuristic read literally (see the module): a blocking obstacle moves away in a
/// random direction.
pub struct PaperHeuristicController {
    rng: ChaCha8Rng,
    /// Online: each obstacle's direction while it blocks (`None`: not blocking).
    heading: Vec<Option<Vec2>>,
    /// Online: each obstacle's centre when it was last asked (a blocked move leaves it there).
    last_center: Vec<Option<Vec2>>,
}

impl Default for PaperHeuristicController {
    fn default() -> Self {
        Self { rng: controller_rng(0), heading: Vec::new(), last_center: Vec::new() }
    }
}

impl PaperHeuristicController {
    fn act_offline(&mut self, s: &OfflineGrid) -> Action {
        let Some(j) = s.current_obstacle() else { return Action::Move(GridMove::Stay) };
        if !cells_on_paths(s).contains(&s.obstacle_cells()[j]) {
            return Action::Move(GridMove::Stay);
        }
        let allowed: Vec<GridMove> = GridMove::ALL[1..].iter().copied().filter(|&m| s.move_allowed(j, m)).collect();
        Action::Move(allowed.choose(&mut self.rng).copied().unwrap_or(GridMove::Stay))
    }

    fn act_online(&mut self, s: &OnlineContinuous) -> Action {
        let world = s.world();
        self.heading.resize(world.obstacles.len(), None);
        self.last_center.resize(world.obstacles.len(), None);
        let mut out = Vec::with_capacity(world.obstacles.len());
        for ((o, heading), last) in world.obstacles.iter().zip(self.heading.iter_mut()).zip(self.last_center.iter_mut())
        {
            let stuck = last.is_some_and(|c| (c - o.rect.center).norm() < 1e-12);
            *last = Some(o.rect.center);
            if !blocks_a_corridor(world, &o.rect) {
                *heading = None;
                out.push(Vec2::zeros());
                continue;
            }
            if stuck {
                *heading = None;
            }
            let rng = &mut self.rng;
            let d = *heading.get_or_insert_with(|| {
                let angle = rng.random::<f64>() * std::f64::consts::TAU;
                Vec2::new(angle.cos(), angle.sin())
            });
            out.push(d * o.max_speed);
        }
        Action::Velocities(out)
    }
}

impl Controller for PaperHeuristicController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::HeuristicPaper
    }

    fn reset(&mut self, _: &AnyScenario, seed: u64) {
        self.rng = controller_rng(seed);
        self.heading.clear();
        self.last_center.clear();
    }

    fn act(&mut self, scenario: &AnyScenario) -> Action {
        match scenario {
            AnyScenario::Offline(s) => self.act_offline(s),
            AnyScenario::Online(s) => self.act_online(s),
        }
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
