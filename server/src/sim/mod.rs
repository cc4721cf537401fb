//! The simulated world: geometry, bodies, the ORCA planner, the spatial index and the step.
//! No I/O and no async here.
//!
//! Entry points: [`World::new`] and [`World::step`]; [`orca::plan_velocity`] plans one agent
//! (used directly by the RVO2 golden tests).

pub mod body;
pub mod error;
pub mod geometry;
pub mod linear_program;
pub mod orca;
pub mod spatial;
pub mod world;

pub use body::{Agent, Obstacle};
pub use error::SimError;
pub use geometry::{Rect, Vec2};
pub use orca::OrcaParams;
pub use world::{Counters, StepReport, World, WorldConfig};
