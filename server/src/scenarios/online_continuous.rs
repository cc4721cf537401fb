//! The online scenario (paper §V-B): continuous space, obstacles move while the agents move.
//!
//! Agents start in a start region and head for goals in a goal region with ORCA; between the
//! regions lies a band of square obstacles placed at random. Each step every obstacle asks for a
//! desired velocity, which its actuator reaches within the acceleration limit (0.1 per step per
//! step, as in the paper). The episode ends when every agent has arrived (terminated) or after
//! `max_steps` (truncated).
//!
//! Rewards (paper Eq. 3): r_oj = team + β · local_j, with
//! - team = (1/n) Σ_i ((d_i − p_i)/‖d_i − p_i‖ · v_i) / v_max — the paper prints (p_i − d_i),
//!   which would reward moving *away* from the goal while its text says the reward "rewards fast
//!   movements towards the destination"; we use (d_i − p_i). Agents that had already arrived
//!   contribute 0. With `time_penalty` (ours, default 0) every agent not yet arrived also
//!   contributes −time_penalty / n per step.
//! - local_j = −collision_penalty · (stopped moves + agents overlapping obstacle j)
//!   − [energy_saving] speed_penalty · ‖u_j‖ / u_max.

use serde::{Deserialize, Serialize};

use super::checks::{count_in_range, non_negative, positive, MAX_BODIES, MAX_THREADS};
use super::kind::ScenarioKind;
use super::observation::{observe, LocalObservation, NeighbourIndex, ObservationLayout};
use super::online_world::{build_world, Tiling};
use super::placement::Region;
use super::rewards::RewardConfig;
use super::scenario::{Action, Scenario, Transition};
use crate::completeness::Regions;
use crate::metrics::{self, EpisodeSummary};
use crate::sim::{OrcaParams, Rect, SimError, StepReport, Vec2, World};

/// Parameters of the online scenario. The paper fixes the acceleration limit (0.1), the
/// communication radius (2) and the episode length (500); everything else is ours.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnlineConfig {
    /// Number of agents (default: 4).
    pub agents: usize,
    /// Number of obstacles (default: 10; the paper evaluates 10..18).
    pub obstacles: usize,
    /// World bounds (default: 0..10 × 0..10 m).
    pub bounds: Region,
    /// Where agents start (default: x 1..9, y 0..2).
    pub start_region: Region,
    /// Where goals lie (default: x 1..9, y 8..10).
    pub goal_region: Region,
    /// Where obstacles are placed at reset (default: x 0..10, y 2..8, between the regions).
    pub obstacle_region: Region,
    /// Obstacle width and height (m) (default: [1.0, 1.0]).
    pub obstacle_size: [f64; 2],
    /// Minimum gap between obstacles at placement (m) (default: 0.1).
    pub obstacle_gap: f64,
    /// Agent radius (m) (default: 0.2).
    pub agent_radius: f64,
    /// Agent speed limit (m/s) (default: 0.1 = 0.1 per step, as in the paper).
    pub agent_max_speed: f64,
    /// Agent preferred speed (m/s) (default: 0.1).
    pub agent_pref_speed: f64,
    /// Arrival distance (m) (default: 0.05).
    pub goal_tolerance: f64,
    /// Obstacle speed limit (m/s) (default: 0.1).
    pub obstacle_max_speed: f64,
    /// Obstacle acceleration limit (m/s²) (default: 0.1, the paper's "maximal acceleration").
    pub obstacle_max_accel: f64,
    /// Communication radius of an obstacle's local observation (m) (default: 2.0).
    pub communication_radius: f64,
    /// Agents listed in a local observation at most (default: 4).
    pub max_observed_agents: usize,
    /// Other obstacles listed in a local observation at most (default: 8).
    pub max_observed_obstacles: usize,
    /// Episode length in steps (default: 500).
    pub max_steps: u32,
    /// Integration step (s) (default: 1.0).
    pub time_step: f64,
    /// The agents' planner (default: neighbour distance 2, 10 neighbours, horizons 10 s / 5 s).
    pub orca: OrcaParams,
    /// Planner threads; results are identical for any value (default: 1).
    pub threads: usize,
    /// Fixed start positions instead of random ones (default: none).
    pub starts: Option<Vec<[f64; 2]>>,
    /// Fixed goal positions instead of random ones (default: none).
    pub goals: Option<Vec<[f64; 2]>>,
    /// Copies ("tiles") of the arena side by side along x, each with `agents` agents and
    /// `obstacles` obstacles drawn as in one arena: k tiles make a world k times larger in area
    /// with k times the bodies at the same density (see `online_world`). Not with `starts` or
    /// `goals` (default: 1).
    pub scale: usize,
}

impl Default for OnlineConfig {
    fn default() -> Self {
        Self {
            agents: 4,
            obstacles: 10,
            bounds: Region::new([0.0, 0.0], [10.0, 10.0]),
            start_region: Region::new([1.0, 0.0], [9.0, 2.0]),
            goal_region: Region::new([1.0, 8.0], [9.0, 10.0]),
            obstacle_region: Region::new([0.0, 2.0], [10.0, 8.0]),
            obstacle_size: [1.0, 1.0],
            obstacle_gap: 0.1,
            agent_radius: 0.2,
            agent_max_speed: 0.1,
            agent_pref_speed: 0.1,
            goal_tolerance: 0.05,
            obstacle_max_speed: 0.1,
            obstacle_max_accel: 0.1,
            communication_radius: 2.0,
            max_observed_agents: 4,
            max_observed_obstacles: 8,
            max_steps: 500,
            time_step: 1.0,
            orca: OrcaParams::default(),
            threads: 1,
            starts: None,
            goals: None,
            scale: 1,
        }
    }
}

/// Checks explicit positions: inside `region` (with the agent's radius) and not overlapping.
pub(super) fn check_positions(
    field: &str,
    points: &[[f64; 2]],
    count: usize,
    radius: f64,
    region: &Rect,
) -> Result<Vec<Vec2>, SimError> {
    if points.len() != count {
        return Err(SimError::config(field, format!("lists {} positions for {count} agents", points.len())));
    }
    let pts: Vec<Vec2> = points.iter().map(|p| Vec2::new(p[0], p[1])).collect();
    for (i, p) in pts.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && region.contains_disc(*p, radius)) {
            return Err(SimError::config(
                format!("{field}[{i}]"),
                format!("({}, {}) does not lie inside its region", p.x, p.y),
            ));
        }
        for (k, q) in pts[..i].iter().enumerate() {
            if (p - q).norm() < 2.0 * radius {
                return Err(SimError::config(format!("{field}[{i}]"), format!("overlaps {field}[{k}]")));
            }
        }
    }
    Ok(pts)
}

impl OnlineConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        count_in_range("online.agents", self.agents, false, MAX_BODIES)?;
        count_in_range("online.obstacles", self.obstacles, true, MAX_BODIES)?;
        count_in_range("online.threads", self.threads, false, MAX_THREADS)?;
        count_in_range("online.max_observed_agents", self.max_observed_agents, true, 1024)?;
        count_in_range("online.max_observed_obstacles", self.max_observed_obstacles, true, 1024)?;
        self.bounds.validate("online.bounds")?;
        self.start_region.validate("online.start_region")?;
        self.goal_region.validate("online.goal_region")?;
        self.obstacle_region.validate("online.obstacle_region")?;
        positive("online.obstacle_size[0]", self.obstacle_size[0])?;
        positive("online.obstacle_size[1]", self.obstacle_size[1])?;
        non_negative("online.obstacle_gap", self.obstacle_gap)?;
        positive("online.agent_radius", self.agent_radius)?;
        positive("online.agent_max_speed", self.agent_max_speed)?;
        positive("online.agent_pref_speed", self.agent_pref_speed)?;
        non_negative("online.goal_tolerance", self.goal_tolerance)?;
        non_negative("online.obstacle_max_speed", self.obstacle_max_speed)?;
        non_negative("online.obstacle_max_accel", self.obstacle_max_accel)?;
        positive("online.communication_radius", self.communication_radius)?;
        positive("online.time_step", self.time_step)?;
        positive("online.orca.neighbor_dist", self.orca.neighbor_dist)?;
        positive("online.orca.time_horizon", self.orca.time_horizon)?;
        positive("online.orca.time_horizon_obst", self.orca.time_horizon_obst)?;
        if self.max_steps == 0 {
            return Err(SimError::config("online.max_steps", "must be at least 1"));
        }
        if self.start_region.rect().aabb_near(&self.goal_region.rect(), 0.0) {
            return Err(SimError::config(
                "online.goal_region",
                "must not overlap online.start_region (the theorems assume S ∩ D = ∅)",
            ));
        }
        let b = self.bounds.rect();
        for (name, r) in [
            ("online.start_region", &self.start_region),
            ("online.goal_region", &self.goal_region),
            ("online.obstacle_region", &self.obstacle_region),
        ] {
            if !b.contains_rect(&r.rect()) {
                return Err(SimError::config(name, "must lie inside online.bounds"));
            }
        }
        self.validate_scale()?;
        if let Some(s) = &self.starts {
            check_positions("online.starts", s, self.agents, self.agent_radius, &self.start_region.rect())?;
        }
        if let Some(g) = &self.goals {
            check_positions("online.goals", g, self.agents, self.agent_radius, &self.goal_region.rect())?;
        }
        Ok(())
    }

    /// `online.scale`: at least 1, with random starts and goals, and small enough that the
    /// bodies and the widened bounds stay within the limits every config is held to.
    fn validate_scale(&self) -> Result<(), SimError> {
        let most = MAX_BODIES / self.agents.max(self.obstacles).max(1);
        count_in_range("online.scale", self.scale, false, most)?;
        if self.scale > 1 && (self.starts.is_some() || self.goals.is_some()) {
            return Err(SimError::config(
                "online.scale",
                "must be 1 with online.starts or online.goals (they place the agents of one arena)",
            ));
        }
        let right = self.world_bounds().max[0];
        if right.is_nan() || right.abs() > super::checks::MAX_COORDINATE {
            return Err(SimError::config(
                "online.scale",
                format!("widens online.bounds to x = {right}, beyond {:e}", super::checks::MAX_COORDINATE),
            ));
        }
        Ok(())
    }

    /// How the arena is tiled (`scale` copies of `bounds` along x).
    pub fn tiling(&self) -> Tiling {
        Tiling::of(self)
    }

    /// The world's bounds: `bounds` widened over every tile.
    pub fn world_bounds(&self) -> Region {
        self.tiling().widen(&self.bounds)
    }

    /// Agents of the whole world (`scale × agents`).
    pub fn total_agents(&self) -> usize {
        self.agents.saturating_mul(self.scale.max(1))
    }

    /// Obstacles of the whole world (`scale × obstacles`).
    pub fn total_obstacles(&self) -> usize {
        self.obstacles.saturating_mul(self.scale.max(1))
    }

    pub fn observation_layout(&self) -> ObservationLayout {
        ObservationLayout { max_agents: self.max_observed_agents, max_obstacles: self.max_observed_obstacles }
    }

    /// A bound on the magnitude of every observation value and every state value, from the
    /// geometry (the spec's `low` = −bound, `high` = bound). Everything starts inside `bounds`;
    /// in `max_steps` steps nothing moves farther than `reach` (the faster of the two speed
    /// limits over the episode's time, doubled for displacement by contact). So an absolute
    /// position is within `extent + reach`, a goal offset within the diagonal plus `reach`, a
    /// neighbour within the communication radius, and speeds, sizes and masks are smaller.
    pub fn value_bound(&self) -> f64 {
        let bounds = self.world_bounds();
        let (lo, hi) = (bounds.min, bounds.max);
        let extent = lo.iter().chain(hi.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
        let diagonal = (hi[0] - lo[0]).hypot(hi[1] - lo[1]);
        let reach =
            2.0 * f64::from(self.max_steps) * self.time_step * self.agent_max_speed.max(self.obstacle_max_speed);
        let sizes = self.obstacle_size[0].max(self.obstacle_size[1]) + self.agent_radius;
        (extent + diagonal + reach + self.communication_radius + sizes + 1.0).ceil()
    }
}

pub struct OnlineContinuous {
    pub config: OnlineConfig,
    pub rewards: RewardConfig,
    world: World,
    /// Where the bodies of `world` are, for the observations (rebuilt with every change).
    index: NeighbourIndex,
    seed: u64,
    terminated: bool,
    truncated: bool,
    last_report: StepReport,
}

impl OnlineContinuous {
    pub fn new(config: OnlineConfig, rewards: RewardConfig) -> Result<Self, SimError> {
        config.validate()?;
        rewards.validate()?;
        let world = build_world(&config, 0)?;
        let mut index = NeighbourIndex::default();
        index.rebuild(&world, config.communication_radius);
        Ok(Self {
            config,
            rewards,
            world,
            index,
            seed: 0,
            terminated: false,
            truncated: false,
            last_report: StepReport::default(),
        })
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn last_report(&self) -> &StepReport {
        &self.last_report
    }

    /// Obstacle `j`'s local observation.
    pub fn observe(&self, j: usize) -> LocalObservation {
        observe(&self.world, &self.index, j, self.config.communication_radius, self.config.observation_layout())
    }

    /// Team reward of the transition from `before` (agent positions and arrival before the step).
    fn team_reward(&self, before: &[(Vec2, bool)]) -> f64 {
        let n = self.world.agents.len() as f64;
        self.world
            .agents
            .iter()
            .zip(before)
            .map(|(a, &(p, was_arrived))| {
                let to_goal = a.goal - p;
                let dist = to_goal.norm();
                if was_arrived || dist < 1e-12 {
                    return 0.0;
                }
                // Velocity that moved the agent this step (a just-arrived agent's stored
                // velocity is already zeroed).
                let v = (a.position - p) / self.config.time_step;
                to_goal.dot(&v) / dist / a.max_speed - self.rewards.time_penalty
            })
            .sum::<f64>()
            / n
    }
}

impl Scenario for OnlineContinuous {
    fn kind(&self) -> ScenarioKind {
        ScenarioKind::OnlineContinuous
    }

    fn reset(&mut self, seed: u64) -> Result<(), SimError> {
        self.world = build_world(&self.config, seed)?;
        self.index.rebuild(&self.world, self.config.communication_radius);
        self.seed = seed;
        self.terminated = false;
        self.truncated = false;
        self.last_report = StepReport::default();
        Ok(())
    }

    fn world(&self) -> &World {
        &self.world
    }

    fn step(&mut self, action: &Action) -> Result<Transition, SimError> {
        if self.done() {
            return Err(SimError::EpisodeOver);
        }
        let Action::Velocities(desired) = action else {
            return Err(SimError::InvalidAction {
                obstacle: 0,
                reason: "the online scenario takes one desired velocity per obstacle".into(),
            });
        };
        let before: Vec<(Vec2, bool)> = self.world.agents.iter().map(|a| (a.position, a.arrived())).collect();
        let report = self.world.step(desired)?;
        self.index.rebuild(&self.world, self.config.communication_radius);
        let team = self.team_reward(&before);
        let rw = &self.rewards;
        let rewards = self
            .world
            .obstacles
            .iter()
            .enumerate()
            .map(|(j, o)| {
                let collisions = report.blocked[j] as u32 + report.obstacle_contacts[j];
                let mut local = -rw.collision_penalty * collisions as f64;
                if rw.energy_saving && o.max_speed > 0.0 {
                    local -= rw.speed_penalty * o.velocity.norm() / o.max_speed;
                }
                team + rw.beta * local
            })
            .collect();
        self.terminated = self.world.all_arrived();
        self.truncated = !self.terminated && self.world.step_index >= self.config.max_steps;
        self.last_report = report;
        Ok(Transition { rewards, terminated: self.terminated, truncated: self.truncated })
    }

    fn done(&self) -> bool {
        self.terminated || self.truncated
    }

    fn metrics(&self) -> EpisodeSummary {
        metrics::from_world(&self.world, self.world.step_index)
    }

    fn regions(&self) -> Regions {
        let c = &self.config;
        Regions {
            environment: c.world_bounds().rect(),
            starts: c.tiling().every_tile(&c.start_region),
            goals: c.tiling().every_tile(&c.goal_region),
            obstacles: self.world.obstacles.iter().map(|o| o.rect).collect(),
            agent_radii: self.world.agents.iter().map(|a| a.radius).collect(),
            agent_max_speed: c.agent_max_speed,
            obstacle_max_speed: c.obstacle_max_speed,
        }
    }
}
