//! `envopt replay`: re-simulates a recording and prints what it found as one JSON line.

use std::io::Write;
use std::path::PathBuf;

use clap::Args;

use super::error::CliError;
use crate::sim::SimError;

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// A recording (`<namespace>.<world>.<episode>.eorec` from `serve --record DIR`).
    pub file: PathBuf,
    /// Write the replayed states as JSON Lines (the format of `simulate --trajectory`).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
}

/// Runs `envopt replay`.
pub fn run(a: ReplayArgs, out: &mut dyn Write) -> Result<(), CliError> {
    let file = |what: &str, p: &std::path::Path, e| CliError::File(format!("{what} {}", p.display()), e);
    let input = std::fs::File::open(&a.file).map_err(|e| file("reading the recording", &a.file, e))?;
    let mut trajectory = match &a.trajectory {
        Some(p) => {
            Some(std::io::BufWriter::new(std::fs::File::create(p).map_err(|e| file("creating the trajectory", p, e))?))
        }
        None => None,
    };
    let sink = trajectory.as_mut().map(|w| w as &mut dyn Write);
    let replayed = crate::replay::replay_from(std::io::BufReader::new(input), sink).map_err(|e| match e {
        crate::replay::ReplayError::Unreadable(m) => CliError::Input(SimError::config(a.file.display().to_string(), m)),
        crate::replay::ReplayError::Differs { .. } => CliError::Replay(e.to_string()),
        crate::replay::ReplayError::Io(io) => {
            file("writing the trajectory", a.trajectory.as_deref().unwrap_or(&a.file), io)
        }
    })?;
    writeln!(out, "{}", serde_json::to_string(&replayed).expect("replays serialise")).map_err(CliError::Stdout)
}
