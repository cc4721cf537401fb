//! The simulator benchmarks' reference scenes, built alike by `cargo bench --bench orca` and by
//! the RVO2 comparison (`examples/orca_cases.rs`, driven by `clients/python/bench/rvo2.py`,
//! which builds the same scenes in RVO2 2.0.3):
//! - [`blocks`]: RVO2's Blocks example: 100 agents in four 5 × 5 groups crossing between four
//!   30 × 30 squares (static obstacles), RVO2's parameters;
//! - [`circle`]: RVO2's Circle example at N agents (a ring, each heading for the antipode);
//! - [`online`]: the online scenario's world (4 agents and `obstacles` rectangles, times `scale`
//!   tiles), its obstacles driven by [`drive`], a fixed pattern of desired velocities.
//!
//! Each scene comes with the number of steps to take before timing (so that bodies interact).

use crate::scenarios::{AnyScenario, ScenarioConfig, ScenarioKind};
use crate::sim::{Agent, Obstacle, OrcaParams, Rect, SimError, Vec2, World, WorldConfig};

/// RVO2's examples' time step.
pub const RVO2_TIME_STEP: f64 = 0.25;

/// Blocks.cc: `setAgentDefaults(15, 10, 5, 5, 2, 2)`.
pub const BLOCKS_ORCA: OrcaParams =
    OrcaParams { neighbor_dist: 15.0, max_neighbors: 10, time_horizon: 5.0, time_horizon_obst: 5.0 };
/// Circle.cc: `setAgentDefaults(15, 10, 10, 10, 1.5, 2)`.
pub const CIRCLE_ORCA: OrcaParams =
    OrcaParams { neighbor_dist: 15.0, max_neighbors: 10, time_horizon: 10.0, time_horizon_obst: 10.0 };

/// Blocks' four squares as (centre, half extents): corners (±10..±40, ±10..±40).
pub const BLOCKS_SQUARES: [([f64; 2], f64); 4] =
    [([-25.0, 25.0], 15.0), ([25.0, 25.0], 15.0), ([25.0, -25.0], 15.0), ([-25.0, -25.0], 15.0)];

/// A scene: the world and the steps to take before timing it.
pub struct Scene {
    pub world: World,
    pub warm_steps: usize,
}

/// Blocks' agents in RVO2's order: group (i, j) of each quadrant, start and goal.
pub fn blocks_agents() -> Vec<([f64; 2], [f64; 2])> {
    let mut out = Vec::with_capacity(100);
    for i in 0..5 {
        for j in 0..5 {
            let (x, y) = (55.0 + i as f64 * 10.0, 55.0 + j as f64 * 10.0);
            out.push(([x, y], [-75.0, -75.0]));
            out.push(([-x, y], [75.0, -75.0]));
            out.push(([x, -y], [-75.0, 75.0]));
            out.push(([-x, -y], [75.0, 75.0]));
        }
    }
    out
}

/// RVO2's Blocks: radius 2, maximum speed 2, preferred speed 1 (the example normalises the
/// vector to the goal), no walls. Timed after 100 steps, when the groups reach the squares.
pub fn blocks(threads: usize) -> Result<Scene, SimError> {
    let agents = blocks_agents()
        .into_iter()
        .map(|(s, g)| {
            let mut a = Agent::new(Vec2::new(s[0], s[1]), Vec2::new(g[0], g[1]), 2.0, 2.0, 0.1);
            a.pref_speed = 1.0;
            a
        })
        .collect();
    let obstacles = BLOCKS_SQUARES
        .iter()
        .map(|&(c, h)| Obstacle::new(Rect::new(Vec2::new(c[0], c[1]), Vec2::new(h, h)), 0.0, 0.0))
        .collect();
    let bounds = Rect::new(Vec2::zeros(), Vec2::new(200.0, 200.0));
    let config = WorldConfig { time_step: RVO2_TIME_STEP, bounds, orca: BLOCKS_ORCA, threads, walls: false };
    Ok(Scene { world: World::new(config, agents, obstacles)?, warm_steps: 100 })
}

/// The ring's radius for N agents: RVO2's 200 m, or larger so that neighbours start 5 m apart.
pub fn circle_radius(n: usize) -> f64 {
    (n as f64 * 5.0 / std::f64::consts::TAU).max(200.0)
}

/// Agent `i` of `n` on the ring.
pub fn circle_start(i: usize, n: usize) -> [f64; 2] {
    let a = i as f64 * std::f64::consts::TAU / n as f64;
    let r = circle_radius(n);
    [r * a.cos(), r * a.sin()]
}

/// RVO2's Circle at `n` agents: radius 1.5, maximum speed 2, preferred speed 1, no walls.
/// Timed once the ring has contracted to where neighbours interact (at most 400 steps).
pub fn circle(n: usize, threads: usize) -> Result<Scene, SimError> {
    let ring = circle_radius(n);
    let agents = (0..n)
        .map(|i| {
            let [x, y] = circle_start(i, n);
            let mut a = Agent::new(Vec2::new(x, y), Vec2::new(-x, -y), 1.5, 2.0, 0.1);
            a.pref_speed = 1.0;
            a
        })
        .collect();
    let bounds = Rect::new(Vec2::zeros(), Vec2::new(ring + 50.0, ring + 50.0));
    let config = WorldConfig { time_step: RVO2_TIME_STEP, bounds, orca: CIRCLE_ORCA, threads, walls: false };
    let warm_steps = ((ring - 60.0).max(0.0) / RVO2_TIME_STEP).min(400.0) as usize;
    Ok(Scene { world: World::new(config, agents, vec![])?, warm_steps })
}

/// The online scenario's world at reset `seed`: `obstacles` rectangles and 4 agents per tile,
/// `scale` tiles (`[online] scale`). Timed from step 0.
pub fn online(obstacles: usize, scale: usize, threads: usize, seed: u64) -> Result<Scene, SimError> {
    let mut config = ScenarioConfig::default();
    config.online.obstacles = obstacles;
    config.online.scale = scale;
    config.online.threads = threads;
    let mut s = AnyScenario::new(ScenarioKind::OnlineContinuous, &config)?;
    s.as_dyn_mut().reset(seed)?;
    Ok(Scene { world: s.as_dyn().world().clone(), warm_steps: 0 })
}

/// Desired obstacle velocities at `step`: each obstacle at its full speed, in a direction that
/// turns every 20 steps (a fixed pattern, so that runs compare alike).
pub fn drive(world: &World, step: usize, out: &mut Vec<Vec2>) {
    out.clear();
    let phase = (step / 20) as f64;
    out.extend(world.obstacles.iter().enumerate().map(|(j, o)| {
        let turn = (j as f64 * 0.618_033_988_75 + phase * 0.371).fract();
        let a = turn * std::f64::consts::TAU;
        Vec2::new(a.cos(), a.sin()) * o.max_speed
    }));
}

/// Takes `steps` steps of `world` from step `from` on, obstacles driven by [`drive`].
pub fn run(world: &mut World, from: usize, steps: usize) -> Result<(), SimError> {
    let mut desired = Vec::with_capacity(world.obstacles.len());
    for t in from..from + steps {
        drive(world, t, &mut desired);
        world.step(&desired)?;
    }
    Ok(())
}
