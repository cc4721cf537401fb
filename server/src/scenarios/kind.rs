//! Which scenario: the names the CLI, configs and the wire use.

use serde::{Deserialize, Serialize};

use crate::sim::SimError;

/// Which scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScenarioKind {
    OfflineGrid,
    OnlineContinuous,
}

impl ScenarioKind {
    pub fn name(self) -> &'static str {
        match self {
            ScenarioKind::OfflineGrid => "offline_grid",
            ScenarioKind::OnlineContinuous => "online_continuous",
        }
    }
}

impl std::str::FromStr for ScenarioKind {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "offline_grid" => Ok(ScenarioKind::OfflineGrid),
            "online_continuous" => Ok(ScenarioKind::OnlineContinuous),
            other => Err(SimError::config(
                "scenario",
                format!("unknown scenario {other:?} (expected offline_grid or online_continuous)"),
            )),
        }
    }
}
