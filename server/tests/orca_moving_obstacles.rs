//! ORCA against moving obstacles, at the planner's level.
//!
//! The planner builds an obstacle's half-planes in the frame moving with the obstacle. So
//! planning against an obstacle moving at `u` must give the same half-planes and the same
//! velocity as planning in that obstacle's frame (every velocity minus `u`, the obstacle at
//! rest), plus `u`. The half-planes are compared directly (`plan_velocity` leaves them in its
//! buffer). The only part of the program that is not frame-invariant is the max-speed disc
//! (centred on zero absolute velocity), so the agents here get a max speed that never binds,
//! and the velocities are compared where both programs are feasible and their optimum lies
//! well inside that disc (checked, not assumed). The RVO2 golden tests only ever see static
//! obstacles; this is what holds the moving frame (`let u = o1.velocity;` in `orca.rs`).

use std::cell::Cell;

use envopt::sim::geometry::Vec2;
use envopt::sim::linear_program::Line;
use envopt::sim::orca::{
    plan_velocity, push_obstacle_neighbor, Neighbor, ObstacleSet, OrcaParams, Plan, PlanningAgent,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// A max speed far beyond every velocity of the cases (|v| ≤ ~5 m/s), so the disc never binds.
const UNBOUNDED_SPEED: f64 = 1e3;
/// Both frames' half-planes and velocities must agree this closely (m/s).
const TOLERANCE: f64 = 1e-9;
/// No case may disagree on which edges are covered (the bug of
/// [`issue_covered_edge_apex_test_depends_on_the_frame`], fixed).
const MAX_COVERED_DISAGREEMENTS: f64 = 0.0;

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
    neighbor: Option<NeighborCase>,
    time_horizon_obst: f64,
}

/// Another agent near the planning one.
#[derive(Clone, Debug)]
struct NeighborCase {
    /// From the planning agent.
    offset: (f64, f64),
    velocity: (f64, f64),
    radius: f64,
}

fn pair(range: f64) -> impl Strategy<Value = (f64, f64)> {
    (-range..range, -range..range)
}

fn case() -> impl Strategy<Value = Case> {
    let neighbor =
        prop::option::of((pair(2.0), pair(1.5), 0.1..0.5f64).prop_map(|(offset, velocity, radius)| NeighborCase {
            offset,
            velocity,
            radius,
        }));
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

/// What the planner made of a case.
struct Planned {
    plan: Plan,
    /// All half-planes, the obstacle's first.
    lines: Vec<Line>,
    obstacle_lines: usize,
    saw_edges: bool,
}

/// The plan of the case's agent, with the obstacle moving at `u` and every velocity shifted by
/// `shift` (the absolute frame: `shift = 0`; the obstacle's frame: `u = 0`, `shift = -u`).
/// Without `obstacle`, the agent sees none of its edges.
fn plan(case: &Case, u: Vec2, shift: Vec2, obstacle: bool) -> Planned {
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
        .map(|n| Neighbor { position: position + v(n.offset), velocity: v(n.velocity) + shift, radius: n.radius })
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
    let plan = plan_velocity(&agent, &neighbors, &edges, &set, &params, 0.25, &mut lines);
    // One line per neighbour follows the obstacle's.
    let obstacle_lines = lines.len() - neighbors.len();
    Planned { plan, lines, obstacle_lines, saw_edges: !edges.is_empty() }
}

#[test]
fn frame_of_reference() {
    let cases = Cell::new(0usize);
    let disagreements = Cell::new(0usize);
    let compared = Cell::new(0usize);
    let deflected = Cell::new(0usize);
    let mut runner = TestRunner::new(Config { cases: 4096, failure_persistence: None, ..Config::default() });
    runner
        .run(&case(), |case| {
            // Agents already overlapping the obstacle are kept: those branches are
            // frame-invariant too.
            cases.set(cases.get() + 1);
            let u = v(case.u);
            let moving = plan(&case, u, Vec2::zeros(), true);
            let relative = plan(&case, Vec2::zeros(), -u, true);
            if moving.obstacle_lines != relative.obstacle_lines {
                // The frames disagree on which edges earlier lines cover: the known bug (see
                // the regression test below), the only frame-dependent decision in
                // `obstacle_lines` (every other one reads the relative velocity, bit for bit
                // the same in both frames).
                disagreements.set(disagreements.get() + 1);
                return Ok(());
            }
            // The half-planes: the moving frame's are the obstacle frame's, moved by u.
            prop_assert_eq!(moving.lines.len(), relative.lines.len());
            for (k, (a, b)) in moving.lines.iter().zip(&relative.lines).enumerate() {
                prop_assert!(
                    (a.point - u - b.point).norm() <= TOLERANCE && (a.direction - b.direction).norm() <= TOLERANCE,
                    "half-plane {}: moving obstacle {:?}, obstacle frame + u {:?} (direction {:?})",
                    k,
                    a,
                    b.point + u,
                    b.direction
                );
            }
            // The velocities, where the max-speed disc cannot have shaped either optimum.
            let inside = |w: Vec2| w.norm() < 0.5 * UNBOUNDED_SPEED;
            let (m, r) = (moving.plan, relative.plan);
            if !(m.feasible && r.feasible && inside(m.velocity) && inside(r.velocity)) {
                return Ok(());
            }
            compared.set(compared.get() + 1);
            let expected = r.velocity + u;
            prop_assert!(
                (m.velocity - expected).norm() <= TOLERANCE,
                "moving obstacle: {:?}, obstacle frame + u: {:?}",
                m.velocity,
                expected
            );
            // Counts cases where the obstacle really changed the plan.
            let unobstructed = plan(&case, u, Vec2::zeros(), false).plan;
            if moving.saw_edges && (m.velocity - unobstructed.velocity).norm() > 1e-3 {
                deflected.set(deflected.get() + 1);
            }
            Ok(())
        })
        .unwrap();
    eprintln!(
        "{} cases: {} disagree on covered edges, {} velocities compared, {} deflected by the obstacle",
        cases.get(),
        disagreements.get(),
        compared.get(),
        deflected.get()
    );
    // The property must have been exercised on plans the obstacle shaped, not only on free ones.
    assert!(compared.get() >= 2000, "only {} cases compared", compared.get());
    assert!(deflected.get() >= 500, "only {} cases deflected by the obstacle", deflected.get());
    let share = disagreements.get() as f64 / cases.get() as f64;
    assert!(share <= MAX_COVERED_DISAGREEMENTS, "{:.1} % of cases disagree on covered edges", share * 100.0);
}

/// Regression (found by [`frame_of_reference`], fixed in `orca.rs`): `obstacle_lines` skips an edge as covered by an
/// earlier line when both its cut-off circles lie beyond that line and the cone's apex `u`
/// satisfies it, `det(l.direction, l.point - u) <= 0.0`. That last test has no tolerance, but a
/// leg line passes through the apex exactly, so for the edge next to it the sign is rounding
/// noise: here the moving frame skips the left edge and the obstacle's frame adds a line for
/// it, which turns the plan from standing still into moving with the obstacle. For static
/// obstacles the same noise can add a line RVO2 (which has no apex test) would not. The fix:
/// `<= ORCA_EPSILON`, like the other two conditions.
#[test]
fn issue_covered_edge_apex_test_depends_on_the_frame() {
    let case = Case {
        half_extents: (0.2, 0.9729194670443594),
        u: (-1.2531530419161974, 1.3530873391659153),
        position: (-1.0221149034329469, 3.9094911223821422),
        velocity: (0.0, -0.687071327630766),
        pref_velocity: (0.0, 0.0),
        radius: 0.37640384641227803,
        neighbor: None,
        time_horizon_obst: 5.160874684738469,
    };
    let u = v(case.u);
    let moving = plan(&case, u, Vec2::zeros(), true);
    let relative = plan(&case, Vec2::zeros(), -u, true);
    assert_eq!(moving.obstacle_lines, relative.obstacle_lines, "the frames disagree on the covered edges");
    let expected = relative.plan.velocity + u;
    assert!((moving.plan.velocity - expected).norm() <= TOLERANCE, "{:?} vs {expected:?}", moving.plan.velocity);
}
