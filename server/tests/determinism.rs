//! Same config, seed and actions give a bit-identical trajectory: twice in one process, with
//! one or two planner threads, and across two processes (the `envopt` binary).

use std::process::Command;

use envopt::controllers::ControllerKind;
use envopt::runner::{run_episode, JsonlRecorder};
use envopt::scenarios::{AnyScenario, ScenarioConfig, ScenarioKind};
use envopt::sim::{Agent, Obstacle, Rect, Vec2, World, WorldConfig};

/// Runs one episode and returns the hash of the final state and the hash after every step.
fn episode_hashes(kind: ScenarioKind, controller: ControllerKind, seed: u64, threads: usize) -> Vec<u64> {
    let mut config = ScenarioConfig::default();
    config.online.threads = threads;
    config.offline.threads = threads;
    let mut scenario = AnyScenario::new(kind, &config).unwrap();
    let mut ctrl = controller.build();
    scenario.as_dyn_mut().reset(seed).unwrap();
    ctrl.reset(&scenario, seed);
    let mut hashes = vec![scenario.as_dyn().world().state_hash()];
    while !scenario.as_dyn().done() {
        let action = match &scenario {
            AnyScenario::Offline(o) if o.phase() == envopt::scenarios::offline_grid::Phase::Navigate => {
                envopt::scenarios::Action::Wait
            }
            _ => ctrl.act(&scenario),
        };
        scenario.as_dyn_mut().step(&action).unwrap();
        hashes.push(scenario.as_dyn().world().state_hash());
    }
    hashes
}

#[test]
fn same_seed_same_trajectory_in_process() {
    for kind in [ScenarioKind::OnlineContinuous, ScenarioKind::OfflineGrid] {
        for controller in ControllerKind::ALL {
            let a = episode_hashes(kind, controller, 11, 1);
            let b = episode_hashes(kind, controller, 11, 1);
            assert!(a.len() > 10, "{kind:?}/{controller:?} ran only {} steps", a.len());
            assert_eq!(a, b, "{kind:?}/{controller:?} diverged");
        }
    }
}

#[test]
fn different_seeds_differ() {
    let a = episode_hashes(ScenarioKind::OnlineContinuous, ControllerKind::Random, 1, 1);
    let b = episode_hashes(ScenarioKind::OnlineContinuous, ControllerKind::Random, 2, 1);
    assert_ne!(a, b);
}

/// A crowd big enough for the planner to use two threads (at least 2 × 256 agents).
fn crowd(threads: usize) -> World {
    let mut agents = Vec::new();
    let n = 4200;
    for i in 0..n {
        let a = i as f64 / n as f64 * std::f64::consts::TAU;
        let ring = 80.0 + (i % 3) as f64 * 5.0;
        let p = Vec2::new(100.0 + ring * a.cos(), 100.0 + ring * a.sin());
        agents.push(Agent::new(p, Vec2::new(200.0, 200.0) - p, 0.1, 1.0, 0.1));
    }
    let obstacles = (0..40)
        .map(|k| {
            let mut o = Obstacle::new(
                Rect::new(Vec2::new(60.0 + (k % 8) as f64 * 10.0, 60.0 + (k / 8) as f64 * 16.0), Vec2::new(1.0, 0.5)),
                0.5,
                0.5,
            );
            o.velocity = Vec2::new(0.1, 0.0);
            o
        })
        .collect();
    let config = WorldConfig {
        time_step: 0.25,
        bounds: Rect::from_corners(Vec2::zeros(), Vec2::new(200.0, 200.0)),
        threads,
        ..Default::default()
    };
    World::new(config, agents, obstacles).unwrap()
}

#[test]
fn thread_count_does_not_change_the_trajectory() {
    let mut one = crowd(1);
    let mut two = crowd(2);
    let actions: Vec<Vec2> =
        (0..one.obstacles.len()).map(|k| Vec2::new(if k % 2 == 0 { 0.4 } else { -0.4 }, 0.2)).collect();
    for _ in 0..60 {
        one.step(&actions).unwrap();
        two.step(&actions).unwrap();
        assert_eq!(one.state_hash(), two.state_hash(), "diverged at step {}", one.step_index);
    }
    // The crowd actually interacted: agents were deflected and obstacles moved.
    assert!(one.agents.iter().any(|a| a.path_length > 1.0));
    assert!(one.obstacles.iter().all(|o| o.travel > 0.0 || o.blocked_moves > 0));
}

fn trajectory_in_process(kind: ScenarioKind, controller: ControllerKind, seed: u64, episodes: u32) -> Vec<u8> {
    let config = ScenarioConfig::default();
    let mut scenario = AnyScenario::new(kind, &config).unwrap();
    let mut ctrl = controller.build();
    let mut buf = Vec::new();
    {
        let mut rec = JsonlRecorder::new(&mut buf);
        for e in 0..episodes {
            run_episode(&mut scenario, ctrl.as_mut(), e, seed + e as u64, Some(&mut rec)).unwrap();
        }
    }
    buf
}

#[test]
fn two_processes_write_identical_trajectories() {
    let dir = std::env::temp_dir().join(format!("envopt-determinism-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (kind, controller) in [("online_continuous", "random"), ("offline_grid", "heuristic")] {
        let mut files = Vec::new();
        for run in 0..2 {
            let path = dir.join(format!("{kind}-{run}.jsonl"));
            let out = Command::new(env!("CARGO_BIN_EXE_envopt"))
                .args([
                    "simulate",
                    "--scenario",
                    kind,
                    "--controller",
                    controller,
                    "--seed",
                    "5",
                    "--episodes",
                    "2",
                    "--trajectory",
                ])
                .arg(&path)
                .output()
                .expect("run envopt");
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            files.push(std::fs::read(&path).unwrap());
        }
        assert!(files[0].len() > 10_000, "trajectory suspiciously short");
        assert_eq!(files[0], files[1], "{kind}: two processes differ");
        // And the binary agrees with the library run here (floats printed exactly).
        let k = kind.parse().unwrap();
        let c = controller.parse().unwrap();
        assert_eq!(files[0], trajectory_in_process(k, c, 5, 2), "{kind}: process and library differ");
    }
    std::fs::remove_dir_all(&dir).ok();
}
