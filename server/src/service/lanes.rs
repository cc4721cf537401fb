//! Fairness inside a namespace: what waits for the namespace's loop is kept in lanes.
//! - The light lane: requests that cost microseconds whatever the world (hello, list, spec,
//!   state, close, and what does not decode). It goes first, so a hello waits for at most the
//!   one request in flight (bounded by `--max-work`), however much work is queued; but after
//!   [`LIGHT_BURST`] light ones in a row a waiting world goes, so that a flood of hellos cannot
//!   starve the steps.
//! - One lane per world: a request on a world's key, a `create` of it, a batched step whose
//!   first world it is, an action for it. Each is answered in arrival order (so a client's
//!   create, reset and steps of a world keep their order); between worlds the loop serves the
//!   lane that waited longest, and a lane it has just served goes behind every lane that
//!   received something meanwhile. So pipelined requests on one world delay another world's
//!   request by at most one request.
//!
//! Lanes are per world rather than per client, because zenoh does not tell a queryable which
//! session a query came from (a session id a client declared could be forged). A client that
//! spreads pipelined heavy requests over k worlds can delay another world's step by up to k
//! requests, never a hello (see the README's "Limits").

use std::collections::{BTreeMap, BTreeSet, VecDeque};

/// Light requests served in a row, at most, while a world's work waits.
pub(super) const LIGHT_BURST: u32 = 64;

/// Which lane a piece of work waits in.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(super) enum Lane {
    /// Cheap requests, served before the others.
    Light,
    /// The namespace's other requests (a batched step naming no world).
    Namespace,
    World(String),
}

struct Queue<T> {
    items: VecDeque<(u64, T)>,
    last_served: u64,
}

/// The lanes of one namespace: push what arrives, pop the next to serve, then say it was
/// served (after taking in what arrived while it was handled).
pub(super) struct Lanes<T> {
    light: VecDeque<T>,
    lanes: BTreeMap<Lane, Queue<T>>,
    /// Lanes with work and not in service, by the stamp that orders them: the later of their
    /// head's arrival and their last service.
    ready: BTreeSet<(u64, Lane)>,
    in_service: Option<Lane>,
    stamp: u64,
    len: usize,
    light_streak: u32,
}

impl<T> Default for Lanes<T> {
    fn default() -> Self {
        Self {
            light: VecDeque::new(),
            lanes: BTreeMap::new(),
            ready: BTreeSet::new(),
            in_service: None,
            stamp: 0,
            len: 0,
            light_streak: 0,
        }
    }
}

impl<T> Lanes<T> {
    /// Items waiting, over every lane.
    pub(super) fn len(&self) -> usize {
        self.len
    }

    fn next_stamp(&mut self) -> u64 {
        self.stamp += 1;
        self.stamp
    }

    pub(super) fn push(&mut self, lane: Lane, item: T) {
        self.len += 1;
        if lane == Lane::Light {
            self.light.push_back(item);
            return;
        }
        let stamp = self.next_stamp();
        let in_service = self.in_service.as_ref() == Some(&lane);
        let q = self.lanes.entry(lane.clone()).or_insert_with(|| Queue { items: VecDeque::new(), last_served: 0 });
        if q.items.is_empty() && !in_service {
            self.ready.insert((stamp.max(q.last_served), lane));
        }
        q.items.push_back((stamp, item));
    }

    /// The next item to serve, and its lane, which stays out of turn until [`Lanes::served`].
    pub(super) fn pop(&mut self) -> Option<(Lane, T)> {
        debug_assert!(self.in_service.is_none(), "pop before the last item was served");
        let world_waits = !self.ready.is_empty();
        if self.light_streak >= LIGHT_BURST && world_waits {
            self.light_streak = 0;
        } else if let Some(item) = self.light.pop_front() {
            self.light_streak += 1;
            self.len -= 1;
            self.in_service = Some(Lane::Light);
            return Some((Lane::Light, item));
        }
        self.light_streak = 0;
        let (_, lane) = self.ready.pop_first()?;
        let q = self.lanes.get_mut(&lane).expect("a ready lane exists");
        let (_, item) = q.items.pop_front().expect("a ready lane has work");
        self.len -= 1;
        self.in_service = Some(lane.clone());
        Some((lane, item))
    }

    /// The item popped from `lane` was handled: the lane goes behind everything that arrived
    /// until now.
    pub(super) fn served(&mut self, lane: Lane) {
        self.in_service = None;
        let stamp = self.next_stamp();
        let Some(q) = self.lanes.get_mut(&lane) else { return };
        q.last_served = stamp;
        match q.items.front() {
            Some(&(head, _)) => {
                self.ready.insert((stamp.max(head), lane));
            }
            None => {
                self.lanes.remove(&lane);
            }
        }
    }

    /// Everything still waiting, in no particular order (at shutdown).
    pub(super) fn drain(&mut self) -> Vec<T> {
        self.ready.clear();
        self.in_service = None;
        self.len = 0;
        let worlds = std::mem::take(&mut self.lanes).into_values().flat_map(|q| q.items.into_iter().map(|(_, t)| t));
        self.light.drain(..).chain(worlds).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(name: &str) -> Lane {
        Lane::World(name.into())
    }

    #[test]
    fn one_lane_is_served_in_arrival_order() {
        let mut l = Lanes::default();
        for k in 0..5 {
            l.push(w("a"), k);
        }
        let mut got = vec![];
        while let Some((lane, k)) = l.pop() {
            got.push(k);
            l.served(lane);
        }
        assert_eq!(got, vec![0, 1, 2, 3, 4]);
        assert_eq!(l.len(), 0);
    }

    #[test]
    fn without_contention_lanes_keep_arrival_order() {
        let mut l = Lanes::default();
        l.push(Lane::Namespace, 0);
        l.push(w("a"), 1);
        l.push(w("b"), 2);
        l.push(Lane::Namespace, 3);
        let mut got = vec![];
        while let Some((lane, k)) = l.pop() {
            got.push(k);
            l.served(lane);
        }
        assert_eq!(got, vec![0, 1, 2, 3]);
    }

    #[test]
    fn what_arrives_during_a_pipelined_lanes_turn_is_served_next() {
        let mut l = Lanes::default();
        for k in 0..20 {
            l.push(w("hostile"), k);
        }
        let (lane, first) = l.pop().unwrap();
        assert_eq!(first, 0);
        // A hello and another world's step arrive while the first step is handled.
        l.push(Lane::Namespace, 100);
        l.push(w("calm"), 200);
        l.served(lane);
        let mut order = vec![];
        while let Some((lane, k)) = l.pop() {
            order.push(k);
            l.served(lane);
        }
        assert_eq!(&order[..2], &[100, 200], "{order:?}");
        assert_eq!(order[2..].to_vec(), (1..20).collect::<Vec<_>>());
    }

    #[test]
    fn light_requests_go_before_queued_heavy_ones() {
        let mut l = Lanes::default();
        for k in 0..20 {
            l.push(w(&format!("hostile{k}")), k);
        }
        let (lane, _) = l.pop().unwrap();
        l.push(Lane::Light, 100);
        l.served(lane);
        assert_eq!(l.pop().map(|(_, k)| k), Some(100));
    }

    #[test]
    fn a_flood_of_light_requests_lets_a_world_through_every_burst() {
        let mut l = Lanes::default();
        l.push(w("a"), 1000);
        for k in 0..(2 * LIGHT_BURST) {
            l.push(Lane::Light, k);
        }
        let mut order = vec![];
        while let Some((lane, k)) = l.pop() {
            order.push(k);
            l.served(lane);
        }
        assert_eq!(order.iter().position(|&k| k == 1000), Some(LIGHT_BURST as usize), "{order:?}");
        assert_eq!(order.len(), 2 * LIGHT_BURST as usize + 1);
    }

    #[test]
    fn busy_lanes_take_turns() {
        let mut l = Lanes::default();
        for k in 0..3 {
            l.push(w("a"), k);
            l.push(w("b"), 10 + k);
        }
        let mut order = vec![];
        while let Some((lane, k)) = l.pop() {
            order.push(k);
            l.served(lane);
        }
        assert_eq!(order, vec![0, 10, 1, 11, 2, 12]);
    }

    #[test]
    fn drain_returns_everything_left() {
        let mut l = Lanes::default();
        l.push(w("a"), 1);
        l.push(w("b"), 2);
        let (lane, _) = l.pop().unwrap();
        l.push(lane, 3);
        let mut left = l.drain();
        left.sort();
        assert_eq!(left, vec![2, 3]);
        assert_eq!(l.len(), 0);
        assert!(l.pop().is_none());
    }
}
