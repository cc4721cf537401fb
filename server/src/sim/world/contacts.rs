//! Contact resolution and overlap counting of the world's step (phase 2).

use super::state::World;
use crate::sim::geometry::{
    disc_disc_penetration, disc_rect_overlaps, disc_rect_penetration, rect_rect_overlaps, rect_rect_penetration, Rect,
    Vec2,
};

/// How far bodies can have moved in a step (bounds the overlap queries on the old grids).
#[derive(Clone, Copy)]
pub(super) struct Reach {
    pub max_radius: f64,
    pub max_move: f64,
    pub max_shift: f64,
}

#[derive(Default)]
pub(super) struct Overlaps {
    pub agent_agent: u32,
    /// Obstacle of every agent–obstacle overlap.
    pub obstacle_hits: Vec<usize>,
}

impl World {
    /// Overlaps after the move among agents `range` (against all bodies).
    pub(super) fn count_overlaps(
        &self,
        range: std::ops::Range<usize>,
        old_positions: &[Vec2],
        reach: Reach,
    ) -> Overlaps {
        let mut out = Overlaps::default();
        let mut seen: Vec<usize> = Vec::new();
        for i in range {
            let a = &self.agents[i];
            self.agent_grid.for_each_near(old_positions[i], a.radius + reach.max_radius + 2.0 * reach.max_move, |k| {
                if k > i {
                    let b = &self.agents[k];
                    // Apart by more than the radii: no overlap, without the square root.
                    let touch = a.radius + b.radius;
                    if (a.position - b.position).norm_squared() > touch * touch {
                        return;
                    }
                    if disc_disc_penetration(a.position, a.radius, b.position, b.radius).is_some() {
                        out.agent_agent += 1;
                    }
                }
            });
            seen.clear();
            self.obstacle_grid.for_each_near(a.position, a.radius + reach.max_shift, |j| {
                if !seen.contains(&j) {
                    seen.push(j);
                    if disc_rect_overlaps(a.position, a.radius, &self.obstacles[j].rect) {
                        out.obstacle_hits.push(j);
                    }
                }
            });
        }
        out
    }

    /// Contact resolution, to a fixed point. An obstacle move is stopped when it would create
    /// or deepen an overlap with the bounds, another obstacle or (given `proposed` agent
    /// positions) an agent; an agent move is stopped when it would create or deepen an overlap
    /// with an obstacle. Each sweep tests every body against the flags of the previous sweep
    /// (so two obstacles moving into each other are both stopped, whatever their indices), and
    /// flags only ever get set, so the loop ends after at most bodies + 1 sweeps. From an
    /// overlap-free state no agent–obstacle overlap can ever arise.
    ///
    /// A test reads its neighbours' flags and nothing else that changes between sweeps, so each
    /// pair is decided once, for both states of the neighbour's flag ([`ContactGraph`]); a sweep
    /// then re-tests only the bodies next to one that the previous sweep flagged (every other
    /// body would fail its test again). This gives the sweeps' outcome exactly (a test checks it
    /// against the sweeps themselves), without testing every body in every sweep.
    pub(super) fn resolve_contacts(
        &self,
        obstacle_velocity: &[Vec2],
        proposed: Option<&[Vec2]>,
        blocked: &mut [bool],
        stopped: &mut [bool],
    ) {
        if self.obstacles.is_empty() {
            // Only obstacles stop moves (agents against obstacles, obstacles against the bounds,
            // each other and agents): with none, nothing is flagged.
            return;
        }
        let g = self.contact_graph(obstacle_velocity, proposed, blocked);
        let m = self.obstacles.len();
        // Body ids: obstacles 0..m, then agents.
        let mut flag: Vec<bool> = blocked.iter().chain(stopped.iter()).copied().collect();
        let hit = |x: usize, flag: &[bool]| {
            g.always[x]
                || g.edges[g.starts[x] as usize..g.starts[x + 1] as usize]
                    .iter()
                    .any(|e| flag[e.on as usize] == e.if_flagged)
        };
        let mut fresh: Vec<usize> = (0..flag.len()).filter(|&x| g.tester[x] && !flag[x] && hit(x, &flag)).collect();
        let mut seen = vec![0u32; flag.len()];
        let mut sweep = 0u32;
        let mut next = Vec::new();
        while !fresh.is_empty() {
            for &x in &fresh {
                flag[x] = true;
            }
            // The next sweep: the unflagged testers next to a body flagged just now, tested
            // against the flags as they are now (all of this sweep's set at once).
            sweep += 1;
            next.clear();
            for &y in &fresh {
                for &x in &g.rev[g.rev_starts[y] as usize..g.rev_starts[y + 1] as usize] {
                    let x = x as usize;
                    if !flag[x] && seen[x] != sweep {
                        seen[x] = sweep;
                        next.push(x);
                    }
                }
            }
            next.retain(|&x| hit(x, &flag));
            std::mem::swap(&mut fresh, &mut next);
        }
        blocked.copy_from_slice(&flag[..m]);
        stopped.copy_from_slice(&flag[m..]);
    }

    /// Every test of [`Self::resolve_contacts`], decided for both states of the neighbour it
    /// reads. Bounds are checked here: a move out of them is flagged in `blocked` at once.
    fn contact_graph(
        &self,
        obstacle_velocity: &[Vec2],
        proposed: Option<&[Vec2]>,
        blocked: &mut [bool],
    ) -> ContactGraph {
        let dt = self.config.time_step;
        let bounds = self.config.bounds;
        let m = self.obstacles.len();
        let n = self.agents.len();
        let current: Vec<Rect> = self.obstacles.iter().map(|o| o.rect).collect();
        let target: Vec<Rect> = current.iter().zip(obstacle_velocity).map(|(r, &u)| r.translated(u * dt)).collect();
        let moving: Vec<bool> = obstacle_velocity.iter().map(|u| u.norm_squared() > 0.0).collect();
        let max_radius = self.agents.iter().map(|a| a.radius).fold(0.0, f64::max);
        let max_shift = obstacle_velocity.iter().map(|u| u.norm() * dt).fold(0.0, f64::max);
        let max_half = current.iter().map(|r| r.half_extents.norm()).fold(0.0, f64::max);
        let agent_reach = proposed
            .map_or(0.0, |p| self.agents.iter().zip(p).map(|(a, q)| (q - a.position).norm()).fold(0.0, f64::max));
        // Whether a move creates or deepens an overlap. Bodies that did not overlap before (the
        // usual case) need only whether they will: the closed-form tests.
        let worse_disc = |before: Option<f64>, p: Vec2, r: f64, rect: &Rect| match before {
            None => disc_rect_overlaps(p, r, rect),
            Some(b) => disc_rect_penetration(p, r, rect).is_some_and(|a| a > b + 1e-12),
        };
        let worse_rect = |before: Option<f64>, a: &Rect, b: &Rect| match before {
            None => rect_rect_overlaps(a, b),
            Some(d) => rect_rect_penetration(a, b).is_some_and(|e| e > d + 1e-12),
        };
        for j in 0..m {
            if moving[j] && !bounds.contains_rect(&target[j]) {
                blocked[j] = true;
            }
        }
        let mut g = ContactGraph::new(m + n);
        // A pair's two outcomes: hit when the neighbour `on` is flagged, and when it is not.
        let pair = |g: &mut ContactGraph, x: usize, on: usize, if_flagged: bool, if_not: bool| {
            if if_flagged && if_not {
                g.always[x] = true;
            } else if if_flagged != if_not {
                g.edges.push(Edge { on: on as u32, if_flagged });
            }
        };
        for j in 0..m {
            g.starts[j] = g.edges.len() as u32;
            if !moving[j] || blocked[j] {
                continue;
            }
            g.tester[j] = true;
            let t = &target[j];
            if let Some(proposed) = proposed {
                // Agents, indexed at their old positions: where they stay when stopped, or
                // where they go.
                self.agent_grid.for_each_near(t.center, t.half_extents.norm() + max_radius + agent_reach, |i| {
                    let a = &self.agents[i];
                    let before = disc_rect_penetration(a.position, a.radius, &current[j]);
                    let stays = worse_disc(before, a.position, a.radius, t);
                    let goes = worse_disc(before, proposed[i], a.radius, t);
                    pair(&mut g, j, m + i, stays, goes);
                });
            }
            // Other obstacles, indexed at their old rectangles: where they stay when blocked,
            // or where they go.
            self.obstacle_grid.for_each_near(t.center, t.half_extents.norm() + max_half + max_shift, |k| {
                if k != j {
                    let before = rect_rect_penetration(&current[j], &current[k]);
                    let stays = worse_rect(before, t, &current[k]);
                    let goes = if moving[k] { worse_rect(before, t, &target[k]) } else { stays };
                    pair(&mut g, j, k, stays, goes);
                }
            });
        }
        for i in 0..n {
            g.starts[m + i] = g.edges.len() as u32;
            let Some(proposed) = proposed else { continue };
            g.tester[m + i] = true;
            let a = &self.agents[i];
            self.obstacle_grid.for_each_near(proposed[i], a.radius + max_half + max_shift, |k| {
                let before = disc_rect_penetration(a.position, a.radius, &current[k]);
                let stays = worse_disc(before, proposed[i], a.radius, &current[k]);
                let goes = if moving[k] { worse_disc(before, proposed[i], a.radius, &target[k]) } else { stays };
                pair(&mut g, m + i, k, stays, goes);
            });
        }
        g.finish();
        g
    }
}

/// A test's dependence on one neighbour: the test hits when the neighbour's flag is `if_flagged`
/// (and misses otherwise).
#[derive(Clone, Copy)]
struct Edge {
    on: u32,
    if_flagged: bool,
}

/// The decided tests of one contact resolution, over body ids (obstacles, then agents): which
/// bodies are tested, which hit whatever their neighbours do, each tester's conditional edges
/// (`edges[starts[x]..starts[x + 1]]`) and, per neighbour, the testers that read it (`rev`).
/// A grid query may list a pair twice; its edge is then listed twice, which changes nothing.
struct ContactGraph {
    tester: Vec<bool>,
    always: Vec<bool>,
    starts: Vec<u32>,
    edges: Vec<Edge>,
    rev_starts: Vec<u32>,
    rev: Vec<u32>,
}

impl ContactGraph {
    fn new(bodies: usize) -> Self {
        Self {
            tester: vec![false; bodies],
            always: vec![false; bodies],
            starts: vec![0; bodies + 1],
            edges: Vec::new(),
            rev_starts: vec![0; bodies + 1],
            rev: Vec::new(),
        }
    }

    /// Closes `starts` and builds the reverse lists (a counting sort by neighbour).
    fn finish(&mut self) {
        let bodies = self.tester.len();
        self.starts[bodies] = self.edges.len() as u32;
        for e in &self.edges {
            self.rev_starts[e.on as usize + 1] += 1;
        }
        for y in 0..bodies {
            self.rev_starts[y + 1] += self.rev_starts[y];
        }
        let mut fill = self.rev_starts[..bodies].to_vec();
        self.rev = vec![0; self.edges.len()];
        for x in 0..bodies {
            for e in &self.edges[self.starts[x] as usize..self.starts[x + 1] as usize] {
                let slot = &mut fill[e.on as usize];
                self.rev[*slot as usize] = x as u32;
                *slot += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::sim::{Agent, Obstacle, WorldConfig};

    impl World {
        /// The reference: every body tested in every sweep, until a sweep flags none (the
        /// implementation before the contact graph). Returns the number of sweeps.
        fn resolve_contacts_by_sweeps(
            &self,
            obstacle_velocity: &[Vec2],
            proposed: Option<&[Vec2]>,
            blocked: &mut [bool],
            stopped: &mut [bool],
        ) -> usize {
            let dt = self.config.time_step;
            let bounds = self.config.bounds;
            let m = self.obstacles.len();
            let current: Vec<Rect> = self.obstacles.iter().map(|o| o.rect).collect();
            let target: Vec<Rect> = current.iter().zip(obstacle_velocity).map(|(r, &u)| r.translated(u * dt)).collect();
            let moving: Vec<bool> = obstacle_velocity.iter().map(|u| u.norm_squared() > 0.0).collect();
            let max_radius = self.agents.iter().map(|a| a.radius).fold(0.0, f64::max);
            let max_shift = obstacle_velocity.iter().map(|u| u.norm() * dt).fold(0.0, f64::max);
            let max_half = current.iter().map(|r| r.half_extents.norm()).fold(0.0, f64::max);
            let agent_reach = proposed
                .map_or(0.0, |p| self.agents.iter().zip(p).map(|(a, q)| (q - a.position).norm()).fold(0.0, f64::max));
            let worse = |before: Option<f64>, after: Option<f64>| match (before, after) {
                (_, None) => false,
                (None, Some(_)) => true,
                (Some(b), Some(a)) => a > b + 1e-12,
            };
            for j in 0..m {
                if moving[j] && !bounds.contains_rect(&target[j]) {
                    blocked[j] = true;
                }
            }
            let mut sweeps = 0;
            loop {
                sweeps += 1;
                // Jacobi sweep: every test reads the flags as they were at the start of the sweep,
                // so the outcome cannot depend on the order of the bodies.
                let blocked_then = blocked.to_vec();
                let stopped_then = stopped.to_vec();
                let mut changed = false;
                for j in 0..m {
                    if !moving[j] || blocked_then[j] {
                        continue;
                    }
                    let t = &target[j];
                    let mut hit = false;
                    if let Some(proposed) = proposed {
                        // Agents, indexed at their old positions.
                        self.agent_grid.for_each_near(
                            t.center,
                            t.half_extents.norm() + max_radius + agent_reach,
                            |i| {
                                if !hit {
                                    let a = &self.agents[i];
                                    let at = if stopped_then[i] { a.position } else { proposed[i] };
                                    hit = worse(
                                        disc_rect_penetration(a.position, a.radius, &current[j]),
                                        disc_rect_penetration(at, a.radius, t),
                                    );
                                }
                            },
                        );
                    }
                    // Other obstacles, indexed at their old rectangles.
                    self.obstacle_grid.for_each_near(t.center, t.half_extents.norm() + max_half + max_shift, |k| {
                        if !hit && k != j {
                            let other = if blocked_then[k] { current[k] } else { target[k] };
                            hit = worse(
                                rect_rect_penetration(&current[j], &current[k]),
                                rect_rect_penetration(t, &other),
                            );
                        }
                    });
                    if hit {
                        blocked[j] = true;
                        changed = true;
                    }
                }
                if let Some(proposed) = proposed {
                    for (i, a) in self.agents.iter().enumerate() {
                        if stopped_then[i] {
                            continue;
                        }
                        let mut hit = false;
                        self.obstacle_grid.for_each_near(proposed[i], a.radius + max_half + max_shift, |k| {
                            if !hit {
                                let rect = if blocked_then[k] { current[k] } else { target[k] };
                                hit = worse(
                                    disc_rect_penetration(a.position, a.radius, &current[k]),
                                    disc_rect_penetration(proposed[i], a.radius, &rect),
                                );
                            }
                        });
                        if hit {
                            stopped[i] = true;
                            changed = true;
                        }
                    }
                }
                if !changed {
                    break sweeps;
                }
            }
        }
    }

    /// Crowded worlds: obstacles packed in a strip, most of them driving the same way (into
    /// the bounds and each other, so that blocks travel down chains over many sweeps), some
    /// head-on, agents among them with proposed moves.
    fn crowded(seed: u64) -> (World, Vec<Vec2>, Vec<Vec2>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let bounds = Rect::from_corners(Vec2::zeros(), Vec2::new(12.0, 6.0));
        let mut obstacles = Vec::new();
        let mut velocity = Vec::new();
        for k in 0..rng.random_range(5..40) {
            let c = Vec2::new(rng.random_range(0.6..11.4), rng.random_range(0.6..5.4));
            let h = Vec2::new(rng.random_range(0.1..0.5), rng.random_range(0.1..0.5));
            obstacles.push(Obstacle::new(Rect::new(c, h), 0.5, 0.5));
            let u = match k % 4 {
                0 | 1 => Vec2::new(0.4, 0.0),
                2 => Vec2::new(-0.4, rng.random_range(-0.2..0.2)),
                _ => Vec2::zeros(),
            };
            velocity.push(u);
        }
        let mut agents = Vec::new();
        let mut proposed = Vec::new();
        for _ in 0..rng.random_range(0..30) {
            let p = Vec2::new(rng.random_range(0.3..11.7), rng.random_range(0.3..5.7));
            agents.push(Agent::new(p, p, 0.2, 0.5, 0.05));
            proposed.push(p + Vec2::new(rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4)));
        }
        let config = WorldConfig { time_step: 1.0, bounds, ..WorldConfig::default() };
        let mut w = World { obstacles, agents, ..World::new(config, vec![], vec![]).unwrap() };
        w.rebuild_grids();
        (w, velocity, proposed)
    }

    #[test]
    fn the_contact_graph_gives_the_sweeps_outcome_exactly() {
        let (mut blocked_total, mut stopped_total, mut late) = (0, 0, 0);
        for seed in 0..400 {
            let (w, velocity, proposed) = crowded(seed);
            for proposed in [None, Some(&proposed[..])] {
                let (m, n) = (w.obstacles.len(), w.agents.len());
                let (mut b1, mut s1) = (vec![false; m], vec![false; n]);
                let (mut b2, mut s2) = (vec![false; m], vec![false; n]);
                w.resolve_contacts(&velocity, proposed, &mut b1, &mut s1);
                let sweeps = w.resolve_contacts_by_sweeps(&velocity, proposed, &mut b2, &mut s2);
                assert_eq!((&b1, &s1), (&b2, &s2), "seed {seed}, proposed {}", proposed.is_some());
                blocked_total += b1.iter().filter(|&&b| b).count();
                stopped_total += s1.iter().filter(|&&s| s).count();
                // Flags set by a third sweep or later: what only the propagation decides.
                late += usize::from(sweeps > 3);
            }
        }
        assert!(blocked_total > 1000 && stopped_total > 100 && late > 20, "{blocked_total} {stopped_total} {late}");
    }

    #[test]
    fn overlap_counts_are_the_brute_force_ones() {
        let (mut pairs_total, mut hits_total) = (0, 0);
        for seed in 0..200 {
            let (w, _, _) = crowded(seed);
            let positions: Vec<Vec2> = w.agents.iter().map(|a| a.position).collect();
            let reach = Reach { max_radius: 0.2, max_move: 0.0, max_shift: 0.0 };
            let mut got = w.count_overlaps(0..w.agents.len(), &positions, reach);
            got.obstacle_hits.sort_unstable();
            let mut pairs = 0;
            let mut hits = Vec::new();
            for (i, a) in w.agents.iter().enumerate() {
                for b in &w.agents[i + 1..] {
                    pairs += u32::from(disc_disc_penetration(a.position, a.radius, b.position, b.radius).is_some());
                }
                hits.extend(
                    (0..w.obstacles.len()).filter(|&j| disc_rect_overlaps(a.position, a.radius, &w.obstacles[j].rect)),
                );
            }
            hits.sort_unstable();
            assert_eq!(got.agent_agent, pairs, "seed {seed}");
            assert_eq!(got.obstacle_hits, hits, "seed {seed}");
            pairs_total += pairs;
            hits_total += hits.len();
        }
        assert!(pairs_total > 50 && hits_total > 200, "{pairs_total} {hits_total}");
    }
}
