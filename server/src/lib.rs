//! envopt: environment optimization for multi-agent navigation.
//!
//! # Layout
//! - [`sim`]: the world — geometry, agents, obstacles, ORCA, spatial index, the two-phase step.
pub mod sim;
