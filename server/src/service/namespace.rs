//! One namespace's loop: it owns the namespace's registry, takes what arrives from its queue one
//! at a time, runs the due deadlines and ticks, replies, writes recordings and hands
//! publications to the publisher.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Instant;

use envopt_protocol::{decode, encode, Body, DecodeError, ErrorCode, Frame};
use tokio::sync::{mpsc, watch};
use tracing::{debug, warn};

use super::counters::Shared;
use super::ingress::{Incoming, QUEUE_CAPACITY};
use super::lanes::{Lane, Lanes};
use super::owners::OwnerTable;
use super::recording::Outcome;
use super::registry::{OnAction, Registry};
use super::request::{Publication, Reply, RequestError, Scope};

/// One namespace: its registry and the loop that owns it.
pub(super) struct Namespace {
    pub(super) registry: Registry,
    pub(super) owners: Arc<OwnerTable>,
    pub(super) rx: mpsc::Receiver<Incoming>,
    /// What was taken from `rx` and waits for its turn (see [`lanes`](super::lanes)).
    pub(super) lanes: Lanes<Work>,
    /// Declared for its matching status only (puts go to each world's own key): states are
    /// built and sent only while somebody subscribes.
    pub(super) state_interest: Option<zenoh::pubsub::Publisher<'static>>,
}

/// What every namespace loop shares with the daemon.
pub(super) struct LoopContext {
    pub(super) stop: watch::Receiver<bool>,
    pub(super) publish: mpsc::Sender<Publication>,
    pub(super) shared: Arc<Shared>,
    pub(super) isolate: bool,
    pub(super) record: Option<Arc<std::sync::Mutex<super::recording::Writer>>>,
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

    /// Hands the registry's recording pieces to the writer (a chunk of at most ~1 MiB each; a
    /// recording that cannot be completed is removed, logged and counted, and the daemon goes
    /// on).
    fn write_recordings(&self, registry: &mut Registry) {
        let Some(writer) = &self.record else {
            registry.recordings.clear();
            return;
        };
        if registry.recordings.is_empty() {
            return;
        }
        let mut w = writer.lock().unwrap_or_else(|p| p.into_inner());
        for (name, piece) in registry.recordings.drain(..) {
            match w.piece(&name, piece) {
                Outcome::Pending => {}
                Outcome::Recorded(path) => {
                    self.shared.recorded.fetch_add(1, Ordering::Relaxed);
                    debug!(path = %path.display(), "recorded");
                }
                Outcome::Dropped(why) => {
                    self.shared.unrecorded.fetch_add(1, Ordering::Relaxed);
                    warn!(recording = %name.display(), "recording dropped: {why}");
                }
                Outcome::Aborted => debug!(recording = %name.display(), "recording aborted: its episode will not end"),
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

/// One piece of work in its lane: requests are decoded on arrival, to find their lane (light,
/// or the world they create or step first), and handled from that decoding.
pub(super) struct Work {
    pub(super) incoming: Incoming,
    decoded: Option<Result<Frame, DecodeError>>,
}

impl Work {
    fn new(incoming: Incoming) -> (Lane, Work) {
        let (lane, decoded) = match &incoming {
            Incoming::Query { scope, query, .. } => {
                // Decoded once, here: the lane depends on the request's kind and worlds. A
                // queued request thus holds its payload and its decoding (both within
                // --max-queued-bytes twice over).
                let decoded = query.payload().map(|p| decode(&p.to_bytes()));
                let lane = match (scope, decoded.as_ref().map(|d| d.as_ref().map(|f| &f.header.body))) {
                    (_, None | Some(Err(_))) => Lane::Light,
                    (
                        _,
                        Some(Ok(Body::Hello { .. } | Body::List {} | Body::Spec {} | Body::State {} | Body::Close {})),
                    ) => Lane::Light,
                    (Scope::World(w), _) => Lane::World(w.clone()),
                    (_, Some(Ok(Body::Create { world, .. }))) => Lane::World(world.clone()),
                    (_, Some(Ok(Body::Step { worlds }))) if !worlds.is_empty() => Lane::World(worlds[0].world.clone()),
                    (Scope::Namespace | Scope::Owner(_), _) => Lane::Namespace,
                };
                (lane, decoded)
            }
            Incoming::Action { world, .. } => (Lane::World(world.clone()), None),
        };
        (lane, Work { incoming, decoded })
    }
}

impl Namespace {
    /// Moves what arrived into the lanes (as much as they may hold).
    fn take_arrivals(&mut self) {
        while self.lanes.len() < QUEUE_CAPACITY {
            let Ok(incoming) = self.rx.try_recv() else { break };
            let (lane, work) = Work::new(incoming);
            self.lanes.push(lane, work);
        }
    }

    pub(super) async fn run(mut self, mut ctx: LoopContext) -> Namespace {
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
            if self.owners.dirty() {
                self.registry.owners_changed(self.owners.take_changes(), Instant::now());
            }
            self.take_arrivals();
            if let Some((lane, work)) = self.lanes.pop() {
                if ctx.stop.has_changed().unwrap_or(true) {
                    self.lanes.push(lane, work);
                    break;
                }
                self.handle(work, &ctx).await;
                // What arrived meanwhile goes ahead of this lane's next item.
                self.take_arrivals();
                self.lanes.served(lane);
                continue;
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
                    Some(incoming) => {
                        let (lane, work) = Work::new(incoming);
                        self.lanes.push(lane, work);
                    }
                    None => break,
                },
                () = self.owners.changed.notified() => {}
                _ = sleep => {}
            }
        }
        self
    }

    async fn handle(&mut self, work: Work, ctx: &LoopContext) {
        let Work { incoming, decoded } = work;
        ctx.shared.release(incoming.bytes());
        match incoming {
            Incoming::Query { scope, query, .. } => {
                ctx.shared.requests.fetch_add(1, Ordering::Relaxed);
                self.refresh_state_interest().await;
                let registry = &mut self.registry;
                let (reply, publications) = ctx.compute(|| handle_query(registry, &scope, &query, decoded));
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

/// Decodes and handles one query: exactly one reply frame.
fn handle_query(
    registry: &mut Registry,
    scope: &Scope,
    query: &zenoh::query::Query,
    decoded: Option<Result<Frame, DecodeError>>,
) -> (Reply, Vec<Publication>) {
    let world = scope.world();
    let error = |code, message: String| (RequestError::new(code, message).frame(world, 0, 0).into(), Vec::new());
    let decoded = decoded.or_else(|| query.payload().map(|p| decode(&p.to_bytes())));
    let Some(decoded) = decoded else {
        return error(ErrorCode::Malformed, "the request has no payload".into());
    };
    let frame = match decoded {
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
