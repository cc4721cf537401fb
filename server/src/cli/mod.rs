//! The `envopt` command line: `simulate`, `compare`, `check`, `defaults`, `serve` and `replay`,
//! one file each; this file holds the clap root and the dispatch, [`error`] the failures and
//! their exit codes, [`scenario_args`] the scenario options they share and [`episodes`] the
//! episode loop and summary of `simulate` and `compare`.
//!
//! Every bad input ends in one line `error: <field>: <reason>` on stderr and exit code 2; so does
//! an output that cannot be written (a missing directory, a full disk: the message names the
//! file, or stdout). A failed daemon exits 1.
//!
//! A reader that stops reading stdout (`envopt simulate --json | head`) ends the command early,
//! quietly and with exit code 0, as ripgrep does: the output was cut short on purpose, nothing
//! failed. (A C program would die of SIGPIPE, which a shell reports as 141; Rust ignores
//! SIGPIPE, so the write fails with `BrokenPipe` instead, and that is where the run stops.)

use std::io::{ErrorKind, Write};

use clap::{Parser, Subcommand};

pub mod check;
pub mod compare;
pub mod defaults;
pub mod episodes;
pub mod error;
pub mod replay;
pub mod scenario_args;
pub mod serve;
pub mod simulate;

pub use check::CheckArgs;
pub use compare::CompareArgs;
pub use episodes::summary_json;
pub use error::CliError;
pub use replay::ReplayArgs;
pub use scenario_args::{load_config, ScenarioArgs};
pub use serve::{LimitArgs, ServeArgs};
pub use simulate::SimulateArgs;

#[derive(Parser, Debug)]
#[command(name = "envopt", version, about = "Environment optimization for multi-agent navigation")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run episodes of a scenario under one controller and report the metrics.
    Simulate(SimulateArgs),
    /// Run every controller on every scenario and print an SPL / PCTSpeed table.
    Compare(CompareArgs),
    /// Evaluate the completeness conditions of Theorems 1 and 2 for a configuration.
    Check(CheckArgs),
    /// Print the default configuration as TOML (a starting point for --config).
    Defaults,
    /// Run the zenoh daemon (its own router on tcp/127.0.0.1:7447 by default) until SIGINT or SIGTERM.
    Serve(ServeArgs),
    /// Re-simulate an episode recorded by `serve --record` and check every state hash bit for
    /// bit (exit 1 at the first difference, naming the step).
    Replay(ReplayArgs),
}

/// Runs a parsed command line, writing results to `out`. A broken pipe on `out` ends the
/// command early with `Ok` (see the module doc).
pub fn run(cli: Cli, out: &mut dyn Write) -> Result<(), CliError> {
    let result = match cli.command {
        Command::Simulate(a) => simulate::run(a, out),
        Command::Compare(a) => compare::run(a, out),
        Command::Check(a) => check::run(a, out),
        Command::Serve(a) => serve::run(a),
        Command::Replay(a) => replay::run(a, out),
        Command::Defaults => defaults::run(out),
    };
    match result {
        Err(CliError::Stdout(e)) if e.kind() == ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}
