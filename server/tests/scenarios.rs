//! Checks every scenario passes (as VMAS does for its scenario files), and the scenario-specific
//! behaviour: rewards, observations, invalid actions, and that the baselines help.

use envopt::controllers::ControllerKind;
use envopt::metrics::mean_std;
use envopt::runner::run_episode;
use envopt::scenarios::offline_grid::Phase;
use envopt::scenarios::{Action, AnyScenario, GridMove, Scenario, ScenarioConfig, ScenarioKind};
use envopt::sim::{SimError, Vec2};

const ALL: [ScenarioKind; 2] = [ScenarioKind::OfflineGrid, ScenarioKind::OnlineContinuous];

fn scenario(kind: ScenarioKind, config: &ScenarioConfig) -> AnyScenario {
    AnyScenario::new(kind, config).unwrap()
}

fn idle_action(s: &AnyScenario) -> Action {
    match s {
        AnyScenario::Offline(o) if o.phase() == Phase::Navigate => Action::Wait,
        AnyScenario::Offline(_) => Action::Move(GridMove::Stay),
        AnyScenario::Online(o) => Action::Velocities(vec![Vec2::zeros(); o.num_obstacles()]),
    }
}

#[test]
fn every_scenario_runs_to_an_end_with_sane_metrics() {
    for kind in ALL {
        let config = ScenarioConfig::default();
        let mut s = scenario(kind, &config);
        for seed in 0..5 {
            s.as_dyn_mut().reset(seed).unwrap();
            let m = s.as_dyn().num_obstacles();
            assert_eq!(m, 10, "{kind:?}: paper default is 10 obstacles");
            assert_eq!(s.as_dyn().world().agents.len(), 4);
            let mut steps = 0;
            let mut last = Default::default();
            while !s.as_dyn().done() {
                let a = idle_action(&s);
                last = s.as_dyn_mut().step(&a).unwrap();
                assert_eq!(last.rewards.len(), m);
                assert!(last.rewards.iter().all(|r| r.is_finite()));
                steps += 1;
                assert!(steps <= 600, "{kind:?} did not end");
            }
            assert!(last.terminated ^ last.truncated);
            let a = idle_action(&s);
            assert_eq!(s.as_dyn_mut().step(&a), Err(SimError::EpisodeOver));
            let metrics = s.as_dyn().metrics();
            for v in [metrics.spl, metrics.pct_speed, metrics.success_rate] {
                assert!((0.0..=1.0 + 1e-9).contains(&v), "{kind:?}: {metrics:?}");
            }
            assert!(metrics.steps <= 500);
            assert_eq!(metrics.agent_obstacle_collisions, 0);
        }
    }
}

#[test]
fn invalid_actions_leave_the_state_untouched() {
    let config = ScenarioConfig::default();
    let mut online = scenario(ScenarioKind::OnlineContinuous, &config);
    online.as_dyn_mut().reset(3).unwrap();
    let before = online.as_dyn().world().state_hash();
    let m = online.as_dyn().num_obstacles();
    let mut nan = vec![Vec2::zeros(); m];
    nan[4] = Vec2::new(f64::NAN, 0.0);
    assert_eq!(
        online.as_dyn_mut().step(&Action::Velocities(nan)),
        Err(SimError::InvalidAction { obstacle: 4, reason: "velocity is not finite".into() })
    );
    let mut inf = vec![Vec2::zeros(); m];
    inf[0] = Vec2::new(0.0, f64::INFINITY);
    assert!(matches!(
        online.as_dyn_mut().step(&Action::Velocities(inf)),
        Err(SimError::InvalidAction { obstacle: 0, .. })
    ));
    assert_eq!(
        online.as_dyn_mut().step(&Action::Velocities(vec![Vec2::zeros(); m - 1])),
        Err(SimError::ActionCount { expected: m, got: m - 1 })
    );
    assert!(online.as_dyn_mut().step(&Action::Move(GridMove::Up)).is_err());
    assert_eq!(online.as_dyn().world().state_hash(), before);
    assert_eq!(online.as_dyn().world().step_index, 0);

    let mut offline = scenario(ScenarioKind::OfflineGrid, &config);
    offline.as_dyn_mut().reset(3).unwrap();
    let before = offline.as_dyn().world().state_hash();
    assert!(offline.as_dyn_mut().step(&Action::Velocities(vec![Vec2::zeros(); 10])).is_err());
    assert!(offline.as_dyn_mut().step(&Action::Wait).is_err());
    assert!(offline.as_dyn_mut().step(&Action::Layout(vec![(0, 0); 10])).is_err());
    assert_eq!(offline.as_dyn().world().state_hash(), before);
}

#[test]
fn online_team_reward_rewards_progress_towards_the_goal() {
    let mut config = ScenarioConfig::default();
    config.online.obstacles = 1;
    let mut s = scenario(ScenarioKind::OnlineContinuous, &config);
    s.as_dyn_mut().reset(0).unwrap();
    // First step: agents accelerate straight at their goals (nothing in the way near the start).
    let t = s.as_dyn_mut().step(&Action::Velocities(vec![Vec2::zeros()])).unwrap();
    assert!(t.rewards[0] > 0.5, "reward {} for moving towards the goals", t.rewards[0]);
    assert!(t.rewards[0] <= 1.0 + 1e-9);
}

#[test]
fn energy_saving_penalises_obstacle_speed() {
    let mut plain = ScenarioConfig::default();
    plain.online.obstacles = 2;
    let mut saving = plain.clone();
    saving.rewards.energy_saving = true;
    let go = Action::Velocities(vec![Vec2::new(0.1, 0.0), Vec2::zeros()]);
    let mut a = scenario(ScenarioKind::OnlineContinuous, &plain);
    let mut b = scenario(ScenarioKind::OnlineContinuous, &saving);
    a.as_dyn_mut().reset(1).unwrap();
    b.as_dyn_mut().reset(1).unwrap();
    let ra = a.as_dyn_mut().step(&go).unwrap().rewards;
    let rb = b.as_dyn_mut().step(&go).unwrap().rewards;
    // The moving obstacle pays β · speed_penalty · |u|/u_max = 0.5 · 1 · 1; the idle one nothing.
    assert!((ra[0] - rb[0] - 0.5).abs() < 1e-9, "{ra:?} vs {rb:?}");
    assert!((ra[1] - rb[1]).abs() < 1e-12);
}

#[test]
fn time_penalty_charges_every_agent_not_arrived() {
    let mut plain = ScenarioConfig::default();
    plain.online.obstacles = 2;
    let mut timed = plain.clone();
    timed.rewards.time_penalty = 0.25;
    let stay = Action::Velocities(vec![Vec2::zeros(); 2]);
    let mut a = scenario(ScenarioKind::OnlineContinuous, &plain);
    let mut b = scenario(ScenarioKind::OnlineContinuous, &timed);
    a.as_dyn_mut().reset(1).unwrap();
    b.as_dyn_mut().reset(1).unwrap();
    let mut steps = 0;
    loop {
        let ta = a.as_dyn_mut().step(&stay).unwrap();
        let tb = b.as_dyn_mut().step(&stay).unwrap();
        let AnyScenario::Online(online) = &a else { unreachable!() };
        // The agents that had not arrived before this step: the ones that just arrived still
        // pay for it.
        let waiting = online
            .world()
            .agents
            .iter()
            .filter(|x| x.arrived_at.is_none_or(|t| t == online.world().step_index))
            .count();
        let n = online.world().agents.len() as f64;
        for j in 0..2 {
            let expect = 0.25 * waiting as f64 / n;
            assert!(
                (ta.rewards[j] - tb.rewards[j] - expect).abs() < 1e-9,
                "step {steps}: {:?} vs {:?}, {waiting} waiting",
                ta.rewards,
                tb.rewards
            );
        }
        steps += 1;
        if ta.terminated || ta.truncated || steps == 400 {
            break;
        }
    }
    assert!(steps > 10);
    let mut bad = ScenarioConfig::default();
    bad.rewards.time_penalty = -1.0;
    let err = AnyScenario::new(ScenarioKind::OnlineContinuous, &bad).err().expect("a negative time penalty is refused");
    assert!(err.to_string().contains("rewards.time_penalty"), "{err}");
}

#[test]
fn local_observations_are_local_and_padded() {
    let config = ScenarioConfig::default();
    let mut s = scenario(ScenarioKind::OnlineContinuous, &config);
    s.as_dyn_mut().reset(7).unwrap();
    let AnyScenario::Online(online) = &s else { unreachable!() };
    let layout = online.config.observation_layout();
    let radius = online.config.communication_radius;
    let world = online.world();
    let mut seen_any = 0;
    for j in 0..world.obstacles.len() {
        let obs = online.observe(j);
        let c = world.obstacles[j].rect.center;
        // Exactly the bodies within the radius (up to the list sizes), nearest first.
        let expect: Vec<usize> = (0..world.obstacles.len())
            .filter(|&k| k != j && (world.obstacles[k].rect.center - c).norm() <= radius)
            .collect();
        assert_eq!(obs.obstacle_ids.len(), expect.len().min(layout.max_obstacles));
        assert!(obs.obstacle_ids.iter().all(|k| expect.contains(k)));
        assert!(obs.agent_ids.iter().all(|&i| (world.agents[i].position - c).norm() <= radius));
        seen_any += obs.obstacle_ids.len();
        let mut flat = Vec::new();
        obs.to_flat(layout, &mut flat);
        assert_eq!(flat.len(), layout.flat_len());
        let obstacle_mask = &flat[flat.len() - layout.max_obstacles..];
        assert_eq!(obstacle_mask.iter().filter(|&&v| v == 1.0).count(), obs.obstacle_ids.len());
    }
    assert!(seen_any > 0, "no obstacle saw a neighbour: the test exercised nothing");
}

/// Mean SPL of a controller over seeded episodes.
fn mean_spl(kind: ScenarioKind, controller: ControllerKind, obstacles: usize, seeds: std::ops::Range<u64>) -> f64 {
    let mut config = ScenarioConfig::default();
    config.online.obstacles = obstacles;
    config.offline.obstacles = obstacles;
    let mut s = scenario(kind, &config);
    let mut c = controller.build();
    let spl: Vec<f64> = seeds.map(|seed| run_episode(&mut s, c.as_mut(), 0, seed, None).unwrap().spl).collect();
    mean_std(&spl).0
}

#[test]
fn baselines_raise_spl_on_crowded_layouts() {
    for (kind, obstacles) in [(ScenarioKind::OnlineContinuous, 16), (ScenarioKind::OfflineGrid, 16)] {
        let none = mean_spl(kind, ControllerKind::None, obstacles, 200..220);
        let heuristic = mean_spl(kind, ControllerKind::Heuristic, obstacles, 200..220);
        let constructive = mean_spl(kind, ControllerKind::Constructive, obstacles, 200..220);
        eprintln!("{kind:?} with {obstacles} obstacles: SPL none {none:.3}, heuristic {heuristic:.3}, constructive {constructive:.3}");
        assert!(heuristic > none + 0.05, "{kind:?}: heuristic {heuristic:.3} vs none {none:.3}");
        assert!(constructive > none + 0.05, "{kind:?}: constructive {constructive:.3} vs none {none:.3}");
    }
}

/// Straight guidance (`offline.guidance = "straight"`) is the setting in which the unmodified
/// layout really deadlocks: with A* guidance `none` succeeds almost always, with straight
/// guidance agents stay stuck behind obstacles until the episode ends; the heuristic's redesign
/// recovers part of it.
#[test]
fn straight_guidance_deadlocks_the_unmodified_layout() {
    use envopt::scenarios::offline_grid::Guidance;
    let success = |guidance: Guidance, controller: ControllerKind| {
        let mut config = ScenarioConfig::default();
        config.offline.guidance = guidance;
        let mut s = scenario(ScenarioKind::OfflineGrid, &config);
        let mut c = controller.build();
        let rates: Vec<f64> =
            (300..340).map(|seed| run_episode(&mut s, c.as_mut(), 0, seed, None).unwrap().success_rate).collect();
        mean_std(&rates).0
    };
    let astar = success(Guidance::Astar, ControllerKind::None);
    let straight = success(Guidance::Straight, ControllerKind::None);
    let heuristic = success(Guidance::Straight, ControllerKind::Heuristic);
    eprintln!("none: success {astar:.3} with A*, {straight:.3} straight; heuristic straight {heuristic:.3}");
    // Measured on these 40 seeds: 0.875, 0.781 and 0.925.
    assert!(astar > 0.85, "A* guidance: none succeeds {astar:.3}");
    assert!(straight < astar - 0.05, "straight guidance: none {straight:.3} against {astar:.3} with A*");
    assert!(heuristic > straight + 0.05, "straight guidance: the heuristic {heuristic:.3} against none {straight:.3}");
}

#[test]
fn offline_design_moves_respect_the_grid() {
    let mut config = ScenarioConfig::default();
    // Obstacle 0 in the corner, obstacle 1 next to it, a start cell above obstacle 0.
    config.offline.obstacles = 2;
    config.offline.agents = 1;
    config.offline.obstacle_cells = Some(vec![[0, 0], [1, 0]]);
    config.offline.starts = Some(vec![[0, 1]]);
    config.offline.goals = Some(vec![[7, 7]]);
    config.offline.rounds = 3;
    let mut s = scenario(ScenarioKind::OfflineGrid, &config);
    s.as_dyn_mut().reset(0).unwrap();
    let AnyScenario::Offline(o) = &mut s else { unreachable!() };
    // Turns alternate 0, 1, 0, 1: each refused move is made by the obstacle it concerns, on its
    // own turn, and must be stopped and penalised by itself; the last one is free and is made.
    let turns = [
        (0, GridMove::Left, "off the grid", None),
        (1, GridMove::Left, "into obstacle 0", None),
        (0, GridMove::Up, "into the start cell", None),
        (1, GridMove::Up, "into a free cell", Some((1, 1))),
    ];
    let mut stopped = 0;
    for (j, mv, what, lands) in turns {
        assert_eq!(o.current_obstacle(), Some(j), "{what}: not obstacle {j}'s turn");
        let before = o.obstacle_cells().to_vec();
        assert_eq!(o.move_allowed(j, mv), lands.is_some(), "{what}");
        let t = o.step(&Action::Move(mv)).unwrap();
        let other = 1 - j;
        assert_eq!(t.rewards[other], 0.0, "{what}: obstacle {other} was rewarded for obstacle {j}'s move");
        match lands {
            None => {
                stopped += 1;
                assert!(t.rewards[j] < 0.0, "{what}: {mv:?} by obstacle {j} was not penalised");
                assert_eq!(o.obstacle_cells(), &before[..], "{what}: {mv:?} by obstacle {j} was not stopped");
            }
            Some(cell) => {
                assert_eq!(t.rewards[j], 0.0, "{what}: an allowed move was penalised");
                assert_eq!(o.obstacle_cells()[j], cell, "{what}: {mv:?} by obstacle {j} was not made");
                assert_eq!(o.obstacle_cells()[other], before[other]);
            }
        }
        assert_eq!(o.metrics().obstacle_collisions, stopped, "{what}: stopped moves counted");
    }
    assert_eq!(o.world().obstacles.iter().map(|b| b.blocked_moves).collect::<Vec<_>>(), vec![2, 1]);
    // The grid observation marks obstacles, starts, goals and whose turn it is (obstacle 0's).
    let g = o.grid_observation();
    assert_eq!(g.len(), (4 + 2) * 64, "4 planes and a start and a goal plane for the one agent");
    assert_eq!(g[..64].iter().sum::<f32>(), 2.0);
    assert_eq!((g[0], g[8 + 1]), (1.0, 1.0)); // obstacles at (0, 0) and (1, 1)
    assert_eq!(g[64 + 8], 1.0); // start (0, 1)
    assert_eq!(g[128 + 63], 1.0); // goal (7, 7)
    assert_eq!(g[192..256].iter().sum::<f32>(), 1.0);
    assert_eq!(g[192], 1.0);
    assert_eq!((g[256 + 8], g[256..320].iter().sum::<f32>()), (1.0, 1.0)); // agent 0's start
    assert_eq!((g[320 + 63], g[320..].iter().sum::<f32>()), (1.0, 1.0)); // agent 0's goal
}

/// Plane 4 + 2i holds agent i's start alone and plane 5 + 2i its goal alone, so the designer
/// knows which start goes with which goal; planes 1 and 2 are their sums.
#[test]
fn offline_observation_pairs_each_start_with_its_goal() {
    let config = ScenarioConfig::default();
    let mut s = scenario(ScenarioKind::OfflineGrid, &config);
    for seed in 0..5 {
        s.as_dyn_mut().reset(seed).unwrap();
        let AnyScenario::Offline(o) = &s else { unreachable!() };
        let (w, h) = (o.config.width, o.config.height);
        let n = o.config.agents;
        assert_eq!(o.config.planes(), 4 + 2 * n);
        let g = o.grid_observation();
        assert_eq!(g.len(), o.config.planes() * w * h);
        let plane = |k: usize| &g[k * w * h..(k + 1) * w * h];
        let at = |c: (usize, usize)| c.1 * w + c.0;
        for i in 0..n {
            let (start, goal) = (o.starts()[i], o.goals()[i]);
            assert_eq!(plane(4 + 2 * i).iter().sum::<f32>(), 1.0, "seed {seed}: agent {i}'s start plane");
            assert_eq!(plane(4 + 2 * i)[at(start)], 1.0, "seed {seed}: agent {i}'s start");
            assert_eq!(plane(5 + 2 * i).iter().sum::<f32>(), 1.0, "seed {seed}: agent {i}'s goal plane");
            assert_eq!(plane(5 + 2 * i)[at(goal)], 1.0, "seed {seed}: agent {i}'s goal");
        }
        for cell in 0..w * h {
            let starts: f32 = (0..n).map(|i| plane(4 + 2 * i)[cell]).sum();
            let goals: f32 = (0..n).map(|i| plane(5 + 2 * i)[cell]).sum();
            assert_eq!((plane(1)[cell], plane(2)[cell]), (starts, goals), "seed {seed}, cell {cell}");
        }
    }
}

/// The spec's grid is the scenario's: its planes × height × width are the observation, and
/// the turn order names the obstacle each design turn moves (the one marked in plane 3).
#[test]
fn offline_spec_grid_and_turn_order_match_the_scenario() {
    use envopt::service::world_entry::WorldEntry;
    let mut config = ScenarioConfig::default();
    config.offline.width = 7;
    config.offline.height = 5;
    config.offline.obstacles = 3;
    config.offline.rounds = 2;
    let mut e = WorldEntry::new("g", ScenarioKind::OfflineGrid, &config, envopt_protocol::Mode::Centralized).unwrap();
    let g = e.spec.grid.clone().expect("offline specs carry the grid");
    assert_eq!((g.width, g.height, g.planes, g.rounds, g.turns), (7, 5, 4 + 2 * 4, 2, 6));
    assert_eq!(g.planes * g.height * g.width, e.spec.observation.width);
    let mut obs = e.reset(3).unwrap();
    for turn in 0..g.turns as usize {
        let AnyScenario::Offline(s) = &e.scenario else { unreachable!() };
        let mover = g.turn_order[turn % g.turn_order.len()] as usize;
        assert_eq!(s.current_obstacle(), Some(mover), "turn {turn}");
        let (w, h) = (g.width as usize, g.height as usize);
        let (x, y) = s.obstacle_cells()[mover];
        assert_eq!(obs[3 * w * h + y * w + x], 1.0, "turn {turn}: plane 3 marks the mover");
        let step = e.apply(&e.parse_actions(&[0.0]).unwrap()).unwrap();
        obs = step.observations;
    }
}

/// The design shaping reward pays a move the change in its obstacle's corridor contacts, so
/// that over the design phase it sums to `shaping × (Φ(final) − Φ(initial))`; none without it.
#[test]
fn offline_shaping_pays_the_change_in_corridor_contacts() {
    let mut config = ScenarioConfig::default();
    // Agent 0 crosses row 3 left to right, agent 1 climbs column 3; obstacle 0 sits on both
    // lines, obstacle 1 on neither, one cell above row 3.
    config.offline.agents = 2;
    config.offline.obstacles = 2;
    config.offline.starts = Some(vec![[0, 3], [3, 0]]);
    config.offline.goals = Some(vec![[7, 3], [3, 7]]);
    config.offline.obstacle_cells = Some(vec![[3, 3], [5, 4]]);
    config.offline.rounds = 3;
    let moves = [
        (GridMove::Up, 0.5, "obstacle 0 leaves row 3, stays in column 3"),
        (GridMove::Down, -0.5, "obstacle 1 steps into row 3"),
        (GridMove::Right, 0.5, "obstacle 0 leaves column 3"),
        (GridMove::Stay, 0.0, "obstacle 1 stays"),
        (GridMove::Right, 0.0, "obstacle 0 moves between two free cells"),
    ];
    for shaping in [0.0, 0.5] {
        config.offline.shaping = shaping;
        let mut s = scenario(ScenarioKind::OfflineGrid, &config);
        s.as_dyn_mut().reset(0).unwrap();
        let AnyScenario::Offline(o) = &mut s else { unreachable!() };
        assert_eq!((o.corridor_contacts((3, 3)), o.corridor_contacts((5, 4))), (2, 0));
        let mut total = 0.0;
        for (k, &(mv, paid, what)) in moves.iter().enumerate() {
            let j = k % 2;
            let t = o.step(&Action::Move(mv)).unwrap();
            assert_eq!(t.rewards[j], shaping / 0.5 * paid, "shaping {shaping}: {what}");
            assert_eq!(t.rewards[1 - j], 0.0, "shaping {shaping}: the other obstacle was paid for {what}");
            total += t.rewards[j];
        }
        assert_eq!(o.obstacle_cells(), &[(5, 4), (5, 3)]);
        // Φ(initial) = −2, Φ(final) = −1 (obstacle 1 in row 3).
        assert_eq!(total, shaping * 1.0);
        // A stopped move pays the stop penalty alone, not the contacts it would have shed:
        // obstacle 1 cannot leave row 3 upwards into obstacle 0.
        let t = o.step(&Action::Move(GridMove::Up)).unwrap();
        assert_eq!(t.rewards[1], -o.rewards.beta * o.rewards.collision_penalty, "shaping {shaping}: a stopped move");
        assert_eq!(o.obstacle_cells()[1], (5, 3));
    }
    // The corridor plane shows the same contacts, cell by cell, as the last plane; agent 1 now
    // climbs column 5, so that rows and columns cannot be swapped unnoticed.
    config.offline.shaping = 0.0;
    config.offline.corridor_plane = true;
    config.offline.starts = Some(vec![[0, 3], [5, 0]]);
    config.offline.goals = Some(vec![[7, 3], [5, 7]]);
    config.offline.obstacle_cells = Some(vec![[1, 1], [2, 6]]);
    let mut s = scenario(ScenarioKind::OfflineGrid, &config);
    s.as_dyn_mut().reset(0).unwrap();
    let AnyScenario::Offline(o) = &s else { unreachable!() };
    assert_eq!(o.config.planes(), 4 + 2 * 2 + 1);
    let g = o.grid_observation();
    assert_eq!(g.len(), o.config.planes() * 64);
    let plane = &g[8 * 64..];
    for y in 0..8 {
        for x in 0..8 {
            let want = usize::from(y == 3) + usize::from(x == 5);
            assert_eq!(plane[y * 8 + x], want as f32, "corridor contacts of cell ({x}, {y})");
            assert_eq!(o.corridor_contacts((x, y)), want);
        }
    }
    config.offline.corridor_plane = false;
    config.offline.shaping = -0.1;
    let err = AnyScenario::new(ScenarioKind::OfflineGrid, &config).err().expect("a negative shaping weight is refused");
    assert!(err.to_string().contains("offline.shaping"), "{err}");
}

#[test]
fn observations_and_state_stay_within_the_specs_bound_when_obstacles_drift_away() {
    // Every obstacle pushed at full speed in +x for a whole episode, against the world's edge:
    // no observation or state value exceeds the spec's bound.
    let config = ScenarioConfig::default();
    let mut s = scenario(ScenarioKind::OnlineContinuous, &config);
    s.as_dyn_mut().reset(3).unwrap();
    let AnyScenario::Online(online) = &mut s else { unreachable!() };
    let bound = online.config.value_bound() as f32;
    let layout = online.config.observation_layout();
    let push = Vec2::new(online.config.obstacle_max_speed, 0.0);
    let (mut worst, mut farthest) = (0.0f32, 0.0f64);
    while !online.done() {
        let a = Action::Velocities(vec![push; online.num_obstacles()]);
        online.step(&a).unwrap();
        for j in 0..online.num_obstacles() {
            let mut flat = Vec::new();
            online.observe(j).to_flat(layout, &mut flat);
            worst = flat.iter().fold(worst, |m, v| m.max(v.abs()));
        }
        let w = online.world();
        for a in &w.agents {
            for v in [a.position.x, a.position.y, a.velocity.x, a.velocity.y, a.goal.x, a.goal.y, a.radius] {
                worst = worst.max(v.abs() as f32);
            }
        }
        for o in &w.obstacles {
            let c = o.rect.center;
            farthest = farthest.max(c.x);
            for v in [c.x, c.y, o.velocity.x, o.velocity.y, o.rect.half_extents.x, o.rect.half_extents.y] {
                worst = worst.max(v.abs() as f32);
            }
        }
    }
    assert!(farthest > 9.0, "the obstacles did not reach the +x edge ({farthest} m): the test exercised little");
    assert!(worst <= bound, "a value of {worst} beyond the bound {bound}");
}
