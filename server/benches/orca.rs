//! Simulation benchmarks (criterion), plus a machine-readable summary.
//!
//! - `circle/<impl>/<N>`: RVO2's Circle example (neighbour distance 15, 10 neighbours, horizons
//!   10/10, radius 1.5, max speed 2, dt 0.25) at N = 4, 100, 1 000, 10 000, for this crate's
//!   step (1 and 2 threads) and for `dodgy_2d` driven with the *same* uniform-grid neighbour
//!   search. Each iteration runs 10 steps from a ring that has been pre-stepped until the agents
//!   interact.
//! - `scale/<bodies>`: 10 000 agents + 1 000 moving obstacles, and twice that.
//! - `online_episode`: the paper's online scenario (4 agents, 14 obstacles) under random
//!   obstacle actions, whole episodes.
//! - `obstacles/<case>`: the obstacle-heavy cases of `envopt::scenes`: RVO2's Blocks (100
//!   agents, 4 static squares, RVO2's parameters), an online world with 18 moving rectangles
//!   (4 agents) and one with 1 000 (`[online] scale = 100`, 400 agents), the obstacles driven by
//!   `scenes::drive`; reported as agent-steps/s and ns per agent-obstacle pair (a step's time
//!   over agents × obstacles). The RVO2 comparison itself is `rvo2_compare.py` (`make bench`).
//!
//! After criterion's report, the bench prints JSON lines: medians from interleaved A/B samples
//! (envopt, then dodgy_2d, alternately, so machine noise hits both alike) and their ratios.
//! `ENVOPT_BENCH_JSON_ONLY=1` skips the criterion part.

use std::borrow::Cow;
use std::time::Instant;

use criterion::{BatchSize, BenchmarkId, Criterion, Throughput};
use envopt::controllers::ControllerKind;
use envopt::runner::run_episode;
use envopt::scenarios::{AnyScenario, ScenarioConfig, ScenarioKind};
use envopt::scenes::{self, Scene};
use envopt::sim::orca::insert_sorted;
use envopt::sim::spatial::UniformGrid;
use envopt::sim::{Agent, Obstacle, OrcaParams, Rect, Vec2, World, WorldConfig};

const STEPS_PER_ITER: usize = 10;
const RVO2_CIRCLE: OrcaParams = scenes::CIRCLE_ORCA;
const DT: f64 = scenes::RVO2_TIME_STEP;

/// RVO2's Circle (`envopt::scenes::circle`), warmed until neighbours interact.
fn circle(n: usize, threads: usize) -> World {
    let mut scene = scenes::circle(n, threads).unwrap();
    scenes::run(&mut scene.world, 0, scene.warm_steps).unwrap();
    scene.world
}

/// The same agents stepped by dodgy_2d with the same neighbour search.
#[derive(Clone)]
struct DodgySim {
    agents: Vec<dodgy_2d::Agent>,
    goals: Vec<dodgy_2d::Vec2>,
    grid: UniformGrid,
    near: Vec<(f64, usize)>,
}

impl DodgySim {
    fn from_world(w: &World) -> Self {
        let v = |p: Vec2| dodgy_2d::Vec2::new(p.x as f32, p.y as f32);
        Self {
            agents: w
                .agents
                .iter()
                .map(|a| dodgy_2d::Agent {
                    position: v(a.position),
                    velocity: v(a.velocity),
                    radius: a.radius as f32,
                    avoidance_responsibility: 1.0,
                })
                .collect(),
            goals: w.agents.iter().map(|a| v(a.goal)).collect(),
            grid: UniformGrid::default(),
            near: Vec::new(),
        }
    }

    fn step(&mut self) {
        let p = RVO2_CIRCLE;
        let options = dodgy_2d::AvoidanceOptions {
            obstacle_margin: 0.0,
            time_horizon: p.time_horizon as f32,
            obstacle_time_horizon: p.time_horizon_obst as f32,
        };
        self.grid.rebuild_points(
            self.agents.iter().map(|a| Vec2::new(a.position.x as f64, a.position.y as f64)),
            p.neighbor_dist,
        );
        let mut new_velocities = Vec::with_capacity(self.agents.len());
        for (i, a) in self.agents.iter().enumerate() {
            let pos = Vec2::new(a.position.x as f64, a.position.y as f64);
            let mut range_sq = p.neighbor_dist * p.neighbor_dist;
            self.near.clear();
            let (agents, near) = (&self.agents, &mut self.near);
            self.grid.for_each_near(pos, p.neighbor_dist, |k| {
                if k != i {
                    let q = agents[k].position;
                    let d = (Vec2::new(q.x as f64, q.y as f64) - pos).norm_squared();
                    insert_sorted(near, d, k, p.max_neighbors, &mut range_sq);
                }
            });
            let neighbours: Vec<Cow<'_, dodgy_2d::Agent>> =
                self.near.iter().map(|&(_, k)| Cow::Borrowed(&self.agents[k])).collect();
            let to_goal = self.goals[i] - a.position;
            let pref = if to_goal.length_squared() > 1.0 { to_goal.normalize() } else { to_goal };
            new_velocities.push(a.compute_avoiding_velocity(&neighbours, &[], pref, 2.0, DT as f32, &options));
        }
        for (a, v) in self.agents.iter_mut().zip(new_velocities) {
            a.velocity = v;
            a.position += v * DT as f32;
        }
    }
}

/// Scale scene: `agents` agents on a lattice and agents/10 moving obstacles between them.
fn scale(agents: usize, threads: usize) -> (World, Vec<Vec2>) {
    let cols = (agents as f64).sqrt().ceil() as usize;
    let spacing = 4.0;
    let mut list = Vec::with_capacity(agents);
    for i in 0..agents {
        let p = Vec2::new((i % cols) as f64 * spacing + 2.0, (i / cols) as f64 * spacing + 2.0);
        let goal = Vec2::new(
            ((i * 7919) % cols) as f64 * spacing + 2.0,
            (((i * 104_729) / cols) % cols) as f64 * spacing + 2.0,
        );
        list.push(Agent::new(p, goal, 0.5, 1.0, 0.1));
    }
    let side = cols as f64 * spacing + 4.0;
    let obstacles: Vec<Obstacle> = (0..agents / 10)
        .map(|k| {
            // In the lattice's gaps: between agents (k spread over the cells).
            let cell = k * 10 + 5;
            let c = Vec2::new((cell % cols) as f64 * spacing + 4.0, (cell / cols) as f64 * spacing + 4.0);
            Obstacle::new(Rect::new(c, Vec2::new(0.8, 0.4)), 0.5, 0.5)
        })
        .collect();
    let desired =
        (0..obstacles.len()).map(|k| if k % 2 == 0 { Vec2::new(0.3, 0.0) } else { Vec2::new(0.0, -0.3) }).collect();
    let config = WorldConfig {
        time_step: DT,
        bounds: Rect::from_corners(Vec2::zeros(), Vec2::new(side, side)),
        orca: OrcaParams { neighbor_dist: 8.0, max_neighbors: 10, time_horizon: 5.0, time_horizon_obst: 2.0 },
        threads,
        walls: true,
    };
    (World::new(config, list, obstacles).unwrap(), desired)
}

/// The obstacle-heavy cases: (name, scene, steps per timing).
fn obstacle_cases() -> Vec<(&'static str, Scene, usize)> {
    let mut out = vec![
        ("blocks", scenes::blocks(1).unwrap(), 100),
        ("online_18", scenes::online(18, 1, 1, 0).unwrap(), 500),
        ("online_1000", scenes::online(10, 100, 1, 0).unwrap(), 20),
    ];
    for (_, scene, _) in &mut out {
        scenes::run(&mut scene.world, 0, scene.warm_steps).unwrap();
    }
    out
}

fn online_config() -> ScenarioConfig {
    let mut c = ScenarioConfig::default();
    c.online.obstacles = 14;
    c
}

fn criterion_benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("circle");
    g.sample_size(10)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    for n in [4usize, 100, 1_000, 10_000] {
        g.throughput(Throughput::Elements((n * STEPS_PER_ITER) as u64));
        let w = circle(n, 1);
        g.bench_with_input(BenchmarkId::new("envopt", n), &w, |b, w| {
            b.iter_batched(
                || w.clone(),
                |mut w| (0..STEPS_PER_ITER).for_each(|_| drop(w.step(&[]).unwrap())),
                BatchSize::LargeInput,
            )
        });
        if n >= 1_000 {
            let w2 = circle(n, 2);
            g.bench_with_input(BenchmarkId::new("envopt_2threads", n), &w2, |b, w| {
                b.iter_batched(
                    || w.clone(),
                    |mut w| (0..STEPS_PER_ITER).for_each(|_| drop(w.step(&[]).unwrap())),
                    BatchSize::LargeInput,
                )
            });
        }
        let d = DodgySim::from_world(&w);
        g.bench_with_input(BenchmarkId::new("dodgy_2d", n), &d, |b, d| {
            b.iter_batched(|| d.clone(), |mut d| (0..STEPS_PER_ITER).for_each(|_| d.step()), BatchSize::LargeInput)
        });
    }
    g.finish();

    let mut g = c.benchmark_group("scale");
    g.sample_size(10)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(3));
    for agents in [10_000usize, 20_000] {
        let (w, desired) = scale(agents, 1);
        g.throughput(Throughput::Elements((agents + agents / 10) as u64));
        g.bench_with_input(BenchmarkId::new("step", agents + agents / 10), &(w, desired), |b, (w, d)| {
            b.iter_batched(|| w.clone(), |mut w| drop(w.step(d).unwrap()), BatchSize::LargeInput)
        });
    }
    g.finish();

    let mut g = c.benchmark_group("obstacles");
    g.sample_size(10);
    for (name, scene, steps) in obstacle_cases() {
        g.throughput(Throughput::Elements((scene.world.agents.len() * steps) as u64));
        g.bench_with_input(BenchmarkId::new("envopt", name), &scene, |b, scene| {
            b.iter_batched(
                || scene.world.clone(),
                |mut w| scenes::run(&mut w, scene.warm_steps, steps).unwrap(),
                BatchSize::LargeInput,
            )
        });
    }
    g.finish();

    let mut g = c.benchmark_group("online_episode");
    g.sample_size(10);
    let config = online_config();
    g.bench_function("random_14_obstacles", |b| {
        let mut s = AnyScenario::new(ScenarioKind::OnlineContinuous, &config).unwrap();
        let mut ctrl = ControllerKind::Random.build();
        let mut seed = 0;
        b.iter(|| {
            seed += 1;
            run_episode(&mut s, ctrl.as_mut(), 0, seed, None).unwrap()
        })
    });
    g.finish();
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Seconds for one run of `f` on a fresh copy of `state`.
fn time_once<T: Clone>(state: &T, f: &impl Fn(&mut T)) -> f64 {
    let mut s = state.clone();
    let t = Instant::now();
    f(&mut s);
    t.elapsed().as_secs_f64()
}

fn samples_for(n: usize) -> usize {
    if n >= 10_000 {
        9
    } else {
        21
    }
}

fn json_summary() {
    let step_world = |w: &mut World| (0..STEPS_PER_ITER).for_each(|_| drop(w.step(&[]).unwrap()));
    let step_dodgy = |d: &mut DodgySim| (0..STEPS_PER_ITER).for_each(|_| d.step());
    for n in [4usize, 100, 1_000, 10_000] {
        let w1 = circle(n, 1);
        let w2 = circle(n, 2);
        let d = DodgySim::from_world(&w1);
        // Repeat tiny problems so that each sample lasts long enough to time.
        let reps = (20_000 / n).max(1);
        let (mut a, mut b, mut c2) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..samples_for(n) {
            a.push((0..reps).map(|_| time_once(&w1, &step_world)).sum::<f64>());
            b.push((0..reps).map(|_| time_once(&d, &step_dodgy)).sum::<f64>());
            c2.push((0..reps).map(|_| time_once(&w2, &step_world)).sum::<f64>());
        }
        let work = (n * STEPS_PER_ITER * reps) as f64;
        let (envopt, dodgy, two) = (work / median(a), work / median(b), work / median(c2));
        println!(
            "{{\"bench\":\"circle\",\"agents\":{n},\"envopt_agent_steps_per_s\":{envopt:.0},\"envopt_2threads_agent_steps_per_s\":{two:.0},\"dodgy_2d_agent_steps_per_s\":{dodgy:.0},\"ratio_vs_dodgy_2d\":{:.3},\"ratio_2threads_vs_dodgy_2d\":{:.3}}}",
            envopt / dodgy,
            two / dodgy
        );
    }
    let mut per_step = Vec::new();
    for agents in [10_000usize, 20_000] {
        let (w, desired) = scale(agents, 1);
        let (w2, _) = scale(agents, 2);
        let step = |w: &mut World| (0..STEPS_PER_ITER).for_each(|_| drop(w.step(&desired).unwrap()));
        let (mut one, mut two) = (Vec::new(), Vec::new());
        for _ in 0..7 {
            one.push(time_once(&w, &step) / STEPS_PER_ITER as f64);
            two.push(time_once(&w2, &step) / STEPS_PER_ITER as f64);
        }
        let (t, t2) = (median(one), median(two));
        per_step.push(t);
        println!(
            "{{\"bench\":\"scale\",\"agents\":{agents},\"obstacles\":{},\"seconds_per_step\":{t:.6},\"seconds_per_step_2threads\":{t2:.6},\"speedup_2threads\":{:.3}}}",
            agents / 10,
            t / t2
        );
    }
    println!("{{\"bench\":\"scale_doubling\",\"time_ratio_2x_bodies\":{:.3}}}", per_step[1] / per_step[0]);
    for (name, scene, steps) in obstacle_cases() {
        let run = |w: &mut World| scenes::run(w, scene.warm_steps, steps).unwrap();
        let samples: Vec<f64> = (0..15).map(|_| time_once(&scene.world, &run) / steps as f64).collect();
        let t = median(samples);
        let (agents, obstacles) = (scene.world.agents.len(), scene.world.obstacles.len());
        println!(
            "{{\"bench\":\"obstacles\",\"case\":\"{name}\",\"agents\":{agents},\"obstacles\":{obstacles},\"seconds_per_step\":{t:.9},\"agent_steps_per_s\":{:.0},\"ns_per_agent_obstacle_pair\":{:.2}}}",
            agents as f64 / t,
            t * 1e9 / (agents * obstacles) as f64
        );
    }
    let config = online_config();
    let mut s = AnyScenario::new(ScenarioKind::OnlineContinuous, &config).unwrap();
    let mut ctrl = ControllerKind::Random.build();
    let mut rates = Vec::new();
    for seed in 0..15 {
        let t = Instant::now();
        let m = run_episode(&mut s, ctrl.as_mut(), 0, seed, None).unwrap();
        rates.push(m.steps as f64 / t.elapsed().as_secs_f64());
    }
    println!("{{\"bench\":\"online_episode\",\"agents\":4,\"obstacles\":14,\"controller\":\"random\",\"steps_per_s\":{:.0}}}", median(rates));
}

fn main() {
    if std::env::var_os("ENVOPT_BENCH_JSON_ONLY").is_none() {
        let mut c = Criterion::default().configure_from_args();
        criterion_benches(&mut c);
        c.final_summary();
    }
    json_summary();
}
