//! The paper's two scenarios behind the [`Scenario`] trait.
//!
//! - [`offline_grid`] (§V-A): an 8×8 grid; obstacles move one cell per turn in rounds, then the
//!   agents navigate the final layout with ORCA. Its parameters are in [`offline_config`], its
//!   moves in [`grid_move`], its cells and shortest paths in [`grid_path`].
//! - [`online_continuous`] (§V-B): obstacles move while the agents move, each on local
//!   information within the communication radius ([`observation`]), placed at random
//!   ([`placement`]); [`online_world`] builds its world, `online.scale` tiles of the arena.
//! - [`scenario`]: the trait, its actions and transitions; [`kind`]: which scenario.
//! - [`config`]: every parameter in one TOML file ([`ScenarioConfig`]), with the rewards
//!   ([`rewards`]) and the bounds every config is checked against ([`checks`]).
//! - [`corridor`]: an agent's straight-line corridor, which the heuristics, the constructive
//!   controller and the offline shaping reward share.
//!
//! A scenario builds its world from its config and a seed, takes actions, and reports rewards,
//! termination and the episode's metrics. All defaults live in the config structs.

pub mod checks;
pub mod config;
pub mod corridor;
pub mod grid_move;
pub mod grid_path;
pub mod kind;
pub mod observation;
pub mod offline_config;
pub mod offline_grid;
pub mod online_continuous;
pub mod online_world;
pub mod placement;
pub mod rewards;
pub mod scenario;

use crate::sim::SimError;

pub use checks::{MAX_BODIES, MAX_COORDINATE, MAX_THREADS};
pub use config::ScenarioConfig;
pub use grid_move::GridMove;
pub use grid_path::Cell;
pub use kind::ScenarioKind;
pub use offline_config::{Guidance, OfflineConfig};
pub use offline_grid::OfflineGrid;
pub use online_continuous::{OnlineConfig, OnlineContinuous};
pub use rewards::RewardConfig;
pub use scenario::{Action, Scenario, Transition};

/// A scenario of either kind (the controllers need to know which one they drive).
// One per world, made once: the 400-odd bytes the online variant has over the offline one
// (its neighbour index) cost nothing, and a box would add a pointer chase to every step.
#[allow(clippy::large_enum_variant)]
pub enum AnyScenario {
    Offline(OfflineGrid),
    Online(OnlineContinuous),
}

impl AnyScenario {
    pub fn new(kind: ScenarioKind, config: &ScenarioConfig) -> Result<Self, SimError> {
        Ok(match kind {
            ScenarioKind::OfflineGrid => {
                AnyScenario::Offline(OfflineGrid::new(config.offline.clone(), config.rewards.clone())?)
            }
            ScenarioKind::OnlineContinuous => {
                AnyScenario::Online(OnlineContinuous::new(config.online.clone(), config.rewards.clone())?)
            }
        })
    }

    pub fn as_dyn(&self) -> &dyn Scenario {
        match self {
            AnyScenario::Offline(s) => s,
            AnyScenario::Online(s) => s,
        }
    }

    pub fn as_dyn_mut(&mut self) -> &mut dyn Scenario {
        match self {
            AnyScenario::Offline(s) => s,
            AnyScenario::Online(s) => s,
        }
    }
}
