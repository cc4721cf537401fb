//! The live owner tokens of a namespace, as the liveliness subscriber sees them; the loop hands
//! them to its registry, whose leases close the worlds of owners gone for longer than the grace
//! ([`registry::leases`](super::registry::leases)).

use tracing::warn;

/// The live owner tokens of one namespace (owner → its sessions), kept by the liveliness
/// subscriber's callback; the loop is woken to pass them to its registry.
#[derive(Default)]
pub(super) struct OwnerTable {
    pub(super) sessions: std::sync::Mutex<std::collections::BTreeMap<String, std::collections::BTreeSet<String>>>,
    pub(super) changed: tokio::sync::Notify,
}

/// Owner tokens tracked per namespace, at most (beyond, new ones are ignored and logged).
const MAX_OWNER_TOKENS: usize = 65_536;

impl OwnerTable {
    pub(super) fn set(&self, owner: &str, session: &str, alive: bool) {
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

    pub(super) fn present(&self) -> std::collections::BTreeSet<String> {
        self.sessions.lock().unwrap_or_else(|p| p.into_inner()).keys().cloned().collect()
    }
}
