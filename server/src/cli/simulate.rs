//! `envopt simulate`: episodes of one scenario under one controller, with their metrics.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::json;

use super::episodes::{
    check_episodes, check_work, metrics_json, run_many, summary_json, table_header, table_row, Progress,
};
use super::error::CliError;
use super::scenario_args::{load_config, ScenarioArgs};
use crate::controllers::ControllerKind;
use crate::runner::{JsonlRecorder, Recorder, RunError};
use crate::scenarios::ScenarioKind;

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// offline_grid or online_continuous.
    #[arg(long)]
    pub scenario: ScenarioKind,
    #[command(flatten)]
    pub common: ScenarioArgs,
    /// Seed of the first episode; episode e uses seed + e.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 1)]
    pub episodes: u32,
    /// none, random, heuristic, heuristic_paper, heuristic_corridor or constructive.
    #[arg(long, default_value = "none")]
    pub controller: ControllerKind,
    /// Print one JSON object per episode, then one summary object.
    #[arg(long)]
    pub json: bool,
    /// Write every body's positions per step to this file (JSON Lines).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Body-steps ((agents + obstacles) × max_steps) an offline navigation may take, as in
    /// `envopt serve` (about a second per 4 000 000 here); a config beyond it is refused.
    #[arg(long, default_value_t = crate::service::Limits::default().work_per_request)]
    pub max_work: u64,
    /// No progress lines on stderr (a long episode prints one about every second).
    #[arg(long)]
    pub quiet: bool,
}

/// A write to the trajectory file that failed.
fn trajectory_write_error(path: &Path, e: std::io::Error) -> CliError {
    CliError::File(format!("trajectory: cannot write {}", path.display()), e)
}

/// Runs `envopt simulate`.
pub fn run(args: SimulateArgs, out: &mut dyn Write) -> Result<(), CliError> {
    check_episodes(args.episodes)?;
    let config = load_config(&args.common, Some(args.scenario))?;
    // Validated first (absurd counts are refused by name), then its work bounded.
    crate::scenarios::AnyScenario::new(args.scenario, &config)?;
    check_work(args.scenario, &config, args.max_work)?;
    let mut progress = Progress::new();
    let mut file = match &args.trajectory {
        Some(p) => Some(JsonlRecorder::new(BufWriter::new(
            File::create(p).map_err(|e| CliError::File(format!("trajectory: {}", p.display()), e))?,
        ))),
        None => None,
    };
    let json = args.json;
    let all = run_many(
        args.scenario,
        args.controller,
        &config,
        args.seed,
        args.episodes,
        file.as_mut().map(|r| r as &mut dyn Recorder),
        (!args.quiet).then_some(&mut progress),
        |e, s, m| {
            let line = if json {
                let mut v = metrics_json(m);
                v["episode"] = json!(e);
                v.to_string()
            } else {
                format!(
                "episode {e:>3}  seed {s:>6}  success {:.2}  SPL {:.3}  PCTSpeed {:.3}  collisions a-a {} a-o {} blocked {}  travel {:.2} m  steps {}",
                m.success_rate, m.spl, m.pct_speed, m.agent_collisions, m.agent_obstacle_collisions, m.obstacle_collisions, m.obstacle_travel, m.steps
            )
            };
            writeln!(out, "{line}").map_err(CliError::Stdout)
        },
    );
    // Only the recorder writes the trajectory, so its I/O errors are the file's.
    let all = all.map_err(|e| match (e, &args.trajectory) {
        (CliError::Run(RunError::Io(e)), Some(path)) => trajectory_write_error(path, e),
        (e, _) => e,
    })?;
    let summary = summary_json(args.scenario, args.controller, &all);
    if json {
        writeln!(out, "{summary}").map_err(CliError::Stdout)?;
    } else {
        writeln!(out, "{}", table_header())
            .and_then(|_| writeln!(out, "{}", table_row(&summary)))
            .map_err(CliError::Stdout)?;
    }
    Ok(())
}
