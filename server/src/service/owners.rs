//! The live owner tokens of a namespace, as the liveliness subscriber sees them. The subscriber's
//! callback records which owners came or went; the loop takes those changes and hands them to its
//! registry, whose leases close the worlds of owners gone for longer than the grace
//! ([`registry::leases`](super::registry::leases)). Each token costs O(log n) here, and a
//! namespace tracks at most `--max-owner-tokens` of them: the excess is refused, counted and
//! logged (the first time, then at every power of two).

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use tracing::warn;

/// The live owner tokens of one namespace, kept by the liveliness subscriber's callback.
pub(super) struct OwnerTable {
    inner: Mutex<Tokens>,
    /// Woken when an owner comes or goes, so that an idle loop hands the change on at once.
    pub(super) changed: tokio::sync::Notify,
    dirty: AtomicBool,
    cap: usize,
}

#[derive(Default)]
struct Tokens {
    sessions: BTreeMap<String, BTreeSet<String>>,
    count: usize,
    /// Owners whose presence changed since the loop last looked: whether they are present now.
    changes: BTreeMap<String, bool>,
    refused: u64,
}

impl OwnerTable {
    pub(super) fn new(cap: usize) -> Self {
        Self { inner: Mutex::default(), changed: tokio::sync::Notify::new(), dirty: AtomicBool::new(false), cap }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Tokens> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A token `owner/<owner>/<session>` appeared (`alive`) or went.
    pub(super) fn set(&self, owner: &str, session: &str, alive: bool) {
        let mut t = self.lock();
        let flipped = if alive {
            if t.sessions.get(owner).is_some_and(|s| s.contains(session)) {
                return;
            }
            if t.count >= self.cap {
                t.refused += 1;
                if t.refused.is_power_of_two() {
                    warn!(
                        owner,
                        refused = t.refused,
                        cap = self.cap,
                        "too many owner tokens: ignored (--max-owner-tokens)"
                    );
                }
                return;
            }
            t.count += 1;
            let s = t.sessions.entry(owner.to_string()).or_default();
            s.insert(session.to_string());
            s.len() == 1
        } else {
            let Some(s) = t.sessions.get_mut(owner) else { return };
            if !s.remove(session) {
                return;
            }
            let gone = s.is_empty();
            if gone {
                t.sessions.remove(owner);
            }
            t.count -= 1;
            gone
        };
        if flipped {
            t.changes.insert(owner.to_string(), alive);
            drop(t);
            self.dirty.store(true, Ordering::Release);
            self.changed.notify_one();
        }
    }

    /// Whether owners came or went since the last call, cheaply (an atomic).
    pub(super) fn dirty(&self) -> bool {
        self.dirty.load(Ordering::Acquire)
    }

    /// The owners that came (`true`) or went (`false`) since the last call.
    pub(super) fn take_changes(&self) -> Vec<(String, bool)> {
        let mut t = self.lock();
        self.dirty.store(false, Ordering::Release);
        std::mem::take(&mut t.changes).into_iter().collect()
    }

    /// Tokens refused beyond the cap, since the daemon started.
    pub(super) fn refused(&self) -> u64 {
        self.lock().refused
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_owner_is_present_while_any_of_its_tokens_lives() {
        let t = OwnerTable::new(10);
        t.set("alice", "s1", true);
        t.set("alice", "s2", true);
        assert_eq!(t.take_changes(), vec![("alice".to_string(), true)]);
        t.set("alice", "s1", false);
        assert!(!t.dirty() && t.take_changes().is_empty(), "alice still holds s2");
        t.set("alice", "s2", false);
        assert_eq!(t.take_changes(), vec![("alice".to_string(), false)]);
    }

    #[test]
    fn tokens_beyond_the_cap_are_refused_and_counted() {
        let t = OwnerTable::new(3);
        for k in 0..5 {
            t.set(&format!("o{k}"), "s", true);
        }
        assert_eq!(t.refused(), 2);
        assert_eq!(t.take_changes().len(), 3);
        // A refused token's going is nothing; a freed place takes the next one.
        t.set("o4", "s", false);
        t.set("o0", "s", false);
        t.set("o4", "s", true);
        assert_eq!(t.take_changes(), vec![("o0".to_string(), false), ("o4".to_string(), true)]);
    }
}
