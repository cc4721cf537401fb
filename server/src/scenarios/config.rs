//! Every scenario parameter in one TOML file: `[online]`, `[offline]`, `[rewards]`.

use serde::{Deserialize, Serialize};

use super::offline_config::OfflineConfig;
use super::online_continuous::OnlineConfig;
use super::rewards::RewardConfig;
use crate::sim::SimError;

/// Every scenario parameter, as one TOML file: `[online]`, `[offline]`, `[rewards]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioConfig {
    pub online: OnlineConfig,
    pub offline: OfflineConfig,
    pub rewards: RewardConfig,
}

impl ScenarioConfig {
    /// Parses a TOML document; errors name the offending key and line.
    pub fn from_toml(text: &str) -> Result<Self, SimError> {
        toml::from_str(text).map_err(|e| {
            let msg = e.message().trim().replace('\n', "; ");
            let at = e.span().map(|s| line_of(text, s.start)).map(|l| format!(" (line {l})")).unwrap_or_default();
            SimError::config("config", format!("{msg}{at}"))
        })
    }
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|&b| b == b'\n').count() + 1
}
