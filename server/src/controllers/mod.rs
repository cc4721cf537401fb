//! Non-learned obstacle controllers, one file each:
//! - [`none`]: the unmodified environment (obstacles stay).
//! - [`random`]: uniformly random actions.
//! - [`heuristic`]: the paper's shortest-path baseline (§V-A "Baseline"), moving off the paths;
//!   `heuristic_paper` is its literal reading, moving away in a random direction.
//! - [`heuristic_corridor`] (ours): offline, moves obstacles off the agents' straight corridors
//!   (what the designer's corridor plane shows) with the designer's move budget; online the
//!   same as `heuristic`.
//! - [`constructive`]: the construction in the proof of Theorem 1 (clear a corridor per agent,
//!   keeping the obstacle area).
//! - [`kind`]: which controller, by name; [`controller`]: the [`Controller`] trait they all
//!   implement. [`ControllerKind::build`] (here) makes one of each.
//!
//! A controller is consulted whenever the scenario wants a decision: every step online, every
//! design turn offline. Each has its own seeded RNG stream, separate from the world's.

pub mod constructive;
pub mod controller;
pub mod heuristic;
pub mod heuristic_corridor;
pub mod kind;
pub mod none;
pub mod random;

pub use controller::{controller_rng, Controller};
pub use kind::ControllerKind;

impl ControllerKind {
    /// A fresh controller of this kind.
    pub fn build(self) -> Box<dyn Controller> {
        match self {
            ControllerKind::None => Box::new(none::NoneController),
            ControllerKind::Random => Box::new(random::RandomController::default()),
            ControllerKind::Heuristic => Box::new(heuristic::HeuristicController::default()),
            ControllerKind::HeuristicPaper => Box::new(heuristic::PaperHeuristicController::default()),
            ControllerKind::HeuristicCorridor => Box::new(heuristic_corridor::CorridorHeuristicController::default()),
            ControllerKind::Constructive => Box::new(constructive::ConstructiveController::default()),
        }
    }
}
