//! What one client may ask of the daemon. Every allocation that a request can size, and the
//! work one request can cause, is bounded by one of these before it is made; going over one is
//! a `limit_exceeded` error that names the limit (the `serve` flag that raises it), its value
//! and what was asked.

use envopt_protocol::ErrorCode;

use super::request::RequestError;

/// The daemon's limits (defaults measured on 2 cores, December 2026; see the README).
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    /// Agents plus obstacles in one world (default: 10 000). A 10 000-body world resets and
    /// steps in milliseconds; 200 000 took 125 s to reset.
    pub bodies_per_world: usize,
    /// Agents plus obstacles over all worlds of a namespace (default: 1 000 000).
    pub bodies_per_namespace: usize,
    /// Worlds per namespace (default: 4096).
    pub worlds_per_namespace: usize,
    /// Worlds that one owner (the lease holder named in `create`) holds in a namespace
    /// (default: 1024, a quarter of a namespace).
    pub worlds_per_owner: usize,
    /// Agents plus obstacles over the worlds of one owner (default: 250 000).
    pub bodies_per_owner: usize,
    /// Realtime worlds per namespace (default: 256): they step on the daemon's clock whether
    /// or not anybody acts.
    pub realtime_worlds: usize,
    /// Ticks per second summed over a namespace's realtime worlds (1000 / period_ms each)
    /// (default: 2000, e.g. 100 worlds at 20 Hz).
    pub tick_rate: f64,
    /// Longest padded neighbour list of the online observation, for agents and for obstacles
    /// (`max_observed_agents`, `max_observed_obstacles`) (default: 64).
    pub observed_neighbors: usize,
    /// Bytes of one request (query payload) (default: 16 MiB). zenoh itself drops any message
    /// beyond the frame limit (64 MiB) before it reaches the daemon.
    pub request_bytes: usize,
    /// Bytes of one decentralized action message (default: 64 KiB; an action takes ~200).
    pub action_bytes: usize,
    /// Bytes of requests and actions waiting for the daemon, over all namespaces (default:
    /// 64 MiB). Beyond it a query is answered `overloaded` and an action is dropped.
    pub queued_bytes: usize,
    /// Body-steps (agents plus obstacles, times simulation steps, summed over worlds) that one
    /// request may simulate (default: 4 000 000, about a second here). An offline world whose
    /// navigation (run to its end inside the last design step) could exceed it is refused at
    /// creation; a batched step beyond it is refused before any world steps.
    pub work_per_request: u64,
    /// Owner liveliness tokens tracked per namespace (default: 16 384, one per learner session
    /// is usual). Beyond it new tokens are ignored, counted and logged: a flood of junk tokens
    /// costs the daemon O(log n) each and cannot grow its memory without bound.
    pub owner_tokens: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            bodies_per_world: 10_000,
            bodies_per_namespace: 1_000_000,
            worlds_per_namespace: 4096,
            worlds_per_owner: 1024,
            bodies_per_owner: 250_000,
            realtime_worlds: 256,
            tick_rate: 2000.0,
            observed_neighbors: 64,
            request_bytes: 16 << 20,
            action_bytes: 64 << 10,
            queued_bytes: 64 << 20,
            work_per_request: 4_000_000,
            owner_tokens: 16_384,
        }
    }
}

impl Limits {
    /// Fails with `limit_exceeded` for a request of `bytes` beyond `--max-request-bytes` (the
    /// message clients repeat when they refuse such a request before sending it).
    pub fn check_request_bytes(limit: usize, bytes: usize) -> Result<(), RequestError> {
        Self::check("--max-request-bytes", limit as u64, bytes as u64, || "request size in bytes".to_string())
    }

    /// Fails with `limit_exceeded` when `asked` exceeds `limit` (named by its `serve` flag).
    pub fn check(flag: &str, limit: u64, asked: u64, what: impl FnOnce() -> String) -> Result<(), RequestError> {
        if asked > limit {
            return Err(RequestError::new(
                ErrorCode::LimitExceeded,
                format!("{}: {asked} is beyond the daemon's limit {flag} = {limit}", what()),
            ));
        }
        Ok(())
    }
}
