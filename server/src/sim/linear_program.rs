//! The velocity-space linear programs of ORCA (van den Berg et al. 2011, §5.2).
//!
//! Each constraint is a directed line; the permitted half-plane lies to its *left*.
//! [`solve_2d`] finds the velocity closest to the preferred one inside all half-planes and the
//! max-speed disc (incremental, Seidel-style); when that is infeasible, [`solve_3d`] minimises
//! the largest violation of the soft (agent) constraints while the first `hard` (obstacle)
//! constraints stay satisfied. Semantics follow RVO2 2.0.3 so that results can be compared
//! with it bit for bit in spirit and within float tolerance in fact.

use super::geometry::{det, Vec2, ORCA_EPSILON};

/// A directed line in velocity space: `point + t * direction`, `direction` of unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    pub point: Vec2,
    pub direction: Vec2,
}

/// Optimises along constraint `line_no`, bounded by the disc of `radius` and by the lines
/// before it. Returns `None` when the line has no feasible point.
fn solve_on_line(lines: &[Line], line_no: usize, radius: f64, opt: Vec2, direction_opt: bool) -> Option<Vec2> {
    let line = lines[line_no];
    let dot = line.point.dot(&line.direction);
    let discriminant = dot * dot + radius * radius - line.point.norm_squared();
    if discriminant < 0.0 {
        // The max-speed disc lies entirely outside this constraint.
        return None;
    }
    let sqrt_disc = discriminant.sqrt();
    let mut t_left = -dot - sqrt_disc;
    let mut t_right = -dot + sqrt_disc;

    for other in &lines[..line_no] {
        let denominator = det(line.direction, other.direction);
        let numerator = det(other.direction, line.point - other.point);
        if denominator.abs() <= ORCA_EPSILON {
            // (Almost) parallel: either entirely permitted or entirely excluded.
            if numerator < 0.0 {
                return None;
            }
            continue;
        }
        let t = numerator / denominator;
        if denominator >= 0.0 {
            // `other` bounds this line on the right.
            t_right = t_right.min(t);
        } else {
            // `other` bounds this line on the left.
            t_left = t_left.max(t);
        }
        if t_left > t_right {
            return None;
        }
    }

    let t = if direction_opt {
        if opt.dot(&line.direction) > 0.0 {
            t_right
        } else {
            t_left
        }
    } else {
        line.direction.dot(&(opt - line.point)).clamp(t_left, t_right)
    };
    Some(line.point + t * line.direction)
}

/// Solves the 2-D program. Returns the result and the index of the first line that could not
/// be satisfied (`lines.len()` when all are), in which case the result is the best point found
/// before that line.
pub fn solve_2d(lines: &[Line], radius: f64, opt: Vec2, direction_opt: bool) -> (Vec2, usize) {
    let mut result = if direction_opt {
        // `opt` is a unit direction here.
        opt * radius
    } else if opt.norm_squared() > radius * radius {
        opt.normalize() * radius
    } else {
        opt
    };
    for (i, line) in lines.iter().enumerate() {
        if det(line.direction, line.point - result) > 0.0 {
            // The current result violates constraint i: re-optimise on line i.
            match solve_on_line(lines, i, radius, opt, direction_opt) {
                Some(r) => result = r,
                None => return (result, i),
            }
        }
    }
    (result, lines.len())
}

/// The 3-D fallback: starting from `begin_line` (the line where [`solve_2d`] failed), minimise
/// the maximum violation of the soft lines `hard..`, keeping the first `hard` lines satisfied.
pub fn solve_3d(lines: &[Line], hard: usize, begin_line: usize, radius: f64, mut result: Vec2) -> Vec2 {
    let mut distance = 0.0;
    let mut projected: Vec<Line> = Vec::with_capacity(lines.len());
    for i in begin_line..lines.len() {
        let li = lines[i];
        if det(li.direction, li.point - result) <= distance {
            continue;
        }
        // The result violates line i by more than the current worst violation.
        projected.clear();
        projected.extend_from_slice(&lines[..hard]);
        // Soft lines before i (none when i is itself a hard line, as in RVO2).
        for lj in &lines[hard.min(i)..i] {
            let determinant = det(li.direction, lj.direction);
            let point = if determinant.abs() <= ORCA_EPSILON {
                if li.direction.dot(&lj.direction) > 0.0 {
                    // Parallel, same direction: line j adds nothing.
                    continue;
                }
                // Parallel, opposite directions: the bisector.
                0.5 * (li.point + lj.point)
            } else {
                li.point + (det(lj.direction, li.point - lj.point) / determinant) * li.direction
            };
            projected.push(Line { point, direction: (lj.direction - li.direction).normalize() });
        }
        let previous = result;
        let away = Vec2::new(-li.direction.y, li.direction.x);
        let (candidate, failed) = solve_2d(&projected, radius, away, true);
        // A failure here can only come from rounding (the previous result is feasible by
        // construction); keep the previous result then.
        result = if failed < projected.len() { previous } else { candidate };
        distance = det(li.direction, li.point - result);
    }
    result
}

/// Runs the full program: 2-D first, the 3-D fallback when the 2-D one is infeasible.
pub fn solve(lines: &[Line], hard: usize, radius: f64, preferred: Vec2) -> (Vec2, bool) {
    let (result, failed) = solve_2d(lines, radius, preferred, false);
    if failed < lines.len() {
        (solve_3d(lines, hard, failed, radius, result), false)
    } else {
        (result, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(px: f64, py: f64, dx: f64, dy: f64) -> Line {
        let d = Vec2::new(dx, dy).normalize();
        Line { point: Vec2::new(px, py), direction: d }
    }

    #[test]
    fn unconstrained_returns_preferred_or_clamped() {
        assert_eq!(solve(&[], 0, 2.0, Vec2::new(1.0, 0.0)).0, Vec2::new(1.0, 0.0));
        let (v, ok) = solve(&[], 0, 1.0, Vec2::new(3.0, 4.0));
        assert!(ok);
        assert!((v - Vec2::new(0.6, 0.8)).norm() < 1e-12);
    }

    #[test]
    fn single_half_plane_projects() {
        // Permitted: y >= 0.5 (left of a line pointing in -x... direction (-1,0) has left = -y;
        // use direction (1,0): left side is +y).
        let l = line(0.0, 0.5, 1.0, 0.0);
        let (v, ok) = solve(&[l], 0, 2.0, Vec2::new(1.0, 0.0));
        assert!(ok);
        assert!((v - Vec2::new(1.0, 0.5)).norm() < 1e-12);
    }

    #[test]
    fn infeasible_falls_back_to_least_violation() {
        // y >= 0.5 and y <= -0.5 cannot both hold: the 3-D program splits the difference.
        let a = line(0.0, 0.5, 1.0, 0.0);
        let b = line(0.0, -0.5, -1.0, 0.0);
        let (v, ok) = solve(&[a, b], 0, 2.0, Vec2::new(0.0, 0.0));
        assert!(!ok);
        assert!(v.y.abs() < 1e-9, "{v:?}");
    }

    #[test]
    fn hard_lines_win_over_soft() {
        let hard = line(0.0, 0.5, 1.0, 0.0); // y >= 0.5
        let soft = line(0.0, -0.5, -1.0, 0.0); // y <= -0.5
        let (v, _) = solve(&[hard, soft], 1, 2.0, Vec2::new(0.0, 0.0));
        assert!(v.y >= 0.5 - 1e-9, "{v:?}");
    }
}
