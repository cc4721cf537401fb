//! The worlds of one namespace and the handling of control requests: a pure function from a
//! decoded request to one reply frame plus the messages to publish, so that it can be tested
//! without a network.

use std::collections::BTreeMap;

use envopt_protocol::{keys, Array, Body, ErrorCode, Frame, Mode, WorldOutcome, WorldRef, PROTOCOL_VERSION};
use rayon::prelude::*;

use super::world_entry::{RequestError, WorldEntry, WorldStep};
use crate::scenarios::{ScenarioConfig, ScenarioKind};

/// At most this many worlds per namespace.
pub const MAX_WORLDS: usize = 4096;
/// Batches of at least this many worlds step in parallel. Between requests rayon's workers go
/// to sleep, and waking them costs more than it saves for small batches: on 2 cores, 64 worlds
/// (0.3 ms of stepping) took p50 0.32–0.41 ms sequentially and 0.45–0.50 ms in parallel when
/// batches came 1.5 ms apart, as a learner's requests do (December 2026).
const PARALLEL_BATCH: usize = 128;

/// Capabilities announced in the hello reply.
pub const CAPABILITIES: [&str; 4] = ["batch_step", "lockstep", "realtime", "state"];

/// Where a request arrived.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Scope {
    Namespace,
    World(String),
}

/// A message to publish after replying.
#[derive(Clone, Debug, PartialEq)]
pub struct Publication {
    pub key: String,
    pub frame: Frame,
    /// Monitoring data (state) may be dropped under congestion; the rest may not.
    pub droppable: bool,
}

pub struct Registry {
    pub namespace: String,
    pub worlds: BTreeMap<String, WorldEntry>,
    /// Scenario defaults for worlds created without a config of their own.
    pub defaults: ScenarioConfig,
    /// Publish the full state after every step.
    pub publish_state: bool,
    /// Whether anybody subscribes to a state key of the namespace now (kept by the serve loop;
    /// without subscribers the state frames are not even built).
    pub state_wanted: bool,
    /// Mode of worlds created without one.
    pub default_mode: Mode,
    pub default_deadline: std::time::Duration,
    pub default_period: std::time::Duration,
    /// Last episode id of every closed world name.
    retired: BTreeMap<String, u64>,
}

fn error_frame(world: &str, e: RequestError) -> Frame {
    Frame::new(world, 0, 0, Body::Error { code: e.code, message: e.message })
}

impl Registry {
    pub fn new(namespace: &str, defaults: ScenarioConfig) -> Self {
        Self {
            namespace: namespace.into(),
            worlds: BTreeMap::new(),
            defaults,
            publish_state: true,
            state_wanted: true,
            default_mode: Mode::Centralized,
            default_deadline: super::decentralized::DEFAULT_DEADLINE,
            default_period: super::decentralized::DEFAULT_PERIOD,
            retired: BTreeMap::new(),
        }
    }

    /// Handles one request; always one reply.
    pub fn handle(&mut self, scope: &Scope, request: Frame) -> (Frame, Vec<Publication>) {
        let world = match scope {
            Scope::Namespace => String::new(),
            Scope::World(w) => w.clone(),
        };
        match self.dispatch(scope, request) {
            Ok(r) => r,
            Err(e) => {
                let mut f = error_frame(&world, e);
                // Let the client resynchronise: the world's current episode and step.
                if let Some(w) = self.worlds.get(&world) {
                    f.header.episode = w.episode;
                    f.header.step = w.step_index();
                }
                (f, Vec::new())
            }
        }
    }

    fn entry(&mut self, world: &str) -> Result<&mut WorldEntry, RequestError> {
        let ns = self.namespace.clone();
        self.worlds.get_mut(world).ok_or_else(|| {
            RequestError::new(ErrorCode::WorldNotFound, format!("no world {world:?} in namespace {ns:?}"))
        })
    }

    fn dispatch(&mut self, scope: &Scope, request: Frame) -> Result<(Frame, Vec<Publication>), RequestError> {
        let Frame { header, arrays } = request;
        if let Scope::World(w) = scope {
            if !header.world.is_empty() && &header.world != w {
                return Err(RequestError::new(
                    ErrorCode::InvalidRequest,
                    format!("header names world {:?} but the request was sent to {w:?}", header.world),
                ));
            }
        }
        let request_frame = Frame { header: header.clone(), arrays };
        match (scope, header.body) {
            (Scope::Namespace, Body::Hello { .. }) => Ok((
                Frame::new(
                    "",
                    0,
                    0,
                    Body::HelloReply {
                        daemon: format!("envopt {} (protocol {PROTOCOL_VERSION})", env!("CARGO_PKG_VERSION")),
                        capabilities: CAPABILITIES.iter().map(|s| s.to_string()).collect(),
                        namespace: self.namespace.clone(),
                        worlds: self.worlds.keys().cloned().collect(),
                    },
                ),
                Vec::new(),
            )),
            (Scope::Namespace, Body::List) => Ok((
                Frame::new("", 0, 0, Body::ListReply { worlds: self.worlds.keys().cloned().collect() }),
                Vec::new(),
            )),
            (Scope::Namespace, Body::Create { world, scenario, config, mode, deadline_ms, period_ms }) => {
                let mode = mode.unwrap_or(self.default_mode);
                let deadline = deadline_ms.map(std::time::Duration::from_millis).unwrap_or(self.default_deadline);
                let period = period_ms.map(std::time::Duration::from_millis).unwrap_or(self.default_period);
                self.create(&world, &scenario, config.as_deref(), mode, deadline, period)
            }
            (Scope::World(w), Body::Reset { seed }) => self.reset(w, seed),
            (Scope::World(w), Body::Spec) => {
                let e = self.entry(w)?;
                Ok((Frame::new(w, e.episode, e.step_index(), Body::SpecReply { spec: e.spec.clone() }), Vec::new()))
            }
            (Scope::World(w), Body::State) => {
                // A snapshot on request (renderers); the same message as on `…/state`.
                let e = self.entry(w)?;
                let [agents, obstacles] = e.state_arrays();
                Ok((Frame::new(w, e.episode, e.step_index(), Body::State).with(agents).with(obstacles), Vec::new()))
            }
            (Scope::World(w), Body::Close) => {
                self.entry(w)?;
                if let Some(e) = self.worlds.remove(w) {
                    self.retired.insert(w.clone(), e.episode);
                }
                Ok((Frame::new(w, 0, 0, Body::Closed), Vec::new()))
            }
            (Scope::World(w), Body::Step { worlds }) => {
                if worlds.len() != 1 || &worlds[0].world != w {
                    return Err(RequestError::new(ErrorCode::InvalidRequest, format!("a step sent to world {w:?} must name exactly that world; batch steps go to the namespace key")));
                }
                self.step(&worlds, &request_frame)
            }
            (Scope::Namespace, Body::Step { worlds }) => self.step(&worlds, &request_frame),
            (scope, body) => Err(RequestError::new(
                ErrorCode::UnexpectedMessage,
                format!(
                    "a {:?} message is not served at the {} control key",
                    body.kind(),
                    match scope {
                        Scope::Namespace => "namespace",
                        Scope::World(_) => "world",
                    }
                ),
            )),
        }
    }

    fn create(
        &mut self,
        world: &str,
        scenario: &str,
        config: Option<&str>,
        mode: Mode,
        deadline: std::time::Duration,
        period: std::time::Duration,
    ) -> Result<(Frame, Vec<Publication>), RequestError> {
        if deadline.is_zero() || period.is_zero() || deadline.as_secs() > 3600 || period.as_secs() > 3600 {
            return Err(RequestError::new(
                ErrorCode::InvalidRequest,
                "deadline_ms and period_ms must lie in 1..=3600000",
            ));
        }
        keys::world(world).map_err(|e| RequestError::new(ErrorCode::InvalidRequest, e.to_string()))?;
        if self.worlds.contains_key(world) {
            return Err(RequestError::new(
                ErrorCode::WorldExists,
                format!("world {world:?} exists already in namespace {:?}", self.namespace),
            ));
        }
        if self.worlds.len() >= MAX_WORLDS {
            return Err(RequestError::new(
                ErrorCode::InvalidRequest,
                format!("namespace {:?} holds the maximum of {MAX_WORLDS} worlds", self.namespace),
            ));
        }
        let kind: ScenarioKind = scenario.parse()?;
        if kind == ScenarioKind::OfflineGrid && mode != Mode::Centralized {
            return Err(RequestError::new(
                ErrorCode::InvalidRequest,
                "the offline scenario runs only in centralized mode (its obstacles take turns)",
            ));
        }
        let config = match config {
            Some(text) => ScenarioConfig::from_toml(text)?,
            None => self.defaults.clone(),
        };
        let mut entry = WorldEntry::new(world, kind, &config, mode)?;
        // Episode ids keep increasing across close and re-create of a name, so that messages
        // meant for the closed world are stale for the new one.
        entry.episode = self.retired.get(world).copied().unwrap_or(0);
        if mode != Mode::Centralized {
            entry.decentral =
                Some(super::decentralized::Decentral::new(mode, entry.spec.obstacles as usize, deadline, period));
        }
        let spec = entry.spec.clone();
        self.worlds.insert(world.to_string(), entry);
        Ok((Frame::new(world, 0, 0, Body::Created { spec }), Vec::new()))
    }

    fn reset(&mut self, world: &str, seed: u64) -> Result<(Frame, Vec<Publication>), RequestError> {
        let ns = self.namespace.clone();
        let e = self.entry(world)?;
        let obs = e.reset(seed)?;
        let o = &e.spec.observation;
        let reply = Frame::new(world, e.episode, 0, Body::ResetReply { spec: e.spec.clone() }).with(Array::f32(
            "observations",
            &[o.rows, o.width],
            &obs,
        ));
        let mut publications = Vec::new();
        if let Some(dc) = e.decentral.as_mut() {
            dc.arm(std::time::Instant::now(), false);
            dc.latest.iter_mut().for_each(|l| *l = (crate::sim::Vec2::zeros(), None));
            publications.extend(super::decentralized::observation_publications(&ns, e));
        }
        publications.extend(self.after_step(world, None));
        Ok((reply, publications))
    }

    /// Validates every world and action first, then steps them all (in parallel for large
    /// batches): either every world steps or none does.
    fn step(&mut self, refs: &[WorldRef], request: &Frame) -> Result<(Frame, Vec<Publication>), RequestError> {
        if refs.is_empty() {
            return Err(RequestError::new(ErrorCode::InvalidRequest, "a step names no world"));
        }
        let mut seen = std::collections::BTreeSet::new();
        for r in refs {
            if !seen.insert(r.world.as_str()) {
                return Err(RequestError::new(
                    ErrorCode::InvalidRequest,
                    format!("world {:?} is listed twice in one step", r.world),
                ));
            }
        }
        let actions = request
            .array("actions")
            .map_err(|e| RequestError::new(ErrorCode::InvalidAction, e.to_string()))?
            .to_f32()
            .map_err(|e| RequestError::new(ErrorCode::InvalidAction, e.to_string()))?;
        // Validate: ids, readiness, staleness, shapes and values.
        let mut parsed = Vec::with_capacity(refs.len());
        let mut offset = 0usize;
        for r in refs {
            let e = self.worlds.get(&r.world).ok_or_else(|| {
                RequestError::new(
                    ErrorCode::WorldNotFound,
                    format!("no world {:?} in namespace {:?}", r.world, self.namespace),
                )
            })?;
            if e.mode != Mode::Centralized {
                return Err(RequestError::new(
                    ErrorCode::UnexpectedMessage,
                    format!(
                        "world {:?} runs in {:?} mode: its actions arrive on {}",
                        r.world,
                        e.mode,
                        keys::action(&self.namespace, &r.world, 0).replace("/0", "/<obstacle>")
                    ),
                ));
            }
            if !e.ready {
                return Err(RequestError::new(ErrorCode::NotReady, format!("world {:?} has not been reset", r.world)));
            }
            if e.scenario.as_dyn().done() {
                return Err(RequestError::new(
                    ErrorCode::NotReady,
                    format!("world {:?}: episode {} is over; reset first", r.world, e.episode),
                ));
            }
            if r.episode != e.episode || r.step != e.step_index() {
                return Err(RequestError::new(
                    ErrorCode::StaleMessage,
                    format!(
                        "world {:?}: the actions answer episode {} step {}, the world is at episode {} step {}",
                        r.world,
                        r.episode,
                        r.step,
                        e.episode,
                        e.step_index()
                    ),
                ));
            }
            let n = (e.spec.action.rows * e.spec.action.width) as usize;
            let block = actions.get(offset..offset + n).ok_or_else(|| {
                RequestError::new(
                    ErrorCode::InvalidAction,
                    format!("the actions array holds {} values, fewer than the worlds listed need", actions.len()),
                )
            })?;
            parsed.push(e.parse_actions(block)?);
            offset += n;
            // One observations array for the whole batch: equal widths (checked before any
            // world steps, so that a refused batch changes nothing).
            if let Some(first) = self.worlds.get(&refs[0].world) {
                if e.spec.observation.width != first.spec.observation.width {
                    return Err(RequestError::new(
                        ErrorCode::InvalidRequest,
                        format!(
                            "a batch step needs equal observation widths; world {:?} differs from {:?}",
                            r.world, refs[0].world
                        ),
                    ));
                }
            }
        }
        if offset != actions.len() {
            return Err(RequestError::new(
                ErrorCode::InvalidAction,
                format!("the actions array holds {} values, the worlds listed need {offset}", actions.len()),
            ));
        }
        // Apply.
        let order: BTreeMap<&str, usize> = refs.iter().enumerate().map(|(i, r)| (r.world.as_str(), i)).collect();
        let mut selected: Vec<(usize, &mut WorldEntry)> =
            self.worlds.iter_mut().filter_map(|(k, e)| order.get(k.as_str()).map(|&i| (i, e))).collect();
        selected.sort_by_key(|(i, _)| *i);
        let run = |(i, e): &mut (usize, &mut WorldEntry)| e.apply(&parsed[*i]);
        let results: Vec<Result<WorldStep, RequestError>> = if selected.len() >= PARALLEL_BATCH {
            selected.par_iter_mut().map(run).collect()
        } else {
            selected.iter_mut().map(run).collect()
        };
        let mut outcomes = Vec::with_capacity(refs.len());
        let mut observations = Vec::new();
        let mut rewards = Vec::new();
        let mut rows = 0u32;
        let mut width = 0u32;
        for (r, result) in refs.iter().zip(results) {
            // Validation above makes failures here internal errors (worlds already stepped
            // cannot be rolled back, so say so).
            let s = result.map_err(|e| {
                RequestError::new(
                    ErrorCode::Internal,
                    format!("world {:?} failed after validation: {}", r.world, e.message),
                )
            })?;
            let e = &self.worlds[&r.world];
            rows += e.spec.observation.rows;
            width = e.spec.observation.width;
            observations.extend_from_slice(&s.observations);
            rewards.extend_from_slice(&s.rewards);
            outcomes.push(WorldOutcome {
                world: r.world.clone(),
                episode: e.episode,
                step: e.step_index(),
                terminated: s.terminated,
                truncated: s.truncated,
                info: s.info,
            });
        }
        let mut publications = Vec::new();
        for o in &outcomes {
            publications.extend(self.after_step(&o.world, o.info.episode.clone()));
        }
        let (world, episode, step) = if refs.len() == 1 {
            (outcomes[0].world.clone(), outcomes[0].episode, outcomes[0].step)
        } else {
            (String::new(), 0, 0)
        };
        let reward_count = rewards.len() as u32;
        let reply = Frame::new(&world, episode, step, Body::StepReply { worlds: outcomes })
            .with(Array::f32("observations", &[rows, width], &observations))
            .with(Array::f32("rewards", &[reward_count], &rewards));
        Ok((reply, publications))
    }

    /// State (and, when an episode ended, its summary) of a world after a reset or step.
    pub fn after_step(&self, world: &str, finished: Option<envopt_protocol::EpisodeSummary>) -> Vec<Publication> {
        let Some(e) = self.worlds.get(world) else { return Vec::new() };
        let mut out = Vec::new();
        if self.publish_state && self.state_wanted {
            let [agents, obstacles] = e.state_arrays();
            out.push(Publication {
                key: keys::state(&self.namespace, world),
                frame: Frame::new(world, e.episode, e.step_index(), Body::State).with(agents).with(obstacles),
                droppable: true,
            });
        }
        if let Some(summary) = finished {
            out.push(Publication {
                key: keys::episode(&self.namespace, world),
                frame: Frame::new(world, e.episode, e.step_index(), Body::Episode { summary }),
                droppable: false,
            });
        }
        out
    }
}
