//! Runs the paper's online scenario under the heuristic baseline and under no controller, and
//! prints both episodes' metrics.
//!
//! `cargo run --release --example online_heuristic -- [obstacles] [seed]`

use envopt::controllers::ControllerKind;
use envopt::runner::run_episode;
use envopt::scenarios::{AnyScenario, ScenarioConfig, ScenarioKind};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let obstacles: usize = args.next().map(|a| a.parse()).transpose()?.unwrap_or(14);
    let seed: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(1);

    let mut config = ScenarioConfig::default();
    config.online.obstacles = obstacles;
    let mut scenario = AnyScenario::new(ScenarioKind::OnlineContinuous, &config)?;

    for kind in [ControllerKind::None, ControllerKind::Heuristic] {
        let mut controller = kind.build();
        let m = run_episode(&mut scenario, controller.as_mut(), 0, seed, None)?;
        println!(
            "{:<10} obstacles {obstacles} seed {seed}: success {:.2}, SPL {:.3}, PCTSpeed {:.3}, {} steps, obstacle travel {:.2} m",
            kind.name(),
            m.success_rate,
            m.spl,
            m.pct_speed,
            m.steps,
            m.obstacle_travel
        );
    }
    Ok(())
}
