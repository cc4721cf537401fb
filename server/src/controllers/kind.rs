//! Which controller: the names the CLI and configs use.

use serde::{Deserialize, Serialize};

use crate::sim::SimError;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    None,
    Random,
    Heuristic,
    HeuristicPaper,
    HeuristicCorridor,
    Constructive,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 6] = [
        ControllerKind::None,
        ControllerKind::Random,
        ControllerKind::Heuristic,
        ControllerKind::HeuristicPaper,
        ControllerKind::HeuristicCorridor,
        ControllerKind::Constructive,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::None => "none",
            ControllerKind::Random => "random",
            ControllerKind::Heuristic => "heuristic",
            ControllerKind::HeuristicPaper => "heuristic_paper",
            ControllerKind::HeuristicCorridor => "heuristic_corridor",
            ControllerKind::Constructive => "constructive",
        }
    }
}

impl std::str::FromStr for ControllerKind {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            SimError::config(
                "controller",
                format!("unknown controller {s:?} (expected none, random, heuristic, heuristic_paper, heuristic_corridor or constructive)"),
            )
        })
    }
}
