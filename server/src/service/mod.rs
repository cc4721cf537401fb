//! `envopt serve`: the zenoh daemon.
//!
//! One zenoh session (router mode by default, listening on `tcp/127.0.0.1:7447` or where
//! `--zenoh-config` says, multicast scouting off) serves one or more namespaces. Per namespace it
//! declares a liveliness token, the namespace and world control queryables, and a subscriber for
//! decentralized actions. Everything that arrives for a namespace goes through its own bounded
//! queue into its own loop, which owns that namespace's worlds: requests are handled one at a
//! time, in arrival order per world and in turns between worlds (`lanes`), no locks, and a step in flight always finishes before shutdown.
//! Namespaces run apart, so a long request in one does not hold up another.
//!
//! ## Layout (dependencies point down only)
//! - [`daemon`]: the [`Daemon`]: zenoh declarations, the loops, shutdown and drain;
//!   [`run_blocking`] with its signals.
//! - [`config`]: [`ServeConfig`] and the zenoh configuration made of it.
//! - `namespace`: one namespace's loop; `ingress`: the zenoh callbacks' queues; `lanes`: the
//!   fair order in which a loop serves what waits (per world); `owners`: the live owner tokens; `publisher`: encoding and putting publications (declared publishers);
//!   [`counters`]: what the daemon counts ([`ServeReport`]).
//! - [`registry`]: the only place that turns requests, actions and ticks into replies and
//!   publications (no network): admission and leases, the batched step, the decentralized path.
//! - [`world_entry`]: one world and its wire conversions (its spec in `world_spec`);
//!   [`recording`]: what `--record` writes; [`timing`]: what each world's episode costs, by part.
//! - [`decentralized`]: the lockstep/realtime bookkeeping, a pure state machine.
//! - [`limits`], [`request`]: the daemon's limits; scopes, typed errors and publications.

pub mod config;
pub mod counters;
pub mod daemon;
pub mod decentralized;
mod ingress;
mod lanes;
pub mod limits;
mod namespace;
mod owners;
mod publisher;
pub mod recording;
pub mod registry;
pub mod request;
pub mod timing;
pub mod world_entry;
mod world_spec;

pub use config::{user_message, zenoh_config, ServeConfig, ServeError, DEFAULT_LISTEN};
pub use counters::ServeReport;
pub use daemon::{run_blocking, serve, Daemon, SHUTDOWN_GRACE};
pub use limits::Limits;
pub use registry::DEFAULT_LEASE_GRACE;
