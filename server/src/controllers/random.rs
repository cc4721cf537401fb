//! Uniformly random actions: a random grid move offline, a desired velocity uniform in the
//! speed disc online.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::controller::{controller_rng, Controller};
use super::kind::ControllerKind;
use crate::scenarios::{Action, AnyScenario, GridMove, Scenario};
use crate::sim::Vec2;

pub struct RandomController {
    rng: ChaCha8Rng,
}

impl Default for RandomController {
    fn default() -> Self {
        Self { rng: controller_rng(0) }
    }
}

impl Controller for RandomController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Random
    }

    fn reset(&mut self, _: &AnyScenario, seed: u64) {
        self.rng = controller_rng(seed);
    }

    fn act(&mut self, scenario: &AnyScenario) -> Action {
        match scenario {
            AnyScenario::Offline(_) => Action::Move(GridMove::ALL[self.rng.random_range(0..GridMove::ALL.len())]),
            AnyScenario::Online(s) => Action::Velocities(
                s.world()
                    .obstacles
                    .iter()
                    .map(|o| {
                        // Uniform in the disc: radius ∝ √u.
                        let r = o.max_speed * self.rng.random::<f64>().sqrt();
                        let a = self.rng.random_range(0.0..std::f64::consts::TAU);
                        Vec2::new(r * a.cos(), r * a.sin())
                    })
                    .collect(),
            ),
        }
    }
}
