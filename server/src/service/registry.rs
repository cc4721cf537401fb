//! The worlds of one namespace, and the only place that turns requests, actions and timer ticks
//! into replies and publications. No network: the daemon hands it decoded requests and the
//! clock, so it is tested without zenoh.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use envopt_protocol::{keys, step_reply, Array, Body, ErrorCode, Event, Frame, Mode, WorldRef, PROTOCOL_VERSION};
use rayon::prelude::*;

use super::decentralized::{Accepted, Decentral};
use super::limits::Limits;
use super::recording;
use super::request::{Publication, Reply, RequestError, Scope};
use super::world_entry::{LastStep, WorldEntry, WorldStep};
use crate::scenarios::{ScenarioConfig, ScenarioKind};

/// Batches of at least this much work (body-steps, as `--max-work` counts them) step their
/// worlds in parallel. Between requests rayon's workers go to sleep, and waking them costs more
/// than it saves for small batches: on 2 cores, 64 worlds of 0.3 ms of stepping took p50
/// 0.32–0.41 ms sequentially and 0.45–0.50 ms in parallel. With 64 worlds of 4 agents and 10
/// obstacles (896 body-steps, ~1.4 ms) a learner's step took p50 3.55 ms sequentially and
/// 2.37–2.96 ms in parallel (`clients/python/bench/step_floor.py`, December 2026).
const PARALLEL_WORK: u64 = 400;

/// What an action sample led to.
#[derive(Debug)]
pub enum OnAction {
    Publish(Vec<Publication>),
    /// The world has every action of its step (lockstep): step it.
    Ready,
}

/// How long a world outlives its owner's last token by default: three times zenoh's
/// transport lease (10 s), after which zenoh has declared a silent link dead.
pub const DEFAULT_LEASE_GRACE: Duration = Duration::from_secs(30);

/// Capabilities announced in the hello reply.
pub const CAPABILITIES: [&str; 4] = ["batch_step", "lockstep", "realtime", "state"];

/// How a world is created, beyond its scenario.
struct Creation {
    mode: Mode,
    deadline: Duration,
    period: Duration,
    owner: Option<String>,
}

/// How worlds are created, unless a create request says otherwise.
#[derive(Clone, Debug)]
pub struct WorldDefaults {
    /// Scenario parameters of worlds created without a config of their own.
    pub scenario: ScenarioConfig,
    pub mode: Mode,
    pub deadline: Duration,
    pub period: Duration,
}

impl Default for WorldDefaults {
    fn default() -> Self {
        Self {
            scenario: ScenarioConfig::default(),
            mode: Mode::Centralized,
            deadline: super::decentralized::DEFAULT_DEADLINE,
            period: super::decentralized::DEFAULT_PERIOD,
        }
    }
}

/// Episode ids of closed world names: a re-created name continues above them, so that messages
/// meant for the closed world are stale for its successor. At most `capacity` names are kept;
/// a forgotten name's episodes are folded into `floor`, which every new name starts above, so
/// ids stay monotonic per name with bounded memory.
#[derive(Debug, Default)]
struct Retired {
    last_episode: BTreeMap<String, u64>,
    /// Names in the order they were closed (oldest first), for pruning.
    order: VecDeque<String>,
    floor: u64,
}

impl Retired {
    fn insert(&mut self, world: &str, episode: u64, capacity: usize) {
        if self.last_episode.insert(world.to_string(), episode).is_none() {
            self.order.push_back(world.to_string());
        }
        while self.order.len() > capacity {
            if let Some(old) = self.order.pop_front() {
                if let Some(e) = self.last_episode.remove(&old) {
                    self.floor = self.floor.max(e);
                }
            }
        }
    }

    /// The episode id a (re-)created world starts from; forgets the name.
    fn take(&mut self, world: &str) -> u64 {
        match self.last_episode.remove(world) {
            Some(e) => {
                self.order.retain(|w| w != world);
                e.max(self.floor)
            }
            None => self.floor,
        }
    }
}

pub struct Registry {
    pub namespace: String,
    pub worlds: BTreeMap<String, WorldEntry>,
    pub defaults: WorldDefaults,
    pub limits: Limits,
    /// Publish the full state after every step (`serve --no-state` turns it off).
    pub publish_state: bool,
    /// Whether anybody subscribes to a state key of the namespace now (kept by the daemon;
    /// without subscribers the state frames are not even built).
    pub state_wanted: bool,
    /// Agents plus obstacles over all worlds, against `limits.bodies_per_namespace`.
    bodies: usize,
    retired: Retired,
    /// Set by the daemon when it stops: a long offline navigation in flight gives up.
    pub cancel: Arc<AtomicBool>,
    /// `serve --record`: worlds record their episodes.
    pub record: bool,
    /// Finished episodes' recordings, (file name, frame), for the daemon to write.
    pub recordings: Vec<(std::path::PathBuf, Frame)>,
    /// How long a world outlives its owner's last token (see [`Registry::update_leases`]).
    pub lease_grace: Duration,
    /// Owners with at least one live token, as last told by [`Registry::update_leases`].
    owners_present: BTreeSet<String>,
    /// Worlds closed because their lease ran out, since the daemon started.
    pub expired: u64,
}

impl Registry {
    pub fn new(namespace: &str, defaults: WorldDefaults, limits: Limits) -> Self {
        Self {
            namespace: namespace.into(),
            worlds: BTreeMap::new(),
            defaults,
            limits,
            publish_state: true,
            state_wanted: true,
            bodies: 0,
            retired: Retired::default(),
            cancel: Arc::default(),
            record: false,
            recordings: Vec::new(),
            lease_grace: DEFAULT_LEASE_GRACE,
            owners_present: BTreeSet::new(),
            expired: 0,
        }
    }

    /// Tells the registry which owners hold a live token now (`present`). A world whose owner
    /// is not among them is closed `lease_grace` after it was first missed (by
    /// [`Registry::on_timer`]); one whose owner is back keeps running.
    pub fn update_leases(&mut self, present: BTreeSet<String>, now: Instant) {
        self.owners_present = present;
        let grace = self.lease_grace;
        for e in self.worlds.values_mut() {
            let Some(owner) = &e.owner else { continue };
            if self.owners_present.contains(owner) {
                e.lease_expires = None;
            } else if e.lease_expires.is_none() {
                e.lease_expires = Some(now + grace);
            }
        }
    }

    /// Closes a world: its bodies are given back and its name is remembered.
    fn close_world(&mut self, w: &str) -> Option<WorldEntry> {
        let e = self.worlds.remove(w)?;
        self.bodies -= e.bodies();
        self.retired.insert(w, e.episode, self.limits.worlds_per_namespace);
        Some(e)
    }

    /// Takes the recording of the world's episode if it just ended.
    fn collect_recording(&mut self, world: &str) {
        if let Some(e) = self.worlds.get_mut(world) {
            if let Some(r) = e.finished_recording.take() {
                let name = recording::file_name(&self.namespace, world, e.episode);
                self.recordings.push((name, recording::frame(&self.namespace, e, &r)));
            }
        }
    }

    /// Closed world names remembered (at most `limits.worlds_per_namespace`).
    pub fn retired_names(&self) -> usize {
        self.retired.last_episode.len()
    }

    /// Handles one request; always one reply.
    pub fn handle(&mut self, scope: &Scope, request: Frame) -> (Reply, Vec<Publication>) {
        let world = scope.world().to_string();
        let result = match (scope, &request.header.body) {
            (Scope::World(w), _) if !request.header.world.is_empty() && &request.header.world != w => {
                Err(RequestError::new(
                    ErrorCode::InvalidRequest,
                    format!("header names world {:?} but the request was sent to {w:?}", request.header.world),
                ))
            }
            // Step replies are written straight from the worlds' last steps.
            (_, Body::Step { .. }) => self.step(scope, &request),
            _ => self.dispatch(scope, request).map(|(f, p)| (f.into(), p)),
        };
        result.unwrap_or_else(|e| {
            // Let the client resynchronise: the world's current episode and step.
            let (episode, step) = self.worlds.get(&world).map(|w| (w.episode, w.step_index())).unwrap_or((0, 0));
            (e.frame(&world, episode, step).into(), Vec::new())
        })
    }

    fn not_found(&self, world: &str) -> RequestError {
        RequestError::new(ErrorCode::WorldNotFound, format!("no world {world:?} in namespace {:?}", self.namespace))
    }

    fn entry(&mut self, world: &str) -> Result<&mut WorldEntry, RequestError> {
        let e = self.not_found(world);
        self.worlds.get_mut(world).ok_or(e)
    }

    fn dispatch(&mut self, scope: &Scope, request: Frame) -> Result<(Frame, Vec<Publication>), RequestError> {
        let none = Vec::new;
        match (scope, &request.header.body) {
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
                none(),
            )),
            (Scope::Namespace, Body::List {}) => {
                Ok((Frame::new("", 0, 0, Body::ListReply { worlds: self.worlds.keys().cloned().collect() }), none()))
            }
            (Scope::Namespace, Body::Create { world, scenario, config, mode, deadline_ms, period_ms, owner }) => {
                let d = &self.defaults;
                let mode = mode.unwrap_or(d.mode);
                let deadline = deadline_ms.map(Duration::from_millis).unwrap_or(d.deadline);
                let period = period_ms.map(Duration::from_millis).unwrap_or(d.period);
                let (world, scenario, config, owner) = (world.clone(), scenario.clone(), config.clone(), owner.clone());
                let how = Creation { mode, deadline, period, owner };
                self.create(&world, &scenario, config.as_deref(), how)
            }
            (Scope::World(w), Body::Reset { seed }) => self.reset(w, *seed),
            (Scope::World(w), Body::Spec {}) => {
                let e = self.entry(w)?;
                Ok((Frame::new(w, e.episode, e.step_index(), Body::SpecReply { spec: e.spec.clone() }), none()))
            }
            (Scope::World(w), Body::State {}) => {
                // A snapshot on request (renderers); the same message as on `…/state`.
                let e = self.entry(w)?;
                Ok((state_frame(e), none()))
            }
            (Scope::World(w), Body::Close {}) => {
                self.close_world(w).ok_or_else(|| self.not_found(w))?;
                Ok((Frame::new(w, 0, 0, Body::Closed {}), none()))
            }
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
        how: Creation,
    ) -> Result<(Frame, Vec<Publication>), RequestError> {
        let Creation { mode, deadline, period, owner } = how;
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
        let ns = &self.namespace;
        Limits::check("--max-worlds", self.limits.worlds_per_namespace as u64, self.worlds.len() as u64 + 1, || {
            format!("namespace {ns:?}: worlds")
        })?;
        let kind: ScenarioKind = scenario.parse()?;
        if kind == ScenarioKind::OfflineGrid && mode != Mode::Centralized {
            return Err(RequestError::new(
                ErrorCode::InvalidRequest,
                "the offline scenario runs only in centralized mode (its obstacles take turns)",
            ));
        }
        let config = match config {
            Some(text) => ScenarioConfig::from_toml(text)?,
            None => self.defaults.scenario.clone(),
        };
        if let Some(o) = &owner {
            keys::owner(o).map_err(|e| RequestError::new(ErrorCode::InvalidRequest, e.to_string()))?;
        }
        self.check_size(world, kind, &config, owner.as_deref())?;
        if mode == Mode::Realtime {
            self.check_realtime(period)?;
        }
        let mut entry = WorldEntry::new(world, kind, &config, mode)?;
        entry.episode = self.retired.take(world);
        entry.record = self.record;
        // An owner whose token the daemon has not seen yet has the grace period to show it.
        if let Some(o) = &owner {
            if !self.owners_present.contains(o) {
                entry.lease_expires = Some(Instant::now() + self.lease_grace);
            }
        }
        entry.owner = owner;
        if mode != Mode::Centralized {
            entry.decentral = Some(Decentral::new(mode, entry.spec.obstacles as usize, deadline, period));
        }
        let spec = entry.spec.clone();
        self.bodies += entry.bodies();
        self.worlds.insert(world.to_string(), entry);
        Ok((Frame::new(world, 0, 0, Body::Created { spec }), Vec::new()))
    }

    /// Refuses a realtime world beyond the namespace's realtime quotas.
    fn check_realtime(&self, period: Duration) -> Result<(), RequestError> {
        let l = &self.limits;
        let realtime: Vec<&WorldEntry> = self.worlds.values().filter(|e| e.mode == Mode::Realtime).collect();
        let ns = &self.namespace;
        Limits::check("--max-realtime-worlds", l.realtime_worlds as u64, realtime.len() as u64 + 1, || {
            format!("namespace {ns:?}: realtime worlds")
        })?;
        let rate = |p: Duration| 1.0 / p.as_secs_f64();
        let total: f64 =
            realtime.iter().filter_map(|e| e.decentral.as_ref()).map(|d| rate(d.period)).sum::<f64>() + rate(period);
        if total > l.tick_rate + 1e-9 {
            return Err(RequestError::new(
                ErrorCode::LimitExceeded,
                format!(
                    "namespace {ns:?}: realtime ticks per second over all worlds: {total:.1} is beyond the daemon's limit --max-tick-rate = {}",
                    l.tick_rate
                ),
            ));
        }
        Ok(())
    }

    /// Worlds and bodies held by `owner` now.
    fn held_by(&self, owner: &str) -> (usize, usize) {
        self.worlds
            .values()
            .filter(|e| e.owner.as_deref() == Some(owner))
            .fold((0, 0), |(w, b), e| (w + 1, b + e.bodies()))
    }

    /// Closes every world whose owner's lease ran out; returns their names.
    fn expire_leases(&mut self, now: Instant) -> Vec<String> {
        let gone: Vec<String> = self
            .worlds
            .iter()
            .filter(|(_, e)| e.lease_expires.is_some_and(|t| t <= now))
            .map(|(k, _)| k.clone())
            .collect();
        for w in &gone {
            self.close_world(w);
            self.expired += 1;
        }
        gone
    }

    /// Refuses, before anything is allocated, a world beyond the daemon's limits.
    fn check_size(
        &self,
        world: &str,
        kind: ScenarioKind,
        c: &ScenarioConfig,
        owner: Option<&str>,
    ) -> Result<(), RequestError> {
        let l = &self.limits;
        let (bodies, steps_in_one_request) = match kind {
            ScenarioKind::OnlineContinuous => {
                for (field, v) in [
                    ("online.max_observed_agents", c.online.max_observed_agents),
                    ("online.max_observed_obstacles", c.online.max_observed_obstacles),
                ] {
                    Limits::check("--max-observed", l.observed_neighbors as u64, v as u64, || {
                        format!("world {world:?}: {field}")
                    })?;
                }
                (c.online.agents.saturating_add(c.online.obstacles), 1u64)
            }
            // The last design turn runs the whole navigation within its request.
            ScenarioKind::OfflineGrid => {
                (c.offline.agents.saturating_add(c.offline.obstacles), u64::from(c.offline.max_steps.max(1)))
            }
        };
        Limits::check("--max-bodies", l.bodies_per_world as u64, bodies as u64, || {
            format!("world {world:?}: agents + obstacles")
        })?;
        Limits::check("--max-namespace-bodies", l.bodies_per_namespace as u64, (self.bodies + bodies) as u64, || {
            format!("namespace {:?}: agents + obstacles over all worlds", self.namespace)
        })?;
        if let Some(o) = owner {
            let (worlds, held) = self.held_by(o);
            Limits::check("--max-owner-worlds", l.worlds_per_owner as u64, worlds as u64 + 1, || {
                format!("owner {o:?} in namespace {:?}: worlds", self.namespace)
            })?;
            Limits::check("--max-owner-bodies", l.bodies_per_owner as u64, (held + bodies) as u64, || {
                format!("owner {o:?} in namespace {:?}: agents + obstacles over its worlds", self.namespace)
            })?;
        }
        Limits::check("--max-work", l.work_per_request, (bodies as u64).saturating_mul(steps_in_one_request), || {
            format!("world {world:?}: (agents + obstacles) × max_steps of the navigation run inside one step")
        })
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
            dc.restart(Instant::now());
            publications.extend(observation_publications(&ns, e));
        }
        publications.extend(self.after_step(world, None));
        Ok((reply, publications))
    }

    /// Validates every world and action first, then steps them all (in parallel for large
    /// batches): either every world steps or none does. A repeat of a world's last step request
    /// (same episode, step and actions: a client retrying after a lost reply) gets the same
    /// reply again; a batch is either all repeats or all new steps.
    fn step(&mut self, scope: &Scope, request: &Frame) -> Result<(Reply, Vec<Publication>), RequestError> {
        let Body::Step { worlds: refs } = &request.header.body else {
            return Err(RequestError::new(ErrorCode::Internal, "a step handler got another message"));
        };
        if let Scope::World(w) = scope {
            if refs.len() != 1 || &refs[0].world != w {
                return Err(RequestError::new(
                    ErrorCode::InvalidRequest,
                    format!(
                        "a step sent to world {w:?} must name exactly that world; batch steps go to the namespace key"
                    ),
                ));
            }
        }
        if refs.is_empty() {
            return Err(RequestError::new(ErrorCode::InvalidRequest, "a step names no world"));
        }
        let mut seen = BTreeSet::new();
        if let Some(r) = refs.iter().find(|r| !seen.insert(r.world.as_str())) {
            return Err(RequestError::new(
                ErrorCode::InvalidRequest,
                format!("world {:?} is listed twice in one step", r.world),
            ));
        }
        let actions = request
            .array("actions")
            .and_then(|a| a.to_f32())
            .map_err(|e| RequestError::new(ErrorCode::InvalidAction, e.to_string()))?;
        let blocks = self.split_actions(refs, &actions)?;
        let repeats = refs
            .iter()
            .zip(&blocks)
            .filter(|(r, b)| self.worlds[&r.world].last_step.as_ref().is_some_and(|l| l.repeats(r, b)))
            .count();
        if repeats == refs.len() {
            return Ok((self.step_reply(scope, refs), Vec::new()));
        }
        // Validate: readiness, shapes and values, staleness, and the work of the whole batch.
        let mut parsed = Vec::with_capacity(refs.len());
        let mut work = 0u64;
        for (r, block) in refs.iter().zip(&blocks) {
            let e = &self.worlds[&r.world];
            // Readiness, shape and values (WorldEntry checks them, nothing else does).
            let checked = e.parse_actions(block)?;
            if r.episode != e.episode || r.step != e.step_index() {
                let retry = e.last_step.as_ref().is_some_and(|l| l.answered == (r.episode, r.step));
                return Err(RequestError::new(
                    ErrorCode::StaleMessage,
                    format!(
                        "world {:?}: the actions answer episode {} step {}, the world is at episode {} step {}{}",
                        r.world,
                        r.episode,
                        r.step,
                        e.episode,
                        e.step_index(),
                        if retry {
                            " (a repeat of the last step is answered again only with the same actions, and only when every world of the batch repeats)"
                        } else {
                            ""
                        }
                    ),
                ));
            }
            parsed.push(checked);
            work += e.work_of_next_step();
        }
        Limits::check("--max-work", self.limits.work_per_request, work, || {
            format!("a step of {} worlds: body-steps", refs.len())
        })?;
        // Apply.
        let order: BTreeMap<&str, usize> = refs.iter().enumerate().map(|(i, r)| (r.world.as_str(), i)).collect();
        let mut selected: Vec<(usize, &mut WorldEntry)> =
            self.worlds.iter_mut().filter_map(|(k, e)| order.get(k.as_str()).map(|&i| (i, e))).collect();
        selected.sort_by_key(|(i, _)| *i);
        let cancel = &*self.cancel;
        let run = |(i, e): &mut (usize, &mut WorldEntry)| {
            let s = e.apply_unless(&parsed[*i], cancel)?;
            let summary = s.info.episode.clone();
            e.remember(&refs[*i], blocks[*i], s);
            Ok::<_, RequestError>(summary)
        };
        let results: Vec<_> = if selected.len() > 1 && work >= PARALLEL_WORK {
            selected.par_iter_mut().map(run).collect()
        } else {
            selected.iter_mut().map(run).collect()
        };
        let mut finished = Vec::new();
        for (r, result) in refs.iter().zip(results) {
            // Validation above makes failures here internal errors (worlds already stepped
            // cannot be rolled back, so say so).
            let summary = result.map_err(|e| match e.code {
                ErrorCode::ShuttingDown => e,
                _ => RequestError::new(
                    ErrorCode::Internal,
                    format!("world {:?} failed after validation: {}", r.world, e.message),
                ),
            })?;
            finished.push((r.world.as_str(), summary));
        }
        let reply = self.step_reply(scope, refs);
        if self.record {
            for (w, _) in &finished {
                self.collect_recording(w);
            }
        }
        let publications = finished.into_iter().flat_map(|(w, summary)| self.after_step(w, summary)).collect();
        Ok((reply, publications))
    }

    /// Each listed world's block of the batch's actions (the worlds exist, are centralized and
    /// share the observation width of the first).
    fn split_actions<'a>(&self, refs: &[WorldRef], actions: &'a [f32]) -> Result<Vec<&'a [f32]>, RequestError> {
        let mut blocks = Vec::with_capacity(refs.len());
        let mut offset = 0usize;
        let mut width = None;
        for r in refs {
            let e = self.worlds.get(&r.world).ok_or_else(|| self.not_found(&r.world))?;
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
            // One observations array for the whole batch: equal widths.
            let w = *width.get_or_insert(e.spec.observation.width);
            if e.spec.observation.width != w {
                return Err(RequestError::new(
                    ErrorCode::InvalidRequest,
                    format!(
                        "a batch step needs equal observation widths; world {:?} differs from {:?}",
                        r.world, refs[0].world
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
            blocks.push(block);
            offset += n;
        }
        if offset != actions.len() {
            return Err(RequestError::new(
                ErrorCode::InvalidAction,
                format!("the actions array holds {} values, the worlds listed need {offset}", actions.len()),
            ));
        }
        Ok(blocks)
    }

    /// The reply of a (batched) step, written straight from every listed world's last step
    /// into the reply's bytes.
    fn step_reply(&self, scope: &Scope, refs: &[WorldRef]) -> Reply {
        let parts: Vec<_> =
            refs.iter().filter_map(|r| self.worlds[&r.world].last_step.as_ref().map(LastStep::part)).collect();
        let width = self.worlds[&refs[0].world].spec.observation.width;
        let (world, episode, step) = match (scope, parts.as_slice()) {
            (Scope::World(w), [one]) => (w.as_str(), one.outcome.episode, one.outcome.step),
            _ => ("", 0, 0),
        };
        Reply::encoded(world, episode, step, step_reply::encode(world, episode, step, width, &parts))
    }

    /// State (and, when an episode ended, its summary) of a world after a reset or step.
    pub fn after_step(&self, world: &str, finished: Option<envopt_protocol::EpisodeSummary>) -> Vec<Publication> {
        let Some(e) = self.worlds.get(world) else { return Vec::new() };
        let mut out = Vec::new();
        if self.publish_state && self.state_wanted {
            out.push(Publication { key: keys::state(&self.namespace, world), frame: state_frame(e), droppable: true });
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

    // -- decentralized modes --------------------------------------------------------------------

    /// Handles one action sample on `…/<world>/act/<obstacle>`: either what to publish now (a
    /// rejection, or nothing while the world waits for more actions), or that the world is
    /// ready to step ([`decentral_step`](Self::decentral_step), which the caller runs once it
    /// has refreshed [`state_wanted`](Self::state_wanted): once per step, not once per action).
    pub fn on_action(&mut self, world: &str, key_obstacle: &str, payload: &[u8]) -> OnAction {
        let Some(e) = self.worlds.get_mut(world) else {
            return OnAction::Publish(Vec::new()); // Not ours (or closed): nobody to tell but the log.
        };
        let (episode, step) = (e.episode, e.step_index());
        let mut obstacle = u32::MAX;
        match accept_action(e, key_obstacle, payload, &mut obstacle) {
            Ok(Accepted::Ready) => OnAction::Ready,
            Ok(Accepted::Waiting) => OnAction::Publish(Vec::new()),
            Err(err) => OnAction::Publish(vec![rejected(&self.namespace, world, episode, step, obstacle, err)]),
        }
    }

    /// The earliest pending deadline, tick or lease expiry of any world.
    pub fn next_due(&self) -> Option<Instant> {
        self.worlds
            .values()
            .filter_map(|e| e.decentral.as_ref().and_then(|d| d.due).into_iter().chain(e.lease_expires).min())
            .min()
    }

    /// Closes the worlds whose lease ran out, then steps every world whose deadline or tick
    /// has come.
    pub fn on_timer(&mut self, now: Instant) -> Vec<Publication> {
        for w in self.expire_leases(now) {
            tracing::info!(namespace = %self.namespace, world = %w, "closed: its owner's lease ran out");
        }
        let due: Vec<String> = self
            .worlds
            .iter()
            .filter(|(_, e)| e.decentral.as_ref().is_some_and(|d| d.is_due(now)))
            .map(|(k, _)| k.clone())
            .collect();
        due.iter().flat_map(|w| self.decentral_step(w, now)).collect()
    }

    /// Steps a decentralized world with the actions it has (defaults for the rest).
    pub fn decentral_step(&mut self, world: &str, now: Instant) -> Vec<Publication> {
        let ns = self.namespace.clone();
        let Some(e) = self.worlds.get_mut(world) else { return Vec::new() };
        let (episode, step) = (e.episode, e.step_index());
        let Some((velocities, missed)) = e.decentral.as_mut().map(|d| d.take(step)) else { return Vec::new() };
        // Lockstep reports its deadline defaults as events; realtime's late answers are counted only.
        let timed_out = if e.mode == Mode::Lockstep { missed } else { Vec::new() };
        let mut out = Vec::new();
        match e.check_velocities(velocities).and_then(|v| e.apply(&v)) {
            Ok(s) => {
                let over = s.terminated || s.truncated;
                if let Some(dc) = e.decentral.as_mut() {
                    dc.arm(now, over);
                }
                if !timed_out.is_empty() {
                    out.push(Publication {
                        key: keys::events(&ns, world),
                        frame: Frame::new(
                            world,
                            episode,
                            step,
                            Body::Event(Event::TimedOut {
                                obstacles: timed_out,
                                default_action: "zero desired velocity".into(),
                            }),
                        ),
                        droppable: false,
                    });
                }
                if !over {
                    out.extend(observation_publications(&ns, e));
                }
                let WorldStep { info, .. } = s;
                out.extend(self.after_step(world, info.episode));
                self.collect_recording(world);
            }
            Err(err) => {
                if let Some(dc) = e.decentral.as_mut() {
                    dc.halt();
                }
                out.push(rejected(&ns, world, episode, step, u32::MAX, err));
            }
        }
        out
    }
}

/// Checks an action sample against its world and hands it to the world's bookkeeping;
/// `obstacle` is set as soon as it is known (for the rejection event).
fn accept_action(
    e: &mut WorldEntry,
    key_obstacle: &str,
    payload: &[u8],
    obstacle: &mut u32,
) -> Result<Accepted, RequestError> {
    let key_obstacle: u32 = key_obstacle.parse().map_err(|_| {
        RequestError::new(ErrorCode::InvalidRequest, format!("obstacle {key_obstacle:?} in the key is not a number"))
    })?;
    *obstacle = key_obstacle;
    if e.decentral.is_none() {
        return Err(RequestError::new(
            ErrorCode::UnexpectedMessage,
            format!("world {:?} runs in centralized mode: send actions in step requests", e.id),
        ));
    }
    let frame =
        envopt_protocol::decode(payload).map_err(|err| RequestError::new(ErrorCode::Malformed, err.to_string()))?;
    let Body::Action { obstacle: body_obstacle } = frame.header.body else {
        return Err(RequestError::new(
            ErrorCode::UnexpectedMessage,
            format!("expected an action, got {:?}", frame.header.body.kind()),
        ));
    };
    if body_obstacle != key_obstacle || body_obstacle >= e.spec.obstacles {
        return Err(RequestError::new(
            ErrorCode::InvalidAction,
            format!("unknown obstacle {body_obstacle} (key says {key_obstacle}, world has {})", e.spec.obstacles),
        ));
    }
    let values = frame
        .array("action")
        .and_then(|a| a.to_f32())
        .map_err(|err| RequestError::new(ErrorCode::InvalidAction, err.to_string()))?;
    // Readiness, width, finiteness and bounds, in one place.
    let velocity = e.parse_obstacle_action(body_obstacle, &values)?;
    let answers = (frame.header.episode, frame.header.step);
    let world_at = (e.episode, e.step_index());
    let dc = e.decentral.as_ref().expect("checked above");
    dc.check_fresh(answers, world_at)?;
    e.decentral.as_mut().expect("checked above").accept(body_obstacle as usize, answers.1, velocity)
}

/// The world's state message (published on `…/state`, and the reply to a state request).
fn state_frame(e: &WorldEntry) -> Frame {
    let [agents, obstacles] = e.state_arrays();
    Frame::new(&e.id, e.episode, e.step_index(), Body::State {}).with(agents).with(obstacles)
}

/// Every obstacle's observation message after a reset or step (decentralized modes).
fn observation_publications(ns: &str, e: &WorldEntry) -> Vec<Publication> {
    let droppable = e.mode == Mode::Realtime;
    (0..e.spec.obstacles)
        .map(|j| {
            let (row, neighbours) = e.local_observation(j as usize);
            Publication {
                key: keys::observation(ns, &e.id, j),
                frame: Frame::new(&e.id, e.episode, e.step_index(), Body::Observation { obstacle: j })
                    .with(Array::f32("observation", &[row.len() as u32], &row))
                    .with(Array::u32("neighbours", &[neighbours.len() as u32], &neighbours)),
                droppable,
            }
        })
        .collect()
}

fn rejected(ns: &str, world: &str, episode: u64, step: u64, obstacle: u32, e: RequestError) -> Publication {
    Publication {
        key: keys::events(ns, world),
        frame: Frame::new(
            world,
            episode,
            step,
            Body::Event(Event::Rejected { obstacle, code: e.code, message: e.message }),
        ),
        droppable: false,
    }
}
