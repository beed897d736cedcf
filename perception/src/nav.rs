//! Collision-aware navigation on an occupancy grid: the grid (cells free or occupied, in the
//! ROS map_server convention of a lower-left origin and rows of increasing y), obstacles grown
//! by the robot's radius, and A* over the 8-connected free cells (diagonal steps cost sqrt 2
//! and may not cut an occupied corner; the octile distance is the admissible heuristic). Ties
//! are broken by cell index, so a plan is the same on every machine.

use crate::{PerceptionError, Result};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// A cell `(ix, iy)`.
pub type Cell = (usize, usize);

/// Most cells a grid may have.
const MAX_CELLS: usize = 16_000_000;

/// An occupancy grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Occupancy {
    width: usize,
    height: usize,
    resolution_m: f64,
    origin_m: [f64; 2],
    occupied: Vec<bool>,
}

impl Occupancy {
    /// A grid of `width x height` cells of `resolution_m`, its lower-left corner at `origin_m`;
    /// `occupied` row after row from the bottom.
    pub fn new(
        width: usize,
        height: usize,
        resolution_m: f64,
        origin_m: [f64; 2],
        occupied: Vec<bool>,
    ) -> Result<Self> {
        let bad = |field: &str, reason: String| PerceptionError::Config {
            field: format!("map.{field}"),
            reason,
        };
        if width == 0 || height == 0 || width.saturating_mul(height) > MAX_CELLS {
            return Err(bad(
                "size",
                format!("{width} x {height} cells: 1 to {MAX_CELLS} in all"),
            ));
        }
        if occupied.len() != width * height {
            return Err(bad(
                "cells",
                format!("{} cells for a {width} x {height} grid", occupied.len()),
            ));
        }
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(bad(
                "resolution",
                format!("must be positive, got {resolution_m}"),
            ));
        }
        if !origin_m.iter().all(|v| v.is_finite()) {
            return Err(bad("origin", "must be finite".into()));
        }
        Ok(Self {
            width,
            height,
            resolution_m,
            origin_m,
            occupied,
        })
    }

    /// Cells across and up.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Cell size (m).
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Whether `c` is inside and free.
    pub fn is_free(&self, c: Cell) -> bool {
        c.0 < self.width && c.1 < self.height && !self.occupied[c.1 * self.width + c.0]
    }

    /// The cell holding world point `p`, if inside.
    pub fn cell_of(&self, p: [f64; 2]) -> Option<Cell> {
        let fx = (p[0] - self.origin_m[0]) / self.resolution_m;
        let fy = (p[1] - self.origin_m[1]) / self.resolution_m;
        (fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64)
            .then_some((fx as usize, fy as usize))
    }

    /// World centre of `c`.
    pub fn centre(&self, c: Cell) -> [f64; 2] {
        [
            self.origin_m[0] + (c.0 as f64 + 0.5) * self.resolution_m,
            self.origin_m[1] + (c.1 as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// The grid with every cell within `radius_m` of an occupied cell's centre occupied too
    /// (the robot's footprint, so a plan for its centre keeps it clear).
    pub fn inflated(&self, radius_m: f64) -> Self {
        let reach = (radius_m.max(0.0) / self.resolution_m).ceil() as isize;
        let r2 = (radius_m / self.resolution_m).powi(2);
        let mut out = self.clone();
        for iy in 0..self.height {
            for ix in 0..self.width {
                if !self.occupied[iy * self.width + ix] {
                    continue;
                }
                for dy in -reach..=reach {
                    for dx in -reach..=reach {
                        let (x, y) = (ix as isize + dx, iy as isize + dy);
                        if (dx * dx + dy * dy) as f64 <= r2
                            && (0..self.width as isize).contains(&x)
                            && (0..self.height as isize).contains(&y)
                        {
                            out.occupied[y as usize * self.width + x as usize] = true;
                        }
                    }
                }
            }
        }
        out
    }
}

/// An open-list entry: lowest `f` first, then lowest cell index.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    index: usize,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.index.cmp(&self.index))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

fn octile(a: Cell, b: Cell) -> f64 {
    let dx = a.0.abs_diff(b.0) as f64;
    let dy = a.1.abs_diff(b.1) as f64;
    dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
}

/// The shortest 8-connected path of free cells from `start` to `goal` (both included), in
/// cells; `None` if either is blocked or no path exists.
pub fn astar(grid: &Occupancy, start: Cell, goal: Cell) -> Option<Vec<Cell>> {
    if !grid.is_free(start) || !grid.is_free(goal) {
        return None;
    }
    let w = grid.width;
    let index = |c: Cell| c.1 * w + c.0;
    let mut g = vec![f64::INFINITY; grid.occupied.len()];
    let mut came: Vec<Option<usize>> = vec![None; grid.occupied.len()];
    let mut closed = vec![false; grid.occupied.len()];
    let mut open = BinaryHeap::new();
    g[index(start)] = 0.0;
    open.push(Open {
        f: octile(start, goal),
        index: index(start),
    });
    while let Some(Open { index: i, .. }) = open.pop() {
        if closed[i] {
            continue;
        }
        closed[i] = true;
        let c = (i % w, i / w);
        if c == goal {
            let mut path = vec![c];
            let mut at = i;
            while let Some(p) = came[at] {
                path.push((p % w, p / w));
                at = p;
            }
            path.reverse();
            return Some(path);
        }
        for dy in -1isize..=1 {
            for dx in -1isize..=1 {
                if dx == 0 && dy == 0 {
                    continue;
                }
                let (nx, ny) = (c.0 as isize + dx, c.1 as isize + dy);
                if nx < 0 || ny < 0 {
                    continue;
                }
                let n = (nx as usize, ny as usize);
                if !grid.is_free(n) {
                    continue;
                }
                let diagonal = dx != 0 && dy != 0;
                // No squeezing between two occupied cells that touch at a corner.
                if diagonal && (!grid.is_free((n.0, c.1)) || !grid.is_free((c.0, n.1))) {
                    continue;
                }
                let step = if diagonal {
                    std::f64::consts::SQRT_2
                } else {
                    1.0
                };
                let ni = index(n);
                let cost = g[i] + step;
                if cost < g[ni] - 1e-12 {
                    g[ni] = cost;
                    came[ni] = Some(i);
                    open.push(Open {
                        f: cost + octile(n, goal),
                        index: ni,
                    });
                }
            }
        }
    }
    None
}

/// A path's length in cells (steps of 1 and sqrt 2).
pub fn path_cells(path: &[Cell]) -> f64 {
    path.windows(2).map(|w| octile(w[0], w[1])).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid from rows of text, top row first: `#` occupied, `.` free.
    fn grid(rows: &[&str]) -> Occupancy {
        let height = rows.len();
        let width = rows[0].len();
        let mut occupied = Vec::new();
        for row in rows.iter().rev() {
            occupied.extend(row.chars().map(|c| c == '#'));
        }
        Occupancy::new(width, height, 0.5, [0.0, 0.0], occupied).unwrap()
    }

    #[test]
    fn straight_and_diagonal_paths_by_hand() {
        let g = grid(&[".....", ".....", ".....", ".....", "....."]);
        let p = astar(&g, (0, 0), (4, 0)).unwrap();
        assert_eq!(p, [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0)]);
        let p = astar(&g, (0, 0), (4, 4)).unwrap();
        assert_eq!(p.len(), 5);
        assert!((path_cells(&p) - 4.0 * std::f64::consts::SQRT_2).abs() < 1e-12);
        // (0,0) -> (4,2): two diagonal steps and two straight ones, 2 + 2 sqrt 2.
        let p = astar(&g, (0, 0), (4, 2)).unwrap();
        assert!((path_cells(&p) - (2.0 + 2.0 * std::f64::consts::SQRT_2)).abs() < 1e-12);
    }

    #[test]
    fn a_wall_is_walked_around() {
        // A wall in column 2 from the bottom up to row 3; the gap is at the top.
        let g = grid(&[".....", "..#..", "..#..", "..#..", "..#.."]);
        let p = astar(&g, (0, 0), (4, 0)).unwrap();
        assert!(p.iter().all(|&c| g.is_free(c)));
        assert!(p.contains(&(2, 4)), "through the gap: {p:?}");
        // To (1, 4): one diagonal and three straight steps (3 + sqrt 2); the step into the gap
        // must be straight, (1, 3) -> (2, 4) would cut the wall's corner; across to (3, 4) is 2;
        // down is the mirror image: 8 + 2 sqrt 2, and no shorter way exists.
        let want = 8.0 + 2.0 * std::f64::consts::SQRT_2;
        assert!(
            (path_cells(&p) - want).abs() < 1e-9,
            "{} vs {want}: {p:?}",
            path_cells(&p)
        );
    }

    #[test]
    fn corners_are_not_cut_and_blocked_ends_have_no_path() {
        // Two occupied cells touching at a corner: the diagonal between them is closed.
        let g = grid(&["#.", ".#"]);
        assert_eq!(astar(&g, (0, 0), (1, 1)), None);
        let g = grid(&["...", "###", "..."]);
        assert_eq!(astar(&g, (0, 0), (0, 2)), None, "walled off");
        let g = grid(&["...", "...", "..."]);
        let blocked = grid(&["...", ".#.", "..."]);
        assert_eq!(astar(&blocked, (1, 1), (0, 0)), None, "start occupied");
        assert_eq!(astar(&g, (0, 0), (5, 5)), None, "goal outside");
    }

    #[test]
    fn inflation_grows_obstacles_by_the_radius() {
        let g = grid(&[".....", ".....", "..#..", ".....", "....."]);
        // 0.5 m cells, radius 0.5 m: the four neighbours, not the diagonals (0.71 m).
        let i = g.inflated(0.5);
        for c in [(2, 2), (1, 2), (3, 2), (2, 1), (2, 3)] {
            assert!(!i.is_free(c), "{c:?}");
        }
        for c in [(1, 1), (3, 3), (0, 2)] {
            assert!(i.is_free(c), "{c:?}");
        }
        assert_eq!(g.cell_of([1.2, 0.1]), Some((2, 0)));
        assert_eq!(g.cell_of([-0.1, 0.1]), None);
        assert_eq!(g.centre((2, 0)), [1.25, 0.25]);
    }

    #[test]
    fn a_grid_that_does_not_add_up_is_refused() {
        let e = Occupancy::new(3, 3, 0.5, [0.0, 0.0], vec![false; 8])
            .unwrap_err()
            .to_string();
        assert!(e.contains("map.cells"), "{e}");
        assert!(Occupancy::new(0, 3, 0.5, [0.0, 0.0], vec![]).is_err());
        assert!(Occupancy::new(1, 1, 0.0, [0.0, 0.0], vec![false]).is_err());
    }
}
