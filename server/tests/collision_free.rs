//! Property tests over random feasible scenarios (proptest):
//! - no agent ever overlaps an obstacle, moving or not (contact resolution guarantees it);
//! - no two agents ever overlap while every plan was feasible and no move was stopped
//!   (ORCA's guarantee);
//! - nothing leaves the bounds.

use std::cell::Cell;

use envopt::sim::geometry::disc_rect_penetration;
use envopt::sim::{Agent, Obstacle, Rect, Vec2, World, WorldConfig};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

#[derive(Clone, Debug)]
struct Case {
    obstacles: Vec<(f64, f64, f64, f64, f64, f64)>, // x, y, half w, half h, desired vx, vy
    agents: Vec<(f64, f64, f64, f64)>,              // start x, y, goal x, y
    moving: bool,
}

fn case() -> impl Strategy<Value = Case> {
    let obstacle = (1.5..18.5f64, 1.5..18.5f64, 0.3..1.5f64, 0.3..1.5f64, -0.3..0.3f64, -0.3..0.3f64);
    let agent = (0.5..19.5f64, 0.5..19.5f64, 0.5..19.5f64, 0.5..19.5f64);
    (prop::collection::vec(obstacle, 0..10), prop::collection::vec(agent, 2..14), any::<bool>())
        .prop_map(|(obstacles, agents, moving)| Case { obstacles, agents, moving })
}

/// Builds a world from the case, dropping bodies that would overlap at the start.
fn build(case: &Case) -> Option<(World, Vec<Vec2>)> {
    let bounds = Rect::from_corners(Vec2::zeros(), Vec2::new(20.0, 20.0));
    let radius = 0.3;
    let mut rects: Vec<Rect> = Vec::new();
    let mut desired = Vec::new();
    for &(x, y, hw, hh, vx, vy) in &case.obstacles {
        let r = Rect::new(Vec2::new(x, y), Vec2::new(hw, hh));
        if bounds.contains_rect(&r) && rects.iter().all(|q| !q.aabb_near(&r, 0.2)) {
            rects.push(r);
            desired.push(if case.moving { Vec2::new(vx, vy) } else { Vec2::zeros() });
        }
    }
    let clear = |p: Vec2| rects.iter().all(|r| r.dist_sq_to_point(p) > (radius + 0.05) * (radius + 0.05));
    let mut agents: Vec<Agent> = Vec::new();
    for &(sx, sy, gx, gy) in &case.agents {
        let (s, g) = (Vec2::new(sx, sy), Vec2::new(gx, gy));
        if clear(s) && clear(g) && agents.iter().all(|a| (a.start - s).norm() > 2.0 * radius + 0.05) {
            agents.push(Agent::new(s, g, radius, 1.0, 0.05));
        }
    }
    if agents.len() < 2 {
        return None;
    }
    let obstacles = rects.into_iter().map(|r| Obstacle::new(r, 0.4, 0.2)).collect();
    let config = WorldConfig { time_step: 0.25, bounds, ..Default::default() };
    Some((World::new(config, agents, obstacles).unwrap(), desired))
}

#[test]
fn agents_never_overlap_obstacles_and_feasible_runs_are_collision_free() {
    let feasible_runs = Cell::new(0usize);
    let runs = Cell::new(0usize);
    let moving_runs = Cell::new(0usize);
    let mut runner = TestRunner::new(Config { cases: 256, failure_persistence: None, ..Config::default() });
    runner
        .run(&case(), |case| {
            let Some((mut world, desired)) = build(&case) else { return Ok(()) };
            runs.set(runs.get() + 1);
            let mut stopped = 0u32;
            let mut infeasible = 0u32;
            let mut agent_overlaps = 0u32;
            for _ in 0..240 {
                let report = world.step(&desired).unwrap();
                stopped += report.stopped_agents;
                infeasible += report.infeasible_plans;
                agent_overlaps += report.agent_agent_overlaps;
                prop_assert_eq!(
                    report.agent_obstacle_overlaps,
                    0,
                    "an agent entered an obstacle at step {}",
                    world.step_index
                );
                for a in &world.agents {
                    prop_assert!(world.config.bounds.contains_disc(a.position, a.radius), "agent left the bounds");
                    for o in &world.obstacles {
                        prop_assert!(disc_rect_penetration(a.position, a.radius, &o.rect).is_none());
                    }
                }
                for o in &world.obstacles {
                    prop_assert!(world.config.bounds.contains_rect(&o.rect), "obstacle left the bounds");
                }
            }
            if world.obstacles.iter().any(|o| o.travel > 0.0) {
                moving_runs.set(moving_runs.get() + 1);
            }
            if infeasible == 0 && stopped == 0 {
                feasible_runs.set(feasible_runs.get() + 1);
                prop_assert_eq!(agent_overlaps, 0, "agents overlapped although every plan was feasible");
            }
            Ok(())
        })
        .unwrap();
    eprintln!(
        "{} runs, {} fully feasible, {} with moving obstacles",
        runs.get(),
        feasible_runs.get(),
        moving_runs.get()
    );
    // The property must have been exercised, not skipped.
    assert!(runs.get() >= 160, "only {} usable cases", runs.get());
    assert!(feasible_runs.get() >= 40, "only {} fully feasible runs", feasible_runs.get());
    assert!(moving_runs.get() >= 40, "only {} runs with moving obstacles", moving_runs.get());
}
