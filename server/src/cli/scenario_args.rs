//! The options every command that builds a scenario shares: the config file and its overrides.

use std::path::PathBuf;

use clap::Args;

use super::error::CliError;
use crate::scenarios::{ScenarioConfig, ScenarioKind};

/// Options shared by every command that builds a scenario.
#[derive(Args, Debug, Clone)]
pub struct ScenarioArgs {
    /// TOML file with `[online]`, `[offline]` and `[rewards]` tables (defaults otherwise).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Number of obstacles (overrides the config).
    #[arg(long)]
    pub obstacles: Option<usize>,
    /// Number of agents (overrides the config).
    #[arg(long)]
    pub agents: Option<usize>,
    /// Planner threads (results are identical for any value).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The config file's scenario config, or the defaults without one.
pub(super) fn read_config(path: Option<&std::path::Path>) -> Result<ScenarioConfig, CliError> {
    match path {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|e| CliError::File(format!("config: {}", path.display()), e))?;
            Ok(ScenarioConfig::from_toml(&text)?)
        }
        None => Ok(ScenarioConfig::default()),
    }
}

/// Loads the config file (if any) and applies the command-line overrides.
pub fn load_config(args: &ScenarioArgs, kind: Option<ScenarioKind>) -> Result<ScenarioConfig, CliError> {
    let mut config = read_config(args.config.as_deref())?;
    let overrides = |obstacles: &mut usize, agents: &mut usize, threads: &mut usize| {
        for (field, value) in [(obstacles, args.obstacles), (agents, args.agents), (threads, args.threads)] {
            if let Some(v) = value {
                *field = v;
            }
        }
    };
    if kind != Some(ScenarioKind::OfflineGrid) {
        let c = &mut config.online;
        overrides(&mut c.obstacles, &mut c.agents, &mut c.threads);
    }
    if kind != Some(ScenarioKind::OnlineContinuous) {
        let c = &mut config.offline;
        overrides(&mut c.obstacles, &mut c.agents, &mut c.threads);
    }
    Ok(config)
}
