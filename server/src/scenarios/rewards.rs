//! How obstacles are rewarded, the same for both scenarios (paper Eq. 3).

use serde::{Deserialize, Serialize};

use super::checks::non_negative;
use crate::sim::SimError;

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
        non_negative("rewards.collision_penalty", self.collision_penalty)?;
        non_negative("rewards.speed_penalty", self.speed_penalty)?;
        non_negative("rewards.time_penalty", self.time_penalty)
    }
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self { beta: 0.5, collision_penalty: 1.0, energy_saving: false, speed_penalty: 1.0, time_penalty: 0.0 }
    }
}
