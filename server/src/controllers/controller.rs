//! What a controller is: consulted after every reset and for every decision, with its own
//! seeded RNG stream.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::kind::ControllerKind;
use crate::scenarios::{Action, AnyScenario};

pub trait Controller {
    fn kind(&self) -> ControllerKind;
    /// Called after every scenario reset, with the episode's seed.
    fn reset(&mut self, scenario: &AnyScenario, seed: u64);
    /// The next decision.
    fn act(&mut self, scenario: &AnyScenario) -> Action;
}

/// The controllers' RNG for an episode: ChaCha8 on stream 1 (the world uses stream 0).
pub fn controller_rng(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    rng
}
