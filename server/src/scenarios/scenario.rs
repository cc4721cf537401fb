//! The interface every scenario offers the CLI, the controllers and the daemon: actions in,
//! transitions, metrics and the completeness regions out.

use super::grid_move::GridMove;
use super::grid_path::Cell;
use super::kind::ScenarioKind;
use crate::completeness::Regions;
use crate::metrics::EpisodeSummary;
use crate::sim::{SimError, Vec2, World};

/// An action for one decision step of a scenario.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Online: one desired velocity per obstacle (m/s).
    Velocities(Vec<Vec2>),
    /// Offline, design phase: the move of the obstacle whose turn it is.
    Move(GridMove),
    /// Offline, design phase: relocate every obstacle at once (the constructive controller;
    /// the total obstacle area is kept). Ends the design phase.
    Layout(Vec<Cell>),
    /// No decision (offline navigation phase: the agents move, the obstacles stay).
    Wait,
}

/// What one step returned.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Transition {
    /// One reward per obstacle.
    pub rewards: Vec<f64>,
    /// The episode ended by reaching its goal state.
    pub terminated: bool,
    /// The episode ended by running out of time.
    pub truncated: bool,
}

/// The scenario interface used by the CLI, the controllers and the daemon.
pub trait Scenario {
    fn kind(&self) -> ScenarioKind;
    /// Rebuilds the world from the config and `seed`.
    fn reset(&mut self, seed: u64) -> Result<(), SimError>;
    fn world(&self) -> &World;
    fn num_obstacles(&self) -> usize {
        self.world().obstacles.len()
    }
    /// Applies one action; the state is left untouched when the action is invalid.
    fn step(&mut self, action: &Action) -> Result<Transition, SimError>;
    fn done(&self) -> bool;
    /// The episode's metrics so far (`seed` and `defaulted` are the caller's to fill).
    fn metrics(&self) -> EpisodeSummary;
    /// The regions and quantities the completeness theorems are stated in.
    fn regions(&self) -> Regions;
}
