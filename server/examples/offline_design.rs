//! Steps the offline scenario by hand: prints the grid, lets the heuristic move the obstacles
//! for the design rounds, prints the final layout, then navigates and reports the metrics.
//!
//! `cargo run --release --example offline_design -- [seed]`

use envopt::controllers::ControllerKind;
use envopt::scenarios::offline_grid::Phase;
use envopt::scenarios::{AnyScenario, OfflineGrid, Scenario, ScenarioConfig, ScenarioKind};

fn draw(grid: &OfflineGrid) -> String {
    let (w, h) = (grid.config.width, grid.config.height);
    let mut rows = Vec::new();
    for y in (0..h).rev() {
        let row: String = (0..w)
            .map(|x| {
                let c = (x, y);
                if grid.obstacle_cells().contains(&c) {
                    '#'
                } else if let Some(i) = grid.starts().iter().position(|&s| s == c) {
                    char::from(b'A' + i as u8)
                } else if let Some(i) = grid.goals().iter().position(|&g| g == c) {
                    char::from(b'a' + i as u8)
                } else {
                    '.'
                }
            })
            .collect();
        rows.push(row);
    }
    rows.join("\n")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seed: u64 = std::env::args().nth(1).map(|a| a.parse()).transpose()?.unwrap_or(3);
    let mut scenario = AnyScenario::new(ScenarioKind::OfflineGrid, &ScenarioConfig::default())?;
    scenario.as_dyn_mut().reset(seed)?;
    let mut heuristic = ControllerKind::Heuristic.build();
    heuristic.reset(&scenario, seed);
    let AnyScenario::Offline(grid) = &scenario else { unreachable!() };
    println!("before (A–D start, a–d goal, # obstacle):\n{}\n", draw(grid));

    while matches!(&scenario, AnyScenario::Offline(g) if matches!(g.phase(), Phase::Design { .. })) {
        let action = heuristic.act(&scenario);
        scenario.as_dyn_mut().step(&action)?;
    }
    let AnyScenario::Offline(grid) = &mut scenario else { unreachable!() };
    println!("after the design rounds:\n{}\n", draw(grid));
    grid.navigate_to_end()?;
    let m = grid.metrics();
    println!(
        "success {:.2}, SPL {:.3}, PCTSpeed {:.3}, {} steps, obstacle travel {:.1} m",
        m.success_rate, m.spl, m.pct_speed, m.steps, m.obstacle_travel
    );
    Ok(())
}
