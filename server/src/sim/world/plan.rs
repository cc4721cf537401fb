//! Phase 1b of the step: every agent plans its velocity with ORCA against the frozen state,
//! on as many threads as the world allows, each with its own scratch buffers.

use crate::sim::body::{Agent, Obstacle};
use crate::sim::geometry::Vec2;
use crate::sim::linear_program::Line;
use crate::sim::orca::{
    insert_sorted, plan_velocity, push_obstacle_neighbor, Neighbor, ObstacleSet, OrcaParams, PlanningAgent,
};
use crate::sim::spatial::UniformGrid;

/// Per-thread scratch buffers of the planner. Aligned to two cache lines so that threads
/// updating their own buffers' lengths do not invalidate each other's lines (false sharing
/// cost more than the second thread gained before this).
#[derive(Default, Clone)]
#[repr(align(128))]
pub(super) struct PlanScratch {
    neighbors: Vec<(f64, usize)>,
    neighbor_states: Vec<Neighbor>,
    edges: Vec<(f64, usize)>,
    lines: Vec<Line>,
    seen: Vec<u32>,
    stamp: u32,
}

/// Read-only view of the frozen state shared by the planning threads.
pub(super) struct PlanContext<'a> {
    pub agents: &'a [Agent],
    pub obstacles: &'a [Obstacle],
    pub agent_grid: &'a UniformGrid,
    pub obstacle_grid: &'a UniformGrid,
    pub set: &'a ObstacleSet,
    pub obstacle_vertex: &'a [usize],
    pub wall_vertex: Option<usize>,
    /// The agents' planner and the integration step (s), from the world's config.
    pub params: &'a OrcaParams,
    pub time_step: f64,
    pub max_obstacle_speed: f64,
}

impl PlanContext<'_> {
    pub fn plan(&self, i: usize, s: &mut PlanScratch) -> (Vec2, bool) {
        // Arrived agents keep planning (with a zero preferred velocity) so that they still make
        // way for others, as in RVO2; a frozen agent would break ORCA's reciprocity.
        let a = &self.agents[i];
        let params = self.params;
        let dt = self.time_step;

        // Agent neighbours: the `max_neighbors` nearest within `neighbor_dist`.
        s.neighbors.clear();
        if params.max_neighbors > 0 {
            let mut range_sq = params.neighbor_dist * params.neighbor_dist;
            let neighbors = &mut s.neighbors;
            self.agent_grid.for_each_point_near(a.position, params.neighbor_dist, |k, p| {
                if k != i {
                    let d = (p - a.position).norm_squared();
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
