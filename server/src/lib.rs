//! envopt: environment optimization for multi-agent navigation.
//!
//! # Layout
//! Dependencies point down this list only (no module imports one above it).
//! - [`cli`]: the `envopt` command line, one file per subcommand (`cli/simulate.rs`,
//!   `cli/compare.rs`, `cli/check.rs`, `cli/defaults.rs`, `cli/serve.rs`, `cli/replay.rs`).
//! - [`replay`]: the bit-exact replay of an episode the daemon recorded (`serve --record`).
//! - [`service`]: the zenoh daemon `envopt serve` (wire types in the `envopt-protocol` crate):
//!   `daemon.rs` (the [`service::Daemon`]), `config.rs`, `namespace.rs` (one namespace's loop),
//!   `ingress.rs`, `owners.rs`, `counters.rs`, `recording.rs`, `world_entry.rs`,
//!   `decentralized.rs` (the lockstep/realtime state machine), and `registry/` (requests,
//!   actions and ticks into replies and publications: `handle.rs`, `admission.rs`, `leases.rs`,
//!   `batch_step.rs`, `actions.rs`, `publications.rs`, `worlds.rs`).
//! - [`runner`]: runs episodes of a scenario under a controller, and records trajectories.
//! - [`controllers`]: non-learned obstacle controllers, one file each (none, random, heuristic
//!   with heuristic_paper, heuristic_corridor, constructive), with `kind.rs` and the `controller.rs` trait.
//! - [`scenes`]: the simulator benchmarks' reference scenes (RVO2's Blocks and Circle, online
//!   worlds of any size), shared by `cargo bench` and the RVO2 comparison.
//! - [`scenarios`]: the paper's offline grid and online continuous scenarios behind one trait
//!   (`scenario.rs`), with their configs, rewards, checks and the agents' corridor.
//! - [`metrics`]: SPL, PCTSpeed, collisions, travel; [`completeness`]: Theorems 1 and 2.
//! - [`sim`]: the world — geometry, agents, obstacles, ORCA, spatial index, the two-phase step
//!   (`sim/world/`: state, step, plan, contacts). No I/O, no async.
//! - [`client`]: a small client of the daemon (tests, benches, examples); it uses none of the
//!   above.

pub mod cli;
pub mod client;
pub mod completeness;
pub mod controllers;
pub mod metrics;
pub mod replay;
pub mod runner;
pub mod scenarios;
pub mod scenes;
pub mod service;
pub mod sim;
