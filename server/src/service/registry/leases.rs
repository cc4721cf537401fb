//! Leases: a world created with an owner lives while the owner holds a liveliness token, and
//! `lease_grace` beyond its last one (default:
//! [`DEFAULT_LEASE_GRACE`](super::worlds::DEFAULT_LEASE_GRACE)).

use std::collections::BTreeSet;
use std::time::Instant;

use super::worlds::Registry;

impl Registry {
    /// Tells the registry which owners hold a live token now (`present`). A world whose owner
    /// is not among them is closed `lease_grace` after it was first missed (by
    /// [`Registry::on_timer`]); one whose owner is back keeps running.
    pub fn update_leases(&mut self, present: BTreeSet<String>, now: Instant) {
        let mut changes: Vec<(String, bool)> =
            self.owners_present.difference(&present).map(|o| (o.clone(), false)).collect();
        changes.extend(present.difference(&self.owners_present).map(|o| (o.clone(), true)));
        self.owners_changed(changes, now);
    }

    /// Tells the registry which owners came (`true`) or went (`false`); see
    /// [`Registry::update_leases`]. Costs O(log n) per change plus one pass over the worlds.
    pub fn owners_changed(&mut self, changes: Vec<(String, bool)>, now: Instant) {
        if changes.is_empty() {
            return;
        }
        for (owner, present) in &changes {
            if *present {
                self.owners_present.insert(owner.clone());
            } else {
                self.owners_present.remove(owner);
            }
        }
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

    /// Closes every world whose owner's lease ran out; returns their names.
    pub(super) fn expire_leases(&mut self, now: Instant) -> Vec<String> {
        let gone: Vec<String> = self
            .worlds
            .iter()
            .filter(|(_, e)| e.lease_expires.is_some_and(|t| t <= now))
            .map(|(k, _)| k.clone())
            .collect();
        for w in &gone {
            if let Some(e) = self.close_world(w) {
                let owner = e.owner.unwrap_or_default();
                self.retired.leases.insert(w.clone(), (owner, self.lease_grace, now));
            }
            self.expired += 1;
        }
        gone
    }
}
