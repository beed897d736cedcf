//! Clearance checks in the testbed: the dish (a cylinder, kept level by the IK) against the floor,
//! the walls, the ceiling, every array's keep-out box and the arm's own base; and spheres swept
//! along the arm's links against the testbed and the arrays. A move is checked at joint-space
//! samples along its whole path.
//!
//! Every shape is upright (boxes turn only about z), so the distance between the dish and a box is
//! exact: the horizontal gap and the vertical gap, combined. A tilted dish (the sleep pose) is
//! padded vertically by its radius times the sine of its tilt.

use crate::model::{ArmModel, Fk};
use crate::motion::Move;
use crate::rig::{Clearances, Dish, Rig};
use k::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;
use std::fmt;

/// What part of the arm came too close.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// The dish on the tool mount.
    Dish,
    /// A point on the arm's links.
    Link,
}

/// What it came too close to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", content = "id", rename_all = "snake_case")]
pub enum Obstacle {
    /// The testbed floor.
    Floor,
    /// The testbed ceiling.
    Ceiling,
    /// A wall: `x_min`, `x_max`, `y_min` or `y_max`.
    Wall(&'static str),
    /// An array's keep-out box, by array id.
    Array(u8),
    /// The arm's own base.
    ArmBase,
}

impl fmt::Display for Obstacle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Obstacle::Floor => write!(f, "the floor"),
            Obstacle::Ceiling => write!(f, "the ceiling"),
            Obstacle::Wall(w) => write!(f, "the {w} wall"),
            Obstacle::Array(id) => write!(f, "array {id}'s keep-out box"),
            Obstacle::ArmBase => write!(f, "the arm's base"),
        }
    }
}

/// A clearance violation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Collision {
    /// The part.
    pub part: Part,
    /// The obstacle.
    pub obstacle: Obstacle,
    /// The gap there is (m; negative when they overlap).
    pub gap_m: f64,
    /// The gap the rig asks for (m).
    pub needed_m: f64,
    /// Where the part was, in `bed` (m).
    pub at_bed_m: [f64; 3],
}

impl fmt::Display for Collision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let part = match self.part {
            Part::Dish => "the dish",
            Part::Link => "an arm link",
        };
        write!(
            f,
            "{part} comes {:.3} m from {} (needs {:.3} m) at ({:.3}, {:.3}, {:.3}) in bed",
            self.gap_m,
            self.obstacle,
            self.needed_m,
            self.at_bed_m[0],
            self.at_bed_m[1],
            self.at_bed_m[2]
        )
    }
}

/// An upright box: centre, yaw, half extents.
#[derive(Debug, Clone, Copy)]
struct UprightBox {
    id: u8,
    centre: [f64; 2],
    yaw_rad: f64,
    half: [f64; 2],
    z: (f64, f64),
}

impl UprightBox {
    /// Horizontal distance from a point to the box's footprint (0 inside).
    fn horizontal_gap(&self, x: f64, y: f64) -> f64 {
        let (s, c) = self.yaw_rad.sin_cos();
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        let ox = (lx.abs() - self.half[0]).max(0.0);
        let oy = (ly.abs() - self.half[1]).max(0.0);
        ox.hypot(oy)
    }
}

/// Gap between upright shapes from their horizontal and vertical gaps (negative when
/// overlapping: the deeper of the two overlaps, as a negative number).
fn combine(h: f64, v: f64) -> f64 {
    if h > 0.0 && v > 0.0 {
        h.hypot(v)
    } else {
        h.max(v)
    }
}

/// Vertical gap between intervals `[a0, a1]` and `[b0, b1]` (negative when overlapping).
fn interval_gap(a: (f64, f64), b: (f64, f64)) -> f64 {
    (b.0 - a.1).max(a.0 - b.1)
}

/// The testbed as the planner sees it.
#[derive(Debug, Clone)]
pub struct Workcell {
    size: [f64; 3],
    bed_from_base: Isometry3<f64>,
    base: [f64; 3],
    dish: Dish,
    clearance: Clearances,
    boxes: Vec<UprightBox>,
}

/// Largest joint step between checked samples along a path (rad): about 1 cm of dish travel at
/// full reach.
pub const PATH_STEP_RAD: f64 = 0.02;
/// Largest spacing of the spheres checked along a link (m).
const LINK_STEP_M: f64 = 0.05;

impl Workcell {
    /// The workcell of a rig.
    pub fn new(rig: &Rig) -> Self {
        let b = rig.base.position_m;
        let boxes = rig
            .arrays
            .iter()
            .map(|m| UprightBox {
                id: m.id,
                centre: [m.position_m[0], m.position_m[1]],
                yaw_rad: m.yaw_rad,
                half: [rig.board.size_m[0] / 2.0, rig.board.size_m[1] / 2.0],
                z: rig.keepout_z(m),
            })
            .collect();
        Self {
            size: rig.testbed_m,
            bed_from_base: Isometry3::from_parts(
                Translation3::new(b[0], b[1], b[2]),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rig.base.yaw_rad),
            ),
            base: b,
            dish: rig.dish,
            clearance: rig.clearance,
            boxes,
        }
    }

    /// The arm base pose in `bed`.
    pub fn bed_from_base(&self) -> &Isometry3<f64> {
        &self.bed_from_base
    }

    /// Highest top of any keep-out box (m).
    pub fn highest_keepout_m(&self) -> f64 {
        self.boxes.iter().map(|b| b.z.1).fold(0.0, f64::max)
    }

    fn check_dish(&self, bed_from_dish: &Isometry3<f64>) -> Result<(), Collision> {
        let p = bed_from_dish.translation.vector;
        let at = [p.x, p.y, p.z];
        let normal = bed_from_dish.rotation * Vector3::z();
        let sin_tilt = (1.0 - normal.z * normal.z).max(0.0).sqrt();
        let r = self.dish.radius_m;
        let half_h = self.dish.height_m / 2.0 + r * sin_tilt;
        let c = &self.clearance;
        let fail = |obstacle, gap_m, needed_m| Collision {
            part: Part::Dish,
            obstacle,
            gap_m,
            needed_m,
            at_bed_m: at,
        };
        let planes = [
            (Obstacle::Floor, p.z - half_h, c.floor_m),
            (Obstacle::Ceiling, self.size[2] - p.z - half_h, c.ceiling_m),
            (Obstacle::Wall("x_min"), p.x - r, c.wall_m),
            (Obstacle::Wall("x_max"), self.size[0] - p.x - r, c.wall_m),
            (Obstacle::Wall("y_min"), p.y - r, c.wall_m),
            (Obstacle::Wall("y_max"), self.size[1] - p.y - r, c.wall_m),
        ];
        for (obstacle, gap, needed) in planes {
            if gap < needed {
                return Err(fail(obstacle, gap, needed));
            }
        }
        let dish_z = (p.z - half_h, p.z + half_h);
        for b in &self.boxes {
            let gap = combine(b.horizontal_gap(p.x, p.y) - r, interval_gap(dish_z, b.z));
            if gap < c.array_m {
                return Err(fail(Obstacle::Array(b.id), gap, c.array_m));
            }
        }
        let h = (p.x - self.base[0]).hypot(p.y - self.base[1]) - c.base_radius_m - r;
        let v = interval_gap(dish_z, (self.base[2], self.base[2] + c.base_height_m));
        let gap = combine(h, v);
        if gap < c.array_m {
            return Err(fail(Obstacle::ArmBase, gap, c.array_m));
        }
        Ok(())
    }

    fn check_link_point(&self, p: &Point3<f64>) -> Result<(), Collision> {
        let r = self.clearance.link_radius_m;
        let fail = |obstacle, gap_m| Collision {
            part: Part::Link,
            obstacle,
            gap_m,
            needed_m: 0.0,
            at_bed_m: [p.x, p.y, p.z],
        };
        let planes = [
            (Obstacle::Floor, p.z - r),
            (Obstacle::Ceiling, self.size[2] - p.z - r),
            (Obstacle::Wall("x_min"), p.x - r),
            (Obstacle::Wall("x_max"), self.size[0] - p.x - r),
            (Obstacle::Wall("y_min"), p.y - r),
            (Obstacle::Wall("y_max"), self.size[1] - p.y - r),
        ];
        for (obstacle, gap) in planes {
            if gap < 0.0 {
                return Err(fail(obstacle, gap));
            }
        }
        for b in &self.boxes {
            let gap = combine(b.horizontal_gap(p.x, p.y), interval_gap((p.z, p.z), b.z)) - r;
            if gap < 0.0 {
                return Err(fail(Obstacle::Array(b.id), gap));
            }
        }
        Ok(())
    }

    /// Checks one pose (its FK in the base frame).
    pub fn check_pose(&self, fk: &Fk) -> Result<(), Collision> {
        self.check_dish(&(self.bed_from_base * fk.base_from_dish))?;
        for seg in fk.link_points.windows(2) {
            let (a, b) = (self.bed_from_base * seg[0], self.bed_from_base * seg[1]);
            let n = ((b - a).norm() / LINK_STEP_M).ceil().max(1.0) as usize;
            for i in 0..=n {
                self.check_link_point(&(a + (b - a) * (i as f64 / n as f64)))?;
            }
        }
        Ok(())
    }

    /// Checks a move at samples along its whole path, end poses included.
    pub fn check_move(&self, model: &mut ArmModel, mv: &Move) -> Result<(), Collision> {
        for q in mv.path(PATH_STEP_RAD) {
            // Path samples lie between two poses within limits, so they are within limits too.
            model.chain.set_joint_positions_unchecked(&q.0);
            self.check_pose(&model.read_fk())?;
        }
        Ok(())
    }
}
