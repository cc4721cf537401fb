//! `envopt compare`: every controller on every scenario, as one SPL / PCTSpeed table
//! (`heuristic_corridor` offline only: online it is `heuristic`).

use std::io::Write;

use clap::Args;

use super::episodes::{check_episodes, run_many, summary_json, table_header, table_row};
use super::error::CliError;
use super::scenario_args::{load_config, ScenarioArgs};
use crate::controllers::ControllerKind;
use crate::scenarios::ScenarioKind;

#[derive(Args, Debug)]
pub struct CompareArgs {
    #[command(flatten)]
    pub common: ScenarioArgs,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 20)]
    pub episodes: u32,
    /// Print JSON summaries instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `envopt compare`.
pub fn run(args: CompareArgs, out: &mut dyn Write) -> Result<(), CliError> {
    check_episodes(args.episodes)?;
    let config = load_config(&args.common, None)?;
    let io = CliError::Stdout;
    if !args.json {
        writeln!(out, "{}", table_header()).map_err(io)?;
    }
    for kind in [ScenarioKind::OfflineGrid, ScenarioKind::OnlineContinuous] {
        for controller in ControllerKind::ALL {
            if kind == ScenarioKind::OnlineContinuous && controller == ControllerKind::HeuristicCorridor {
                continue; // online it acts exactly as `heuristic`
            }
            let all = run_many(kind, controller, &config, args.seed, args.episodes, None, None, |_, _, _| Ok(()))?;
            let summary = summary_json(kind, controller, &all);
            let line = if args.json { summary.to_string() } else { table_row(&summary) };
            writeln!(out, "{line}").map_err(io)?;
        }
    }
    Ok(())
}
