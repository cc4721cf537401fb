//! Non-learned obstacle controllers, one file each:
//! - [`none`]: the unmodified environment (obstacles stay).
//! - [`random`]: uniformly random actions.
//! - [`heuristic`]: the paper's shortest-path baseline (§V-A "Baseline"), moving off the paths;
//!   `heuristic_paper` is its literal reading, moving away in a random direction.
//! - [`constructive`]: the construction in the proof of Theorem 1 (clear a corridor per agent,
//!   keeping the obstacle area).
//!
//! A controller is consulted whenever the scenario wants a decision: every step online, every
//! design turn offline. Each has its own seeded RNG stream, separate from the world's.

pub mod constructive;
pub mod heuristic;
pub mod none;
pub mod random;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scenarios::{Action, AnyScenario};
use crate::sim::SimError;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    None,
    Random,
    Heuristic,
    HeuristicPaper,
    Constructive,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 5] = [
        ControllerKind::None,
        ControllerKind::Random,
        ControllerKind::Heuristic,
        ControllerKind::HeuristicPaper,
        ControllerKind::Constructive,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::None => "none",
            ControllerKind::Random => "random",
            ControllerKind::Heuristic => "heuristic",
            ControllerKind::HeuristicPaper => "heuristic_paper",
            ControllerKind::Constructive => "constructive",
        }
    }

    pub fn build(self) -> Box<dyn Controller> {
        match self {
            ControllerKind::None => Box::new(none::NoneController),
            ControllerKind::Random => Box::new(random::RandomController::default()),
            ControllerKind::Heuristic => Box::new(heuristic::HeuristicController::default()),
            ControllerKind::HeuristicPaper => Box::new(heuristic::PaperHeuristicController::default()),
            ControllerKind::Constructive => Box::new(constructive::ConstructiveController::default()),
        }
    }
}

impl std::str::FromStr for ControllerKind {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            SimError::config(
                "controller",
                format!("unknown controller {s:?} (expected none, random, heuristic, heuristic_paper or constructive)"),
            )
        })
    }
}

pub trait Controller {
    fn kind(&self) -> ControllerKind;
    /// Called after every scenario reset, with the episode's seed.
    fn reset(&mut self, scenario: &AnyScenario, seed: u64);
    /// The next decision.
    fn act(&mut self, scenario: &AnyScenario) -> Action;
}

/// The controllers' RNG for an episode: ChaCha8 on stream 1 (the world uses stream 0).
pub fn controller_rng(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    rng
}
