//! `heuristic_paper`, the paper's heuristic read literally: a blocking obstacle "moves away
//! randomly". Online it keeps one random direction at full speed while it blocks, drawing again
//! only when a contact stopped it; offline it moves to any free neighbouring cell, on a path or
//! not (ours prefers cells on no path).

use envopt::controllers::heuristic::cells_on_paths;
use envopt::controllers::ControllerKind;
use envopt::scenarios::offline_grid::Phase;
use envopt::scenarios::{Action, AnyScenario, GridMove, ScenarioConfig, ScenarioKind};

#[test]
fn online_a_blocking_obstacle_keeps_one_random_direction_at_full_speed() {
    let mut config = ScenarioConfig::default();
    config.online.obstacles = 14;
    let mut s = AnyScenario::new(ScenarioKind::OnlineContinuous, &config).unwrap();
    let (mut moving, mut new_directions, mut held, mut redrawn, mut off_perpendicular) = (0, 0, 0, 0, 0);
    for seed in 0..5 {
        s.as_dyn_mut().reset(seed).unwrap();
        let mut c = ControllerKind::HeuristicPaper.build();
        let mut ours = ControllerKind::Heuristic.build();
        c.reset(&s, seed);
        ours.reset(&s, seed);
        let mut last: Vec<Option<envopt::sim::Vec2>> = vec![None; 14];
        let mut centres: Vec<Option<envopt::sim::Vec2>> = vec![None; 14];
        for _ in 0..150 {
            if s.as_dyn().done() {
                break;
            }
            let Action::Velocities(v) = c.act(&s) else { panic!("online actions are velocities") };
            let Action::Velocities(theirs) = ours.act(&s) else { panic!() };
            let world = s.as_dyn().world();
            for (j, (o, a)) in world.obstacles.iter().zip(&v).enumerate() {
                if a.norm() == 0.0 {
                    last[j] = None;
                    continue;
                }
                moving += 1;
                assert!((a.norm() - o.max_speed).abs() < 1e-9, "full speed: {} against {}", a.norm(), o.max_speed);
                let stuck = centres[j].is_some_and(|c| (c - o.rect.center).norm() < 1e-12);
                match last[j] {
                    Some(d) if (d - a).norm() < 1e-12 => held += 1,
                    Some(_) => {
                        assert!(stuck, "obstacle {j} changed direction while blocking, though it moved");
                        redrawn += 1;
                    }
                    None => new_directions += 1,
                }
                // Ours moves perpendicular to a line; a random direction mostly does not match it.
                if theirs[j].norm() > 0.0 && (theirs[j] - a).norm() > 1e-6 {
                    off_perpendicular += 1;
                }
                last[j] = Some(*a);
            }
            for (c, o) in centres.iter_mut().zip(&world.obstacles) {
                *c = Some(o.rect.center);
            }
            s.as_dyn_mut().step(&Action::Velocities(v)).unwrap();
        }
    }
    eprintln!("moving {moving}, new directions {new_directions}, held {held}, drawn again when stuck {redrawn}, unlike ours {off_perpendicular}");
    assert!(new_directions >= 10 && held > new_directions, "blocking obstacles must move, and hold their direction");
    assert!(off_perpendicular > moving / 2, "the directions are random, not ours");
}

#[test]
fn offline_a_blocking_obstacle_moves_to_any_free_cell() {
    let mut config = ScenarioConfig::default();
    config.offline.obstacles = 16;
    let mut s = AnyScenario::new(ScenarioKind::OfflineGrid, &config).unwrap();
    let (mut stayed_off_path, mut moved_on_path, mut onto_path) = (0, 0, 0);
    for seed in 0..20 {
        s.as_dyn_mut().reset(seed).unwrap();
        let mut c = ControllerKind::HeuristicPaper.build();
        c.reset(&s, seed);
        loop {
            let AnyScenario::Offline(o) = &s else { unreachable!() };
            if !matches!(o.phase(), Phase::Design { .. }) {
                break;
            }
            let j = o.current_obstacle().unwrap();
            let paths = cells_on_paths(o);
            let here = o.obstacle_cells()[j];
            let action = c.act(&s);
            let Action::Move(m) = action else { panic!("design turns are moves") };
            if !paths.contains(&here) {
                assert_eq!(m, GridMove::Stay, "an obstacle on no path stays");
                stayed_off_path += 1;
            } else if m != GridMove::Stay {
                moved_on_path += 1;
                let target = |m: GridMove| {
                    let (dx, dy) = m.offset();
                    ((here.0 as i64 + dx) as usize, (here.1 as i64 + dy) as usize)
                };
                // Onto a path although a free cell on no path was next to it: ours never does that.
                let could_leave =
                    GridMove::ALL[1..].iter().any(|&k| o.move_allowed(j, k) && !paths.contains(&target(k)));
                onto_path += (paths.contains(&target(m)) && could_leave) as u32;
            }
            s.as_dyn_mut().step(&action).unwrap();
        }
    }
    eprintln!("stayed {stayed_off_path}, moved {moved_on_path}, of which onto a path when a cell on none was free {onto_path}");
    assert!(stayed_off_path > 0 && moved_on_path > 10);
    assert!(onto_path > 0, "random moves land on paths even when they need not (ours never does)");
}
