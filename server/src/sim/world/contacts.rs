//! Contact resolution and overlap counting of the world's step (phase 2).

use super::state::World;
use crate::sim::geometry::{disc_disc_penetration, disc_rect_penetration, rect_rect_penetration, Rect, Vec2};

/// How far bodies can have moved in a step (bounds the overlap queries on the old grids).
#[derive(Clone, Copy)]
pub(super) struct Reach {
    pub max_radius: f64,
    pub max_move: f64,
    pub max_shift: f64,
}

#[derive(Default)]
pub(super) struct Overlaps {
    pub agent_agent: u32,
    /// Obstacle of every agent–obstacle overlap.
    pub obstacle_hits: Vec<usize>,
}

impl World {
    /// Overlaps after the move among agents `range` (against all bodies).
    pub(super) fn count_overlaps(
        &self,
        range: std::ops::Range<usize>,
        old_positions: &[Vec2],
        reach: Reach,
    ) -> Overlaps {
        let mut out = Overlaps::default();
        let mut seen: Vec<usize> = Vec::new();
        for i in range {
            let a = &self.agents[i];
            self.agent_grid.for_each_near(old_positions[i], a.radius + reach.max_radius + 2.0 * reach.max_move, |k| {
                if k > i {
                    let b = &self.agents[k];
                    if disc_disc_penetration(a.position, a.radius, b.position, b.radius).is_some() {
                        out.agent_agent += 1;
                    }
                }
            });
            seen.clear();
            self.obstacle_grid.for_each_near(a.position, a.radius + reach.max_shift, |j| {
                if !seen.contains(&j) {
                    seen.push(j);
                    if disc_rect_penetration(a.position, a.radius, &self.obstacles[j].rect).is_some() {
                        out.obstacle_hits.push(j);
                    }
                }
            });
        }
        out
    }

    /// Contact resolution, to a fixed point. An obstacle move is stopped when it would create
    /// or deepen an overlap with the bounds, another obstacle or (given `proposed` agent
    /// positions) an agent; an agent move is stopped when it would create or deepen an overlap
    /// with an obstacle. Each sweep tests every body against the flags of the previous sweep
    /// (so two obstacles moving into each other are both stopped, whatever their indices), and
    /// flags only ever get set, so the loop ends after at most bodies + 1 sweeps. From an
    /// overlap-free state no agent–obstacle overlap can ever arise.
    pub(super) fn resolve_contacts(
        &self,
        obstacle_velocity: &[Vec2],
        proposed: Option<&[Vec2]>,
        blocked: &mut [bool],
        stopped: &mut [bool],
    ) {
        let dt = self.config.time_step;
        let bounds = self.config.bounds;
        let m = self.obstacles.len();
        let current: Vec<Rect> = self.obstacles.iter().map(|o| o.rect).collect();
        let target: Vec<Rect> = current.iter().zip(obstacle_velocity).map(|(r, &u)| r.translated(u * dt)).collect();
        let moving: Vec<bool> = obstacle_velocity.iter().map(|u| u.norm_squared() > 0.0).collect();
        let max_radius = self.agents.iter().map(|a| a.radius).fold(0.0, f64::max);
        let max_shift = obstacle_velocity.iter().map(|u| u.norm() * dt).fold(0.0, f64::max);
        let max_half = current.iter().map(|r| r.half_extents.norm()).fold(0.0, f64::max);
        let agent_reach = proposed
            .map_or(0.0, |p| self.agents.iter().zip(p).map(|(a, q)| (q - a.position).norm()).fold(0.0, f64::max));
        let worse = |before: Option<f64>, after: Option<f64>| match (before, after) {
            (_, None) => false,
            (None, Some(_)) => true,
            (Some(b), Some(a)) => a > b + 1e-12,
        };
        for j in 0..m {
            if moving[j] && !bounds.contains_rect(&target[j]) {
                blocked[j] = true;
            }
        }
        loop {
            // Jacobi sweep: every test reads the flags as they were at the start of the sweep,
            // so the outcome cannot depend on the order of the bodies.
            let blocked_then = blocked.to_vec();
            let stopped_then = stopped.to_vec();
            let mut changed = false;
            for j in 0..m {
                if !moving[j] || blocked_then[j] {
                    continue;
                }
                let t = &target[j];
                let mut hit = false;
                if let Some(proposed) = proposed {
                    // Agents, indexed at their old positions.
                    self.agent_grid.for_each_near(t.center, t.half_extents.norm() + max_radius + agent_reach, |i| {
                        if !hit {
                            let a = &self.agents[i];
                            let at = if stopped_then[i] { a.position } else { proposed[i] };
                            hit = worse(
                                disc_rect_penetration(a.position, a.radius, &current[j]),
                                disc_rect_penetration(at, a.radius, t),
                            );
                        }
                    });
                }
                // Other obstacles, indexed at their old rectangles.
                self.obstacle_grid.for_each_near(t.center, t.half_extents.norm() + max_half + max_shift, |k| {
                    if !hit && k != j {
                        let other = if blocked_then[k] { current[k] } else { target[k] };
                        hit = worse(rect_rect_penetration(&current[j], &current[k]), rect_rect_penetration(t, &other));
                    }
                });
                if hit {
                    blocked[j] = true;
                    changed = true;
                }
            }
            if let Some(proposed) = proposed {
                for (i, a) in self.agents.iter().enumerate() {
                    if stopped_then[i] {
                        continue;
                    }
                    let mut hit = false;
                    self.obstacle_grid.for_each_near(proposed[i], a.radius + max_half + max_shift, |k| {
                        if !hit {
                            let rect = if blocked_then[k] { current[k] } else { target[k] };
                            hit = worse(
                                disc_rect_penetration(a.position, a.radius, &current[k]),
                                disc_rect_penetration(proposed[i], a.radius, &rect),
                            );
                        }
                    });
                    if hit {
                        stopped[i] = true;
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
    }
}
