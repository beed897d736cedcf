//! Collision-aware navigation on an occupancy grid (`scensory_rig::map`): A* over the
//! 8-connected free cells (diagonal steps cost sqrt 2
//! and may not cut an occupied corner; the octile distance is the admissible heuristic). Ties
//! are broken by cell index, so a plan is the same on every machine.

pub use scensory_rig::map::{Cell, Occupancy};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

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
    let (w, h) = grid.size();
    let n = w * h;
    let index = |c: Cell| c.1 * w + c.0;
    let mut g = vec![f64::INFINITY; n];
    let mut came: Vec<Option<usize>> = vec![None; n];
    let mut closed = vec![false; n];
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

/// The map as a `nav_msgs/OccupancyGrid` in frame `map`: 100 where occupied, 0 where free.
pub fn map_msg(
    map: &Occupancy,
    stamp: scensory_labeling::Timestamp,
) -> scensory_dataset::recording::msg::OccupancyGrid {
    use scensory_dataset::recording::{msg, ros_time};
    let (w, h) = map.size();
    let (lo, _) = map.bounds();
    let mut data = Vec::with_capacity(w * h);
    for iy in 0..h {
        for ix in 0..w {
            data.push(if map.is_free((ix, iy)) { 0 } else { 100 });
        }
    }
    msg::OccupancyGrid {
        header: msg::Header {
            stamp: ros_time(stamp),
            frame_id: "map".into(),
        },
        map_load_time: ros_time(stamp),
        resolution: map.resolution_m() as f32,
        width: w as u32,
        height: h as u32,
        position: msg::Xyz {
            x: lo[0],
            y: lo[1],
            z: 0.0,
        },
        orientation: msg::Quaternion::default(),
        data,
    }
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
}
