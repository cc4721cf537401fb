//! The paper's two scenarios, one file each, behind the [`Scenario`] trait.
//!
//! - [`offline_grid`] (§V-A): an 8×8 grid; obstacles move one cell per turn in rounds, then the
//!   agents navigate the final layout with ORCA.
//! - [`online_continuous`] (§V-B): obstacles move while the agents move, each on local
//!   information within the communication radius.
//!
//! A scenario builds its world from its config and a seed, takes actions, and reports rewards,
//! termination and the episode's metrics. All defaults live in the config structs, loadable from
//! one TOML file ([`ScenarioConfig`]).

pub mod grid_path;
pub mod observation;
pub mod offline_grid;
pub mod online_continuous;
pub mod placement;

use serde::{Deserialize, Serialize};

use crate::completeness::Regions;
use crate::metrics::EpisodeMetrics;
use crate::sim::{SimError, Vec2, World};

pub use offline_grid::{Cell, GridMove, OfflineConfig, OfflineGrid};
pub use online_continuous::{OnlineConfig, OnlineContinuous};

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

/// How obstacles are rewarded (paper Eq. 3: r_oj = team + β · local).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Weight β of the local (per-obstacle) reward (default: 0.5).
    pub beta: f64,
    /// Local penalty per stopped move and per agent overlapping the obstacle (default: 1.0).
    pub collision_penalty: f64,
    /// Adds the energy-saving speed penalty to the local reward (default: false).
    pub energy_saving: bool,
    /// Weight of the speed penalty, per unit of speed relative to the obstacle's maximum
    /// (default: 1.0).
    pub speed_penalty: f64,
    /// Ours, not the paper's: subtracted from the team reward per step for every agent that has
    /// not arrived, so that an episode's undiscounted team return is minus the agents' delay
    /// (the progress term alone sums to the same total however late the agents arrive)
    /// (default: 0.0, the paper's reward).
    pub time_penalty: f64,
}

impl RewardConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        if !(self.beta.is_finite() && (0.0..=1.0).contains(&self.beta)) {
            return Err(SimError::config(
                "rewards.beta",
                format!("must lie in [0, 1] (paper Eq. 3), got {}", self.beta),
            ));
        }
        online_continuous::non_negative("rewards.collision_penalty", self.collision_penalty)?;
        online_continuous::non_negative("rewards.speed_penalty", self.speed_penalty)?;
        online_continuous::non_negative("rewards.time_penalty", self.time_penalty)
    }
}

/// Upper bound on agents and on obstacles per world (a guard against typos such as an extra
/// zero allocating gigabytes).
pub const MAX_BODIES: usize = 100_000;
/// Upper bound on |coordinate| in configs (m).
pub const MAX_COORDINATE: f64 = 1e6;
/// Upper bound on planner threads.
pub const MAX_THREADS: usize = 256;

/// Fails unless `value` lies in `1..=max` (or `0..=max` when `zero_ok`).
pub(crate) fn count_in_range(field: &str, value: usize, zero_ok: bool, max: usize) -> Result<(), SimError> {
    let min = if zero_ok { 0 } else { 1 };
    if value < min || value > max {
        return Err(SimError::config(field, format!("must lie in {min}..={max}, got {value}")));
    }
    Ok(())
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self { beta: 0.5, collision_penalty: 1.0, energy_saving: false, speed_penalty: 1.0, time_penalty: 0.0 }
    }
}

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
    fn metrics(&self) -> EpisodeMetrics;
    /// The regions and quantities the completeness theorems are stated in.
    fn regions(&self) -> Regions;
}

/// A scenario of either kind (the controllers need to know which one they drive).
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
