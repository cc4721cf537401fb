//! What arrives from zenoh: queries and action samples, handed from the callbacks to their
//! namespace's bounded queue, or refused there and then (too large, or the queue full).

use std::sync::atomic::Ordering;

use envopt_protocol::{encode, keys, ErrorCode};
use tokio::sync::mpsc;

use super::counters::Shared;
use super::limits::Limits;
use super::request::{RequestError, Scope};

/// What arrives in a namespace's loop, with the bytes it holds of the queue budget.
pub(super) enum Incoming {
    Query { scope: Scope, query: zenoh::query::Query, bytes: usize },
    Action { world: String, obstacle: String, payload: Vec<u8> },
}

impl Incoming {
    pub(super) fn bytes(&self) -> usize {
        match self {
            Incoming::Query { bytes, .. } => *bytes,
            Incoming::Action { payload, .. } => payload.len(),
        }
    }
}

/// Requests and actions waiting for one namespace's loop, at most (the bytes they hold are
/// bounded by [`Limits::queued_bytes`]). Beyond either a query is answered `overloaded` at once
/// and an action is dropped (and counted), so memory stays bounded.
pub(super) const QUEUE_CAPACITY: usize = 4096;

/// Hands a query to its namespace's loop. Too large a request is refused, and a full queue
/// answered `overloaded`, at once (from the zenoh callback thread, synchronously).
pub(super) fn queue_query(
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
    if let Err(e) = Limits::check_request_bytes(limits.request_bytes, bytes) {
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
pub(super) fn queue_action(
    tx: &mpsc::Sender<Incoming>,
    shared: &Shared,
    limits: &Limits,
    sample: zenoh::sample::Sample,
) {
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

/// Whether a key is literal (no wildcards): only those are served.
pub(super) fn literal(key: &str) -> bool {
    !key.contains('*') && !key.contains('$')
}
