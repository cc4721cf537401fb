//! How a command fails, and the exit code each failure ends with.

use crate::runner::RunError;
use crate::sim::SimError;

/// A CLI failure: bad input or an unwritable output (exit 2), or a failed daemon (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("{0}")]
    Input(#[from] SimError),
    /// A file that cannot be read or written: what it is for and its path, then the cause.
    #[error("{0}: {1}")]
    File(String, std::io::Error),
    /// Results cannot be written (a broken pipe on stdout ends [`run`](super::run) quietly instead).
    #[error("writing to stdout: {0}")]
    Stdout(std::io::Error),
    #[error("{0}")]
    Run(#[from] RunError),
    #[error("{0}")]
    Serve(String),
    /// A replay that differs from its recording.
    #[error("the replay differs from the recording at {0}")]
    Replay(String),
}

impl CliError {
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Input(_) | CliError::File(..) | CliError::Stdout(_) | CliError::Run(_) => 2,
            CliError::Serve(_) | CliError::Replay(_) => 1,
        }
    }
}
