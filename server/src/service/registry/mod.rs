//! The worlds of one namespace, and the only place that turns requests, actions and timer ticks
//! into replies and publications. No network: the daemon hands it decoded requests and the
//! clock, so it is tested without zenoh.
//!
//! - [`worlds`]: the [`Registry`] itself, creation defaults and closed names.
//! - [`handle`]: one request in, one reply out (the entry point for control keys).
//! - [`admission`]: whether a create request gets its world (limits, quotas).
//! - [`leases`]: worlds that die with their owner's liveliness token, after a grace.
//! - [`batch_step`]: the batched step of centralized worlds.
//! - [`actions`]: the decentralized path: action samples, deadlines and ticks.
//! - [`publications`]: what a world publishes after a reset or step.

pub mod actions;
pub mod admission;
pub mod batch_step;
pub mod handle;
pub mod leases;
pub mod publications;
pub mod worlds;

pub use actions::OnAction;
pub use handle::CAPABILITIES;
pub use worlds::{Registry, WorldDefaults, DEFAULT_LEASE_GRACE};
