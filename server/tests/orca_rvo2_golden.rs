//! One-step ORCA velocities against RVO2 2.0.3 (through PyPI's `pyrvo`) on RVO2's own Circle and
//! Blocks examples. The fixtures come from `fixtures/gen_orca_golden.py`; each snapshot holds
//! every agent's state before a step and the velocity RVO2 chose in that step.
//!
//! Tolerance: RVO2 computes in f32, this crate in f64, so agreement is bounded by f32 rounding
//! (~1e-7 relative on speeds of ~2 m/s) accumulated through the linear programs. We require
//! |Δv| ≤ 1e-5 m/s for at least 99.5 % of agent-steps and ≤ 1e-4 m/s for all of them. The few
//! agents between the two bounds (4 of 4 000 in Circle when this was written, none in Blocks)
//! sit where two constraint lines meet at a shallow angle, so that RVO2's f32 rounding of the
//! line points moves their intersection by ~1e-5.

use envopt::sim::geometry::Vec2;
use envopt::sim::orca::{
    insert_sorted, plan_velocity, push_obstacle_neighbor, Neighbor, ObstacleSet, OrcaParams, PlanningAgent,
};
use serde::Deserialize;

const TOLERANCE: f64 = 1e-5;
const HARD_TOLERANCE: f64 = 1e-4;
const MIN_FRACTION_WITHIN: f64 = 0.995;

#[derive(Deserialize)]
struct Params {
    time_step: f64,
    neighbor_dist: f64,
    max_neighbors: usize,
    time_horizon: f64,
    time_horizon_obst: f64,
    radius: f64,
    max_speed: f64,
}

#[derive(Deserialize)]
struct AgentState {
    position: [f64; 2],
    velocity: [f64; 2],
    pref_velocity: [f64; 2],
    new_velocity: [f64; 2],
}

#[derive(Deserialize)]
struct Snapshot {
    step: u32,
    agents: Vec<AgentState>,
}

#[derive(Deserialize)]
struct Fixture {
    params: Params,
    obstacles: Vec<Vec<[f64; 2]>>,
    snapshots: Vec<Snapshot>,
}

fn v(a: [f64; 2]) -> Vec2 {
    Vec2::new(a[0], a[1])
}

struct Outcome {
    max_error: f64,
    constrained: usize,
    with_obstacle_edges: usize,
    checked: usize,
    beyond: usize,
}

fn check(path: &str) -> Outcome {
    let text = std::fs::read_to_string(path).expect("fixture readable");
    let fx: Fixture = serde_json::from_str(&text).expect("fixture parses");
    let p = &fx.params;
    let params = OrcaParams {
        neighbor_dist: p.neighbor_dist,
        max_neighbors: p.max_neighbors,
        time_horizon: p.time_horizon,
        time_horizon_obst: p.time_horizon_obst,
    };
    let mut set = ObstacleSet::default();
    for (k, poly) in fx.obstacles.iter().enumerate() {
        let pts: Vec<Vec2> = poly.iter().copied().map(v).collect();
        set.add_polygon(&pts, Vec2::zeros(), k);
    }
    let mut out = Outcome { max_error: 0.0, constrained: 0, with_obstacle_edges: 0, checked: 0, beyond: 0 };
    let mut failures = Vec::new();
    let mut lines = Vec::new();
    for snap in &fx.snapshots {
        for (i, a) in snap.agents.iter().enumerate() {
            let pos = v(a.position);
            // RVO2's neighbour sets: the `max_neighbors` nearest agents strictly within
            // neighbor_dist, and the visible obstacle edges within the obstacle range.
            let mut near: Vec<(f64, usize)> = Vec::new();
            let mut range_sq = p.neighbor_dist * p.neighbor_dist;
            for (k, b) in snap.agents.iter().enumerate() {
                if k != i {
                    insert_sorted(&mut near, (v(b.position) - pos).norm_squared(), k, p.max_neighbors, &mut range_sq);
                }
            }
            let neighbors: Vec<Neighbor> = near
                .iter()
                .map(|&(_, k)| Neighbor {
                    position: v(snap.agents[k].position),
                    velocity: v(snap.agents[k].velocity),
                    radius: p.radius,
                })
                .collect();
            let reach = p.time_horizon_obst * p.max_speed + p.radius;
            let mut edges = Vec::new();
            for vertex in 0..set.vertices.len() {
                push_obstacle_neighbor(&mut edges, &set, vertex, pos, reach * reach);
            }
            let me = PlanningAgent {
                position: pos,
                velocity: v(a.velocity),
                pref_velocity: v(a.pref_velocity),
                radius: p.radius,
                max_speed: p.max_speed,
            };
            let plan = plan_velocity(&me, &neighbors, &edges, &set, &params, p.time_step, &mut lines);
            let expected = v(a.new_velocity);
            let err = (plan.velocity - expected).norm();
            out.max_error = out.max_error.max(err);
            out.checked += 1;
            if (expected - v(a.pref_velocity)).norm() > 1e-3 {
                out.constrained += 1;
            }
            if !edges.is_empty() {
                out.with_obstacle_edges += 1;
            }
            if err > TOLERANCE {
                out.beyond += 1;
            }
            if err > HARD_TOLERANCE {
                failures.push(format!(
                    "step {} agent {i}: got {:?}, RVO2 {:?} (|Δ| = {err:.3e}, feasible = {})",
                    snap.step,
                    plan.velocity.as_slice(),
                    a.new_velocity,
                    plan.feasible
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} agents differ from RVO2:\n{}",
        failures.len(),
        out.checked,
        failures[..failures.len().min(20)].join("\n")
    );
    let within = 1.0 - out.beyond as f64 / out.checked as f64;
    assert!(within >= MIN_FRACTION_WITHIN, "only {:.2} % of agent-steps within {TOLERANCE:e} of RVO2", within * 100.0);
    out
}

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn circle_matches_rvo2() {
    let o = check(&fixture("orca_circle.json"));
    eprintln!(
        "circle: {} agent-steps, {} constrained, {} beyond 1e-5, max |Δv| = {:.3e}",
        o.checked, o.constrained, o.beyond, o.max_error
    );
    // The comparison means something only if many agents were actually deflected.
    assert!(o.constrained > 1000, "only {} constrained agents", o.constrained);
}

#[test]
fn blocks_matches_rvo2() {
    let o = check(&fixture("orca_blocks.json"));
    eprintln!(
        "blocks: {} agent-steps, {} constrained, {} near obstacle edges, {} beyond 1e-5, max |Δv| = {:.3e}",
        o.checked, o.constrained, o.with_obstacle_edges, o.beyond, o.max_error
    );
    assert!(o.with_obstacle_edges > 300, "only {} agents near obstacles", o.with_obstacle_edges);
}
