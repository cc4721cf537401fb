//! One world of the daemon: a scenario plus its episode bookkeeping, and the conversions between
//! the scenario and the wire (specs, flat observation rows, action rows, state arrays).

use envopt_protocol::{Array, EpisodeSummary, ErrorCode, Mode, Spec, StepInfo, WorldOutcome, WorldRef};

use crate::scenarios::offline_grid::Phase;
use crate::scenarios::{Action, AnyScenario, GridMove, Scenario, ScenarioConfig, ScenarioKind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use super::decentralized::Decentral;
use super::timing::Meter;
use super::world_spec::spec_of;
use crate::sim::Vec2;

pub use super::request::RequestError;

/// The id in an empty neighbour slot of an observation message (`u32::MAX`).
pub const NO_NEIGHBOUR: u32 = u32::MAX;

/// Slack on the per-component action bound, for f32 round trips of exactly ±max.
const BOUND_SLACK: f32 = 1e-6;

pub struct WorldEntry {
    pub id: String,
    pub scenario: AnyScenario,
    pub spec: Spec,
    /// Resets so far (0: never reset; the current episode's id otherwise).
    pub episode: u64,
    pub seed: u64,
    pub ready: bool,
    pub mode: Mode,
    /// Decentralized modes only.
    pub decentral: Option<Decentral>,
    /// The last centralized step, kept so that a client retrying after a lost reply gets the
    /// same reply again (cleared by a reset).
    pub last_step: Option<LastStep>,
    pub kind: ScenarioKind,
    /// The whole scenario config the world was built from (recordings store it).
    pub config: ScenarioConfig,
    /// Whether episodes are recorded; the current one, and the pieces of recordings waiting for
    /// the registry (chunks of [`recording::CHUNK_BYTES`](super::recording::CHUNK_BYTES)).
    pub record: bool,
    recording: Option<Recording>,
    pub recording_pieces: Vec<RecordingPiece>,
    /// Bytes of actions gathered before a chunk is handed over.
    pub record_chunk_bytes: usize,
    /// The lease holder named at creation (`None`: no lease).
    pub owner: Option<String>,
    /// When the world is closed unless its owner shows a token again (`None`: the owner is
    /// there, or there is no lease).
    pub lease_expires: Option<std::time::Instant>,
    /// What the current episode has cost, by part (a fresh meter at every reset, so that
    /// publications still queued from the last episode count there).
    pub meter: Meter,
}

/// A world's last centralized step: what it answered and what it replied.
pub struct LastStep {
    /// (episode, step) the actions answered.
    pub answered: (u64, u64),
    pub actions: Vec<f32>,
    pub outcome: WorldOutcome,
    pub observations: Vec<f32>,
    pub rewards: Vec<f32>,
    /// Observation rows.
    pub rows: u32,
    pub agents: u32,
}

impl LastStep {
    /// This world's share of a step reply.
    pub fn part(&self) -> envopt_protocol::step_reply::WorldPart<'_> {
        envopt_protocol::step_reply::WorldPart {
            outcome: &self.outcome,
            observations: &self.observations,
            rows: self.rows,
            rewards: &self.rewards,
            agents: self.agents,
        }
    }
}

/// An action block that [`WorldEntry::parse_actions`] accepted: the world was running and every
/// value finite and within bounds. Only such actions are applied, so nothing is checked twice.
/// It keeps the wire values, which a recording stores.
pub struct Checked {
    action: Action,
    values: Vec<f32>,
}

/// The episode being recorded (`envopt serve --record`): every action applied since the last
/// chunk was handed over and the state hash after it.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    pub seed: u64,
    pub actions: Vec<f32>,
    pub hashes: Vec<u64>,
    /// The episode's step at which `actions` starts.
    pub first_step: u64,
    /// Chunks handed over so far.
    pub handed: u64,
}

/// What a world hands the registry for its recording (see [`recording`](super::recording)).
#[derive(Clone, Debug)]
pub enum RecordingPiece {
    Chunk {
        episode: u64,
        chunk: Recording,
        last: bool,
    },
    /// The episode's recording was started on disk and will not end.
    Abort {
        episode: u64,
    },
}

impl LastStep {
    /// Whether a step request for this world repeats this step exactly.
    pub fn repeats(&self, r: &WorldRef, actions: &[f32]) -> bool {
        self.answered == (r.episode, r.step) && self.actions == actions
    }
}

/// Step outcome of one world.
pub struct WorldStep {
    /// Observation rows (empty for a decentralized world, which publishes messages instead).
    pub observations: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminated: bool,
    pub truncated: bool,
    pub info: StepInfo,
}

impl WorldEntry {
    pub fn new(id: &str, kind: ScenarioKind, config: &ScenarioConfig, mode: Mode) -> Result<Self, RequestError> {
        let scenario = AnyScenario::new(kind, config)?;
        let spec = spec_of(&scenario, mode);
        Ok(Self {
            id: id.into(),
            scenario,
            spec,
            episode: 0,
            seed: 0,
            ready: false,
            mode,
            decentral: None,
            last_step: None,
            kind,
            config: config.clone(),
            record: false,
            recording: None,
            recording_pieces: Vec::new(),
            record_chunk_bytes: super::recording::CHUNK_BYTES,
            owner: None,
            lease_expires: None,
            meter: Meter::default(),
        })
    }

    pub fn step_index(&self) -> u64 {
        match &self.scenario {
            AnyScenario::Online(s) => s.world().step_index as u64,
            // Offline: design turns and navigation count as one step each.
            AnyScenario::Offline(s) => match s.phase() {
                Phase::Design { turn } => turn as u64,
                Phase::Navigate => (s.config.rounds * s.obstacle_cells().len()) as u64 + s.world().step_index as u64,
            },
        }
    }

    /// Starts an episode; returns its first observation rows.
    pub fn reset(&mut self, seed: u64) -> Result<Vec<f32>, RequestError> {
        let start = Instant::now();
        self.scenario.as_dyn_mut().reset(seed)?;
        self.abort_recording();
        self.meter = Meter::default();
        self.meter.0.reset(start.elapsed());
        self.episode += 1;
        self.seed = seed;
        self.ready = true;
        self.last_step = None;
        self.recording = self.record.then(|| Recording { seed, ..Default::default() });
        // A decentralized world's reset reply carries rows too, but its workers act on the
        // observation messages, which are what its meter counts.
        Ok(if self.decentral.is_some() { self.observations() } else { self.timed_observations() })
    }

    /// Drops the episode being recorded; its chunks already handed over are aborted.
    pub fn abort_recording(&mut self) {
        if let Some(r) = self.recording.take() {
            if r.handed > 0 {
                self.recording_pieces.push(RecordingPiece::Abort { episode: self.episode });
            }
        }
    }

    /// [`observations`](Self::observations), timed.
    fn timed_observations(&self) -> Vec<f32> {
        let start = Instant::now();
        let rows = self.observations();
        self.meter.0.observations(start.elapsed());
        rows
    }

    /// Observation rows, flattened.
    pub fn observations(&self) -> Vec<f32> {
        match &self.scenario {
            AnyScenario::Online(s) => {
                let layout = s.config.observation_layout();
                let mut out = Vec::with_capacity(layout.flat_len() * s.num_obstacles());
                for j in 0..s.num_obstacles() {
                    s.observe(j).to_flat(layout, &mut out);
                }
                out
            }
            AnyScenario::Offline(s) => s.grid_observation(),
        }
    }

    /// One obstacle's observation row (decentralized modes; online only).
    pub fn observation_row(&self, obstacle: usize) -> Vec<f32> {
        self.local_observation(obstacle).0
    }

    /// One obstacle's observation row and the ids of the obstacles it lists, in the order of the
    /// row's obstacle slots, [`NO_NEIGHBOUR`] in the empty ones (online; offline: no ids).
    pub fn local_observation(&self, obstacle: usize) -> (Vec<f32>, Vec<u32>) {
        match &self.scenario {
            AnyScenario::Online(s) => {
                let layout = s.config.observation_layout();
                let o = s.observe(obstacle);
                let mut out = Vec::new();
                o.to_flat(layout, &mut out);
                let mut ids = vec![NO_NEIGHBOUR; layout.max_obstacles];
                for (slot, &id) in ids.iter_mut().zip(&o.obstacle_ids) {
                    *slot = id as u32;
                }
                (out, ids)
            }
            AnyScenario::Offline(s) => (s.grid_observation(), Vec::new()),
        }
    }

    /// Agents plus obstacles (what the daemon's limits count).
    pub fn bodies(&self) -> usize {
        let w = self.scenario.as_dyn().world();
        // Before the first reset the world is empty: count what the config asks for.
        let asked = match &self.scenario {
            AnyScenario::Online(s) => s.config.total_agents() + s.config.total_obstacles(),
            AnyScenario::Offline(s) => s.config.agents + s.config.obstacles,
        };
        asked.max(w.agents.len() + w.obstacles.len())
    }

    /// Body-steps the next step may simulate: one step online; offline, the last design turn
    /// runs the whole navigation.
    pub fn work_of_next_step(&self) -> u64 {
        let bodies = self.bodies() as u64;
        match &self.scenario {
            AnyScenario::Online(_) => bodies,
            AnyScenario::Offline(s) => match s.phase() {
                Phase::Design { turn } if turn + 1 < s.config.rounds * s.obstacle_cells().len() => 1,
                _ => bodies * u64::from(s.config.max_steps.max(1)),
            },
        }
    }

    /// Keeps a step's reply for a retry of the same request.
    pub fn remember(&mut self, r: &WorldRef, actions: &[f32], s: WorldStep) {
        self.last_step = Some(LastStep {
            answered: (r.episode, r.step),
            actions: actions.to_vec(),
            outcome: WorldOutcome {
                episode: self.episode,
                step: self.step_index(),
                terminated: s.terminated,
                truncated: s.truncated,
                info: s.info,
            },
            observations: s.observations,
            rewards: s.rewards,
            rows: self.spec.observation.rows,
            agents: self.spec.agents,
        });
    }

    /// Fails unless an episode is running: the world was reset and its episode is not over.
    pub fn check_running(&self) -> Result<(), RequestError> {
        if !self.ready {
            return Err(RequestError::new(ErrorCode::NotReady, format!("world {:?} has not been reset", self.id)));
        }
        if self.scenario.as_dyn().done() {
            return Err(RequestError::new(
                ErrorCode::NotReady,
                format!("world {:?}: episode {} is over; reset first", self.id, self.episode),
            ));
        }
        Ok(())
    }

    /// Checks one obstacle's action row (decentralized modes) with the same rules as a whole
    /// block, and returns its desired velocity.
    pub fn parse_obstacle_action(&self, obstacle: u32, values: &[f32]) -> Result<Vec2, RequestError> {
        self.check_running()?;
        let width = self.spec.action.width as usize;
        if values.len() != width {
            return Err(RequestError::new(
                ErrorCode::InvalidAction,
                format!("expected {width} values, got {}", values.len()),
            ));
        }
        self.check_values(values, obstacle as usize)?;
        Ok(Vec2::new(values[0] as f64, values[1] as f64))
    }

    /// Finite, and (online) within the action bounds; `first` is the obstacle of `values[0]`.
    fn check_values(&self, values: &[f32], first: usize) -> Result<(), RequestError> {
        let a = &self.spec.action;
        let obstacle = |k: usize| first + k / a.width as usize;
        if let Some(k) = values.iter().position(|v| !v.is_finite()) {
            return Err(RequestError::new(
                ErrorCode::InvalidAction,
                format!("world {:?}: action of obstacle {} is not finite ({})", self.id, obstacle(k), values[k]),
            ));
        }
        if let AnyScenario::Online(_) = &self.scenario {
            let (low, high) = (a.low.unwrap_or(f32::NEG_INFINITY), a.high.unwrap_or(f32::INFINITY));
            if let Some(k) = values.iter().position(|v| *v < low - BOUND_SLACK || *v > high + BOUND_SLACK) {
                return Err(RequestError::new(
                    ErrorCode::InvalidAction,
                    format!(
                        "world {:?}: action of obstacle {} is {}, outside [{low}, {high}]",
                        self.id,
                        obstacle(k),
                        values[k]
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Checks an action block without touching the world: the episode is running, the block
    /// has the spec's shape, and every value is finite and within bounds.
    pub fn parse_actions(&self, values: &[f32]) -> Result<Checked, RequestError> {
        self.check_running()?;
        let a = &self.spec.action;
        let expected = (a.rows * a.width) as usize;
        if values.len() != expected {
            return Err(RequestError::new(
                ErrorCode::InvalidAction,
                format!(
                    "world {:?}: expected {} action values ({} rows × {}), got {}",
                    self.id,
                    expected,
                    a.rows,
                    a.width,
                    values.len()
                ),
            ));
        }
        self.check_values(values, 0)?;
        match &self.scenario {
            AnyScenario::Online(_) => {
                let v = values.chunks_exact(2).map(|c| Vec2::new(c[0] as f64, c[1] as f64)).collect();
                Ok(Checked { action: Action::Velocities(v), values: values.to_vec() })
            }
            AnyScenario::Offline(s) => {
                if s.phase() == Phase::Navigate {
                    return Ok(Checked { action: Action::Wait, values: values.to_vec() });
                }
                let v = values[0];
                match (v.fract() == 0.0).then(|| GridMove::from_index(v as u32)).flatten() {
                    Some(m) if v >= 0.0 => Ok(Checked { action: Action::Move(m), values: values.to_vec() }),
                    _ => Err(RequestError::new(
                        ErrorCode::InvalidAction,
                        format!("world {:?}: move index {v} is not one of 0..5", self.id),
                    )),
                }
            }
        }
    }

    /// The velocities a decentralized world steps with (each one checked as it arrived, the
    /// rest defaults), once the episode is known to run.
    pub fn check_velocities(&self, velocities: Vec<Vec2>) -> Result<Checked, RequestError> {
        self.check_running()?;
        // Every velocity came from f32 values (or is zero): the f32s are exact.
        let values = velocities.iter().flat_map(|v| [v.x as f32, v.y as f32]).collect();
        Ok(Checked { action: Action::Velocities(velocities), values })
    }

    /// Applies a checked action. Offline: when the design phase ends, the navigation runs to its
    /// end within this step.
    pub fn apply(&mut self, action: &Checked) -> Result<WorldStep, RequestError> {
        self.apply_unless(action, &AtomicBool::new(false))
    }

    /// [`apply`](Self::apply), giving up (with `shutting_down`) when `cancel` is set during an
    /// offline navigation: the daemon sets it when it stops, so that a long request does not
    /// hold up its exit. The world is then left mid-episode.
    pub fn apply_unless(&mut self, action: &Checked, cancel: &AtomicBool) -> Result<WorldStep, RequestError> {
        let start = Instant::now();
        let mut t = self.scenario.as_dyn_mut().step(&action.action)?;
        let mut info = StepInfo::default();
        if let AnyScenario::Offline(s) = &mut self.scenario {
            while s.phase() == Phase::Navigate && !(t.terminated || t.truncated) {
                if cancel.load(Ordering::Relaxed) {
                    return Err(RequestError::new(ErrorCode::ShuttingDown, "the daemon is shutting down"));
                }
                t = s.step(&Action::Wait)?;
            }
        }
        self.meter.0.step(start.elapsed());
        if let AnyScenario::Online(s) = &self.scenario {
            let r = s.last_report();
            info.blocked = r.blocked.iter().enumerate().filter(|(_, b)| **b).map(|(j, _)| j as u32).collect();
            info.agent_agent_overlaps = r.agent_agent_overlaps;
            info.agent_obstacle_overlaps = r.agent_obstacle_overlaps;
            info.arrived = r.arrived.iter().map(|&i| i as u32).collect();
        }
        if t.terminated || t.truncated {
            let mut s = EpisodeSummary { seed: self.seed, ..self.scenario.as_dyn().metrics() };
            if let Some(dc) = &self.decentral {
                s.defaulted = dc.defaulted().to_vec();
            }
            info.episode = Some(s);
        }
        info.state_hash = self.scenario.as_dyn().world().state_hash();
        if let Some(r) = self.recording.as_mut() {
            r.actions.extend_from_slice(&action.values);
            r.hashes.push(info.state_hash);
            let last = t.terminated || t.truncated;
            if last || r.actions.len() * 4 >= self.record_chunk_bytes {
                let chunk = Recording {
                    seed: r.seed,
                    actions: std::mem::take(&mut r.actions),
                    hashes: std::mem::take(&mut r.hashes),
                    first_step: r.first_step,
                    handed: 0,
                };
                r.first_step += chunk.hashes.len() as u64;
                r.handed += 1;
                self.recording_pieces.push(RecordingPiece::Chunk { episode: self.episode, chunk, last });
                if last {
                    self.recording = None;
                }
            }
        }
        Ok(WorldStep {
            // A decentralized step publishes observation messages instead (built and timed there).
            observations: if self.decentral.is_some() { Vec::new() } else { self.timed_observations() },
            rewards: t.rewards.iter().map(|&r| r as f32).collect(),
            terminated: t.terminated,
            truncated: t.truncated,
            info,
        })
    }

    /// The `agents` and `obstacles` arrays of a state message.
    pub fn state_arrays(&self) -> [Array; 2] {
        let w = self.scenario.as_dyn().world();
        let agents: Vec<f32> = w
            .agents
            .iter()
            .flat_map(|a| [a.position.x, a.position.y, a.velocity.x, a.velocity.y, a.radius, a.goal.x, a.goal.y])
            .map(|v| v as f32)
            .collect();
        let obstacles: Vec<f32> = w
            .obstacles
            .iter()
            .flat_map(|o| {
                [
                    o.rect.center.x,
                    o.rect.center.y,
                    o.velocity.x,
                    o.velocity.y,
                    o.rect.half_extents.x,
                    o.rect.half_extents.y,
                ]
            })
            .map(|v| v as f32)
            .collect();
        [
            Array::f32("agents", &[w.agents.len() as u32, 7], &agents),
            Array::f32("obstacles", &[w.obstacles.len() as u32, 6], &obstacles),
        ]
    }
}
