//! The unmodified environment: obstacles never move.

use super::controller::Controller;
use super::kind::ControllerKind;
use crate::scenarios::{Action, AnyScenario, GridMove, Scenario};
use crate::sim::Vec2;

pub struct NoneController;

impl Controller for NoneController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::None
    }

    fn reset(&mut self, _: &AnyScenario, _: u64) {}

    fn act(&mut self, scenario: &AnyScenario) -> Action {
        match scenario {
            AnyScenario::Offline(_) => Action::Move(GridMove::Stay),
            AnyScenario::Online(s) => Action::Velocities(vec![Vec2::zeros(); s.num_obstacles()]),
        }
    }
}
