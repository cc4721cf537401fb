//! The offline scenario (paper §V-A): an 8×8 grid; obstacles are moved one cell at a time in
//! rounds *before* the agents move, then the agents navigate the final layout in continuous
//! space with ORCA.
//!
//! Design phase: turn k moves obstacle k mod m by one [`GridMove`]; `rounds × m` turns in all.
//! A move into another obstacle, a start or goal cell, or off the grid is stopped and counts as
//! that obstacle's collision. Navigation phase: the agents follow A* paths over the final layout
//! (8-connected, no corner cutting) with ORCA for at most `max_steps` steps; an agent without a
//! path heads straight for its goal.
//!
//! Rewards: during the design phase the moving obstacle gets β · (−collision_penalty) for a
//! stopped move, plus, with `shaping` > 0 (ours), the change in its corridor contacts
//! ([`OfflineConfig::shaping`]); when navigation ends every obstacle gets the team reward SPL + PCTSpeed
//! (paper: "the sum of the PCTSpeed and the ratio of the shortest distance to the travelled
//! distance").

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::corridor::Corridor;
use super::grid_move::GridMove;
use super::grid_path::{shortest_path, Cell, Occupied};
use super::kind::ScenarioKind;
pub use super::offline_config::{Guidance, OfflineConfig};
use super::rewards::RewardConfig;
use super::scenario::{Action, Scenario, Transition};
use crate::completeness::Regions;
use crate::metrics::{self, EpisodeSummary};
use crate::sim::{Agent, Obstacle, Rect, SimError, Vec2, World, WorldConfig};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Design turn `turn` of `rounds × m`.
    Design {
        turn: usize,
    },
    Navigate,
}

pub struct OfflineGrid {
    pub config: OfflineConfig,
    pub rewards: RewardConfig,
    world: World,
    seed: u64,
    phase: Phase,
    starts: Vec<Cell>,
    goals: Vec<Cell>,
    obstacle_cells: Vec<Cell>,
    /// Design moves that were stopped.
    design_collisions: u64,
    terminated: bool,
    truncated: bool,
}

impl OfflineGrid {
    pub fn new(config: OfflineConfig, rewards: RewardConfig) -> Result<Self, SimError> {
        config.validate()?;
        rewards.validate()?;
        let mut s = Self {
            config,
            rewards,
            world: World::new(WorldConfig::default(), vec![], vec![])?,
            seed: 0,
            phase: Phase::Navigate,
            starts: vec![],
            goals: vec![],
            obstacle_cells: vec![],
            design_collisions: 0,
            terminated: false,
            truncated: false,
        };
        s.reset(0)?;
        Ok(s)
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn starts(&self) -> &[Cell] {
        &self.starts
    }

    pub fn goals(&self) -> &[Cell] {
        &self.goals
    }

    pub fn obstacle_cells(&self) -> &[Cell] {
        &self.obstacle_cells
    }

    /// The obstacle whose turn it is (design phase only).
    pub fn current_obstacle(&self) -> Option<usize> {
        match self.phase {
            Phase::Design { turn } if !self.obstacle_cells.is_empty() => Some(turn % self.obstacle_cells.len()),
            _ => None,
        }
    }

    pub fn cell_rect(&self, c: Cell) -> Rect {
        let s = self.config.cell_size;
        Rect::from_corners(
            Vec2::new(c.0 as f64 * s, c.1 as f64 * s),
            Vec2::new((c.0 + 1) as f64 * s, (c.1 + 1) as f64 * s),
        )
    }

    pub fn cell_center(&self, c: Cell) -> Vec2 {
        self.cell_rect(c).center
    }

    /// Occupancy by obstacles, row-major.
    pub fn occupancy(&self) -> Vec<bool> {
        let mut occ = vec![false; self.config.width * self.config.height];
        for c in &self.obstacle_cells {
            occ[c.1 * self.config.width + c.0] = true;
        }
        occ
    }

    /// Cells an obstacle may not enter: starts and goals.
    pub fn reserved(&self, c: Cell) -> bool {
        self.starts.contains(&c) || self.goals.contains(&c)
    }

    /// The design-phase observation: [`OfflineConfig::planes`] channels × height × width (f32,
    /// plane-major, then rows): 0 obstacles, 1 every agent's start, 2 every goal, 3 the obstacle
    /// whose turn it is, then per agent i a one-hot plane of its start (4 + 2i) and of its goal
    /// (5 + 2i), as the paper models each agent's location: which start goes with which goal;
    /// with `corridor_plane`, plane 4 + 2n holds each cell's [`Self::corridor_contacts`].
    pub fn grid_observation(&self) -> Vec<f32> {
        let (w, h) = (self.config.width, self.config.height);
        let mut out = vec![0.0f32; self.config.planes() * w * h];
        let mut set = |ch: usize, c: Cell| out[ch * w * h + c.1 * w + c.0] = 1.0;
        for &c in &self.obstacle_cells {
            set(0, c);
        }
        for (i, (&start, &goal)) in self.starts.iter().zip(&self.goals).enumerate() {
            set(1, start);
            set(2, goal);
            set(4 + 2 * i, start);
            set(5 + 2 * i, goal);
        }
        if let Some(j) = self.current_obstacle() {
            set(3, self.obstacle_cells[j]);
        }
        if self.config.corridor_plane {
            let base = (4 + 2 * self.starts.len()) * w * h;
            for y in 0..h {
                for x in 0..w {
                    out[base + y * w + x] = self.corridor_contacts((x, y)) as f32;
                }
            }
        }
        out
    }

    /// The agents whose corridor (start to goal, widened by the agent's radius plus
    /// [`CORRIDOR_MARGIN`](super::corridor::CORRIDOR_MARGIN)) meets cell `c`: the contacts of the shaping reward.
    pub fn corridor_contacts(&self, c: Cell) -> usize {
        let rect = self.cell_rect(c);
        let radius = self.config.agent_radius;
        self.starts
            .iter()
            .zip(&self.goals)
            .filter(|&(&s, &g)| Corridor::of_agent(self.cell_center(s), self.cell_center(g), radius).meets(&rect))
            .count()
    }

    fn target_of(&self, c: Cell, m: GridMove) -> Option<Cell> {
        let (dx, dy) = m.offset();
        let (x, y) = (c.0 as i64 + dx, c.1 as i64 + dy);
        (x >= 0 && y >= 0 && (x as usize) < self.config.width && (y as usize) < self.config.height)
            .then_some((x as usize, y as usize))
    }

    /// Whether obstacle `j` may make move `m` now.
    pub fn move_allowed(&self, j: usize, m: GridMove) -> bool {
        if m == GridMove::Stay {
            return true;
        }
        match self.target_of(self.obstacle_cells[j], m) {
            Some(t) => !self.reserved(t) && !self.obstacle_cells.contains(&t),
            None => false,
        }
    }

    fn set_obstacle_cell(&mut self, j: usize, c: Cell) {
        let old = self.obstacle_cells[j];
        let rect = self.cell_rect(c);
        let o = &mut self.world.obstacles[j];
        o.travel += (old.0.abs_diff(c.0) + old.1.abs_diff(c.1)) as f64 * self.config.cell_size;
        o.rect = rect;
        self.obstacle_cells[j] = c;
    }

    fn design_turns(&self) -> usize {
        self.config.rounds * self.obstacle_cells.len()
    }

    /// Ends the design phase: plans every agent's guidance path over the final layout (none with
    /// straight guidance: the agents head for their goals).
    fn begin_navigation(&mut self) {
        self.phase = Phase::Navigate;
        let occ = self.occupancy();
        let (w, h) = (self.config.width, self.config.height);
        for i in 0..self.starts.len() {
            let path = match self.config.guidance {
                Guidance::Astar => shortest_path(w, h, &occ, self.starts[i], self.goals[i], Occupied::Impassable),
                Guidance::Straight => None,
            };
            let waypoints: Vec<Vec2> = match path {
                // Drop the start cell; the last waypoint is the goal itself.
                Some(p) => p[1..p.len().saturating_sub(1)].iter().map(|&c| self.cell_center(c)).collect(),
                None => Vec::new(),
            };
            let a = &mut self.world.agents[i];
            a.waypoints = waypoints;
            a.next_waypoint = 0;
        }
    }

    fn finish_if_over(&mut self) -> Transition {
        let m = self.obstacle_cells.len();
        self.terminated = self.world.all_arrived();
        self.truncated = !self.terminated && self.world.step_index >= self.config.max_steps;
        let rewards = if self.terminated || self.truncated {
            let mtr = self.metrics();
            vec![mtr.spl + mtr.pct_speed; m]
        } else {
            vec![0.0; m]
        };
        Transition { rewards, terminated: self.terminated, truncated: self.truncated }
    }

    /// Runs the navigation phase to its end; returns the final transition.
    pub fn navigate_to_end(&mut self) -> Result<Transition, SimError> {
        loop {
            let t = self.step(&Action::Wait)?;
            if t.terminated || t.truncated {
                return Ok(t);
            }
        }
    }

    fn validate_layout(&self, cells: &[Cell]) -> Result<(), SimError> {
        if cells.len() != self.obstacle_cells.len() {
            return Err(SimError::InvalidAction {
                obstacle: 0,
                reason: format!("layout lists {} cells for {} obstacles", cells.len(), self.obstacle_cells.len()),
            });
        }
        for (j, &c) in cells.iter().enumerate() {
            if c.0 >= self.config.width || c.1 >= self.config.height || self.reserved(c) || cells[..j].contains(&c) {
                return Err(SimError::InvalidAction {
                    obstacle: j,
                    reason: format!("cell {c:?} is off the grid, reserved or taken"),
                });
            }
        }
        Ok(())
    }
}

impl Scenario for OfflineGrid {
    fn kind(&self) -> ScenarioKind {
        ScenarioKind::OfflineGrid
    }

    fn reset(&mut self, seed: u64) -> Result<(), SimError> {
        let c = &self.config;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (w, h) = (c.width, c.height);
        let all: Vec<Cell> = (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).collect();
        let to_cells = |l: &Vec<[usize; 2]>| l.iter().map(|c| (c[0], c[1])).collect::<Vec<Cell>>();
        // Cells already used, as a mask: fixed cells first, so random ones avoid them.
        let mut taken = vec![false; w * h];
        let take = |cells: &[Cell], field: &str, taken: &mut Vec<bool>| -> Result<(), SimError> {
            for (i, &cell) in cells.iter().enumerate() {
                let k = cell.1 * w + cell.0;
                if taken[k] {
                    return Err(SimError::config(
                        format!("{field}[{i}]"),
                        format!("cell {cell:?} is already used by another body"),
                    ));
                }
                taken[k] = true;
            }
            Ok(())
        };
        let fixed_starts = c.starts.as_ref().map(to_cells);
        let fixed_goals = c.goals.as_ref().map(to_cells);
        let fixed_obstacles = c.obstacle_cells.as_ref().map(to_cells);
        for (cells, field) in [
            (&fixed_starts, "offline.starts"),
            (&fixed_goals, "offline.goals"),
            (&fixed_obstacles, "offline.obstacle_cells"),
        ] {
            if let Some(cells) = cells {
                take(cells, field, &mut taken)?;
            }
        }
        // `count` random cells not yet taken.
        let random_free = |taken: &[bool], count: usize, rng: &mut ChaCha8Rng| {
            let mut pool: Vec<Cell> = all.iter().copied().filter(|x| !taken[x.1 * w + x.0]).collect();
            pool.shuffle(rng);
            pool.truncate(count);
            pool
        };
        let starts = match fixed_starts {
            Some(cells) => cells,
            None => {
                let pool = random_free(&taken, c.agents, &mut rng);
                if pool.len() < c.agents {
                    return Err(SimError::config("offline.agents", "not enough free cells for the start cells"));
                }
                take(&pool, "offline.starts", &mut taken)?;
                pool
            }
        };
        let goals = match fixed_goals {
            Some(cells) => cells,
            None => {
                let mut goals = Vec::new();
                for &s in &starts {
                    let mut pool: Vec<Cell> = all
                        .iter()
                        .copied()
                        .filter(|g| {
                            !taken[g.1 * w + g.0] && g.0.abs_diff(s.0) + g.1.abs_diff(s.1) >= c.min_start_goal_distance
                        })
                        .collect();
                    if pool.is_empty() {
                        return Err(SimError::config(
                            "offline.min_start_goal_distance",
                            "no free goal cell is that far from a start",
                        ));
                    }
                    pool.shuffle(&mut rng);
                    goals.push(pool[0]);
                    take(&pool[..1], "offline.goals", &mut taken)?;
                }
                goals
            }
        };
        let obstacle_cells = match fixed_obstacles {
            Some(cells) => cells,
            None => random_free(&taken, c.obstacles, &mut rng),
        };
        self.starts = starts;
        self.goals = goals;
        self.obstacle_cells = obstacle_cells;
        let agents = (0..self.starts.len())
            .map(|i| {
                let mut a = Agent::new(
                    self.cell_center(self.starts[i]),
                    self.cell_center(self.goals[i]),
                    c.agent_radius,
                    c.agent_max_speed,
                    c.goal_tolerance,
                );
                a.pref_speed = c.agent_pref_speed.min(c.agent_max_speed);
                a
            })
            .collect();
        // Obstacles stand still while the agents navigate.
        let obstacles = self.obstacle_cells.iter().map(|&cell| Obstacle::new(self.cell_rect(cell), 0.0, 0.0)).collect();
        let bounds =
            Rect::from_corners(Vec2::zeros(), Vec2::new(c.width as f64 * c.cell_size, c.height as f64 * c.cell_size));
        let wc = WorldConfig { time_step: c.time_step, bounds, orca: c.orca.clone(), threads: c.threads, walls: true };
        self.world = World::new(wc, agents, obstacles)?;
        self.seed = seed;
        self.design_collisions = 0;
        self.terminated = false;
        self.truncated = false;
        self.phase = Phase::Design { turn: 0 };
        if self.design_turns() == 0 {
            self.begin_navigation();
        }
        Ok(())
    }

    fn world(&self) -> &World {
        &self.world
    }

    fn step(&mut self, action: &Action) -> Result<Transition, SimError> {
        if self.done() {
            return Err(SimError::EpisodeOver);
        }
        let m = self.obstacle_cells.len();
        match (self.phase, action) {
            (Phase::Design { turn }, Action::Move(mv)) => {
                let j = turn % m;
                let mut rewards = vec![0.0; m];
                if self.move_allowed(j, *mv) {
                    if let Some(t) = self.target_of(self.obstacle_cells[j], *mv) {
                        if self.config.shaping > 0.0 {
                            let before = self.corridor_contacts(self.obstacle_cells[j]) as f64;
                            rewards[j] = self.config.shaping * (before - self.corridor_contacts(t) as f64);
                        }
                        self.set_obstacle_cell(j, t);
                    }
                } else {
                    self.design_collisions += 1;
                    self.world.obstacles[j].blocked_moves += 1;
                    rewards[j] = -self.rewards.beta * self.rewards.collision_penalty;
                }
                self.phase = Phase::Design { turn: turn + 1 };
                if turn + 1 >= self.design_turns() {
                    self.begin_navigation();
                }
                Ok(Transition { rewards, terminated: false, truncated: false })
            }
            (Phase::Design { .. }, Action::Layout(cells)) => {
                self.validate_layout(cells)?;
                for (j, &c) in cells.iter().enumerate() {
                    self.set_obstacle_cell(j, c);
                }
                self.begin_navigation();
                Ok(Transition { rewards: vec![0.0; m], terminated: false, truncated: false })
            }
            (Phase::Navigate, Action::Wait) => {
                self.world.step(&vec![Vec2::zeros(); m])?;
                Ok(self.finish_if_over())
            }
            (Phase::Design { .. }, _) => Err(SimError::InvalidAction {
                obstacle: self.current_obstacle().unwrap_or(0),
                reason: "the design phase takes a grid move".into(),
            }),
            (Phase::Navigate, _) => Err(SimError::InvalidAction {
                obstacle: 0,
                reason: "obstacles do not act while the agents navigate".into(),
            }),
        }
    }

    fn done(&self) -> bool {
        self.terminated || self.truncated
    }

    fn metrics(&self) -> EpisodeSummary {
        let mut m = metrics::from_world(&self.world, self.world.step_index);
        m.obstacle_collisions += self.design_collisions;
        m
    }

    fn regions(&self) -> Regions {
        let c = &self.config;
        Regions {
            environment: Rect::from_corners(
                Vec2::zeros(),
                Vec2::new(c.width as f64 * c.cell_size, c.height as f64 * c.cell_size),
            ),
            starts: self.starts.iter().map(|&s| self.cell_rect(s)).collect(),
            goals: self.goals.iter().map(|&g| self.cell_rect(g)).collect(),
            obstacles: self.obstacle_cells.iter().map(|&o| self.cell_rect(o)).collect(),
            agent_radii: self.world.agents.iter().map(|a| a.radius).collect(),
            agent_max_speed: c.agent_max_speed,
            obstacle_max_speed: c.obstacle_max_speed,
        }
    }
}
