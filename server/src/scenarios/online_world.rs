//! The online scenario's world at reset: `online.scale` tiles of the base arena side by side
//! along x, each with its own agents and obstacles drawn from the base arena's distribution.
//!
//! Tile `t` spans x ∈ [x0 + t·W, x0 + (t+1)·W] (W = the width of `online.bounds`); its start,
//! goal and obstacle regions are the base ones moved by t·W. Agents `t·agents .. (t+1)·agents`
//! start and end in tile `t` (so each agent's problem, and its travel distance, is the base
//! arena's), obstacles `t·obstacles .. (t+1)·obstacles` are placed in tile `t`'s obstacle
//! region. Placement checks spacing against everything placed so far, so bodies of neighbouring
//! tiles keep their distances across the border too. There are no walls between tiles: only the
//! widened bounds are walls. With scale 1 the draws are exactly those of a single arena.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::online_continuous::{check_positions, OnlineConfig};
use super::placement::{PlacedDiscs, PlacedRects, Region};
use crate::sim::{Agent, Obstacle, Rect, SimError, Vec2, World, WorldConfig};

/// How the base arena is repeated: `scale` tiles of `width` × `height` along x.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tiling {
    pub scale: usize,
    pub width: f64,
    pub height: f64,
}

impl Tiling {
    pub fn of(config: &OnlineConfig) -> Self {
        let b = &config.bounds;
        Self { scale: config.scale.max(1), width: b.max[0] - b.min[0], height: b.max[1] - b.min[1] }
    }

    /// `region` moved into tile `t` (tile 0: `region` itself, bit for bit).
    pub fn shift(&self, region: &Region, t: usize) -> Region {
        if t == 0 {
            return *region;
        }
        let dx = t as f64 * self.width;
        Region::new([region.min[0] + dx, region.min[1]], [region.max[0] + dx, region.max[1]])
    }

    /// `region` widened over every tile (scale 1: `region` itself).
    pub fn widen(&self, region: &Region) -> Region {
        if self.scale == 1 {
            return *region;
        }
        let dx = (self.scale - 1) as f64 * self.width;
        Region::new(region.min, [region.max[0] + dx, region.max[1]])
    }

    /// `region` in every tile, tile 0 first.
    pub fn every_tile(&self, region: &Region) -> Vec<Rect> {
        (0..self.scale).map(|t| self.shift(region, t).rect()).collect()
    }
}

/// Paper §III setup: starts (and goals) at least 2r̂ apart as discs and 2r̂ from the region's
/// boundary, i.e. centres 4r̂ apart; per tile, in tile order.
fn agent_positions(
    rng: &mut ChaCha8Rng,
    config: &OnlineConfig,
    tiling: &Tiling,
    region: &Region,
    field: &str,
) -> Result<Vec<Vec2>, SimError> {
    let r = config.agent_radius;
    let mut placed = PlacedDiscs::new(4.0 * r);
    for t in 0..tiling.scale {
        placed.add_in_region(rng, &tiling.shift(region, t).rect(), config.agents, r, 2.0 * r, field)?;
    }
    Ok(placed.centres)
}

pub(super) fn build_world(config: &OnlineConfig, seed: u64) -> Result<World, SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tiling = Tiling::of(config);
    let r = config.agent_radius;
    let starts = match &config.starts {
        Some(s) => check_positions("online.starts", s, config.agents, r, &config.start_region.rect())?,
        None => agent_positions(&mut rng, config, &tiling, &config.start_region, "online.start_region")?,
    };
    let goals = match &config.goals {
        Some(g) => check_positions("online.goals", g, config.agents, r, &config.goal_region.rect())?,
        None => agent_positions(&mut rng, config, &tiling, &config.goal_region, "online.goal_region")?,
    };
    let half = Vec2::new(config.obstacle_size[0], config.obstacle_size[1]) * 0.5;
    let mut rects = PlacedRects::new(half, config.obstacle_gap);
    for t in 0..tiling.scale {
        // The start and goal regions of this tile and of its neighbours (a border can touch).
        let near = t.saturating_sub(1)..=(t + 1).min(tiling.scale - 1);
        let avoid: Vec<Rect> = near
            .flat_map(|u| [tiling.shift(&config.start_region, u).rect(), tiling.shift(&config.goal_region, u).rect()])
            .collect();
        let region = tiling.shift(&config.obstacle_region, t).rect();
        rects.add_in_region(&mut rng, &region, config.obstacles, &avoid, "online.obstacles")?;
    }
    let agents = starts
        .iter()
        .zip(&goals)
        .map(|(&s, &g)| {
            let mut a = Agent::new(s, g, r, config.agent_max_speed, config.goal_tolerance);
            a.pref_speed = config.agent_pref_speed.min(config.agent_max_speed);
            a
        })
        .collect();
    let obstacles = rects
        .rects
        .into_iter()
        .map(|rect| Obstacle::new(rect, config.obstacle_max_speed, config.obstacle_max_accel))
        .collect();
    let wc = WorldConfig {
        time_step: config.time_step,
        bounds: tiling.widen(&config.bounds).rect(),
        orca: config.orca.clone(),
        threads: config.threads,
        walls: true,
    };
    World::new(wc, agents, obstacles)
}
