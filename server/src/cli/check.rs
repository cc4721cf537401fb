//! `envopt check`: the completeness conditions of Theorems 1 and 2 for one layout, and what the
//! constructive controller achieves on it.

use std::io::Write;

use clap::Args;
use serde_json::json;

use super::error::CliError;
use super::scenario_args::{load_config, ScenarioArgs};
use crate::controllers::constructive;
use crate::scenarios::{AnyScenario, ScenarioKind};

#[derive(Args, Debug)]
pub struct CheckArgs {
    #[arg(long)]
    pub scenario: ScenarioKind,
    #[command(flatten)]
    pub common: ScenarioArgs,
    /// Seed of the (random) layout checked.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

/// Runs `envopt check`.
pub fn run(args: CheckArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let config = load_config(&args.common, Some(args.scenario))?;
    let mut scenario = AnyScenario::new(args.scenario, &config)?;
    scenario.as_dyn_mut().reset(args.seed)?;
    let regions = scenario.as_dyn().regions();
    let t1 = regions.theorem1();
    let t2 = regions.theorem2();
    // What the proof's construction achieves on this very layout.
    let construction = match &scenario {
        AnyScenario::Offline(s) => constructive::offline_layout(s).1,
        AnyScenario::Online(s) => constructive::online_targets(s).1,
    };
    let io = CliError::Stdout;
    if args.json {
        let v = json!({
            "scenario": args.scenario.name(),
            "seed": args.seed,
            "theorem1": t1,
            "theorem2": t2,
            "construction": {"displaced": construction.displaced, "placed": construction.placed, "complete": construction.complete()},
        });
        writeln!(out, "{v}").map_err(io)?;
    } else {
        let verdict = |b: bool| if b { "holds" } else { "does not hold" };
        writeln!(
            out,
            "Theorem 1 (offline): free area {:.3} m² vs 2·n·d_max·r̂ = 2·{}·{:.3}·{:.3} = {:.3} m²: {}",
            t1.free_area,
            t1.agents,
            t1.d_max,
            t1.max_radius,
            t1.required_area,
            verdict(t1.holds)
        )
        .map_err(io)?;
        writeln!(
            out,
            "Theorem 2 (online): capacity {:.4} m²/s vs 2·n·r̂·|v̂| = 2·{}·{:.3}·{:.3} = {:.4} m²/s, free space {}: {}",
            t2.capacity,
            t2.agents,
            t2.max_radius,
            t2.max_agent_speed,
            t2.required_capacity,
            if t2.free_space_nonempty { "non-empty" } else { "empty" },
            verdict(t2.holds)
        )
        .map_err(io)?;
        writeln!(
            out,
            "Construction (constructive controller): {} obstacles in the agents' corridors, {} relocated outside them: {}",
            construction.displaced,
            construction.placed,
            if construction.complete() { "every agent has a clear corridor" } else { "incomplete, not enough free space" }
        )
        .map_err(io)?;
    }
    Ok(())
}
