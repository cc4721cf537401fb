//! `envopt serve`: the zenoh daemon.
//!
//! One zenoh session (router mode by default, listening on `tcp/127.0.0.1:7447` or where
//! `--zenoh-config` says, multicast scouting off) serves one or more namespaces. Per namespace it declares a liveliness token,
//! the namespace and world control queryables, and a subscriber for decentralized actions.
//! Everything that arrives for a namespace goes through its own bounded queue into its own loop,
//! which owns that namespace's worlds: requests are handled one at a time, in arrival order, no
//! locks, and a step in flight always finishes before shutdown. Namespaces run apart, so a long
//! request in one does not hold up another.
//!
//! ## Layout (dependencies point down only)
//! - [`Daemon`] (this file): zenoh declarations, the loops, shutdown and drain.
//! - [`registry`]: the only place that turns requests, actions and ticks into replies and
//!   publications (no network).
//! - [`world_entry`]: one world and its wire conversions.
//! - [`decentralized`]: the lockstep/realtime bookkeeping, a pure state machine.
//! - [`limits`], [`request`]: the daemon's limits; scopes, typed errors and publications.

pub mod decentralized;
pub mod limits;
pub mod recording;
pub mod registry;
pub mod request;
pub mod world_entry;

use std::future::Future;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use envopt_protocol::{decode, encode, keys, Body, ErrorCode};
use tokio::sync::{mpsc, watch};
use tracing::{debug, error, info, warn};
use zenoh::qos::{CongestionControl, Priority};

use crate::scenarios::ScenarioConfig;
pub use limits::Limits;
pub use registry::DEFAULT_LEASE_GRACE;
use registry::{OnAction, Registry, WorldDefaults};
use request::{Publication, Reply, RequestError, Scope};

/// How the daemon runs.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// Endpoints to listen on; empty: the `zenoh_file`'s, else `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// `--zenoh-config FILE`: a zenoh configuration (JSON5, zenoh's own format) that the
    /// flags complete: TLS, access control, further endpoints. See [`zenoh_config`].
    pub zenoh_file: Option<std::path::PathBuf>,
    /// Endpoints of an existing zenoh network to join (peer mode); empty: be the router.
    pub connect: Vec<String>,
    /// Namespaces served (default: `default`).
    pub namespaces: Vec<String>,
    /// Multicast scouting (default: off).
    pub multicast: bool,
    /// Scenario defaults for created worlds.
    pub defaults: ScenarioConfig,
    /// Mode of worlds created without one.
    pub default_mode: envopt_protocol::Mode,
    /// Lockstep deadline (default: 500 ms).
    pub deadline: Duration,
    /// Realtime period (default: 50 ms).
    pub period: Duration,
    /// How long a world outlives the last liveliness token of its owner (default: 30 s).
    pub lease_grace: Duration,
    /// Publish every world's state after every step (default: true).
    pub publish_state: bool,
    /// Let zenoh hand large messages to same-host peers through shared memory (default: true).
    pub shared_memory: bool,
    /// What one client may ask (default: see [`Limits`]).
    pub limits: Limits,
    /// `--record DIR`: one file per finished episode (see [`recording`]).
    pub record: Option<std::path::PathBuf>,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            listen: vec![DEFAULT_LISTEN.into()],
            zenoh_file: None,
            connect: Vec::new(),
            namespaces: vec!["default".into()],
            multicast: false,
            defaults: ScenarioConfig::default(),
            default_mode: envopt_protocol::Mode::Centralized,
            deadline: decentralized::DEFAULT_DEADLINE,
            period: decentralized::DEFAULT_PERIOD,
            lease_grace: DEFAULT_LEASE_GRACE,
            publish_state: true,
            shared_memory: true,
            limits: Limits::default(),
            record: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: impl std::fmt::Display) -> ServeError {
    ServeError::Zenoh(user_message(&e))
}

/// Where the daemon listens when neither `--listen` nor the zenoh file says.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// The zenoh configuration of the daemon.
///
/// With a `zenoh_file` the file is the base, so TLS, access control, timeouts and anything
/// else zenoh documents are set the way zenoh documents them. Then the daemon sets what it
/// needs whatever the file says: its mode (router, or peer with `--connect`), multicast
/// scouting (`--multicast`), shared memory and the largest message. `--listen` and
/// `--connect` replace the file's endpoints when given; the daemon listens on
/// `tcp/127.0.0.1:7447` only when neither the flags nor the file list any.
pub fn zenoh_config(c: &ServeConfig) -> Result<zenoh::Config, ServeError> {
    for e in &c.listen {
        check_endpoint("--listen", e)?;
    }
    for e in &c.connect {
        check_endpoint("--connect", e)?;
    }
    let mut z = match &c.zenoh_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| ServeError::Config(format!("--zenoh-config {}: {}", path.display(), user_message(&e))))?,
        None => zenoh::Config::default(),
    };
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    let set = |z: &mut zenoh::Config, k: &str, v: &str| {
        z.insert_json5(k, v).map_err(|e| ServeError::Config(format!("{k}: {}", user_message(&e))))
    };
    set(&mut z, "mode", if c.connect.is_empty() { "\"router\"" } else { "\"peer\"" })?;
    if !c.listen.is_empty() {
        set(&mut z, "listen/endpoints", &json(&c.listen))?;
    } else if !sets_endpoints(&z, "listen/endpoints") {
        set(&mut z, "listen/endpoints", &json(&[DEFAULT_LISTEN.to_string()]))?;
    }
    if !c.connect.is_empty() {
        set(&mut z, "connect/endpoints", &json(&c.connect))?;
    }
    set(&mut z, "scouting/multicast/enabled", if c.multicast { "true" } else { "false" })?;
    set(&mut z, "transport/shared_memory/enabled", if c.shared_memory { "true" } else { "false" })?;
    // zenoh reassembles fragmented messages up to 1 GiB by default; no valid frame is larger
    // than the protocol's limit, so nothing larger is let into the daemon's memory.
    let max_message = envopt_protocol::MAX_FRAME_BYTES.max(c.limits.request_bytes) + (64 << 10);
    set(&mut z, "transport/link/rx/max_message_size", &max_message.to_string())?;
    Ok(z)
}

/// Whether `key` of `z` lists endpoints other than zenoh's defaults (which, for a router, are
/// every interface on port 7447: never listened on unless asked for).
fn sets_endpoints(z: &zenoh::Config, key: &str) -> bool {
    let value =
        |c: &zenoh::Config| c.get_json(key).ok().and_then(|v| serde_json::from_str::<serde_json::Value>(&v).ok());
    fn any(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::Array(a) => !a.is_empty(),
            serde_json::Value::Object(m) => m.values().any(any),
            serde_json::Value::String(_) => true,
            _ => false,
        }
    }
    let v = value(z);
    v.as_ref().is_some_and(any) && v != value(&zenoh::Config::default())
}

/// A zenoh error's message without the Rust source location zenoh appends (" at /…/x.rs:12.").
pub fn user_message(e: &dyn std::fmt::Display) -> String {
    let s = e.to_string();
    let cut = s.find(" at /").or_else(|| s.find(" at C:")).filter(|&i| s[i..].contains(".rs:"));
    cut.map_or(s.clone(), |i| s[..i].to_string()).trim_end_matches('.').trim().to_string()
}

/// This build carries zenoh's TCP and TLS transports: endpoints are `tcp/<host>:<port>` or
/// `tls/<host>:<port>`.
fn check_endpoint(field: &str, e: &str) -> Result<(), ServeError> {
    let bad = |why: &str| {
        ServeError::Config(format!(
            "{field} {e:?}: {why} (expected tcp/<host>:<port> or tls/<host>:<port>, e.g. tcp/127.0.0.1:7447)"
        ))
    };
    let addr = e
        .strip_prefix("tcp/")
        .or_else(|| e.strip_prefix("tls/"))
        .ok_or_else(|| bad("only the tcp and tls transports are built in"))?;
    let addr = addr.split(['#', '?']).next().unwrap_or(addr);
    let (host, port) = addr.rsplit_once(':').ok_or_else(|| bad("no port"))?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(bad("bad host or port"));
    }
    Ok(())
}

/// What arrives in a namespace's loop, with the bytes it holds of the queue budget.
enum Incoming {
    Query { scope: Scope, query: zenoh::query::Query, bytes: usize },
    Action { world: String, obstacle: String, payload: Vec<u8> },
}

impl Incoming {
    fn bytes(&self) -> usize {
        match self {
            Incoming::Query { bytes, .. } => *bytes,
            Incoming::Action { payload, .. } => payload.len(),
        }
    }
}

/// Requests and actions waiting for one namespace's loop, at most (the bytes they hold are
/// bounded by [`Limits::queued_bytes`]). Beyond either a query is answered `overloaded` at once
/// and an action is dropped (and counted), so memory stays bounded.
const QUEUE_CAPACITY: usize = 4096;
/// Publications waiting for the publisher task, at most; droppable ones (state, realtime
/// observations) are dropped beyond it, the others wait.
const PUBLISH_CAPACITY: usize = 65_536;
/// How long queued publications (episode summaries) may take to go out at shutdown.
const PUBLISH_GRACE: Duration = Duration::from_millis(500);

/// Counters reported when the daemon stops.
#[derive(Clone, Debug, Default)]
pub struct ServeReport {
    pub requests: u64,
    pub errors: u64,
    pub actions: u64,
    /// Actions dropped because the queue was full.
    pub dropped_actions: u64,
    /// Queries answered `overloaded` because the queue was full.
    pub overloaded: u64,
    /// Requests refused and actions dropped for their size (beyond `request_bytes` or
    /// `action_bytes`).
    pub oversized: u64,
    /// World states sent (built only while somebody subscribes).
    pub states: u64,
    /// Episodes recorded (`--record`), and recordings that could not be written.
    pub recorded: u64,
    pub unrecorded: u64,
}

/// Counters and the queue budget, shared by the zenoh callbacks and the loops.
#[derive(Default)]
struct Shared {
    requests: AtomicU64,
    errors: AtomicU64,
    actions: AtomicU64,
    dropped_actions: AtomicU64,
    overloaded: AtomicU64,
    oversized: AtomicU64,
    states: AtomicU64,
    recorded: AtomicU64,
    unrecorded: AtomicU64,
    /// Bytes of the requests and actions in every queue now.
    queued_bytes: AtomicUsize,
}

impl Shared {
    fn report(&self) -> ServeReport {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        ServeReport {
            requests: get(&self.requests),
            errors: get(&self.errors),
            actions: get(&self.actions),
            dropped_actions: get(&self.dropped_actions),
            overloaded: get(&self.overloaded),
            oversized: get(&self.oversized),
            states: get(&self.states),
            recorded: get(&self.recorded),
            unrecorded: get(&self.unrecorded),
        }
    }

    /// Takes `bytes` of the queue budget, or says there is not enough left.
    fn reserve(&self, bytes: usize, budget: usize) -> bool {
        let before = self.queued_bytes.fetch_add(bytes, Ordering::Relaxed);
        if before + bytes > budget {
            self.queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
            return false;
        }
        true
    }

    fn release(&self, bytes: usize) {
        self.queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
    }
}

/// The daemon: declared on one session, run until shutdown, then drained.
pub struct Daemon {
    /// The one zenoh session every declaration below lives on; closed last.
    session: zenoh::Session,
    /// Each namespace's worlds and the queue its queryables and subscriber feed.
    namespaces: Vec<Namespace>,
    /// The control queryables: undeclared first when draining, so that no request arrives after
    /// the loops stop.
    queryables: Vec<zenoh::query::Queryable<()>>,
    /// The action subscribers (decentralized modes), undeclared with the queryables.
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// One liveliness token per namespace, which clients wait for; undeclared last, so that
    /// clients see the daemon for as long as it answers.
    tokens: Vec<zenoh::liveliness::LivelinessToken>,
    /// Publications go out from their own task, so that a slow subscriber cannot stall a loop
    /// (and with it every world of the namespace).
    publish: mpsc::Sender<Publication>,
    publisher: tokio::task::JoinHandle<()>,
    shared: Arc<Shared>,
    /// Set when the daemon stops: a long offline navigation in flight gives up, so that the
    /// exit is not held up by it.
    cancel: Arc<std::sync::atomic::AtomicBool>,
    /// Only with several namespaces do the loops step off the runtime's workers
    /// (`block_in_place`), so that one namespace's long request cannot hold up another's.
    isolate: bool,
    /// Where finished episodes are recorded (`--record`).
    record: Option<Arc<std::path::PathBuf>>,
}

/// The live owner tokens of one namespace (owner → its sessions), kept by the liveliness
/// subscriber's callback; the loop is woken to pass them to its registry.
#[derive(Default)]
struct OwnerTable {
    sessions: std::sync::Mutex<std::collections::BTreeMap<String, std::collections::BTreeSet<String>>>,
    changed: tokio::sync::Notify,
}

/// Owner tokens tracked per namespace, at most (beyond, new ones are ignored and logged).
const MAX_OWNER_TOKENS: usize = 65_536;

impl OwnerTable {
    fn set(&self, owner: &str, session: &str, alive: bool) {
        let mut t = self.sessions.lock().unwrap_or_else(|p| p.into_inner());
        if alive {
            if t.values().map(|s| s.len()).sum::<usize>() >= MAX_OWNER_TOKENS {
                warn!(owner, "too many owner tokens: ignored");
                return;
            }
            t.entry(owner.to_string()).or_default().insert(session.to_string());
        } else if let Some(s) = t.get_mut(owner) {
            s.remove(session);
            if s.is_empty() {
                t.remove(owner);
            }
        }
        drop(t);
        self.changed.notify_one();
    }

    fn present(&self) -> std::collections::BTreeSet<String> {
        self.sessions.lock().unwrap_or_else(|p| p.into_inner()).keys().cloned().collect()
    }
}

/// One namespace: its registry and the loop that owns it.
struct Namespace {
    registry: Registry,
    owners: Arc<OwnerTable>,
    rx: mpsc::Receiver<Incoming>,
    /// Declared for its matching status only (puts go to each world's own key): states are
    /// built and sent only while somebody subscribes.
    state_interest: Option<zenoh::pubsub::Publisher<'static>>,
}

impl Daemon {
    /// Opens the session and declares every namespace's queryables, subscriber and token.
    pub async fn declare(config: &ServeConfig) -> Result<Daemon, ServeError> {
        for ns in &config.namespaces {
            keys::namespace(ns).map_err(|e| ServeError::Config(e.to_string()))?;
        }
        if config.namespaces.is_empty() {
            return Err(ServeError::Config("no namespace to serve".into()));
        }
        if let Some(dir) = &config.record {
            std::fs::create_dir_all(dir)
                .and_then(|()| tempfile_probe(dir))
                .map_err(|e| ServeError::Config(format!("--record {}: {e}", dir.display())))?;
        }
        let session = zenoh::open(zenoh_config(config)?).await.map_err(zerr)?;
        let shared = Arc::new(Shared::default());
        let limits = Arc::new(config.limits.clone());
        let defaults = WorldDefaults {
            scenario: config.defaults.clone(),
            mode: config.default_mode,
            deadline: config.deadline,
            period: config.period,
        };
        let (mut namespaces, mut queryables, mut subscribers, mut tokens) = (vec![], vec![], vec![], vec![]);
        let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
        for ns in &config.namespaces {
            let (tx, rx) = mpsc::channel::<Incoming>(QUEUE_CAPACITY);
            let mut registry = Registry::new(ns, defaults.clone(), config.limits.clone());
            registry.publish_state = config.publish_state;
            registry.cancel = cancel.clone();
            registry.record = config.record.is_some();
            registry.lease_grace = config.lease_grace;
            let owners = Arc::new(OwnerTable::default());
            let (table, name) = (owners.clone(), ns.clone());
            subscribers.push(
                session
                    .liveliness()
                    .declare_subscriber(keys::all_owner_tokens(ns))
                    .history(true)
                    .callback(move |sample| {
                        if let Some((owner, sess)) = keys::parse_owner_token(&name, sample.key_expr().as_str()) {
                            table.set(owner, sess, sample.kind() == zenoh::sample::SampleKind::Put);
                        }
                    })
                    .await
                    .map_err(zerr)?,
            );
            let ns_key = keys::namespace_ctl(ns);
            let (t, sh, l) = (tx.clone(), shared.clone(), limits.clone());
            queryables.push(
                session
                    .declare_queryable(ns_key.clone())
                    .callback(move |query| {
                        // Wildcard queries could reach several namespaces: not served.
                        if query.key_expr().as_str() == ns_key {
                            queue_query(&t, &sh, &l, Scope::Namespace, query);
                        }
                    })
                    .await
                    .map_err(zerr)?,
            );
            let (t, sh, l) = (tx.clone(), shared.clone(), limits.clone());
            queryables.push(
                session
                    .declare_queryable(keys::all_world_ctl(ns))
                    .callback(move |query| {
                        let key = query.key_expr().as_str();
                        let Some(world) = keys::parse(key).map(|(_, w, _)| w.to_string()) else { return };
                        if literal(key) && keys::world(&world).is_ok() {
                            queue_query(&t, &sh, &l, Scope::World(world), query);
                        }
                    })
                    .await
                    .map_err(zerr)?,
            );
            let (t, sh, l) = (tx, shared.clone(), limits.clone());
            subscribers.push(
                session
                    .declare_subscriber(keys::all_actions(ns))
                    .callback(move |sample| queue_action(&t, &sh, &l, sample))
                    .await
                    .map_err(zerr)?,
            );
            let state_interest = if config.publish_state {
                Some(session.declare_publisher(keys::all_states(ns)).await.map_err(zerr)?)
            } else {
                None
            };
            tokens.push(session.liveliness().declare_token(keys::daemon_token(ns)).await.map_err(zerr)?);
            namespaces.push(Namespace { registry, owners, rx, state_interest });
            info!(namespace = %ns, listen = ?config.listen, connect = ?config.connect, "serving");
        }
        let (publish, mut pub_rx) = mpsc::channel::<Publication>(PUBLISH_CAPACITY);
        let publisher = {
            let session = session.clone();
            tokio::spawn(async move {
                while let Some(p) = pub_rx.recv().await {
                    publish_one(&session, p).await;
                }
            })
        };
        let isolate = namespaces.len() > 1;
        let record = config.record.clone().map(Arc::new);
        Ok(Daemon {
            session,
            namespaces,
            queryables,
            subscribers,
            tokens,
            publish,
            publisher,
            shared,
            cancel,
            isolate,
            record,
        })
    }

    /// Serves until `shutdown` resolves, then drains.
    pub async fn run(mut self, shutdown: impl Future<Output = ()>) -> Result<ServeReport, ServeError> {
        let (stop, stopped) = watch::channel(false);
        let loops: Vec<_> = std::mem::take(&mut self.namespaces)
            .into_iter()
            .map(|ns| {
                let ctx = LoopContext {
                    stop: stopped.clone(),
                    publish: self.publish.clone(),
                    shared: self.shared.clone(),
                    isolate: self.isolate,
                    record: self.record.clone(),
                };
                tokio::spawn(ns.run(ctx))
            })
            .collect();
        shutdown.await;
        self.cancel.store(true, Ordering::Relaxed);
        let _ = stop.send(true);
        for l in loops {
            match l.await {
                Ok(ns) => self.namespaces.push(ns),
                Err(e) => error!(error = %e, "a namespace loop failed"),
            }
        }
        self.drain().await
    }

    /// Stops taking requests, answers the ones still queued with `shutting_down`, lets queued
    /// publications go out briefly, undeclares everything and closes the session.
    async fn drain(mut self) -> Result<ServeReport, ServeError> {
        for q in self.queryables.drain(..) {
            q.undeclare().await.map_err(zerr)?;
        }
        for s in self.subscribers.drain(..) {
            s.undeclare().await.map_err(zerr)?;
        }
        for ns in &mut self.namespaces {
            if let Some(p) = ns.state_interest.take() {
                p.undeclare().await.map_err(zerr)?;
            }
            while let Ok(incoming) = ns.rx.try_recv() {
                if let Incoming::Query { scope, query, .. } = incoming {
                    let e = RequestError::new(ErrorCode::ShuttingDown, "the daemon is shutting down");
                    let _ = query.reply(query.key_expr().clone(), encode(&e.frame(scope.world(), 0, 0))).await;
                }
            }
        }
        let report = self.shared.report();
        info!(
            requests = report.requests,
            errors = report.errors,
            actions = report.actions,
            dropped_actions = report.dropped_actions,
            overloaded = report.overloaded,
            oversized = report.oversized,
            states = report.states,
            "shutting down"
        );
        drop(self.publish);
        let _ = tokio::time::timeout(PUBLISH_GRACE, self.publisher).await;
        for t in self.tokens {
            t.undeclare().await.map_err(zerr)?;
        }
        self.session.close().await.map_err(zerr)?;
        Ok(report)
    }
}

/// Runs the daemon until `shutdown` resolves; then drains it (see [`Daemon`]).
pub async fn serve(config: ServeConfig, shutdown: impl Future<Output = ()>) -> Result<ServeReport, ServeError> {
    Daemon::declare(&config).await?.run(shutdown).await
}

/// What every namespace loop shares with the daemon.
struct LoopContext {
    stop: watch::Receiver<bool>,
    publish: mpsc::Sender<Publication>,
    shared: Arc<Shared>,
    isolate: bool,
    record: Option<Arc<std::path::PathBuf>>,
}

impl LoopContext {
    /// Runs the registry's (possibly long) work: off the runtime's worker when namespaces must
    /// not wait for each other.
    fn compute<R>(&self, work: impl FnOnce() -> R) -> R {
        let multi = tokio::runtime::Handle::try_current()
            .is_ok_and(|h| h.runtime_flavor() == tokio::runtime::RuntimeFlavor::MultiThread);
        if self.isolate && multi {
            tokio::task::block_in_place(work)
        } else {
            work()
        }
    }

    /// Writes the episodes the registry finished recording (a few tens of KB each; a failed
    /// write is logged and counted, and the daemon goes on).
    fn write_recordings(&self, registry: &mut Registry) {
        let Some(dir) = &self.record else { return };
        for (name, frame) in registry.recordings.drain(..) {
            let path = dir.join(name);
            match std::fs::write(&path, encode(&frame)) {
                Ok(()) => {
                    self.shared.recorded.fetch_add(1, Ordering::Relaxed);
                    debug!(path = %path.display(), "recorded");
                }
                Err(e) => {
                    self.shared.unrecorded.fetch_add(1, Ordering::Relaxed);
                    warn!(path = %path.display(), error = %e, "recording not written");
                }
            }
        }
    }

    async fn enqueue(&self, publications: Vec<Publication>) {
        for p in publications {
            if matches!(p.frame.header.body, Body::State {}) {
                self.shared.states.fetch_add(1, Ordering::Relaxed);
            }
            if p.droppable {
                let _ = self.publish.try_send(p);
            } else if self.publish.send(p).await.is_err() {
                warn!("publisher stopped");
            }
        }
    }
}

impl Namespace {
    async fn run(mut self, mut ctx: LoopContext) -> Namespace {
        loop {
            // Due deadlines and ticks once per turn, then one request or action: neither a
            // stream of requests nor a crowd of realtime worlds can starve the other.
            let now = Instant::now();
            if self.registry.next_due().is_some_and(|t| t <= now) {
                self.refresh_state_interest().await;
                let publications = ctx.compute(|| self.registry.on_timer(now));
                ctx.write_recordings(&mut self.registry);
                ctx.enqueue(publications).await;
            }
            let due = self.registry.next_due();
            let sleep = async {
                match due {
                    Some(t) => tokio::time::sleep_until(tokio::time::Instant::from_std(t)).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                biased;
                _ = ctx.stop.changed() => break,
                incoming = self.rx.recv() => match incoming {
                    Some(incoming) => self.handle(incoming, &ctx).await,
                    None => break,
                },
                () = self.owners.changed.notified() => {
                    self.registry.update_leases(self.owners.present(), Instant::now());
                }
                _ = sleep => {}
            }
        }
        self
    }

    async fn handle(&mut self, incoming: Incoming, ctx: &LoopContext) {
        ctx.shared.release(incoming.bytes());
        match incoming {
            Incoming::Query { scope, query, .. } => {
                ctx.shared.requests.fetch_add(1, Ordering::Relaxed);
                self.refresh_state_interest().await;
                let registry = &mut self.registry;
                let (reply, publications) = ctx.compute(|| handle_query(registry, &scope, &query));
                let bytes = if !envopt_protocol::codec::within_limits(&reply.bytes) {
                    ctx.shared.errors.fetch_add(1, Ordering::Relaxed);
                    let message = format!(
                        "the reply would take {} bytes, beyond the frame limits: use smaller batches",
                        reply.bytes.len()
                    );
                    encode(&RequestError::new(ErrorCode::TooLarge, message).frame(
                        &reply.world,
                        reply.episode,
                        reply.step,
                    ))
                } else {
                    if reply.error.is_some() {
                        ctx.shared.errors.fetch_add(1, Ordering::Relaxed);
                    }
                    reply.bytes
                };
                // A reply travels with the query's congestion control: clients send their
                // requests with Block (see the client examples).
                if let Err(e) = query.reply(query.key_expr().clone(), bytes).await {
                    warn!(error = %e, "reply failed");
                }
                drop(query);
                ctx.write_recordings(&mut self.registry);
                ctx.enqueue(publications).await;
            }
            Incoming::Action { world, obstacle, payload } => {
                ctx.shared.actions.fetch_add(1, Ordering::Relaxed);
                let publications = match self.registry.on_action(&world, &obstacle, &payload) {
                    OnAction::Publish(p) => p,
                    OnAction::Ready => {
                        self.refresh_state_interest().await;
                        let registry = &mut self.registry;
                        ctx.compute(|| registry.decentral_step(&world, Instant::now()))
                    }
                };
                ctx.write_recordings(&mut self.registry);
                ctx.enqueue(publications).await;
            }
        }
    }

    /// Whether anybody subscribes to the namespace's states, asked just before a request, an
    /// action or a timer is handled. A subscriber declared before a request on the same session
    /// is routed before it, so its states are never missed; the question is a routing-table
    /// lookup.
    async fn refresh_state_interest(&mut self) {
        if let Some(p) = &self.state_interest {
            self.registry.state_wanted = p.matching_status().await.map(|m| m.matching()).unwrap_or(true);
        }
    }
}

/// Hands a query to its namespace's loop. Too large a request is refused, and a full queue
/// answered `overloaded`, at once (from the zenoh callback thread, synchronously).
fn queue_query(
    tx: &mpsc::Sender<Incoming>,
    shared: &Shared,
    limits: &Limits,
    scope: Scope,
    query: zenoh::query::Query,
) {
    use zenoh::Wait;
    let bytes = query.payload().map_or(0, |p| p.len());
    let refuse = |query: &zenoh::query::Query, scope: &Scope, e: RequestError| {
        let _ = query.reply(query.key_expr().clone(), encode(&e.frame(scope.world(), 0, 0))).wait();
    };
    if let Err(e) = Limits::check("--max-request-bytes", limits.request_bytes as u64, bytes as u64, || {
        "request size in bytes".to_string()
    }) {
        shared.oversized.fetch_add(1, Ordering::Relaxed);
        return refuse(&query, &scope, e);
    }
    let busy = RequestError::new(ErrorCode::Overloaded, "the daemon's request queue is full; retry later");
    if !shared.reserve(bytes, limits.queued_bytes) {
        shared.overloaded.fetch_add(1, Ordering::Relaxed);
        return refuse(&query, &scope, busy);
    }
    if let Err(mpsc::error::TrySendError::Full(Incoming::Query { scope, query, .. })) =
        tx.try_send(Incoming::Query { scope, query, bytes })
    {
        shared.release(bytes);
        shared.overloaded.fetch_add(1, Ordering::Relaxed);
        refuse(&query, &scope, busy);
    }
}

/// Hands an action sample to its namespace's loop, or drops it (and counts it) when it is too
/// large or the queue is full: nobody waits for a reply to an action.
fn queue_action(tx: &mpsc::Sender<Incoming>, shared: &Shared, limits: &Limits, sample: zenoh::sample::Sample) {
    let Some((_, world, rest)) = keys::parse(sample.key_expr().as_str()) else { return };
    if sample.payload().len() > limits.action_bytes {
        shared.oversized.fetch_add(1, Ordering::Relaxed);
        return;
    }
    let payload = sample.payload().to_bytes().into_owned();
    if !shared.reserve(payload.len(), limits.queued_bytes) {
        shared.dropped_actions.fetch_add(1, Ordering::Relaxed);
        return;
    }
    let obstacle = rest.get(1).map(|s| s.to_string()).unwrap_or_default();
    let bytes = payload.len();
    if tx.try_send(Incoming::Action { world: world.to_string(), obstacle, payload }).is_err() {
        shared.release(bytes);
        shared.dropped_actions.fetch_add(1, Ordering::Relaxed);
    }
}

/// Fails unless files can be created in `dir` (checked at start, so that a read-only folder is
/// a usage error rather than a stream of warnings).
fn tempfile_probe(dir: &std::path::Path) -> std::io::Result<()> {
    let probe = dir.join(format!(".envopt-probe-{}", std::process::id()));
    std::fs::write(&probe, b"")?;
    std::fs::remove_file(probe)
}

/// Whether a key is literal (no wildcards): only those are served.
fn literal(key: &str) -> bool {
    !key.contains('*') && !key.contains('$')
}

/// Decodes and handles one query: exactly one reply frame.
fn handle_query(registry: &mut Registry, scope: &Scope, query: &zenoh::query::Query) -> (Reply, Vec<Publication>) {
    let world = scope.world();
    let error = |code, message: String| (RequestError::new(code, message).frame(world, 0, 0).into(), Vec::new());
    let Some(payload) = query.payload() else {
        return error(ErrorCode::Malformed, "the request has no payload".into());
    };
    let bytes = payload.to_bytes();
    let frame = match decode(&bytes) {
        Ok(f) => f,
        Err(envopt_protocol::DecodeError::VersionMismatch { peer, ours }) => {
            return error(
                ErrorCode::VersionMismatch,
                format!("protocol version mismatch: client speaks {peer}, daemon speaks {ours}"),
            );
        }
        Err(e) => return error(ErrorCode::Malformed, e.to_string()),
    };
    let kind = frame.header.body.kind();
    let (reply, publications) = registry.handle(scope, frame);
    if let Some(e) = &reply.error {
        warn!(namespace = %registry.namespace, world = %world, request = kind, code = ?e.code, "{}", e.message);
    } else {
        debug!(namespace = %registry.namespace, world = %reply.world, episode = reply.episode, step = reply.step, request = kind, "handled");
    }
    (reply, publications)
}

async fn publish_one(session: &zenoh::Session, p: Publication) {
    let bytes = encode(&p.frame);
    let put = session.put(&p.key, bytes);
    let put = if p.droppable {
        put.congestion_control(CongestionControl::Drop).priority(Priority::DataLow)
    } else {
        put.congestion_control(CongestionControl::Block)
    };
    if let Err(e) = put.await {
        warn!(key = %p.key, error = %e, "publish failed");
    }
}

/// How long the daemon may take to stop after SIGINT or SIGTERM before it exits regardless.
pub const SHUTDOWN_GRACE: Duration = Duration::from_millis(1800);

/// Runs the daemon on a fresh tokio runtime until SIGINT or SIGTERM. Whatever it is doing, the
/// process ends within [`SHUTDOWN_GRACE`] of the signal: a request in flight is bounded by
/// [`Limits::work_per_request`], and a watchdog exits (status 1) should a drain take longer.
pub fn run_blocking(config: ServeConfig) -> Result<ServeReport, ServeError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| ServeError::Config(e.to_string()))?;
    let result = runtime.block_on(async move {
        let shutdown = async {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("SIGTERM handler");
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            std::thread::spawn(|| {
                std::thread::sleep(SHUTDOWN_GRACE);
                error!("the daemon did not stop within {SHUTDOWN_GRACE:?} of the signal; exiting");
                std::process::exit(1);
            });
        };
        serve(config, shutdown).await
    });
    // Do not wait on stray blocking work: the session is closed already.
    runtime.shutdown_timeout(Duration::from_millis(200));
    result
}
