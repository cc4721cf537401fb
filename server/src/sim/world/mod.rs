//! The world and its two-phase step.
//!
//! Phase 1 decides from the frozen state: every obstacle's actuator turns its desired velocity
//! into this step's velocity, then every agent plans with ORCA against the other agents' current
//! velocities and the obstacles' velocities for this step. Phase 2 integrates: obstacle moves
//! that would overlap an agent, another obstacle or leave the bounds are stopped (a fixed point,
//! so the outcome does not depend on the order of the obstacles), agents move, and overlaps are
//! counted. Nothing in a step depends on iteration order, thread count or the clock.
//!
//! - [`state`]: the world, its config, reports and counters, and its state hash.
//! - `step`: the step, phase by phase; `plan`: the agents' ORCA planning (phase 1b);
//!   `contacts`: contact resolution and overlap counts (phase 2).

mod contacts;
mod plan;
pub mod state;
mod step;

pub use state::{Counters, StateHasher, StepReport, World, WorldConfig};
