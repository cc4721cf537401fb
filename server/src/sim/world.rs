//! The world and its two-phase step.
//!
//! Phase 1 decides from the frozen state: every obstacle's actuator turns its desired velocity
//! into this step's velocity, then every agent plans with ORCA against the other agents' current
//! velocities and the obstacles' velocities for this step. Phase 2 integrates: obstacle moves
//! that would overlap an agent, another obstacle or leave the bounds are stopped (a fixed point,
//! so the outcome does not depend on the order of the obstacles), agents move, and overlaps are
//! counted. Nothing in a step depends on iteration order, thread count or the clock.

use serde::{Deserialize, Serialize};

use super::body::{Agent, Obstacle};
use super::error::SimError;
use super::geometry::{Rect, Vec2};
use super::linear_program::Line;
use super::orca::{
    insert_sorted, plan_velocity, push_obstacle_neighbor, Neighbor, ObstacleSet, OrcaParams, PlanningAgent,
};
use super::spatial::UniformGrid;

mod contacts;
use contacts::{Overlaps, Reach};

/// Owner id of the wall polygon's vertices.
const WALL: usize = usize::MAX;
/// Below this many agents per thread the planner stays on one thread: measured here, handing
/// work to a second thread costs more than it saves for ~1 000 agents.
const MIN_AGENTS_PER_THREAD: usize = 2048;
/// Agent-grid cell edge, in neighbour distances: a neighbour query covers 3×3 cells (larger
/// cells measured no faster on the benchmarks' crowds).
const AGENT_CELL_PER_NEIGHBOR_DIST: f64 = 1.0;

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
    /// machine's cores, and only above 2 048 agents per chunk); results are identical for any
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

/// Per-thread scratch buffers of the planner. Aligned to two cache lines so that threads
/// updating their own buffers' lengths do not invalidate each other's lines (false sharing
/// cost more than the second thread gained before this).
#[derive(Default, Clone)]
#[repr(align(128))]
struct PlanScratch {
    neighbors: Vec<(f64, usize)>,
    neighbor_states: Vec<Neighbor>,
    edges: Vec<(f64, usize)>,
    lines: Vec<Line>,
    seen: Vec<u32>,
    stamp: u32,
}

#[derive(Clone)]
pub struct World {
    pub config: WorldConfig,
    pub agents: Vec<Agent>,
    pub obstacles: Vec<Obstacle>,
    /// Steps taken since the world was built.
    pub step_index: u32,
    pub counters: Counters,
    agent_grid: UniformGrid,
    obstacle_grid: UniformGrid,
    obstacle_set: ObstacleSet,
    /// First vertex of each obstacle's polygon in `obstacle_set` (walls come last).
    obstacle_vertex: Vec<usize>,
    wall_vertex: Option<usize>,
    scratch: Vec<PlanScratch>,
    new_velocities: Vec<(Vec2, bool)>,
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

    /// Advances one step; `desired` holds one desired velocity per obstacle (clamped to the
    /// obstacle's speed limit by its actuator). Nothing changes when an action is invalid.
    pub fn step(&mut self, desired: &[Vec2]) -> Result<StepReport, SimError> {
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

    fn rebuild_grids(&mut self) {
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
        let threads = self.scratch.len().min(n / MIN_AGENTS_PER_THREAD).max(1);
        let ctx = PlanContext {
            agents: &self.agents,
            obstacles: &self.obstacles,
            agent_grid: &self.agent_grid,
            obstacle_grid: &self.obstacle_grid,
            set: &self.obstacle_set,
            obstacle_vertex: &self.obstacle_vertex,
            wall_vertex: self.wall_vertex,
            config: &self.config,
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
        let proposed: Vec<Vec2> = self
            .agents
            .iter()
            .zip(&self.new_velocities)
            .map(|(a, &(v, _))| {
                let p = a.position + v * dt;
                let (lo, hi) = (bounds.min().add_scalar(a.radius), bounds.max().add_scalar(-a.radius));
                Vec2::new(p.x.clamp(lo.x, hi.x.max(lo.x)), p.y.clamp(lo.y, hi.y.max(lo.y)))
            })
            .collect();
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

        // Apply agent moves.
        let old_positions: Vec<Vec2> = self.agents.iter().map(|a| a.position).collect();
        let step_after = self.step_index + 1;
        for (i, a) in self.agents.iter_mut().enumerate() {
            let (v, _) = self.new_velocities[i];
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
                continue;
            }
            // Advance along the guidance path.
            while a.next_waypoint < a.waypoints.len()
                && (a.waypoints[a.next_waypoint] - a.position).norm() <= a.goal_tolerance.max(a.max_speed * dt)
            {
                a.next_waypoint += 1;
            }
            if (a.goal - a.position).norm() <= a.goal_tolerance {
                a.arrived_at = Some(step_after);
                report.arrived.push(i);
            }
        }
        self.step_index = step_after;

        // Count overlaps in the new state. The grids still index the old positions; bodies
        // moved at most `max_move` (agents) and `max_shift` (obstacles), so widening the
        // queries by that finds every overlapping pair without rebuilding them.
        let max_move = self.agents.iter().zip(&old_positions).map(|(a, p)| (a.position - p).norm()).fold(0.0, f64::max);
        let max_shift =
            self.obstacles.iter().zip(&current).map(|(o, r)| (o.rect.center - r.center).norm()).fold(0.0, f64::max);
        let reach = Reach { max_radius, max_move, max_shift };
        let n = self.agents.len();
        let threads = self.scratch.len().min(n / MIN_AGENTS_PER_THREAD).max(1);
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

/// Read-only view of the frozen state shared by the planning threads.
struct PlanContext<'a> {
    agents: &'a [Agent],
    obstacles: &'a [Obstacle],
    agent_grid: &'a UniformGrid,
    obstacle_grid: &'a UniformGrid,
    set: &'a ObstacleSet,
    obstacle_vertex: &'a [usize],
    wall_vertex: Option<usize>,
    config: &'a WorldConfig,
    max_obstacle_speed: f64,
}

impl PlanContext<'_> {
    fn plan(&self, i: usize, s: &mut PlanScratch) -> (Vec2, bool) {
        // Arrived agents keep planning (with a zero preferred velocity) so that they still make
        // way for others, as in RVO2; a frozen agent would break ORCA's reciprocity.
        let a = &self.agents[i];
        let params = &self.config.orca;
        let dt = self.config.time_step;

        // Agent neighbours: the `max_neighbors` nearest within `neighbor_dist`.
        s.neighbors.clear();
        if params.max_neighbors > 0 {
            let mut range_sq = params.neighbor_dist * params.neighbor_dist;
            let agents = self.agents;
            let neighbors = &mut s.neighbors;
            self.agent_grid.for_each_near(a.position, params.neighbor_dist, |k| {
                if k != i {
                    let d = (agents[k].position - a.position).norm_squared();
                    insert_sorted(neighbors, d, k, params.max_neighbors, &mut range_sq);
                }
            });
        }
        s.neighbor_states.clear();
        s.neighbor_states.extend(s.neighbors.iter().map(|&(_, k)| {
            let b = &self.agents[k];
            Neighbor { position: b.position, velocity: b.velocity, radius: b.radius }
        }));

        // Obstacle edges within reach of the obstacle time horizon (obstacles move, so the
        // reach includes their speed).
        s.edges.clear();
        let reach = params.time_horizon_obst * (a.max_speed + self.max_obstacle_speed) + a.radius;
        let range_sq = reach * reach;
        s.stamp = s.stamp.wrapping_add(1);
        if s.seen.len() < self.obstacles.len() || s.stamp == 0 {
            s.seen.clear();
            s.seen.resize(self.obstacles.len(), 0);
            s.stamp = 1;
        }
        {
            let (seen, stamp, edges) = (&mut s.seen, s.stamp, &mut s.edges);
            self.obstacle_grid.for_each_near(a.position, reach, |j| {
                if seen[j] == stamp {
                    return;
                }
                seen[j] = stamp;
                if self.obstacles[j].rect.dist_sq_to_point(a.position) >= range_sq {
                    return;
                }
                let first = self.obstacle_vertex[j];
                for v in first..first + 4 {
                    push_obstacle_neighbor(edges, self.set, v, a.position, range_sq);
                }
            });
        }
        if let Some(first) = self.wall_vertex {
            for v in first..first + 4 {
                push_obstacle_neighbor(&mut s.edges, self.set, v, a.position, range_sq);
            }
        }

        let me = PlanningAgent {
            position: a.position,
            velocity: a.velocity,
            pref_velocity: a.preferred_velocity(dt),
            radius: a.radius,
            max_speed: a.max_speed,
        };
        let plan = plan_velocity(&me, &s.neighbor_states, &s.edges, self.set, params, dt, &mut s.lines);
        (plan.velocity, plan.feasible)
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
