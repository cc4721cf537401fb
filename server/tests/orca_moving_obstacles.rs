//! ORCA against moving obstacles, at the planner's level.
//!
//! The planner builds an obstacle's half-planes in the frame moving with the obstacle. So
//! planning against an obstacle moving at `u` must give the same velocity as planning in that
//! obstacle's frame (every velocity minus `u`, the obstacle at rest), plus `u`. The only part of
//! the program that is not frame-invariant is the max-speed disc (centred on zero absolute
//! velocity), so the agents here get a max speed that never binds, and the comparison is made
//! where both programs are feasible and their optimum lies well inside that disc (checked, not
//! assumed). The RVO2 golden tests only ever see static obstacles; this is what holds the
//! moving frame (`let u = o1.velocity;` in `orca.rs`).

use std::cell::Cell;

use envopt::sim::geometry::Vec2;
use envopt::sim::orca::{
    plan_velocity, push_obstacle_neighbor, Neighbor, ObstacleSet, OrcaParams, Plan, PlanningAgent,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// A max speed far beyond every velocity of the cases (|v| ≤ ~5 m/s), so the disc never binds.
const UNBOUNDED_SPEED: f64 = 1e3;
/// Both frames' velocities must agree this closely (m/s).
const TOLERANCE: f64 = 1e-9;

#[derive(Clone, Debug)]
struct Case {
    /// Half extents of the rectangle (centred at the origin).
    half_extents: (f64, f64),
    /// Obstacle velocity u.
    u: (f64, f64),
    position: (f64, f64),
    velocity: (f64, f64),
    pref_velocity: (f64, f64),
    radius: f64,
    /// An optional neighbour: offset from the agent, velocity, radius.
    neighbor: Option<((f64, f64), (f64, f64), f64)>,
    time_horizon_obst: f64,
}

fn pair(range: f64) -> impl Strategy<Value = (f64, f64)> {
    (-range..range, -range..range)
}

fn case() -> impl Strategy<Value = Case> {
    let neighbor = prop::option::of((pair(2.0), pair(1.5), 0.1..0.5f64));
    ((0.2..1.5f64, 0.2..1.5f64), pair(1.5), pair(4.0), pair(1.5), pair(1.5), 0.1..0.5f64, neighbor, 0.5..6.0f64)
        .prop_map(|(half_extents, u, position, velocity, pref_velocity, radius, neighbor, time_horizon_obst)| Case {
            half_extents,
            u,
            position,
            velocity,
            pref_velocity,
            radius,
            neighbor,
            time_horizon_obst,
        })
}

fn v((x, y): (f64, f64)) -> Vec2 {
    Vec2::new(x, y)
}

/// The rectangle's corners, counter-clockwise.
fn rectangle(half_extents: (f64, f64)) -> [Vec2; 4] {
    let (hx, hy) = half_extents;
    [Vec2::new(-hx, -hy), Vec2::new(hx, -hy), Vec2::new(hx, hy), Vec2::new(-hx, hy)]
}

/// The plan of the case's agent, with the obstacle moving at `u` and every velocity shifted by
/// `shift` (the absolute frame: `shift = 0`; the obstacle's frame: `u = 0`, `shift = -u`).
/// Without `obstacle`, the agent sees none of its edges. Also returns whether it saw any.
fn plan(case: &Case, u: Vec2, shift: Vec2, obstacle: bool) -> (Plan, bool) {
    let mut set = ObstacleSet::default();
    set.add_polygon(&rectangle(case.half_extents), u, 0);
    let position = v(case.position);
    let mut edges = Vec::new();
    if obstacle {
        for vertex in 0..set.vertices.len() {
            push_obstacle_neighbor(&mut edges, &set, vertex, position, f64::MAX);
        }
    }
    let neighbors: Vec<Neighbor> = case
        .neighbor
        .iter()
        .map(|&(offset, velocity, radius)| Neighbor {
            position: position + v(offset),
            velocity: v(velocity) + shift,
            radius,
        })
        .collect();
    let agent = PlanningAgent {
        position,
        velocity: v(case.velocity) + shift,
        pref_velocity: v(case.pref_velocity) + shift,
        radius: case.radius,
        max_speed: UNBOUNDED_SPEED,
    };
    let params = OrcaParams { time_horizon_obst: case.time_horizon_obst, ..OrcaParams::default() };
    let mut lines = Vec::new();
    (plan_velocity(&agent, &neighbors, &edges, &set, &params, 0.25, &mut lines), !edges.is_empty())
}

/// The agent's disc overlaps the rectangle (at the origin) already.
fn overlapping(case: &Case) -> bool {
    let (hx, hy) = case.half_extents;
    let p = v(case.position);
    let d = Vec2::new((p.x.abs() - hx).max(0.0), (p.y.abs() - hy).max(0.0));
    d.norm() < case.radius
}

#[test]
fn frame_of_reference() {
    let compared = Cell::new(0usize);
    let deflected = Cell::new(0usize);
    let mut runner = TestRunner::new(Config { cases: 4096, failure_persistence: None, ..Config::default() });
    runner
        .run(&case(), |case| {
            if overlapping(&case) {
                return Ok(());
            }
            let u = v(case.u);
            let (moving, saw_edges) = plan(&case, u, Vec2::zeros(), true);
            let (relative, _) = plan(&case, Vec2::zeros(), -u, true);
            // Only where the max-speed disc cannot have shaped either optimum (see the module doc).
            let inside = |w: Vec2| w.norm() < 0.5 * UNBOUNDED_SPEED;
            if !(moving.feasible && relative.feasible && inside(moving.velocity) && inside(relative.velocity)) {
                return Ok(());
            }
            compared.set(compared.get() + 1);
            let expected = relative.velocity + u;
            prop_assert!(
                (moving.velocity - expected).norm() <= TOLERANCE,
                "moving obstacle: {:?}, obstacle frame + u: {:?}",
                moving.velocity,
                expected
            );
            // Counts cases where the obstacle really changed the plan.
            let (unobstructed, _) = plan(&case, u, Vec2::zeros(), false);
            if saw_edges && (moving.velocity - unobstructed.velocity).norm() > 1e-3 {
                deflected.set(deflected.get() + 1);
            }
            Ok(())
        })
        .unwrap();
    eprintln!("{} cases compared, {} deflected by the obstacle", compared.get(), deflected.get());
    // The property must have been exercised on plans the obstacle shaped, not only on free ones.
    assert!(compared.get() >= 2000, "only {} cases compared", compared.get());
    assert!(deflected.get() >= 500, "only {} cases deflected by the obstacle", deflected.get());
}
