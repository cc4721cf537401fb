//! Shortest paths on an occupancy grid (A*, integer costs so ties break the same way on every
//! machine). Used for the offline agents' guidance and by the heuristic controller.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// A grid cell `(column, row)`.
pub type Cell = (usize, usize);

const ORTHOGONAL: u32 = 10;
const DIAGONAL: u32 = 14;

/// How a search treats occupied cells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Occupied {
    /// Occupied cells cannot be entered; diagonal moves may not cut an occupied corner.
    Impassable,
    /// Occupied cells can be entered at this extra cost (4-connected search), so the path
    /// found is the one that crosses the fewest obstacles.
    Penalty(u32),
}

/// Shortest path from `from` to `to` (both included) on a `width × height` grid, or `None`.
pub fn shortest_path(
    width: usize,
    height: usize,
    occupied: &[bool],
    from: Cell,
    to: Cell,
    mode: Occupied,
) -> Option<Vec<Cell>> {
    let idx = |c: Cell| c.1 * width + c.0;
    let n = width * height;
    let free = |x: i64, y: i64| {
        x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height && !occupied[y as usize * width + x as usize]
    };
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height;
    let h = |c: Cell| {
        let dx = c.0.abs_diff(to.0) as u32;
        let dy = c.1.abs_diff(to.1) as u32;
        match mode {
            Occupied::Impassable => ORTHOGONAL * dx.max(dy) + (DIAGONAL - ORTHOGONAL) * dx.min(dy),
            Occupied::Penalty(_) => ORTHOGONAL * (dx + dy),
        }
    };
    let mut best = vec![u32::MAX; n];
    let mut parent = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    best[idx(from)] = 0;
    heap.push(Reverse((h(from), 0u32, idx(from))));
    const STEPS: [(i64, i64); 8] = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)];
    while let Some(Reverse((_, g, i))) = heap.pop() {
        if g > best[i] {
            continue;
        }
        let c = (i % width, i / width);
        if c == to {
            let mut path = vec![c];
            let mut k = i;
            while parent[k] != usize::MAX {
                k = parent[k];
                path.push((k % width, k / width));
            }
            path.reverse();
            return Some(path);
        }
        let steps: &[(i64, i64)] = match mode {
            Occupied::Impassable => &STEPS,
            Occupied::Penalty(_) => &STEPS[..4],
        };
        for &(dx, dy) in steps {
            let (nx, ny) = (c.0 as i64 + dx, c.1 as i64 + dy);
            let cost = match mode {
                Occupied::Impassable => {
                    if !free(nx, ny) {
                        continue;
                    }
                    if dx != 0 && dy != 0 {
                        // No corner cutting: both orthogonal neighbours must be free.
                        if !free(c.0 as i64 + dx, c.1 as i64) || !free(c.0 as i64, c.1 as i64 + dy) {
                            continue;
                        }
                        DIAGONAL
                    } else {
                        ORTHOGONAL
                    }
                }
                Occupied::Penalty(p) => {
                    if !inside(nx, ny) {
                        continue;
                    }
                    ORTHOGONAL + if occupied[ny as usize * width + nx as usize] { p } else { 0 }
                }
            };
            let j = ny as usize * width + nx as usize;
            let ng = g + cost;
            if ng < best[j] {
                best[j] = ng;
                parent[j] = i;
                heap.push(Reverse((ng + h((nx as usize, ny as usize)), ng, j)));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goes_around_a_wall() {
        // 5×5 with a wall in column 2, rows 0..4 (gap at row 4).
        let mut occ = vec![false; 25];
        for y in 0..4 {
            occ[y * 5 + 2] = true;
        }
        let p = shortest_path(5, 5, &occ, (0, 0), (4, 0), Occupied::Impassable).unwrap();
        assert_eq!(p.first(), Some(&(0, 0)));
        assert_eq!(p.last(), Some(&(4, 0)));
        assert!(p.iter().all(|c| !occ[c.1 * 5 + c.0]));
        assert!(p.contains(&(2, 4)));
    }

    #[test]
    fn blocked_grid_has_no_path_but_penalty_search_crosses_fewest() {
        let mut occ = vec![false; 25];
        for y in 0..5 {
            occ[y * 5 + 2] = true;
        }
        assert!(shortest_path(5, 5, &occ, (0, 0), (4, 0), Occupied::Impassable).is_none());
        let p = shortest_path(5, 5, &occ, (0, 0), (4, 0), Occupied::Penalty(100)).unwrap();
        assert_eq!(p.iter().filter(|c| occ[c.1 * 5 + c.0]).count(), 1);
    }
}
