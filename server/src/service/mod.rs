//! `envopt serve`: the zenoh daemon.
//!
//! One zenoh session (router mode by default, listening on `tcp/127.0.0.1:7447`, multicast
//! scouting off) serves one or more namespaces. Per namespace it declares a liveliness token,
//! the namespace and world control queryables, and a subscriber for decentralized actions.
//! Everything that arrives goes through one channel into one loop that owns the worlds, so
//! requests are handled one at a time, in arrival order: no locks, and a step in flight always
//! finishes before shutdown. Batched steps use both cores inside that loop.
//!
//! - [`registry`]: control requests → one reply + publications (no network).
//! - [`world_entry`]: a world and its wire conversions.
//! - [`decentralized`]: lockstep and realtime modes.

pub mod decentralized;
pub mod registry;
pub mod world_entry;

use std::future::Future;
use std::time::{Duration, Instant};

use envopt_protocol::{decode, encode, keys, Body, ErrorCode, Frame};
use tracing::{debug, info, warn};
use zenoh::qos::{CongestionControl, Priority};

use crate::scenarios::ScenarioConfig;
use registry::{Publication, Registry, Scope};

/// How the daemon runs.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// Endpoints to listen on (default: `tcp/127.0.0.1:7447`).
    pub listen: Vec<String>,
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
    /// Publish every world's state after every step (default: true).
    pub publish_state: bool,
    /// Let zenoh hand large messages to same-host peers through shared memory (default: true).
    pub shared_memory: bool,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: Vec::new(),
            namespaces: vec!["default".into()],
            multicast: false,
            defaults: ScenarioConfig::default(),
            default_mode: envopt_protocol::Mode::Centralized,
            deadline: decentralized::DEFAULT_DEADLINE,
            period: decentralized::DEFAULT_PERIOD,
            publish_state: true,
            shared_memory: true,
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
    ServeError::Zenoh(e.to_string())
}

/// The zenoh configuration of the daemon.
pub fn zenoh_config(c: &ServeConfig) -> Result<zenoh::Config, ServeError> {
    for e in &c.listen {
        check_endpoint("--listen", e)?;
    }
    for e in &c.connect {
        check_endpoint("--connect", e)?;
    }
    let mut z = zenoh::Config::default();
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    let set = |z: &mut zenoh::Config, k: &str, v: &str| {
        z.insert_json5(k, v).map_err(|e| ServeError::Config(format!("{k}: {e}")))
    };
    set(&mut z, "mode", if c.connect.is_empty() { "\"router\"" } else { "\"peer\"" })?;
    set(&mut z, "listen/endpoints", &json(&c.listen))?;
    set(&mut z, "connect/endpoints", &json(&c.connect))?;
    set(&mut z, "scouting/multicast/enabled", if c.multicast { "true" } else { "false" })?;
    set(&mut z, "transport/shared_memory/enabled", if c.shared_memory { "true" } else { "false" })?;
    Ok(z)
}

/// This build carries only zenoh's TCP transport: endpoints are `tcp/<host>:<port>`.
fn check_endpoint(field: &str, e: &str) -> Result<(), ServeError> {
    let bad = |why: &str| {
        ServeError::Config(format!("{field} {e:?}: {why} (expected tcp/<host>:<port>, e.g. tcp/127.0.0.1:7447)"))
    };
    let addr = e.strip_prefix("tcp/").ok_or_else(|| bad("only the tcp transport is built in"))?;
    let addr = addr.split('#').next().unwrap_or(addr);
    let (host, port) = addr.rsplit_once(':').ok_or_else(|| bad("no port"))?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(bad("bad host or port"));
    }
    Ok(())
}

/// What arrives in the loop.
enum Incoming {
    Query { ns: usize, scope: Scope, query: zenoh::query::Query },
    Action { ns: usize, world: String, obstacle: String, payload: Vec<u8> },
}

/// Requests and actions waiting for the loop, at most. Beyond it a query is answered
/// `overloaded` at once and an action is dropped (and counted), so memory stays bounded.
const QUEUE_CAPACITY: usize = 4096;
/// Publications waiting for the publisher task, at most; droppable ones (state, realtime
/// observations) are dropped beyond it, the others wait.
const PUBLISH_CAPACITY: usize = 65_536;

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
    /// World states sent (built only while somebody subscribes).
    pub states: u64,
}

/// Hands a query to the loop; when the queue is full, answers `overloaded` at once (from the
/// zenoh callback thread, synchronously).
fn queue_query(
    tx: &tokio::sync::mpsc::Sender<Incoming>,
    overloaded: &std::sync::atomic::AtomicU64,
    ns: usize,
    scope: Scope,
    query: zenoh::query::Query,
) {
    use zenoh::Wait;
    if let Err(tokio::sync::mpsc::error::TrySendError::Full(Incoming::Query { scope, query, .. })) =
        tx.try_send(Incoming::Query { ns, scope, query })
    {
        overloaded.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let world = match &scope {
            Scope::World(w) => w.as_str(),
            Scope::Namespace => "",
        };
        let message = "the daemon's request queue is full; retry later".to_string();
        let f = Frame::new(world, 0, 0, Body::Error { code: ErrorCode::Overloaded, message });
        let _ = query.reply(query.key_expr().clone(), encode(&f)).wait();
    }
}

/// Whether a key is literal (no wildcards): only those are served.
fn literal(key: &str) -> bool {
    !key.contains('*') && !key.contains('$')
}

/// Runs the daemon until `shutdown` resolves; then stops taking requests, answers the ones
/// still queued with `shutting_down`, undeclares everything and closes the session.
pub async fn serve(config: ServeConfig, shutdown: impl Future<Output = ()>) -> Result<ServeReport, ServeError> {
    for ns in &config.namespaces {
        keys::namespace(ns).map_err(|e| ServeError::Config(e.to_string()))?;
    }
    if config.namespaces.is_empty() {
        return Err(ServeError::Config("no namespace to serve".into()));
    }
    let session = zenoh::open(zenoh_config(&config)?).await.map_err(zerr)?;
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Incoming>(QUEUE_CAPACITY);
    let dropped_actions = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let overloaded = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let mut registries = Vec::new();
    let mut tokens = Vec::new();
    let mut queryables = Vec::new();
    let mut subscribers = Vec::new();
    let mut state_interest = Vec::new();
    for (i, ns) in config.namespaces.iter().enumerate() {
        let mut r = Registry::new(ns, config.defaults.clone());
        r.publish_state = config.publish_state;
        r.default_mode = config.default_mode;
        r.default_deadline = config.deadline;
        r.default_period = config.period;
        registries.push(r);
        let (t, busy) = (tx.clone(), overloaded.clone());
        let ns_key = keys::namespace_ctl(ns);
        queryables.push(
            session
                .declare_queryable(ns_key.clone())
                .callback(move |query| {
                    // Wildcard queries could reach several namespaces: not served.
                    if query.key_expr().as_str() != ns_key {
                        return;
                    }
                    queue_query(&t, &busy, i, Scope::Namespace, query);
                })
                .await
                .map_err(zerr)?,
        );
        let (t, busy) = (tx.clone(), overloaded.clone());
        queryables.push(
            session
                .declare_queryable(keys::all_world_ctl(ns))
                .callback(move |query| {
                    let key = query.key_expr().as_str().to_string();
                    let Some(world) = keys::parse(&key).map(|(_, w, _)| w.to_string()) else { return };
                    if !literal(&key) || keys::world(&world).is_err() {
                        return;
                    }
                    queue_query(&t, &busy, i, Scope::World(world), query);
                })
                .await
                .map_err(zerr)?,
        );
        let (t, dropped) = (tx.clone(), dropped_actions.clone());
        subscribers.push(
            session
                .declare_subscriber(keys::all_actions(ns))
                .callback(move |sample| {
                    if let Some((_, world, rest)) = keys::parse(sample.key_expr().as_str()) {
                        let obstacle = rest.get(1).map(|s| s.to_string()).unwrap_or_default();
                        let payload = sample.payload().to_bytes().into_owned();
                        if t.try_send(Incoming::Action { ns: i, world: world.to_string(), obstacle, payload }).is_err()
                        {
                            dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        }
                    }
                })
                .await
                .map_err(zerr)?,
        );
        // Declared for its matching status only (puts go to each world's own key): states are
        // built and sent only while somebody subscribes.
        state_interest.push(if config.publish_state {
            Some(session.declare_publisher(keys::all_states(ns)).await.map_err(zerr)?)
        } else {
            None
        });
        tokens.push(session.liveliness().declare_token(keys::daemon_token(ns)).await.map_err(zerr)?);
        info!(namespace = %ns, listen = ?config.listen, connect = ?config.connect, "serving");
    }
    drop(tx);
    // Publications go out from their own task, so that a slow subscriber cannot stall the
    // loop (and with it every world).
    let (pub_tx, mut pub_rx) = tokio::sync::mpsc::channel::<Publication>(PUBLISH_CAPACITY);
    let publisher = {
        let session = session.clone();
        tokio::spawn(async move {
            while let Some(p) = pub_rx.recv().await {
                publish(&session, p).await;
            }
        })
    };
    let states = std::sync::atomic::AtomicU64::new(0);
    let enqueue = |publications: Vec<Publication>| {
        let pub_tx = pub_tx.clone();
        let states = &states;
        async move {
            for p in publications {
                if matches!(p.frame.header.body, Body::State) {
                    states.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
                if p.droppable {
                    let _ = pub_tx.try_send(p);
                } else if pub_tx.send(p).await.is_err() {
                    warn!("publisher stopped");
                }
            }
        }
    };
    let mut report = ServeReport::default();
    tokio::pin!(shutdown);
    loop {
        // Due deadlines and ticks first: a stream of actions must not starve them.
        let now = Instant::now();
        if registries.iter().filter_map(Registry::next_due).any(|t| t <= now) {
            refresh_state_interest(&mut registries, &state_interest).await;
            for r in registries.iter_mut() {
                enqueue(r.on_timer(now)).await;
            }
        }
        let due = registries.iter().filter_map(Registry::next_due).min();
        let sleep = async {
            match due {
                Some(t) => tokio::time::sleep_until(tokio::time::Instant::from_std(t)).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            _ = sleep => {}
            incoming = rx.recv() => match incoming {
                Some(Incoming::Query { ns, scope, query }) => {
                    report.requests += 1;
                    refresh_state_interest(&mut registries, &state_interest).await;
                    let (reply, publications) = handle_query(&mut registries[ns], &scope, &query);
                    let mut bytes = encode(&reply);
                    if !envopt_protocol::codec::within_limits(&bytes) {
                        let message = format!("the reply would take {} bytes, beyond the frame limits: use smaller batches", bytes.len());
                        bytes = encode(&Frame::new(&reply.header.world, reply.header.episode, reply.header.step, Body::Error { code: ErrorCode::TooLarge, message }));
                        report.errors += 1;
                    } else if matches!(reply.header.body, Body::Error { .. }) {
                        report.errors += 1;
                    }
                    // A reply travels with the query's congestion control: clients send their
                    // requests with Block (see the client examples).
                    if let Err(e) = query.reply(query.key_expr().clone(), bytes).await {
                        warn!(error = %e, "reply failed");
                    }
                    drop(query);
                    enqueue(publications).await;
                }
                Some(Incoming::Action { ns, world, obstacle, payload }) => {
                    report.actions += 1;
                    refresh_state_interest(&mut registries, &state_interest).await;
                    let publications = registries[ns].on_action(&world, &obstacle, &payload, Instant::now());
                    enqueue(publications).await;
                }
                None => break,
            },
        }
    }
    // Stop taking requests, then answer what is still queued.
    for q in queryables {
        q.undeclare().await.map_err(zerr)?;
    }
    for s in subscribers {
        s.undeclare().await.map_err(zerr)?;
    }
    for p in state_interest.into_iter().flatten() {
        p.undeclare().await.map_err(zerr)?;
    }
    while let Ok(incoming) = rx.try_recv() {
        if let Incoming::Query { scope, query, .. } = incoming {
            let world = match &scope {
                Scope::World(w) => w.as_str(),
                Scope::Namespace => "",
            };
            let f = Frame::new(
                world,
                0,
                0,
                Body::Error { code: ErrorCode::ShuttingDown, message: "the daemon is shutting down".into() },
            );
            let _ = query.reply(query.key_expr().clone(), encode(&f)).await;
        }
    }
    report.dropped_actions = dropped_actions.load(std::sync::atomic::Ordering::Relaxed);
    report.overloaded = overloaded.load(std::sync::atomic::Ordering::Relaxed);
    report.states = states.load(std::sync::atomic::Ordering::Relaxed);
    info!(
        requests = report.requests,
        errors = report.errors,
        actions = report.actions,
        dropped_actions = report.dropped_actions,
        overloaded = report.overloaded,
        states = report.states,
        "shutting down"
    );
    drop(pub_tx);
    // Let queued publications (episode summaries) go out, briefly.
    let _ = tokio::time::timeout(Duration::from_millis(500), publisher).await;
    for t in tokens {
        t.undeclare().await.map_err(zerr)?;
    }
    session.close().await.map_err(zerr)?;
    Ok(report)
}

/// Whether anybody subscribes to each namespace's states, asked just before a request, an
/// action or a timer is handled. A subscriber declared before a request on the same session is
/// routed before it, so its states are never missed; the question is a routing-table lookup.
async fn refresh_state_interest(registries: &mut [Registry], interest: &[Option<zenoh::pubsub::Publisher<'static>>]) {
    for (r, p) in registries.iter_mut().zip(interest) {
        if let Some(p) = p {
            r.state_wanted = p.matching_status().await.map(|m| m.matching()).unwrap_or(true);
        }
    }
}

/// Decodes and handles one query: exactly one reply frame.
fn handle_query(registry: &mut Registry, scope: &Scope, query: &zenoh::query::Query) -> (Frame, Vec<Publication>) {
    let world = match scope {
        Scope::World(w) => w.clone(),
        Scope::Namespace => String::new(),
    };
    let error = |code, message: String| (Frame::new(&world, 0, 0, Body::Error { code, message }), Vec::new());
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
    if let Body::Error { code, message } = &reply.header.body {
        warn!(namespace = %registry.namespace, world = %world, request = kind, code = ?code, "{message}");
    } else {
        debug!(namespace = %registry.namespace, world = %reply.header.world, episode = reply.header.episode, step = reply.header.step, request = kind, "handled");
    }
    (reply, publications)
}

async fn publish(session: &zenoh::Session, p: Publication) {
    {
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
}

/// Runs the daemon on a fresh tokio runtime until SIGINT or SIGTERM.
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
        };
        serve(config, shutdown).await
    });
    // Do not wait on stray blocking work: the session is closed already.
    runtime.shutdown_timeout(Duration::from_millis(200));
    result
}
