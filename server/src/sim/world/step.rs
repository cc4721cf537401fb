//! The two-phase step itself (see [`super`]): actuators and the moves the obstacles alone stop,
//! then planning, then integration, contact resolution and overlap counts.

use super::contacts::{Overlaps, Reach};
use super::plan::PlanContext;
use super::state::{StepReport, World};
use crate::sim::body::Agent;
use crate::sim::error::SimError;
use crate::sim::geometry::{Rect, Vec2};

/// Owner id of the wall polygon's vertices.
const WALL: usize = usize::MAX;
/// Below this many agents per thread the planner stays on one thread: a hand-off to rayon's
/// pool costs a few µs, a few hundred agents' planning tens of µs.
const MIN_AGENTS_PER_THREAD: usize = 256;
/// Agent-grid cell edge, in neighbour distances: a neighbour query covers 3×3 cells (larger
/// cells measured no faster on the benchmarks' crowds).
const AGENT_CELL_PER_NEIGHBOR_DIST: f64 = 1.0;

impl World {
    /// Advances one step; `desired` holds one desired velocity per obstacle (clamped to the
    /// obstacle's speed limit by its actuator). Nothing changes when an action is invalid.
    pub fn step(&mut self, desired: &[Vec2]) -> Result<StepReport, SimError> {
        // A world that splits its step over threads steps on one of rayon's workers, which then
        // takes a share of every parallel part itself. Stepped from any other thread, that
        // thread would sleep through the parallel parts while the pool's workers spin through
        // the serial ones, three threads on the cores that two can use.
        if self.parallel() && rayon::current_thread_index().is_none() {
            return rayon::scope(|_| self.step_here(desired));
        }
        self.step_here(desired)
    }

    /// Whether the planner splits this world's agents over threads.
    fn parallel(&self) -> bool {
        self.threads() > 1
    }

    /// The planner's and the overlap count's threads for this world.
    fn threads(&self) -> usize {
        self.scratch.len().min(self.agents.len() / MIN_AGENTS_PER_THREAD).max(1)
    }

    fn step_here(&mut self, desired: &[Vec2]) -> Result<StepReport, SimError> {
        if desired.len() != self.obstacles.len() {
            return Err(SimError::ActionCount { expected: self.obstacles.len(), got: desired.len() });
        }
        if let Some((j, _)) = desired.iter().enumerate().find(|(_, v)| !(v.x.is_finite() && v.y.is_finite())) {
            return Err(SimError::InvalidAction { obstacle: j, reason: "velocity is not finite".into() });
        }
        let dt = self.config.time_step;

        // Phase 1a: obstacle actuators, and the moves that the bounds or other obstacles stop
        // (these depend on the obstacles alone, so agents plan with what will really happen).
        let mut obstacle_velocity: Vec<Vec2> =
            self.obstacles.iter().zip(desired).map(|(o, &d)| o.actuate(d, dt)).collect();
        self.rebuild_grids();
        let m = self.obstacles.len();
        let mut blocked = vec![false; m];
        let mut stopped = vec![false; self.agents.len()];
        self.resolve_contacts(&obstacle_velocity, None, &mut blocked, &mut stopped);
        for (u, &b) in obstacle_velocity.iter_mut().zip(&blocked) {
            if b {
                *u = Vec2::zeros();
            }
        }

        // Phase 1b: agents plan against the frozen state.
        self.rebuild_obstacle_set(&obstacle_velocity);
        self.plan_agents();

        // Phase 2: integrate.
        Ok(self.integrate(&obstacle_velocity, blocked))
    }

    pub(super) fn rebuild_grids(&mut self) {
        self.agent_grid.rebuild_points(
            self.agents.iter().map(|a| a.position),
            AGENT_CELL_PER_NEIGHBOR_DIST * self.config.orca.neighbor_dist.max(1e-3),
        );
        // Cells about as large as the agents' obstacle reach, so that a query covers few cells.
        let typical = self.obstacles.iter().map(|o| o.rect.half_extents.max() * 2.0).fold(0.0, f64::max);
        let orca = &self.config.orca;
        let fastest = self.agents.iter().map(|a| a.max_speed).fold(0.0, f64::max)
            + self.obstacles.iter().map(|o| o.max_speed).fold(0.0, f64::max);
        let reach = orca.time_horizon_obst * fastest;
        self.obstacle_grid
            .rebuild_boxes(self.obstacles.iter().map(|o| (o.rect.min(), o.rect.max())), typical.max(reach).max(1e-3));
    }

    fn rebuild_obstacle_set(&mut self, obstacle_velocity: &[Vec2]) {
        let bounds = self.config.bounds;
        self.obstacle_set.clear();
        self.obstacle_vertex.clear();
        for (j, o) in self.obstacles.iter().enumerate() {
            self.obstacle_vertex.push(self.obstacle_set.vertices.len());
            self.obstacle_set.add_polygon(&o.rect.corners_ccw(), obstacle_velocity[j], j);
        }
        self.wall_vertex = None;
        if self.config.walls {
            self.wall_vertex = Some(self.obstacle_set.vertices.len());
            // Clockwise: the enclosing boundary, seen from inside.
            let mut c = bounds.corners_ccw();
            c.reverse();
            self.obstacle_set.add_polygon(&c, Vec2::zeros(), WALL);
        }
    }

    fn plan_agents(&mut self) {
        let n = self.agents.len();
        self.new_velocities.clear();
        self.new_velocities.resize(n, (Vec2::zeros(), true));
        let threads = self.threads();
        let ctx = PlanContext {
            agents: &self.agents,
            obstacles: &self.obstacles,
            agent_grid: &self.agent_grid,
            obstacle_grid: &self.obstacle_grid,
            set: &self.obstacle_set,
            obstacle_vertex: &self.obstacle_vertex,
            wall_vertex: self.wall_vertex,
            params: &self.config.orca,
            time_step: self.config.time_step,
            max_obstacle_speed: self.obstacles.iter().map(|o| o.max_speed).fold(0.0, f64::max),
        };
        if threads == 1 {
            let scratch = &mut self.scratch[0];
            for (i, out) in self.new_velocities.iter_mut().enumerate() {
                *out = ctx.plan(i, scratch);
            }
        } else {
            // A persistent pool: spawning threads every step costs ~40 µs each here.
            use rayon::prelude::*;
            let chunk = n.div_ceil(threads);
            let ctx = &ctx;
            self.new_velocities.par_chunks_mut(chunk).zip(self.scratch.par_iter_mut()).enumerate().for_each(
                |(k, (outs, scratch))| {
                    for (off, out) in outs.iter_mut().enumerate() {
                        *out = ctx.plan(k * chunk + off, scratch);
                    }
                },
            );
        }
    }

    fn integrate(&mut self, obstacle_velocity: &[Vec2], pre_blocked: Vec<bool>) -> StepReport {
        let dt = self.config.time_step;
        let bounds = self.config.bounds;
        let m = self.obstacles.len();
        let mut report = StepReport { blocked: pre_blocked, obstacle_contacts: vec![0; m], ..Default::default() };

        // Proposed agent positions (kept inside the bounds as a last resort).
        let threads = self.threads();
        let velocities = &self.new_velocities;
        let proposed: Vec<Vec2> = map_agents(&self.agents, threads, |i, a| {
            let p = a.position + velocities[i].0 * dt;
            let (lo, hi) = (bounds.min().add_scalar(a.radius), bounds.max().add_scalar(-a.radius));
            Vec2::new(p.x.clamp(lo.x, hi.x.max(lo.x)), p.y.clamp(lo.y, hi.y.max(lo.y)))
        });
        report.infeasible_plans = self.new_velocities.iter().filter(|(_, ok)| !ok).count() as u32;

        let mut stopped = vec![false; self.agents.len()];
        self.resolve_contacts(obstacle_velocity, Some(&proposed), &mut report.blocked, &mut stopped);
        let current: Vec<Rect> = self.obstacles.iter().map(|o| o.rect).collect();
        let target: Vec<Rect> = current.iter().zip(obstacle_velocity).map(|(r, &u)| r.translated(u * dt)).collect();
        let max_radius = self.agents.iter().map(|a| a.radius).fold(0.0, f64::max);
        report.stopped_agents = stopped.iter().filter(|&&s| s).count() as u32;

        // Apply obstacle moves.
        for (j, o) in self.obstacles.iter_mut().enumerate() {
            if report.blocked[j] {
                o.velocity = Vec2::zeros();
                o.blocked_moves += 1;
                self.counters.blocked_moves += 1;
            } else {
                o.velocity = obstacle_velocity[j];
                o.travel += (target[j].center - o.rect.center).norm();
                o.rect = target[j];
            }
        }

        // Apply agent moves: each agent on its own, so on the planner's threads; then the
        // arrivals in index order.
        let step_after = self.step_index + 1;
        let velocities = &self.new_velocities;
        let moves: Vec<(Vec2, bool)> = map_agents_mut(&mut self.agents, threads, |i, a| {
            let old = a.position;
            let (v, _) = velocities[i];
            if stopped[i] {
                a.velocity = Vec2::zeros();
            } else {
                if !a.arrived() {
                    a.path_length += (proposed[i] - a.position).norm();
                }
                a.velocity = v;
                a.position = proposed[i];
            }
            if a.arrived() {
                return (old, false);
            }
            // Advance along the guidance path.
            while a.next_waypoint < a.waypoints.len()
                && (a.waypoints[a.next_waypoint] - a.position).norm() <= a.goal_tolerance.max(a.max_speed * dt)
            {
                a.next_waypoint += 1;
            }
            let arrives = (a.goal - a.position).norm() <= a.goal_tolerance;
            if arrives {
                a.arrived_at = Some(step_after);
            }
            (old, arrives)
        });
        report.arrived.extend(moves.iter().enumerate().filter(|(_, m)| m.1).map(|(i, _)| i));
        let old_positions: Vec<Vec2> = moves.iter().map(|m| m.0).collect();
        self.step_index = step_after;

        // Count overlaps in the new state. The grids still index the old positions; bodies
        // moved at most `max_move` (agents) and `max_shift` (obstacles), so widening the
        // queries by that finds every overlapping pair without rebuilding them.
        let max_move = self.agents.iter().zip(&old_positions).map(|(a, p)| (a.position - p).norm()).fold(0.0, f64::max);
        let max_shift =
            self.obstacles.iter().zip(&current).map(|(o, r)| (o.rect.center - r.center).norm()).fold(0.0, f64::max);
        let reach = Reach { max_radius, max_move, max_shift };
        let n = self.agents.len();
        let counts: Vec<Overlaps> = if threads == 1 {
            vec![self.count_overlaps(0..n, &old_positions, reach)]
        } else {
            use rayon::prelude::*;
            let chunk = n.div_ceil(threads);
            (0..threads)
                .into_par_iter()
                .map(|k| self.count_overlaps(k * chunk..((k + 1) * chunk).min(n), &old_positions, reach))
                .collect()
        };
        // Integer sums: the same in any order.
        for c in counts {
            report.agent_agent_overlaps += c.agent_agent;
            report.agent_obstacle_overlaps += c.obstacle_hits.len() as u32;
            for j in c.obstacle_hits {
                report.obstacle_contacts[j] += 1;
            }
        }
        self.counters.agent_agent_overlaps += report.agent_agent_overlaps as u64;
        self.counters.agent_obstacle_overlaps += report.agent_obstacle_overlaps as u64;
        self.counters.infeasible_plans += report.infeasible_plans as u64;
        report
    }
}

/// `f(i, agent)` for every agent, in index order, split over `threads` threads when above one.
fn map_agents<T: Send>(agents: &[Agent], threads: usize, f: impl Fn(usize, &Agent) -> T + Sync) -> Vec<T> {
    if threads == 1 {
        return agents.iter().enumerate().map(|(i, a)| f(i, a)).collect();
    }
    use rayon::prelude::*;
    agents.par_iter().enumerate().with_min_len(agents.len().div_ceil(threads)).map(|(i, a)| f(i, a)).collect()
}

/// [`map_agents`] for `f` that changes the agent.
fn map_agents_mut<T: Send>(agents: &mut [Agent], threads: usize, f: impl Fn(usize, &mut Agent) -> T + Sync) -> Vec<T> {
    if threads == 1 {
        return agents.iter_mut().enumerate().map(|(i, a)| f(i, a)).collect();
    }
    use rayon::prelude::*;
    let share = agents.len().div_ceil(threads);
    agents.par_iter_mut().enumerate().with_min_len(share).map(|(i, a)| f(i, a)).collect()
}
