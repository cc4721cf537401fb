//! `envopt defaults`: the default configuration as TOML.

use std::io::Write;

use super::error::CliError;
use crate::scenarios::ScenarioConfig;

/// Runs `envopt defaults`.
pub fn run(out: &mut dyn Write) -> Result<(), CliError> {
    let text = toml::to_string(&ScenarioConfig::default()).expect("defaults serialise");
    out.write_all(text.as_bytes()).map_err(CliError::Stdout)
}
