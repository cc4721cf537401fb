//! Episode metrics: SPL, PCTSpeed, success, collisions, obstacle travel, length.
//!
//! - **SPL** (Anderson et al. 2018): (1/N) Σ_i S_i · l_i / max(p_i, l_i), with S_i = 1 when
//!   agent i arrived, p_i its travelled distance, and l_i the **straight-line distance from its
//!   start to its goal**. With movable obstacles the best layout clears the straight line, so
//!   the obstacle-free shortest path is the fair reference, and it does not depend on the
//!   layout being evaluated. This choice is fixed for every scenario and controller.
//! - **PCTSpeed**: (1/N) Σ_i (p_i / (T_i · dt)) / v_max,i, the average speed as a fraction of
//!   the maximum, with T_i the step at which agent i arrived (the episode length if it did not).
//! - Collisions: agent–agent and agent–obstacle overlapping pairs summed over steps, and
//!   obstacle moves that were stopped.
//!
//! An episode's metrics are the wire's [`EpisodeSummary`], one type from the simulator to the
//! daemon's `…/episode` messages and the CLI's `--json` lines: [`from_world`] fills every metric,
//! the caller the `seed`, and the daemon the decentralized-only `defaulted`. A new metric is one
//! field of `EpisodeSummary` and its line in [`from_world`]; `simulate` and `compare` average
//! every metric field ([`metric_fields`]) without further edits.

pub use envopt_protocol::EpisodeSummary;

use crate::sim::World;

/// Fields of [`EpisodeSummary`] that are not metrics of the episode: its identity and the
/// decentralized modes' per-obstacle defaulted steps.
pub const NOT_METRICS: [&str; 2] = ["seed", "defaulted"];

/// SPL of one agent: S · l / max(p, l).
pub fn spl_term(success: bool, shortest: f64, travelled: f64) -> f64 {
    if !success {
        return 0.0;
    }
    let denom = travelled.max(shortest);
    if denom <= 0.0 {
        1.0
    } else {
        shortest / denom
    }
}

/// PCTSpeed of one agent.
pub fn pct_speed_term(travelled: f64, steps: u32, time_step: f64, max_speed: f64) -> f64 {
    if steps == 0 || max_speed <= 0.0 {
        return 0.0;
    }
    (travelled / (steps as f64 * time_step)) / max_speed
}

/// Metrics of `world` after `steps` navigation steps (`seed` 0 and no `defaulted` steps: the
/// caller's to fill).
pub fn from_world(world: &World, steps: u32) -> EpisodeSummary {
    let n = world.agents.len().max(1) as f64;
    let dt = world.config.time_step;
    let mut m = EpisodeSummary { steps, ..Default::default() };
    // A count over N, not a sum of 1/N: six of six agents make exactly 1, not 0.999….
    let arrived = world.agents.iter().filter(|a| a.arrived()).count();
    m.success_rate = arrived as f64 / n;
    for a in &world.agents {
        let success = a.arrived();
        let shortest = (a.goal - a.start).norm();
        m.spl += spl_term(success, shortest, a.path_length) / n;
        m.pct_speed += pct_speed_term(a.path_length, a.arrived_at.unwrap_or(steps), dt, a.max_speed) / n;
    }
    m.agent_collisions = world.counters.agent_agent_overlaps;
    m.agent_obstacle_collisions = world.counters.agent_obstacle_overlaps;
    m.obstacle_collisions = world.counters.blocked_moves;
    m.obstacle_travel = sum(world.obstacles.iter().map(|o| o.travel));
    m
}

/// The summary's metrics by field name, every field but [`NOT_METRICS`], in the summary's JSON
/// key order (sorted): what `simulate` and `compare` average. A value that JSON cannot hold
/// (NaN) is NaN here.
pub fn metric_fields(s: &EpisodeSummary) -> Vec<(String, f64)> {
    let serde_json::Value::Object(fields) = serde_json::to_value(s).expect("summaries serialise") else {
        unreachable!("a summary serialises as an object")
    };
    fields
        .into_iter()
        .filter(|(k, _)| !NOT_METRICS.contains(&k.as_str()))
        .map(|(k, v)| (k, v.as_f64().unwrap_or(f64::NAN)))
        .collect()
}

/// A sum that starts from +0.0: `Iterator::sum` of f64 starts from −0.0 (the IEEE identity),
/// so an empty sum (no obstacles) would print as `-0.0`.
fn sum(values: impl Iterator<Item = f64>) -> f64 {
    values.fold(0.0, |a, b| a + b)
}

/// Mean and (population) standard deviation. The mean of equal values is that value exactly
/// (every episode at success 1 gives 1), and neither is ever −0.0.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = sum(values.iter().copied()) / n;
    if values.iter().all(|&v| v == values[0]) {
        // Exactly, not up to the rounding of the sum; `+ 0.0` turns −0.0 into 0.0.
        return (values[0] + 0.0, 0.0);
    }
    let var = sum(values.iter().map(|v| (v - mean) * (v - mean))) / n;
    (mean + 0.0, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spl_by_hand() {
        // Arrived along a path 25 % longer than the straight line.
        assert!((spl_term(true, 4.0, 5.0) - 0.8).abs() < 1e-12);
        // A path "shorter" than the straight line (goal tolerance) counts as 1.
        assert_eq!(spl_term(true, 4.0, 3.96), 1.0);
        assert_eq!(spl_term(false, 4.0, 4.0), 0.0);
    }

    #[test]
    fn pct_speed_by_hand() {
        // 4 m in 50 steps of 1 s at max 0.1 m/s: 0.08 / 0.1 = 0.8.
        assert!((pct_speed_term(4.0, 50, 1.0, 0.1) - 0.8).abs() < 1e-12);
        assert_eq!(pct_speed_term(4.0, 0, 1.0, 0.1), 0.0);
    }

    #[test]
    fn every_metric_field_is_averaged() {
        let s = EpisodeSummary {
            seed: 7,
            success_rate: 0.5,
            spl: 0.25,
            pct_speed: 0.75,
            agent_collisions: 1,
            agent_obstacle_collisions: 2,
            obstacle_collisions: 3,
            obstacle_travel: 4.5,
            steps: 6,
            defaulted: vec![9],
        };
        let fields = metric_fields(&s);
        let expected = [
            ("agent_collisions", 1.0),
            ("agent_obstacle_collisions", 2.0),
            ("obstacle_collisions", 3.0),
            ("obstacle_travel", 4.5),
            ("pct_speed", 0.75),
            ("spl", 0.25),
            ("steps", 6.0),
            ("success_rate", 0.5),
        ];
        let fields: Vec<(&str, f64)> = fields.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        assert_eq!(fields, expected);
        // Every field of the summary is a metric or named as not one.
        let serde_json::Value::Object(all) = serde_json::to_value(&s).unwrap() else { unreachable!() };
        assert_eq!(all.len(), expected.len() + NOT_METRICS.len());
        assert!(NOT_METRICS.iter().all(|k| all.contains_key(*k)));
    }

    #[test]
    fn mean_std_by_hand() {
        let (m, s) = mean_std(&[1.0, 3.0]);
        assert_eq!((m, s), (2.0, 1.0));
        // Ten times 0.1 sums to 0.9999999999999999; the mean of equal values is that value.
        assert_eq!(mean_std(&[0.1; 10]), (0.1, 0.0));
        let (m, s) = mean_std(&[-0.0, -0.0]);
        assert!(m.is_sign_positive() && s.is_sign_positive(), "{m} ± {s}");
    }
}

#[cfg(test)]
mod world_tests {
    use super::*;
    use crate::sim::{Agent, Rect, Vec2, World, WorldConfig};

    /// One agent, nothing in the way: 4 m at 0.1 m per step, slowing only to land on the goal,
    /// arrives after exactly 40 steps along the straight line: SPL 1, PCTSpeed 1.
    #[test]
    fn straight_run_by_hand() {
        let agent = Agent::new(Vec2::new(1.0, 5.0), Vec2::new(5.0, 5.0), 0.2, 0.1, 0.05);
        let config =
            WorldConfig { bounds: Rect::from_corners(Vec2::zeros(), Vec2::new(10.0, 10.0)), ..Default::default() };
        let mut w = World::new(config, vec![agent], vec![]).unwrap();
        while !w.all_arrived() {
            w.step(&[]).unwrap();
            assert!(w.step_index <= 60);
        }
        let m = from_world(&w, w.step_index);
        assert_eq!(w.agents[0].arrived_at, Some(40));
        assert!((w.agents[0].path_length - 4.0).abs() < 1e-9, "{}", w.agents[0].path_length);
        assert!((m.spl - 1.0).abs() < 1e-9 && (m.pct_speed - 1.0).abs() < 1e-9, "{m:?}");
        assert_eq!(m.success_rate, 1.0);
    }

    /// Two agents, one never arrives (its goal is walled off by the bounds it cannot leave):
    /// success 1/2, SPL = (1 + 0) / 2.
    #[test]
    fn partial_success_by_hand() {
        let ok = Agent::new(Vec2::new(1.0, 1.0), Vec2::new(3.0, 1.0), 0.2, 0.1, 0.05);
        let mut stuck = Agent::new(Vec2::new(8.0, 8.0), Vec2::new(8.0, 8.0), 0.2, 0.1, 0.05);
        stuck.goal = Vec2::new(8.0, 20.0); // outside the bounds: unreachable
        let config =
            WorldConfig { bounds: Rect::from_corners(Vec2::zeros(), Vec2::new(10.0, 10.0)), ..Default::default() };
        let mut w = World::new(config, vec![ok, stuck], vec![]).unwrap();
        for _ in 0..100 {
            w.step(&[]).unwrap();
        }
        let m = from_world(&w, 100);
        assert_eq!(m.success_rate, 0.5);
        assert!((m.spl - 0.5).abs() < 1e-9, "{m:?}");
        // Agent 0: 2 m in 20 steps → 1.0; agent 1 pushed against the wall: 1.8 m in 100 steps.
        let expect = (1.0 + (w.agents[1].path_length / 100.0) / 0.1) / 2.0;
        assert!((m.pct_speed - expect).abs() < 1e-12);
        assert!(w.agents[1].position.y <= 10.0 - 0.2 + 1e-9);
    }
}
