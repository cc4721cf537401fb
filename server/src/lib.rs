//! envopt: environment optimization for multi-agent navigation.
//!
//! # Layout
//! - [`sim`]: the world — geometry, agents, obstacles, ORCA, spatial index, the two-phase step.
//!   No I/O, no async.
//! - [`scenarios`]: the paper's offline grid and online continuous scenarios behind one trait.
//! - [`controllers`]: non-learned obstacle controllers: none, random, heuristic, heuristic_paper, constructive.
//! - [`metrics`]: SPL, PCTSpeed, collisions, travel; [`completeness`]: Theorems 1 and 2.
//! - [`runner`]: runs episodes of a scenario under a controller, and records trajectories.
//! - [`replay`]: the bit-exact replay of an episode the daemon recorded (`serve --record`).
//! - [`service`]: the zenoh daemon `envopt serve` (wire types in the `envopt-protocol` crate).
//! - [`client`]: a small client of the daemon (tests, benches, examples).
//! - [`cli`]: the `envopt` command line.

pub mod cli;
pub mod client;
pub mod completeness;
pub mod controllers;
pub mod metrics;
pub mod replay;
pub mod runner;
pub mod scenarios;
pub mod service;
pub mod sim;
