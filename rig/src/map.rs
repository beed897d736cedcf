//! The occupancy grid a mobile robot plans on and the mobile twin's walls come from, in the ROS
//! `map_server` convention: a lower-left origin, rows of increasing y, and on disk a YAML file
//! (`image`, `resolution`, `origin: [x, y, yaw]`, `negate`, `occupied_thresh`, `free_thresh`)
//! beside a PGM or PNG image whose top row is the map's far edge. A pixel's occupancy is
//! `(255 - v) / 255` (`v / 255` with `negate: 1`); above `occupied_thresh` it is occupied, below
//! `free_thresh` free, between unknown, which a robot must treat as not free. A yaw other than 0
//! is refused (rotated maps are rare and would need a transform everywhere).

use crate::{Result, RigError};
use serde::Deserialize;
use std::path::{Path, PathBuf};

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
        let bad = |field: &str, reason: String| RigError::Invalid(format!("map {field}: {reason}"));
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

/// The YAML half of a `map_server` map.
#[derive(Debug, Clone, PartialEq, Deserialize)]
struct MapYaml {
    image: PathBuf,
    resolution: f64,
    origin: [f64; 3],
    #[serde(default)]
    negate: u8,
    #[serde(default = "occupied_thresh")]
    occupied_thresh: f64,
    #[serde(default = "free_thresh")]
    free_thresh: f64,
    #[serde(default)]
    mode: Option<String>,
}

fn occupied_thresh() -> f64 {
    0.65
}

fn free_thresh() -> f64 {
    0.196
}

impl Occupancy {
    /// Loads a `map_server` map: the YAML at `yaml`, its image relative to it.
    pub fn load(yaml: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(yaml).map_err(|error| RigError::Io {
            file: yaml.to_path_buf(),
            error,
        })?;
        let parse = |message: String| RigError::Parse {
            file: yaml.to_path_buf(),
            message,
        };
        let m: MapYaml = serde_norway::from_str(&text).map_err(|e| parse(e.to_string()))?;
        if m.origin[2] != 0.0 {
            return Err(parse(format!(
                "origin yaw {} is not 0: rotated maps are not supported",
                m.origin[2]
            )));
        }
        if let Some(mode) = m.mode.as_deref().filter(|&x| x != "trinary") {
            return Err(parse(format!("mode {mode}: only trinary maps are read")));
        }
        if !(0.0..=1.0).contains(&m.free_thresh)
            || !(0.0..=1.0).contains(&m.occupied_thresh)
            || m.free_thresh > m.occupied_thresh
        {
            return Err(parse(format!(
                "free_thresh {} and occupied_thresh {} must lie in 0..=1, free below occupied",
                m.free_thresh, m.occupied_thresh
            )));
        }
        let file = yaml.parent().unwrap_or(Path::new("")).join(&m.image);
        let img = image::open(&file)
            .map_err(|e| RigError::Parse {
                file: file.clone(),
                message: format!("not a readable map image: {e}"),
            })?
            .to_luma8();
        let (width, height) = (img.width() as usize, img.height() as usize);
        let mut occupied = Vec::with_capacity(width * height);
        // The image's top row is the map's last.
        for row in (0..height).rev() {
            for col in 0..width {
                let v = f64::from(img.get_pixel(col as u32, row as u32).0[0]) / 255.0;
                let p = if m.negate == 0 { 1.0 - v } else { v };
                // Occupied and unknown both block.
                occupied.push(p >= m.free_thresh);
            }
        }
        Self::new(
            width,
            height,
            m.resolution,
            [m.origin[0], m.origin[1]],
            occupied,
        )
        .map_err(|e| parse(e.to_string()))
    }

    /// The map's extent: lower-left and upper-right corners (m).
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        (
            self.origin_m,
            [
                self.origin_m[0] + self.width as f64 * self.resolution_m,
                self.origin_m[1] + self.height as f64 * self.resolution_m,
            ],
        )
    }

    /// Whether world point `p` lies in a free cell.
    pub fn is_free_at(&self, p: [f64; 2]) -> bool {
        self.cell_of(p).is_some_and(|c| self.is_free(c))
    }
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
        assert_eq!(g.bounds(), ([0.0, 0.0], [2.5, 2.5]));
    }

    #[test]
    fn a_grid_that_does_not_add_up_is_refused() {
        let e = Occupancy::new(3, 3, 0.5, [0.0, 0.0], vec![false; 8])
            .unwrap_err()
            .to_string();
        assert!(e.contains("map cells"), "{e}");
        assert!(Occupancy::new(0, 3, 0.5, [0.0, 0.0], vec![]).is_err());
        assert!(Occupancy::new(1, 1, 0.0, [0.0, 0.0], vec![false]).is_err());
    }

    fn write_map(dir: &Path, pixels: &[u8], w: usize, h: usize, yaml: &str) -> PathBuf {
        let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
        pgm.extend_from_slice(pixels);
        std::fs::write(dir.join("m.pgm"), pgm).unwrap();
        let file = dir.join("m.yaml");
        std::fs::write(&file, yaml).unwrap();
        file
    }

    #[test]
    fn a_map_server_map_reads_with_its_origin_and_thresholds() {
        let dir = tempfile::tempdir().unwrap();
        // 3 x 2 pixels, top row first: black (occupied), white (free), mid-grey (unknown, 205
        // as map_saver writes it); bottom row all white.
        let file = write_map(
            dir.path(),
            &[0, 254, 205, 254, 254, 254],
            3,
            2,
            "image: m.pgm\nresolution: 0.1\norigin: [-1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        );
        let m = Occupancy::load(&file).unwrap();
        assert_eq!(m.size(), (3, 2));
        // The bottom row (y index 0) is free, the top row holds the wall and the unknown.
        assert!(m.is_free((0, 0)) && m.is_free((1, 0)) && m.is_free((2, 0)));
        assert!(!m.is_free((0, 1)) && m.is_free((1, 1)) && !m.is_free((2, 1)));
        assert!(m.is_free_at([-0.85, 2.05]) && !m.is_free_at([-0.95, 2.15]));
        assert_eq!(m.bounds(), ([-1.0, 2.0], [-0.7, 2.2]));
    }

    #[test]
    fn map_files_with_problems_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = |extra: &str| {
            format!("image: m.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\n{extra}")
        };
        let e = Occupancy::load(&write_map(dir.path(), &[0], 1, 1, &yaml("mode: scale\n")))
            .unwrap_err();
        assert!(
            e.to_string().contains("m.yaml") && e.to_string().contains("trinary"),
            "{e}"
        );
        let e = Occupancy::load(&write_map(
            dir.path(),
            &[0],
            1,
            1,
            "image: m.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.5]\n",
        ))
        .unwrap_err();
        assert!(e.to_string().contains("yaw"), "{e}");
        std::fs::write(dir.path().join("m.pgm"), b"not an image").unwrap();
        std::fs::write(dir.path().join("m.yaml"), yaml("")).unwrap();
        let e = Occupancy::load(&dir.path().join("m.yaml")).unwrap_err();
        assert!(e.to_string().contains("m.pgm"), "{e}");
        let e = Occupancy::load(&dir.path().join("absent.yaml")).unwrap_err();
        assert!(e.to_string().contains("absent.yaml"), "{e}");
    }
}
