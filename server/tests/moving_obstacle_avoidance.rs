//! An agent avoids a moving obstacle by planning, not by contact resolution.
//!
//! `World::step` stops an agent or an obstacle whose move would overlap the other; that safety
//! net would hide a planner that ignored obstacle velocities. So here, over a whole run, the net
//! must never act (no stopped agent, no blocked obstacle, no overlap), and every planned velocity
//! must keep the disc clear of the moving rectangle over the obstacle time horizon. Two
//! encounters: head-on, and the obstacle crossing the agent's path. Each run must really have
//! been threatened: at some steps the agent's preferred velocity would have hit the obstacle
//! within the horizon.

use envopt::sim::{Agent, Obstacle, Rect, Vec2, World, WorldConfig};

const RADIUS: f64 = 0.3;
const STEPS: u32 = 100;
/// Samples of the obstacle time horizon checked per step.
const SAMPLES: u32 = 100;
/// Penetration below this counts as clear (m): the planner's lines are exact up to rounding.
const SLACK: f64 = 1e-6;

struct Encounter {
    start: Vec2,
    goal: Vec2,
    obstacle: Rect,
    /// The obstacle's constant velocity.
    u: Vec2,
}

fn world(e: &Encounter) -> World {
    let config = WorldConfig {
        time_step: 0.25,
        bounds: Rect::from_corners(Vec2::zeros(), Vec2::new(30.0, 20.0)),
        ..Default::default()
    };
    let agent = Agent::new(e.start, e.goal, RADIUS, 1.0, 0.05);
    let mut obstacle = Obstacle::new(e.obstacle, e.u.norm(), 1.0);
    obstacle.velocity = e.u;
    World::new(config, vec![agent], vec![obstacle]).unwrap()
}

/// Whether an agent at `p` moving at `velocity` relative to the rectangle comes closer than its
/// radius within `horizon`.
fn hits(rect: &Rect, p: Vec2, velocity: Vec2, horizon: f64) -> bool {
    (0..=SAMPLES).any(|k| {
        let t = horizon * k as f64 / SAMPLES as f64;
        rect.dist_sq_to_point(p + velocity * t).sqrt() < RADIUS - SLACK
    })
}

/// Runs the encounter; returns the steps at which the preferred velocity was on a collision
/// course, and the agent's largest distance from the straight start–goal line.
fn run(name: &str, e: &Encounter) -> (u32, f64) {
    let mut w = world(e);
    let horizon = w.config.orca.time_horizon_obst;
    let dt = w.config.time_step;
    let mut threatened = 0;
    let mut deviation: f64 = 0.0;
    let line = (e.goal - e.start).normalize();
    for _ in 0..STEPS {
        let (p, rect) = (w.agents[0].position, w.obstacles[0].rect);
        let preferred = w.agents[0].preferred_velocity(dt);
        let report = w.step(&[e.u]).unwrap();
        let step = w.step_index;
        // Contact resolution never had to act.
        assert_eq!(report.stopped_agents, 0, "{name}: the agent was stopped at step {step}");
        assert_eq!(report.blocked, vec![false], "{name}: the obstacle was blocked at step {step}");
        assert_eq!(report.agent_obstacle_overlaps, 0, "{name}: overlap at step {step}");
        assert_eq!(report.infeasible_plans, 0, "{name}: infeasible plan at step {step}");
        // The plan itself keeps the disc clear of the moving rectangle over the horizon.
        let (v, u) = (w.agents[0].velocity, w.obstacles[0].velocity);
        assert_eq!(u, e.u, "{name}: the obstacle did not move as asked at step {step}");
        assert!(
            !hits(&rect, p, v - u, horizon),
            "{name}: step {step}: velocity {v:?} runs into the obstacle moving at {u:?} within {horizon} s"
        );
        if !w.agents[0].arrived() && hits(&rect, p, preferred - u, horizon) {
            threatened += 1;
        }
        let off = w.agents[0].position - e.start;
        deviation = deviation.max((off - off.dot(&line) * line).norm());
    }
    assert!(w.agents[0].arrived(), "{name}: the agent did not arrive");
    let travel = w.obstacles[0].travel;
    let expected = e.u.norm() * dt * STEPS as f64;
    assert!((travel - expected).abs() < 1e-9, "{name}: the obstacle travelled {travel} m, not {expected} m");
    eprintln!("{name}: {threatened} threatened steps, largest deviation {deviation:.2} m");
    (threatened, deviation)
}

#[test]
fn head_on_obstacle_is_avoided_by_planning() {
    // The agent heads +x along y = 10; the obstacle comes the other way, 0.6 m off the line, so
    // the agent must step 0.3 m aside (radius 0.3 + half height 0.6 − 0.6) and the side to
    // pass on is decided by geometry, not by rounding. (Squarely head-on, ORCA backs away in
    // front of the obstacle instead, into the wall: avoidance within the horizon is all it
    // promises.)
    let e = Encounter {
        start: Vec2::new(3.0, 10.0),
        goal: Vec2::new(27.0, 10.0),
        obstacle: Rect::new(Vec2::new(16.0, 10.6), Vec2::new(0.6, 0.6)),
        u: Vec2::new(-0.5, 0.0),
    };
    let (threatened, deviation) = run("head-on", &e);
    assert!(threatened >= 3, "the obstacle never threatened the agent ({threatened} steps)");
    assert!(deviation > 0.3 - SLACK, "the agent passed without stepping aside ({deviation:.2} m)");
}

#[test]
fn crossing_obstacle_is_avoided_by_planning() {
    // The obstacle crosses the agent's line from below and would reach it when the agent does.
    let e = Encounter {
        start: Vec2::new(8.0, 10.0),
        goal: Vec2::new(27.0, 10.0),
        obstacle: Rect::new(Vec2::new(15.0, 6.5), Vec2::new(1.0, 0.6)),
        u: Vec2::new(0.0, 0.5),
    };
    let (threatened, _) = run("crossing", &e);
    assert!(threatened >= 3, "the obstacle never threatened the agent ({threatened} steps)");
}
