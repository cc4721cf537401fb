//! A world's spec: what it looks like to a learner (shapes, bounds, tiles), made of its
//! scenario's config.

use envopt_protocol::{DType, GridSpec, Mode, SpaceSpec, Spec};

use crate::scenarios::{AnyScenario, Scenario, ScenarioKind};

pub(super) fn spec_of(scenario: &AnyScenario, mode: Mode) -> Spec {
    match scenario {
        AnyScenario::Online(s) => {
            let c = &s.config;
            let m = s.num_obstacles() as u32;
            let (b, tiling) = (c.world_bounds(), c.tiling());
            Spec {
                scenario: ScenarioKind::OnlineContinuous.name().into(),
                mode,
                agents: c.total_agents() as u32,
                obstacles: m,
                observation: SpaceSpec {
                    rows: m,
                    width: c.observation_layout().flat_len() as u32,
                    dtype: DType::F32,
                    low: Some(-c.value_bound() as f32),
                    high: Some(c.value_bound() as f32),
                    discrete: None,
                },
                action: SpaceSpec {
                    rows: m,
                    width: 2,
                    dtype: DType::F32,
                    low: Some(-c.obstacle_max_speed as f32),
                    high: Some(c.obstacle_max_speed as f32),
                    discrete: None,
                },
                max_steps: c.max_steps,
                time_step: c.time_step,
                communication_radius: c.communication_radius,
                max_observed_agents: c.max_observed_agents as u32,
                max_observed_obstacles: c.max_observed_obstacles as u32,
                bounds: [b.min[0], b.min[1], b.max[0], b.max[1]],
                grid: None,
                scale: tiling.scale as u32,
                tile: (tiling.scale > 1).then_some([tiling.width, tiling.height]),
            }
        }
        AnyScenario::Offline(s) => {
            let c = &s.config;
            Spec {
                scenario: ScenarioKind::OfflineGrid.name().into(),
                mode,
                agents: c.agents as u32,
                obstacles: s.num_obstacles() as u32,
                observation: SpaceSpec {
                    rows: 1,
                    width: (c.planes() * c.width * c.height) as u32,
                    dtype: DType::F32,
                    low: Some(0.0),
                    high: Some(1.0),
                    discrete: None,
                },
                action: SpaceSpec {
                    rows: 1,
                    width: 1,
                    dtype: DType::F32,
                    low: Some(0.0),
                    high: Some(4.0),
                    discrete: Some(5),
                },
                max_steps: c.max_steps,
                time_step: c.time_step,
                communication_radius: 0.0,
                max_observed_agents: 0,
                max_observed_obstacles: 0,
                bounds: [0.0, 0.0, c.width as f64 * c.cell_size, c.height as f64 * c.cell_size],
                grid: Some(GridSpec {
                    width: c.width as u32,
                    height: c.height as u32,
                    planes: c.planes() as u32,
                    cell_size: c.cell_size,
                    rounds: c.rounds as u32,
                    turns: (c.rounds * c.obstacles) as u32,
                    // Turn k moves obstacle k mod m (offline_grid.rs).
                    turn_order: (0..c.obstacles as u32).collect(),
                    corridor_plane: c.corridor_plane,
                }),
                scale: 1,
                tile: None,
            }
        }
    }
}
