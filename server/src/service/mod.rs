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

/// Counters reported when the daemon stops.
#[derive(Clone, Debug, Default)]
pub struct ServeReport {
    pub requests: u64,
    pub errors: u64,
    pub actions: u64,
}

/// Runs the daemon until `shutdown` resolves; then undeclares everything and closes the
/// session.
pub async fn serve(config: ServeConfig, shutdown: impl Future<Output = ()>) -> Result<ServeReport, ServeError> {
    for ns in &config.namespaces {
        keys::namespace(ns).map_err(|e| ServeError::Config(e.to_string()))?;
    }
    if config.namespaces.is_empty() {
        return Err(ServeError::Config("no namespace to serve".into()));
    }
    let session = zenoh::open(zenoh_config(&config)?).await.map_err(zerr)?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<Incoming>();
    let mut registries = Vec::new();
    let mut tokens = Vec::new();
    let mut queryables = Vec::new();
    let mut subscribers = Vec::new();
    for (i, ns) in config.namespaces.iter().enumerate() {
        let mut r = Registry::new(ns, config.defaults.clone());
        r.publish_state = config.publish_state;
        r.default_mode = config.default_mode;
        r.default_deadline = config.deadline;
        r.default_period = config.period;
        registries.push(r);
        let t = tx.clone();
        queryables.push(
            session
                .declare_queryable(keys::namespace_ctl(ns))
                .callback(move |query| {
                    let _ = t.send(Incoming::Query { ns: i, scope: Scope::Namespace, query });
                })
                .await
                .map_err(zerr)?,
        );
        let t = tx.clone();
        queryables.push(
            session
                .declare_queryable(keys::all_world_ctl(ns))
                .callback(move |query| {
                    let world =
                        keys::parse(query.key_expr().as_str()).map(|(_, w, _)| w.to_string()).unwrap_or_default();
                    let _ = t.send(Incoming::Query { ns: i, scope: Scope::World(world), query });
                })
                .await
                .map_err(zerr)?,
        );
        let t = tx.clone();
        subscribers.push(
            session
                .declare_subscriber(keys::all_actions(ns))
                .callback(move |sample| {
                    if let Some((_, world, rest)) = keys::parse(sample.key_expr().as_str()) {
                        let obstacle = rest.get(1).map(|s| s.to_string()).unwrap_or_default();
                        let _ = t.send(Incoming::Action {
                            ns: i,
                            world: world.to_string(),
                            obstacle,
                            payload: sample.payload().to_bytes().into_owned(),
                        });
                    }
                })
                .await
                .map_err(zerr)?,
        );
        tokens.push(session.liveliness().declare_token(keys::daemon_token(ns)).await.map_err(zerr)?);
        info!(namespace = %ns, listen = ?config.listen, connect = ?config.connect, "serving");
    }
    drop(tx);
    let mut report = ServeReport::default();
    tokio::pin!(shutdown);
    loop {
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
            incoming = rx.recv() => match incoming {
                Some(Incoming::Query { ns, scope, query }) => {
                    report.requests += 1;
                    let (reply, publications) = handle_query(&mut registries[ns], &scope, &query);
                    if matches!(reply.header.body, Body::Error { .. }) {
                        report.errors += 1;
                    }
                    // A reply travels with the query's congestion control: clients send their
                    // requests with Block (see the client examples).
                    if let Err(e) = query.reply(query.key_expr().clone(), encode(&reply)).await {
                        warn!(error = %e, "reply failed");
                    }
                    drop(query);
                    publish(&session, publications).await;
                }
                Some(Incoming::Action { ns, world, obstacle, payload }) => {
                    report.actions += 1;
                    let publications = registries[ns].on_action(&world, &obstacle, &payload, Instant::now());
                    publish(&session, publications).await;
                }
                None => break,
            },
            _ = sleep => {
                let now = Instant::now();
                for r in registries.iter_mut() {
                    let publications = r.on_timer(now);
                    publish(&session, publications).await;
                }
            }
        }
    }
    info!(requests = report.requests, errors = report.errors, actions = report.actions, "shutting down");
    for s in subscribers {
        s.undeclare().await.map_err(zerr)?;
    }
    for q in queryables {
        q.undeclare().await.map_err(zerr)?;
    }
    for t in tokens {
        t.undeclare().await.map_err(zerr)?;
    }
    session.close().await.map_err(zerr)?;
    Ok(report)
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

async fn publish(session: &zenoh::Session, publications: Vec<Publication>) {
    for p in publications {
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
