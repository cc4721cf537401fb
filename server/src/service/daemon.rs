//! The daemon as a struct: [`Daemon::declare`] opens the session and declares every
//! namespace's queryables, subscribers and token; [`Daemon::run`] serves until shutdown;
//! `drain` answers what is still queued, lets publications go out and closes the session.

use std::future::Future;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use envopt_protocol::{encode, keys, ErrorCode};
use tokio::sync::{mpsc, watch};
use tracing::{error, info};

use super::config::{zenoh_config, zerr, ServeConfig, ServeError};
use super::counters::{ServeReport, Shared};
use super::ingress::{literal, queue_action, queue_query, Incoming, QUEUE_CAPACITY};
use super::namespace::{LoopContext, Namespace};
use super::owners::OwnerTable;
use super::publisher::Publishers;
use super::recording::Writer;
use super::registry::{Registry, WorldDefaults};
use super::request::{Publication, RequestError, Scope};

/// Publications waiting for the publisher task, at most; droppable ones (state, realtime
/// observations) are dropped beyond it, the others wait.
const PUBLISH_CAPACITY: usize = 65_536;

/// How long queued publications (episode summaries) may take to go out at shutdown.
const PUBLISH_GRACE: Duration = Duration::from_millis(500);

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
    /// Writes the recordings (`--record`), for every namespace.
    record: Option<Arc<std::sync::Mutex<Writer>>>,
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
            remove_partials(dir);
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
            registry.bind_owners = config.bind_owners;
            let owners = Arc::new(OwnerTable::new(config.limits.owner_tokens));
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
            let (t, sh, l, name) = (tx.clone(), shared.clone(), limits.clone(), ns.clone());
            queryables.push(
                session
                    .declare_queryable(keys::all_owner_ctl(ns))
                    .callback(move |query| {
                        let key = query.key_expr().as_str();
                        if let Some(owner) = keys::parse_owner_ctl(&name, key).filter(|_| literal(key)) {
                            queue_query(&t, &sh, &l, Scope::Owner(owner.to_string()), query);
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
            namespaces.push(Namespace { registry, owners, rx, lanes: Default::default(), state_interest });
            info!(namespace = %ns, listen = ?config.listen, connect = ?config.connect, "serving");
        }
        let (publish, mut pub_rx) = mpsc::channel::<Publication>(PUBLISH_CAPACITY);
        let publisher = {
            let session = session.clone();
            tokio::spawn(async move {
                let mut publishers = Publishers::default();
                while let Some(p) = pub_rx.recv().await {
                    publishers.publish(&session, p).await;
                }
            })
        };
        let isolate = namespaces.len() > 1;
        let record =
            config.record.clone().map(|dir| Arc::new(std::sync::Mutex::new(Writer::new(dir, config.record_max_bytes))));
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
            let queued = ns.lanes.drain().into_iter().map(|w| w.incoming);
            let arrived = std::iter::from_fn(|| ns.rx.try_recv().ok());
            for incoming in queued.chain(arrived).collect::<Vec<_>>() {
                if let Incoming::Query { scope, query, .. } = incoming {
                    let e = RequestError::new(ErrorCode::ShuttingDown, "the daemon is shutting down");
                    let _ = query.reply(query.key_expr().clone(), encode(&e.frame(scope.world(), 0, 0))).await;
                }
            }
        }
        for ns in &self.namespaces {
            self.shared.refused_tokens.fetch_add(ns.owners.refused(), Ordering::Relaxed);
        }
        if let Some(w) = self.record.take() {
            let w = w.lock().unwrap_or_else(|p| p.into_inner());
            self.shared.rotated.fetch_add(w.rotated, Ordering::Relaxed);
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
            refused_tokens = report.refused_tokens,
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

/// Removes what a daemon that was killed left half written in `dir` (`*.eorec.partial`).
fn remove_partials(dir: &std::path::Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let suffix = format!(".{}.{}", super::recording::EXTENSION, super::recording::PARTIAL);
    let mut removed = 0;
    for e in entries.flatten() {
        if e.file_name().to_string_lossy().ends_with(&suffix) && std::fs::remove_file(e.path()).is_ok() {
            removed += 1;
        }
    }
    if removed > 0 {
        info!(dir = %dir.display(), removed, "removed recordings a previous daemon left unfinished");
    }
}

/// Fails unless files can be created in `dir` (checked at start, so that a read-only folder is
/// a usage error rather than a stream of warnings).
fn tempfile_probe(dir: &std::path::Path) -> std::io::Result<()> {
    let probe = dir.join(format!(".envopt-probe-{}", std::process::id()));
    std::fs::write(&probe, b"")?;
    std::fs::remove_file(probe)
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
