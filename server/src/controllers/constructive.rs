//! The construction in the proof of Theorem 1: give every agent an obstacle-free straight
//! corridor from its start to its goal, of width 2r̂, by relocating the obstacles that lie in a
//! corridor to free space elsewhere. Obstacles are moved, never removed, so the obstacle area
//! stays the same. When the free space is too small (the theorem's area condition), some
//! obstacles cannot be placed; they stay where they are and [`ConstructiveReport`] says so.
//!
//! - Offline: the corridors are the cells the capsule of radius r̂ around each start–goal
//!   segment touches; the relocation is applied as one layout (a relocation, as in the proof,
//!   not a sequence of one-cell moves), each displaced obstacle going to the nearest free cell.
//! - Online: targets are chosen on a 0.25 m lattice outside every corridor (radius r̂ plus a
//!   0.1 m margin), the regions and the other obstacles, nearest first; obstacles then drive to
//!   their targets within their speed and acceleration limits, braking to stop on them.

use super::controller::Controller;
use super::kind::ControllerKind;
use crate::scenarios::corridor::Corridor;
use crate::scenarios::{Action, AnyScenario, Cell, GridMove, OfflineGrid, OnlineContinuous, Scenario};
use crate::sim::{Rect, Vec2};

/// Spacing of candidate target positions online (m).
const LATTICE: f64 = 0.25;
/// Candidate target positions per displaced obstacle, at most (about).
const MAX_CANDIDATES: f64 = 40_000.0;
/// Clearance kept between relocated obstacles online (m).
const GAP: f64 = 0.05;

/// What the construction achieved for the current episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ConstructiveReport {
    /// Obstacles that had to move out of a corridor.
    pub displaced: usize,
    /// Of those, how many found a place outside every corridor.
    pub placed: usize,
}

impl ConstructiveReport {
    pub fn complete(&self) -> bool {
        self.placed == self.displaced
    }
}

#[derive(Default)]
pub struct ConstructiveController {
    /// Online: each obstacle's target position.
    targets: Vec<Vec2>,
    pub report: ConstructiveReport,
}

/// Offline: the relocated layout and the report.
pub fn offline_layout(s: &OfflineGrid) -> (Vec<Cell>, ConstructiveReport) {
    let (w, h) = (s.config.width, s.config.height);
    let r_hat = s.world().agents.iter().map(|a| a.radius).fold(0.0, f64::max);
    // The proof's corridors of width 2r̂, between cell centres: no margin on the grid.
    let corridors: Vec<Corridor> = s
        .starts()
        .iter()
        .zip(s.goals())
        .map(|(&a, &b)| Corridor { from: s.cell_center(a), to: s.cell_center(b), half_width: r_hat })
        .collect();
    let in_corridor = |c: Cell| {
        let rect = s.cell_rect(c);
        corridors.iter().any(|k| k.meets(&rect))
    };
    let mut layout: Vec<Cell> = s.obstacle_cells().to_vec();
    let mut report = ConstructiveReport::default();
    let displaced: Vec<usize> = (0..layout.len()).filter(|&j| in_corridor(layout[j])).collect();
    report.displaced = displaced.len();
    for j in displaced {
        let from = layout[j];
        let best = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&c| !s.reserved(c) && !in_corridor(c) && !layout.contains(&c))
            .min_by_key(|&c| (c.0.abs_diff(from.0) + c.1.abs_diff(from.1), c.1, c.0));
        if let Some(c) = best {
            layout[j] = c;
            report.placed += 1;
        }
    }
    (layout, report)
}

/// Online: target positions and the report.
pub fn online_targets(s: &OnlineContinuous) -> (Vec<Vec2>, ConstructiveReport) {
    let world = s.world();
    let c = &s.config;
    let r_hat = world.agents.iter().map(|a| a.radius).fold(0.0, f64::max);
    let corridors: Vec<Corridor> = world.agents.iter().map(|a| Corridor::of_agent(a.start, a.goal, r_hat)).collect();
    let in_corridor = |r: &Rect| corridors.iter().any(|k| k.meets(r));
    let tiling = c.tiling();
    let regions: Vec<Rect> =
        tiling.every_tile(&c.start_region).into_iter().chain(tiling.every_tile(&c.goal_region)).collect();
    let bounds = c.world_bounds().rect();
    let mut targets: Vec<Vec2> = world.obstacles.iter().map(|o| o.rect.center).collect();
    let displaced: Vec<usize> = (0..targets.len()).filter(|&j| in_corridor(&world.obstacles[j].rect)).collect();
    let mut report = ConstructiveReport { displaced: displaced.len(), placed: 0 };
    // Obstacles that stay, and those already placed, are taken space.
    let mut fixed: Vec<bool> = (0..targets.len()).map(|j| !displaced.contains(&j)).collect();
    let lo = bounds.min();
    let hi = bounds.max();
    // At most ~MAX_CANDIDATES lattice points: coarser spacing in large worlds.
    let spacing = LATTICE.max(((hi.x - lo.x) * (hi.y - lo.y) / MAX_CANDIDATES).sqrt());
    let nx = ((hi.x - lo.x) / spacing).floor() as usize;
    let ny = ((hi.y - lo.y) / spacing).floor() as usize;
    for j in displaced {
        let half = world.obstacles[j].rect.half_extents;
        let from = world.obstacles[j].rect.center;
        let mut best: Option<(f64, Vec2)> = None;
        for iy in 0..=ny {
            for ix in 0..=nx {
                let p = Vec2::new(lo.x + ix as f64 * spacing, lo.y + iy as f64 * spacing);
                let r = Rect::new(p, half);
                if !bounds.contains_rect(&r) || in_corridor(&r) || regions.iter().any(|g| r.aabb_near(g, 0.0)) {
                    continue;
                }
                if (0..targets.len()).any(|k| {
                    k != j && fixed[k] && r.aabb_near(&Rect::new(targets[k], world.obstacles[k].rect.half_extents), GAP)
                }) {
                    continue;
                }
                let d = (p - from).norm_squared();
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, p));
                }
            }
        }
        if let Some((_, p)) = best {
            targets[j] = p;
            fixed[j] = true;
            report.placed += 1;
        }
    }
    (targets, report)
}

impl ConstructiveController {
    fn act_online(&self, s: &OnlineContinuous) -> Action {
        let dt = s.config.time_step;
        Action::Velocities(
            s.world()
                .obstacles
                .iter()
                .zip(&self.targets)
                .map(|(o, &t)| {
                    let to = t - o.rect.center;
                    let d = to.norm();
                    if d < 1e-9 {
                        return Vec2::zeros();
                    }
                    // Brake so as to stop on the target: v ≤ √(2 a d), and never overshoot in a step.
                    let speed = o.max_speed.min((2.0 * o.max_accel * d).sqrt()).min(d / dt);
                    to * (speed / d)
                })
                .collect(),
        )
    }
}

impl Controller for ConstructiveController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Constructive
    }

    fn reset(&mut self, scenario: &AnyScenario, _: u64) {
        match scenario {
            AnyScenario::Offline(s) => {
                self.targets.clear();
                self.report = offline_layout(s).1;
            }
            AnyScenario::Online(s) => (self.targets, self.report) = online_targets(s),
        }
    }

    fn act(&mut self, scenario: &AnyScenario) -> Action {
        match scenario {
            AnyScenario::Offline(s) => {
                if s.current_obstacle().is_some() {
                    Action::Layout(offline_layout(s).0)
                } else {
                    Action::Move(GridMove::Stay)
                }
            }
            AnyScenario::Online(s) => self.act_online(s),
        }
    }
}
