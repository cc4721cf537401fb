//! `heuristic_corridor`: offline it moves obstacles off the agents' straight corridors within the
//! designer's move budget and never makes a stopped move; online it is `heuristic`.

use envopt::controllers::{Controller, ControllerKind};
use envopt::metrics::mean_std;
use envopt::runner::run_episode;
use envopt::scenarios::offline_grid::Phase;
use envopt::scenarios::{Action, AnyScenario, Guidance, Scenario, ScenarioConfig, ScenarioKind};

/// Runs the design phase under `c`; returns the obstacles' corridor contacts summed before and
/// after, and the moves that would have been stopped.
fn design(s: &mut AnyScenario, c: &mut dyn Controller, seed: u64) -> (usize, usize, usize) {
    s.as_dyn_mut().reset(seed).unwrap();
    c.reset(s, seed);
    let contacts = |s: &AnyScenario| {
        let AnyScenario::Offline(o) = s else { unreachable!() };
        o.obstacle_cells().iter().map(|&c| o.corridor_contacts(c)).sum::<usize>()
    };
    let before = contacts(s);
    let mut stopped = 0;
    loop {
        let AnyScenario::Offline(o) = &*s else { unreachable!() };
        if o.phase() == Phase::Navigate {
            break;
        }
        let j = o.current_obstacle().unwrap();
        let Action::Move(m) = c.act(s) else { panic!("offline actions are moves") };
        let AnyScenario::Offline(o) = &mut *s else { unreachable!() };
        if !o.move_allowed(j, m) {
            stopped += 1;
        }
        o.step(&Action::Move(m)).unwrap();
    }
    (before, contacts(s), stopped)
}

#[test]
fn offline_an_obstacle_reaches_the_fewest_contacts_within_its_moves() {
    let mut config = ScenarioConfig::default();
    // Agent 0 crosses row 3, agent 1 climbs column 3: obstacle 0 sits on both lines (2 contacts,
    // 1 in each neighbour, 0 two moves away on a diagonal); obstacle 1 on neither.
    config.offline.agents = 2;
    config.offline.obstacles = 2;
    config.offline.starts = Some(vec![[0, 3], [3, 0]]);
    config.offline.goals = Some(vec![[7, 3], [3, 7]]);
    config.offline.obstacle_cells = Some(vec![[3, 3], [5, 4]]);
    for (rounds, want) in [(1, 1), (2, 0), (3, 0)] {
        config.offline.rounds = rounds;
        let mut s = AnyScenario::new(ScenarioKind::OfflineGrid, &config).unwrap();
        for seed in 0..8 {
            let mut c = ControllerKind::HeuristicCorridor.build();
            let (before, after, stopped) = design(&mut s, c.as_mut(), seed);
            let AnyScenario::Offline(o) = &s else { unreachable!() };
            assert_eq!(
                (before, after, stopped),
                (2, want, 0),
                "{rounds} rounds, seed {seed}: {:?}",
                o.obstacle_cells()
            );
            assert_eq!(o.obstacle_cells()[1], (5, 4), "an obstacle on no corridor stays");
            // With moves to spare it goes no further than it must: two moves to a diagonal.
            let (x, y) = o.obstacle_cells()[0];
            assert_eq!(x.abs_diff(3) + y.abs_diff(3), rounds.min(2), "{rounds} rounds, seed {seed}");
        }
    }
    // Three agents cross rows 2, 3 and 4: from (3, 3) every neighbour has 1 contact as well, and
    // the nearest free cells, rows 1 and 5, are two moves away. With one move it must stay.
    config.offline.agents = 3;
    config.offline.starts = Some(vec![[0, 2], [0, 3], [0, 4]]);
    config.offline.goals = Some(vec![[7, 2], [7, 3], [7, 4]]);
    config.offline.obstacle_cells = Some(vec![[3, 3], [6, 6]]);
    for (rounds, want) in [(1, 1), (2, 0)] {
        config.offline.rounds = rounds;
        let mut s = AnyScenario::new(ScenarioKind::OfflineGrid, &config).unwrap();
        let mut c = ControllerKind::HeuristicCorridor.build();
        let (_, after, stopped) = design(&mut s, c.as_mut(), 0);
        let AnyScenario::Offline(o) = &s else { unreachable!() };
        assert_eq!((after, stopped), (want, 0), "{rounds} rounds: {:?}", o.obstacle_cells());
        if rounds == 1 {
            assert_eq!(o.obstacle_cells()[0], (3, 3), "a move that cannot end on fewer contacts is not made");
        }
    }
}

/// On the scenario's own layouts (straight guidance, 14 obstacles) it leaves fewer contacts
/// than `heuristic`, which looks at empty-grid paths, never makes a stopped move, and the agents
/// get through better for it.
#[test]
fn offline_it_clears_more_of_the_straight_corridors_than_heuristic() {
    let mut config = ScenarioConfig::default();
    config.offline.obstacles = 14;
    config.offline.guidance = Guidance::Straight;
    let mut s = AnyScenario::new(ScenarioKind::OfflineGrid, &config).unwrap();
    let (mut ours, mut theirs, mut initial) = (0, 0, 0);
    for seed in 300..330 {
        let (before, after, stopped) = design(&mut s, ControllerKind::HeuristicCorridor.build().as_mut(), seed);
        assert_eq!(stopped, 0, "seed {seed}: a stopped move");
        assert!(after <= before, "seed {seed}: contacts {before} -> {after}");
        initial += before;
        ours += after;
        theirs += design(&mut s, ControllerKind::Heuristic.build().as_mut(), seed).1;
    }
    eprintln!(
        "corridor contacts over 30 layouts: {initial} at the start, heuristic {theirs}, heuristic_corridor {ours}"
    );
    assert!(ours * 2 < initial && ours < theirs, "contacts: start {initial}, heuristic {theirs}, ours {ours}");
    let mut spl = |kind: ControllerKind| {
        let mut c = kind.build();
        let v: Vec<f64> = (300..330).map(|seed| run_episode(&mut s, c.as_mut(), 0, seed, None).unwrap().spl).collect();
        mean_std(&v).0
    };
    let (ours, theirs) = (spl(ControllerKind::HeuristicCorridor), spl(ControllerKind::Heuristic));
    eprintln!("SPL over 30 layouts: heuristic {theirs:.3}, heuristic_corridor {ours:.3}");
    assert!(ours > theirs, "SPL: heuristic {theirs:.3}, ours {ours:.3}");
}

#[test]
fn online_it_acts_as_heuristic() {
    let mut config = ScenarioConfig::default();
    config.online.obstacles = 14;
    let mut s = AnyScenario::new(ScenarioKind::OnlineContinuous, &config).unwrap();
    let mut moved = 0;
    for seed in 0..3 {
        s.as_dyn_mut().reset(seed).unwrap();
        let (mut ours, mut theirs) = (ControllerKind::HeuristicCorridor.build(), ControllerKind::Heuristic.build());
        ours.reset(&s, seed);
        theirs.reset(&s, seed);
        for _ in 0..100 {
            if s.as_dyn().done() {
                break;
            }
            let a = ours.act(&s);
            let Action::Velocities(v) = &a else { panic!("online actions are velocities") };
            let Action::Velocities(w) = theirs.act(&s) else { panic!() };
            assert_eq!(v, &w, "seed {seed}");
            moved += v.iter().filter(|x| x.norm() > 0.0).count();
            s.as_dyn_mut().step(&a).unwrap();
        }
    }
    assert!(moved > 0, "no obstacle moved: the comparison saw nothing");
}
