//! ORCA: optimal reciprocal collision avoidance (van den Berg et al. 2011) for disc agents among
//! polygonal obstacles that may move.
//!
//! Semantics follow RVO2 2.0.3: each agent takes half of the avoidance effort towards another
//! agent; obstacles are non-reactive, so an agent takes full responsibility for them. RVO2 only
//! knows static obstacles; here every obstacle polygon has a velocity `u` and its half-planes are
//! built on the agent's velocity *relative* to `u`, then translated by `u` back into absolute
//! velocity space. With `u = 0` this is exactly RVO2's construction, which the golden tests check.

use serde::{Deserialize, Serialize};

use super::geometry::{det, left_of, Vec2, ORCA_EPSILON};
use super::linear_program::{self, Line};

/// The planner's parameters, as RVO2 exposes them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OrcaParams {
    /// Centre distance within which other agents are considered (m) (default: 2.0).
    pub neighbor_dist: f64,
    /// At most this many nearest agents are considered (default: 10).
    pub max_neighbors: usize,
    /// Look-ahead for agent–agent avoidance (s) (default: 10.0).
    pub time_horizon: f64,
    /// Look-ahead for agent–obstacle avoidance (s) (default: 5.0).
    pub time_horizon_obst: f64,
}

impl Default for OrcaParams {
    fn default() -> Self {
        Self { neighbor_dist: 2.0, max_neighbors: 10, time_horizon: 10.0, time_horizon_obst: 5.0 }
    }
}

/// One vertex of an obstacle polygon, with the edge to its successor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleVertex {
    pub point: Vec2,
    /// Unit vector from this vertex to the next one.
    pub unit_dir: Vec2,
    /// Whether the polygon is convex at this vertex (RVO2's `isConvex_`).
    pub convex: bool,
    pub next: usize,
    pub prev: usize,
    /// Velocity of the polygon this vertex belongs to (m/s).
    pub velocity: Vec2,
    /// Index of the body the polygon belongs to (an obstacle id, or `usize::MAX` for walls).
    pub body: usize,
}

/// All obstacle polygons of one step, flattened into RVO2's vertex ring representation.
#[derive(Clone, Debug, Default)]
pub struct ObstacleSet {
    pub vertices: Vec<ObstacleVertex>,
}

impl ObstacleSet {
    pub fn clear(&mut self) {
        self.vertices.clear();
    }

    /// Adds a polygon given counter-clockwise (an enclosing boundary is given clockwise, as in
    /// RVO2). Two-vertex polygons are line segments with both sides solid.
    pub fn add_polygon(&mut self, points: &[Vec2], velocity: Vec2, body: usize) {
        let n = points.len();
        assert!(n >= 2, "an obstacle polygon needs at least two vertices");
        let base = self.vertices.len();
        for i in 0..n {
            let next = (i + 1) % n;
            let prev = (i + n - 1) % n;
            let convex = if n == 2 { true } else { left_of(points[prev], points[i], points[next]) >= 0.0 };
            self.vertices.push(ObstacleVertex {
                point: points[i],
                unit_dir: (points[next] - points[i]).normalize(),
                convex,
                next: base + next,
                prev: base + prev,
                velocity,
                body,
            });
        }
    }
}

/// The planning agent's own state for one step.
#[derive(Clone, Copy, Debug)]
pub struct PlanningAgent {
    pub position: Vec2,
    pub velocity: Vec2,
    pub pref_velocity: Vec2,
    pub radius: f64,
    pub max_speed: f64,
}

/// Another agent as the planning agent sees it.
#[derive(Clone, Copy, Debug)]
pub struct Neighbor {
    pub position: Vec2,
    pub velocity: Vec2,
    pub radius: f64,
}

/// Inserts `(dist_sq, item)` into the distance-sorted `list` the way RVO2 does: keep at most
/// `max_len`, and shrink `range_sq` to the farthest kept distance once full.
#[inline]
pub fn insert_sorted<T: Copy>(list: &mut Vec<(f64, T)>, dist_sq: f64, item: T, max_len: usize, range_sq: &mut f64) {
    if dist_sq >= *range_sq {
        return;
    }
    if list.len() < max_len {
        list.push((dist_sq, item));
    }
    let mut i = list.len() - 1;
    while i != 0 && dist_sq < list[i - 1].0 {
        list[i] = list[i - 1];
        i -= 1;
    }
    list[i] = (dist_sq, item);
    if list.len() == max_len {
        *range_sq = list[list.len() - 1].0;
    }
}

/// Collects, sorted by distance, the obstacle edges the agent can see within `range_sq`
/// (RVO2: the agent must be strictly on the outer, right-hand side of the edge).
pub fn push_obstacle_neighbor(
    list: &mut Vec<(f64, usize)>,
    set: &ObstacleSet,
    vertex: usize,
    position: Vec2,
    range_sq: f64,
) {
    let v1 = &set.vertices[vertex];
    let v2 = &set.vertices[v1.next];
    if left_of(v1.point, v2.point, position) >= 0.0 {
        return;
    }
    let dist_sq = super::geometry::dist_sq_point_segment(v1.point, v2.point, position);
    let mut unbounded = range_sq;
    insert_sorted(list, dist_sq, vertex, usize::MAX, &mut unbounded);
}

#[inline]
fn perp_left(v: Vec2) -> Vec2 {
    Vec2::new(-v.y, v.x)
}

/// The two tangent ("leg") directions from the agent to a disc of `radius` at `rel` (relative
/// position), as in RVO2: (left leg, right leg).
#[inline]
fn legs(rel: Vec2, dist_sq: f64, radius: f64) -> (Vec2, Vec2) {
    let leg = (dist_sq - radius * radius).sqrt();
    let left = Vec2::new(rel.x * leg - rel.y * radius, rel.x * radius + rel.y * leg) / dist_sq;
    let right = Vec2::new(rel.x * leg + rel.y * radius, -rel.x * radius + rel.y * leg) / dist_sq;
    (left, right)
}

/// Appends the half-planes of the visible obstacle edges (full responsibility).
fn obstacle_lines(
    agent: &PlanningAgent,
    edges: &[(f64, usize)],
    set: &ObstacleSet,
    params: &OrcaParams,
    lines: &mut Vec<Line>,
) {
    let inv_t = 1.0 / params.time_horizon_obst;
    let r = agent.radius;
    let r_sq = r * r;
    for &(_, first) in edges {
        let mut o1 = &set.vertices[first];
        let mut o2 = &set.vertices[o1.next];
        // Everything below is in the frame moving with the obstacle.
        let u = o1.velocity;
        let velocity = agent.velocity - u;
        let rel1 = o1.point - agent.position;
        let rel2 = o2.point - agent.position;

        // Already covered by an earlier obstacle's half-planes? Both cut-off circles must lie
        // beyond the line, and (for moving obstacles) so must nothing of the cone behind them:
        // the cone's apex is u, so u must satisfy the line. RVO2 omits the apex test because
        // for static obstacles u = 0 always satisfies the earlier obstacle lines.
        let covered = lines.iter().any(|l| {
            det(inv_t * rel1 + u - l.point, l.direction) - inv_t * r >= -ORCA_EPSILON
                && det(inv_t * rel2 + u - l.point, l.direction) - inv_t * r >= -ORCA_EPSILON
                && det(l.direction, l.point - u) <= ORCA_EPSILON
        });
        if covered {
            continue;
        }

        let dist_sq1 = rel1.norm_squared();
        let dist_sq2 = rel2.norm_squared();
        let edge = o2.point - o1.point;
        let s = (-rel1).dot(&edge) / edge.norm_squared();
        let dist_sq_line = (-rel1 - s * edge).norm_squared();

        let push = |lines: &mut Vec<Line>, point: Vec2, direction: Vec2| {
            lines.push(Line { point: point + u, direction });
        };

        if s < 0.0 && dist_sq1 <= r_sq {
            // Collision with the left vertex; ignore if non-convex.
            if o1.convex {
                push(lines, Vec2::zeros(), perp_left(rel1).normalize());
            }
            continue;
        } else if s > 1.0 && dist_sq2 <= r_sq {
            // Collision with the right vertex; ignore if non-convex or if the next edge
            // takes care of it.
            if o2.convex && det(rel2, o2.unit_dir) >= 0.0 {
                push(lines, Vec2::zeros(), perp_left(rel2).normalize());
            }
            continue;
        } else if (0.0..1.0).contains(&s) && dist_sq_line <= r_sq {
            // Collision with the edge itself.
            push(lines, Vec2::zeros(), -o1.unit_dir);
            continue;
        }

        // No collision: compute the legs. Seen obliquely, both legs come from one vertex;
        // at a non-convex vertex a leg extends the cut-off line.
        let (mut left_leg, mut right_leg);
        if s < 0.0 && dist_sq_line <= r_sq {
            // Oblique view: the left vertex defines the velocity obstacle.
            if !o1.convex {
                continue;
            }
            o2 = o1;
            (left_leg, right_leg) = legs(rel1, dist_sq1, r);
        } else if s > 1.0 && dist_sq_line <= r_sq {
            // Oblique view: the right vertex defines the velocity obstacle.
            if !o2.convex {
                continue;
            }
            o1 = o2;
            (left_leg, right_leg) = legs(rel2, dist_sq2, r);
        } else {
            // The usual case.
            left_leg = if o1.convex { legs(rel1, dist_sq1, r).0 } else { -o1.unit_dir };
            right_leg = if o2.convex { legs(rel2, dist_sq2, r).1 } else { o1.unit_dir };
        }

        // A leg may not point into the neighbouring edge at a convex vertex: take that edge's
        // cut-off line instead, and add no constraint if the velocity projects on such a
        // "foreign" leg.
        let left_neighbor = &set.vertices[o1.prev];
        let mut left_foreign = false;
        let mut right_foreign = false;
        if o1.convex && det(left_leg, -left_neighbor.unit_dir) >= 0.0 {
            left_leg = -left_neighbor.unit_dir;
            left_foreign = true;
        }
        if o2.convex && det(right_leg, o2.unit_dir) <= 0.0 {
            right_leg = o2.unit_dir;
            right_foreign = true;
        }

        // Cut-off centres and the projection of the (relative) velocity.
        let left_cutoff = inv_t * (o1.point - agent.position);
        let right_cutoff = inv_t * (o2.point - agent.position);
        let cutoff_vec = right_cutoff - left_cutoff;
        let same_vertex = std::ptr::eq(o1, o2);

        let t = if same_vertex { 0.5 } else { (velocity - left_cutoff).dot(&cutoff_vec) / cutoff_vec.norm_squared() };
        let t_left = (velocity - left_cutoff).dot(&left_leg);
        let t_right = (velocity - right_cutoff).dot(&right_leg);

        if (t < 0.0 && t_left < 0.0) || (same_vertex && t_left < 0.0 && t_right < 0.0) {
            // Project on the left cut-off circle.
            let unit_w = (velocity - left_cutoff).normalize();
            push(lines, left_cutoff + r * inv_t * unit_w, Vec2::new(unit_w.y, -unit_w.x));
            continue;
        } else if t > 1.0 && t_right < 0.0 {
            // Project on the right cut-off circle.
            let unit_w = (velocity - right_cutoff).normalize();
            push(lines, right_cutoff + r * inv_t * unit_w, Vec2::new(unit_w.y, -unit_w.x));
            continue;
        }

        // Project on the left leg, the right leg or the cut-off line, whichever is closest.
        let dist_sq_cutoff = if !(0.0..=1.0).contains(&t) || same_vertex {
            f64::INFINITY
        } else {
            (velocity - (left_cutoff + t * cutoff_vec)).norm_squared()
        };
        let dist_sq_left =
            if t_left < 0.0 { f64::INFINITY } else { (velocity - (left_cutoff + t_left * left_leg)).norm_squared() };
        let dist_sq_right = if t_right < 0.0 {
            f64::INFINITY
        } else {
            (velocity - (right_cutoff + t_right * right_leg)).norm_squared()
        };

        if dist_sq_cutoff <= dist_sq_left && dist_sq_cutoff <= dist_sq_right {
            // The cut-off line.
            let direction = -o1.unit_dir;
            push(lines, left_cutoff + r * inv_t * perp_left(direction), direction);
        } else if dist_sq_left <= dist_sq_right {
            // The left leg.
            if left_foreign {
                continue;
            }
            push(lines, left_cutoff + r * inv_t * perp_left(left_leg), left_leg);
        } else {
            // The right leg.
            if right_foreign {
                continue;
            }
            let direction = -right_leg;
            push(lines, right_cutoff + r * inv_t * perp_left(direction), direction);
        }
    }
}

/// Appends the reciprocal half-planes towards neighbouring agents (half the effort each).
fn agent_lines(
    agent: &PlanningAgent,
    neighbors: &[Neighbor],
    params: &OrcaParams,
    time_step: f64,
    lines: &mut Vec<Line>,
) {
    let inv_t = 1.0 / params.time_horizon;
    for other in neighbors {
        let rel_pos = other.position - agent.position;
        let rel_vel = agent.velocity - other.velocity;
        let dist_sq = rel_pos.norm_squared();
        let combined = agent.radius + other.radius;
        let combined_sq = combined * combined;
        let (direction, u);
        if dist_sq > combined_sq {
            // No collision. w: from the cut-off centre to the relative velocity.
            let w = rel_vel - inv_t * rel_pos;
            let w_len_sq = w.norm_squared();
            let dot1 = w.dot(&rel_pos);
            if dot1 < 0.0 && dot1 * dot1 > combined_sq * w_len_sq {
                // Project on the cut-off circle.
                let w_len = w_len_sq.sqrt();
                let unit_w = w / w_len;
                direction = Vec2::new(unit_w.y, -unit_w.x);
                u = (combined * inv_t - w_len) * unit_w;
            } else {
                // Project on the legs.
                let (left, right) = legs(rel_pos, dist_sq, combined);
                direction = if det(rel_pos, w) > 0.0 { left } else { -right };
                u = rel_vel.dot(&direction) * direction - rel_vel;
            }
        } else {
            // Already colliding: project on the cut-off circle of one time step.
            let inv_dt = 1.0 / time_step;
            let w = rel_vel - inv_dt * rel_pos;
            let w_len = w.norm();
            let unit_w = w / w_len;
            direction = Vec2::new(unit_w.y, -unit_w.x);
            u = (combined * inv_dt - w_len) * unit_w;
        }
        lines.push(Line { point: agent.velocity + 0.5 * u, direction });
    }
}

/// Result of planning one agent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    pub velocity: Vec2,
    /// False when the 2-D program was infeasible and the 3-D fallback was used.
    pub feasible: bool,
}

/// Computes the agent's new velocity from the frozen state: obstacle half-planes first (hard),
/// then agent half-planes, then the linear programs. `lines` is a reusable buffer.
pub fn plan_velocity(
    agent: &PlanningAgent,
    neighbors: &[Neighbor],
    obstacle_edges: &[(f64, usize)],
    obstacles: &ObstacleSet,
    params: &OrcaParams,
    time_step: f64,
    lines: &mut Vec<Line>,
) -> Plan {
    lines.clear();
    obstacle_lines(agent, obstacle_edges, obstacles, params, lines);
    let hard = lines.len();
    agent_lines(agent, neighbors, params, time_step, lines);
    let (velocity, feasible) = linear_program::solve(lines, hard, agent.max_speed, agent.pref_velocity);
    Plan { velocity, feasible }
}
