//! What the daemon counts: [`ServeReport`] when it stops, and the atomic counters and queue
//! budget that the zenoh callbacks and the namespace loops share.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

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
    /// Owner tokens ignored beyond `--max-owner-tokens`.
    pub refused_tokens: u64,
    /// Complete recordings removed to stay within `--record-max-bytes`.
    pub rotated: u64,
}

/// Counters and the queue budget, shared by the zenoh callbacks and the loops.
#[derive(Default)]
pub(super) struct Shared {
    pub(super) requests: AtomicU64,
    pub(super) errors: AtomicU64,
    pub(super) actions: AtomicU64,
    pub(super) dropped_actions: AtomicU64,
    pub(super) overloaded: AtomicU64,
    pub(super) oversized: AtomicU64,
    pub(super) states: AtomicU64,
    pub(super) recorded: AtomicU64,
    pub(super) unrecorded: AtomicU64,
    pub(super) refused_tokens: AtomicU64,
    pub(super) rotated: AtomicU64,
    /// Bytes of the requests and actions in every queue now.
    pub(super) queued_bytes: AtomicUsize,
}

impl Shared {
    pub(super) fn report(&self) -> ServeReport {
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
            refused_tokens: get(&self.refused_tokens),
            rotated: get(&self.rotated),
        }
    }

    /// Takes `bytes` of the queue budget, or says there is not enough left.
    pub(super) fn reserve(&self, bytes: usize, budget: usize) -> bool {
        let before = self.queued_bytes.fetch_add(bytes, Ordering::Relaxed);
        if before + bytes > budget {
            self.queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
            return false;
        }
        true
    }

    pub(super) fn release(&self, bytes: usize) {
        self.queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
    }
}
