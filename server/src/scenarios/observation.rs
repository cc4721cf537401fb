//! Local observations of the online scenario: what one obstacle sees within its communication
//! radius, as fixed-size padded neighbour lists with masks (f32, ready for the wire).
//!
//! Layout of [`LocalObservation::to_flat`] (all f32, positions relative to the observing
//! obstacle's centre, metres and metres per second):
//! ```text
//! own       [6]            x, y (absolute), vx, vy, half_width, half_height
//! agents    [A × 8]        dx, dy, vx, vy, goal_dx, goal_dy (goal − agent), radius, arrived
//! agent_mask[A]            1 for a real neighbour, 0 for padding
//! obstacles [O × 6]        dx, dy, vx, vy, half_width, half_height
//! obstacle_mask[O]
//! ```
//! Neighbours are those whose centre lies within the radius, nearest first (ties by index).
//! They are found through a [`NeighbourIndex`] of the state (uniform grids with cells of the
//! radius), so observing all m obstacles costs O(m) rather than O(m²) for bounded density;
//! the index only narrows the candidates, the radius test and the order are exact.

use serde::{Deserialize, Serialize};

use crate::sim::spatial::UniformGrid;
use crate::sim::{Vec2, World};

pub const OWN_FEATURES: usize = 6;
pub const AGENT_FEATURES: usize = 8;
pub const OBSTACLE_FEATURES: usize = 6;

/// Sizes of the padded lists.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObservationLayout {
    pub max_agents: usize,
    pub max_obstacles: usize,
}

impl ObservationLayout {
    /// Length of the flat f32 vector.
    pub fn flat_len(&self) -> usize {
        OWN_FEATURES + self.max_agents * (AGENT_FEATURES + 1) + self.max_obstacles * (OBSTACLE_FEATURES + 1)
    }
}

/// One obstacle's local view.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalObservation {
    pub own: [f32; OWN_FEATURES],
    pub agents: Vec<[f32; AGENT_FEATURES]>,
    pub obstacles: Vec<[f32; OBSTACLE_FEATURES]>,
    /// Indices of the agents and obstacles seen (for tests and locality checks).
    pub agent_ids: Vec<usize>,
    pub obstacle_ids: Vec<usize>,
}

impl LocalObservation {
    pub fn to_flat(&self, layout: ObservationLayout, out: &mut Vec<f32>) {
        out.extend_from_slice(&self.own);
        for k in 0..layout.max_agents {
            out.extend_from_slice(self.agents.get(k).unwrap_or(&[0.0; AGENT_FEATURES]));
        }
        out.extend((0..layout.max_agents).map(|k| (k < self.agents.len()) as u8 as f32));
        for k in 0..layout.max_obstacles {
            out.extend_from_slice(self.obstacles.get(k).unwrap_or(&[0.0; OBSTACLE_FEATURES]));
        }
        out.extend((0..layout.max_obstacles).map(|k| (k < self.obstacles.len()) as u8 as f32));
    }
}

/// Agent positions and obstacle centres of one state, in uniform grids: rebuilt after every
/// reset and step (O(n + m)), then shared by all m observations of that state.
#[derive(Clone, Debug, Default)]
pub struct NeighbourIndex {
    agents: UniformGrid,
    obstacles: UniformGrid,
}

impl NeighbourIndex {
    pub fn rebuild(&mut self, world: &World, radius: f64) {
        self.agents.rebuild_points(world.agents.iter().map(|a| a.position), radius);
        self.obstacles.rebuild_points(world.obstacles.iter().map(|o| o.rect.center), radius);
    }
}

/// What obstacle `j` observes within `radius`, given the `index` of the same state.
pub fn observe(
    world: &World,
    index: &NeighbourIndex,
    j: usize,
    radius: f64,
    layout: ObservationLayout,
) -> LocalObservation {
    let me = &world.obstacles[j];
    let c = me.rect.center;
    let r_sq = radius * radius;
    // The grid query is a box test on cells; a little slack keeps a body at exactly the radius
    // from being dropped by rounding there. The exact test below decides.
    let reach = radius * (1.0 + 1e-9) + 1e-12;
    let nearest = |items: &mut Vec<(f64, usize)>, max: usize| {
        items.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        items.truncate(max);
    };
    let mut agents: Vec<(f64, usize)> = Vec::new();
    index.agents.for_each_near(c, reach, |i| {
        let d = (world.agents[i].position - c).norm_squared();
        if d <= r_sq {
            agents.push((d, i));
        }
    });
    nearest(&mut agents, layout.max_agents);
    let mut obstacles: Vec<(f64, usize)> = Vec::new();
    index.obstacles.for_each_near(c, reach, |k| {
        let d = (world.obstacles[k].rect.center - c).norm_squared();
        if k != j && d <= r_sq {
            obstacles.push((d, k));
        }
    });
    nearest(&mut obstacles, layout.max_obstacles);
    let rel = |p: Vec2| p - c;
    LocalObservation {
        own: [
            c.x as f32,
            c.y as f32,
            me.velocity.x as f32,
            me.velocity.y as f32,
            me.rect.half_extents.x as f32,
            me.rect.half_extents.y as f32,
        ],
        agents: agents
            .iter()
            .map(|&(_, i)| {
                let a = &world.agents[i];
                let d = rel(a.position);
                let g = a.goal - a.position;
                [
                    d.x as f32,
                    d.y as f32,
                    a.velocity.x as f32,
                    a.velocity.y as f32,
                    g.x as f32,
                    g.y as f32,
                    a.radius as f32,
                    a.arrived() as u8 as f32,
                ]
            })
            .collect(),
        obstacles: obstacles
            .iter()
            .map(|&(_, k)| {
                let o = &world.obstacles[k];
                let d = rel(o.rect.center);
                [
                    d.x as f32,
                    d.y as f32,
                    o.velocity.x as f32,
                    o.velocity.y as f32,
                    o.rect.half_extents.x as f32,
                    o.rect.half_extents.y as f32,
                ]
            })
            .collect(),
        agent_ids: agents.iter().map(|&(_, i)| i).collect(),
        obstacle_ids: obstacles.iter().map(|&(_, k)| k).collect(),
    }
}
