//! `heuristic_corridor` (ours): the offline baseline that knows what the CNN designer's corridor
//! plane shows, with the designer's move budget.
//!
//! The paper's heuristic ([`super::heuristic`]) looks at empty-grid 4-connected paths; under
//! straight guidance the agents do not follow those, they follow the straight start-goal lines.
//! This controller looks at those lines instead: on an obstacle's turn, when its cell meets some
//! agent's straight corridor ([`OfflineGrid::corridor_contacts`], the plane the designer sees
//! with `--corridor-plane` and the contacts its shaping reward pays for), it searches the free
//! cells it could reach with the moves it has left (one cell per move, one move per round, as the
//! designer; other obstacles as they stand now) for the fewest contacts, the nearest of those
//! first, and takes one step along a shortest way there (a random one among equals, from the
//! controller's seeded stream). An obstacle on no corridor, or with no better cell in reach,
//! stays. It never makes a move that would be stopped.
//!
//! Online the agents already head straight for their goals, and [`super::heuristic`] already
//! clears the same corridors: there `heuristic_corridor` acts exactly as `heuristic` (same RNG
//! stream, same actions), and the evaluations leave it out of online tables.

use std::collections::VecDeque;

use rand::seq::IndexedRandom;

use super::controller::Controller;
use super::heuristic::HeuristicController;
use super::kind::ControllerKind;
use crate::scenarios::offline_grid::Phase;
use crate::scenarios::{Action, AnyScenario, Cell, GridMove, OfflineGrid};

#[derive(Default)]
pub struct CorridorHeuristicController {
    /// Online behaviour, and the seeded RNG stream offline.
    online: HeuristicController,
}

/// Moves obstacle `j` has left, this turn included.
fn moves_left(s: &OfflineGrid, j: usize) -> usize {
    let m = s.obstacle_cells().len();
    match s.phase() {
        Phase::Design { turn } => {
            let total = s.config.rounds * m;
            // Turns turn, turn + m, ... below total are j's (turn % m == j).
            debug_assert_eq!(turn % m, j);
            total.saturating_sub(turn).div_ceil(m)
        }
        Phase::Navigate => 0,
    }
}

/// The first moves of the shortest ways from obstacle `j`'s cell to the best cell within
/// `budget` moves: the fewest corridor contacts, then the fewest moves. Empty when no reachable
/// cell has fewer contacts than the obstacle's own.
pub fn best_first_moves(s: &OfflineGrid, j: usize, budget: usize) -> Vec<GridMove> {
    let (w, h) = (s.config.width, s.config.height);
    let here = s.obstacle_cells()[j];
    let here_contacts = s.corridor_contacts(here);
    if here_contacts == 0 || budget == 0 {
        return Vec::new();
    }
    let index = |c: Cell| c.1 * w + c.0;
    let free = |c: Cell| c == here || (!s.reserved(c) && !s.obstacle_cells().contains(&c));
    // Breadth-first: each cell's distance and the set of first moves that reach it that soon.
    let mut dist = vec![usize::MAX; w * h];
    let mut first: Vec<Vec<GridMove>> = vec![Vec::new(); w * h];
    dist[index(here)] = 0;
    let mut queue = VecDeque::from([here]);
    let mut best: Option<(usize, usize, Cell)> = None; // (contacts, distance, cell)
    while let Some(c) = queue.pop_front() {
        let d = dist[index(c)];
        if c != here {
            let key = (s.corridor_contacts(c), d);
            if best.is_none_or(|(bc, bd, _)| key < (bc, bd)) {
                best = Some((key.0, key.1, c));
            }
        }
        if d == budget {
            continue;
        }
        for m in GridMove::ALL[1..].iter().copied() {
            let (dx, dy) = m.offset();
            let (x, y) = (c.0 as i64 + dx, c.1 as i64 + dy);
            if x < 0 || y < 0 || x as usize >= w || y as usize >= h {
                continue;
            }
            let t = (x as usize, y as usize);
            if !free(t) {
                continue;
            }
            let via: Vec<GridMove> = if c == here { vec![m] } else { first[index(c)].clone() };
            let ti = index(t);
            if dist[ti] == usize::MAX {
                dist[ti] = d + 1;
                first[ti] = via;
                queue.push_back(t);
            } else if dist[ti] == d + 1 {
                for v in via {
                    if !first[ti].contains(&v) {
                        first[ti].push(v);
                    }
                }
            }
        }
    }
    match best {
        Some((contacts, _, cell)) if contacts < here_contacts => {
            let mut moves = first[index(cell)].clone();
            // A fixed order (GridMove::ALL's) so the random choice does not depend on the search.
            moves.sort_by_key(|m| GridMove::ALL.iter().position(|a| a == m));
            moves
        }
        _ => Vec::new(),
    }
}

impl CorridorHeuristicController {
    fn act_offline(&mut self, s: &OfflineGrid) -> Action {
        let Some(j) = s.current_obstacle() else { return Action::Move(GridMove::Stay) };
        let moves = best_first_moves(s, j, moves_left(s, j));
        Action::Move(moves.choose(self.online.rng()).copied().unwrap_or(GridMove::Stay))
    }
}

impl Controller for CorridorHeuristicController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::HeuristicCorridor
    }

    fn reset(&mut self, scenario: &AnyScenario, seed: u64) {
        self.online.reset(scenario, seed);
    }

    fn act(&mut self, scenario: &AnyScenario) -> Action {
        match scenario {
            AnyScenario::Offline(s) => self.act_offline(s),
            AnyScenario::Online(_) => self.online.act(scenario),
        }
    }
}
