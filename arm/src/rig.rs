//! Rig geometry (`rig.toml`): the testbed, the arm's base and dish mount, its motion limits, the
//! clearances kept, and the sensor arrays. Parsed into raw serde structs that mirror the file
//! (unknown fields rejected), then validated into [`Rig`], whose errors name the field.
//!
//! Lengths are metres and angles degrees in the file; [`Rig`] holds radians.

use crate::model::{Joints, NamedPose};
use crate::{ArmError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The most bytes a rig file may hold (a real one is a few KiB).
pub const MAX_RIG_FILE_BYTES: u64 = 1 << 20;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    testbed: RawTestbed,
    arm: RawArm,
    #[serde(default)]
    dish: RawDish,
    #[serde(default)]
    clearance: RawClearance,
    #[serde(default)]
    board: RawBoard,
    #[serde(default)]
    arrays: Vec<RawArray>,
    /// The drivers' ports and backends: parsed and checked by `scensory_rig::Hardware`,
    /// which owns the drivers; the geometry has no use for it.
    #[serde(default, rename = "hardware")]
    _hardware: Option<toml::Table>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTestbed {
    size_m: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArm {
    base_position_m: [f64; 3],
    #[serde(default)]
    base_yaw_deg: f64,
    tool_offset_m: [f64; 3],
    #[serde(default = "default_park")]
    park: String,
    #[serde(default = "default_velocity_fraction")]
    velocity_fraction: f64,
    #[serde(default = "default_accel")]
    accel_rad_s2: f64,
    #[serde(default = "default_min_move")]
    min_move_s: f64,
}

fn default_park() -> String {
    "sleep".into()
}
fn default_velocity_fraction() -> f64 {
    0.5
}
fn default_accel() -> f64 {
    // MoveIt's wx200 joint_limits.yaml: 5.0 rad/s^2 for every arm joint.
    5.0
}
fn default_min_move() -> f64 {
    1.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDish {
    diameter_m: f64,
    height_m: f64,
}

impl Default for RawDish {
    fn default() -> Self {
        Self {
            diameter_m: 0.09,
            height_m: 0.02,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawClearance {
    wall_m: f64,
    floor_m: f64,
    ceiling_m: f64,
    array_m: f64,
    base_radius_m: f64,
    base_height_m: f64,
    link_radius_m: f64,
}

impl Default for RawClearance {
    fn default() -> Self {
        Self {
            wall_m: 0.03,
            floor_m: 0.03,
            ceiling_m: 0.05,
            array_m: 0.03,
            base_radius_m: 0.08,
            base_height_m: 0.13,
            link_radius_m: 0.035,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawBoard {
    size_m: [f64; 3],
    stand_to_floor: bool,
}

impl Default for RawBoard {
    fn default() -> Self {
        // 95 x 124 mm PCB; 50 mm deep with the MOx sensors standing on its face.
        Self {
            size_m: [0.05, 0.095, 0.124],
            stand_to_floor: true,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArray {
    id: u8,
    position_m: [f64; 3],
    yaw_deg: f64,
}

/// The arm's base pose in `bed`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BasePose {
    /// `base_link` origin in `bed` (m).
    pub position_m: [f64; 3],
    /// Yaw of the base's +x from `bed` +x (rad).
    pub yaw_rad: f64,
}

/// Motion settings for planned moves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotionSettings {
    /// Fraction of the URDF velocity limits used (0, 1].
    pub velocity_fraction: f64,
    /// Joint acceleration limit (rad/s^2).
    pub accel_rad_s2: f64,
    /// Shortest move (s).
    pub min_move_s: f64,
}

/// The dish (a level cylinder).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Dish {
    /// Radius (m).
    pub radius_m: f64,
    /// Height (m).
    pub height_m: f64,
}

/// Clearances the planner keeps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Clearances {
    /// Dish to each wall (m).
    pub wall_m: f64,
    /// Dish to the floor (m).
    pub floor_m: f64,
    /// Dish to the ceiling (m).
    pub ceiling_m: f64,
    /// Dish to each array's keep-out box (m).
    pub array_m: f64,
    /// Radius of the arm base's keep-out cylinder about the waist axis (m).
    pub base_radius_m: f64,
    /// Height of that cylinder above `base_link` (m).
    pub base_height_m: f64,
    /// Radius of the spheres swept along the arm's links (m).
    pub link_radius_m: f64,
}

/// One array board's keep-out box in its own frame (centred on the array centre).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Board {
    /// Depth (local x), width (local y), height (z) (m).
    pub size_m: [f64; 3],
    /// Whether the keep-out box extends down to the floor (the board's stand).
    pub stand_to_floor: bool,
}

/// One array's mount in `bed`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ArrayMount {
    /// Array id.
    pub id: u8,
    /// Centre in `bed` (m).
    pub position_m: [f64; 3],
    /// Facing direction's yaw (rad).
    pub yaw_rad: f64,
}

/// The arm's park pose (where it waits for load and unload).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Park {
    /// Name of the pose.
    pub pose: NamedPose,
    /// Its joints.
    pub joints: Joints,
}

/// A validated rig.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rig {
    /// Interior size (m): length (x), width (y), height (z).
    pub testbed_m: [f64; 3],
    /// Arm base pose.
    pub base: BasePose,
    /// Dish centre in `ee_gripper_link` (m).
    pub tool_offset_m: [f64; 3],
    /// Park pose.
    pub park: Park,
    /// Motion settings.
    pub motion: MotionSettings,
    /// The dish.
    pub dish: Dish,
    /// Clearances.
    pub clearance: Clearances,
    /// The boards' keep-out box.
    pub board: Board,
    /// The arrays.
    pub arrays: Vec<ArrayMount>,
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ArmError {
    ArmError::InvalidValue {
        field: field.into(),
        reason: reason.into(),
    }
}

fn finite3(field: &str, v: [f64; 3]) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite, got {v:?}")))
    }
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be positive, got {}", shown(v)),
        ))
    }
}

/// An angle in degrees, one turn either way at most (a larger one is a typo, not a pose).
fn angle_deg(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && (-360.0..=360.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be -360 to 360 degrees, got {}", shown(v)),
        ))
    }
}

/// `v` as a person would write it: `1e300`, not three hundred digits.
fn shown(v: f64) -> String {
    if v.abs() >= 1e9 {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be zero or more, got {}", shown(v)),
        ))
    }
}

/// The corners of an upright box (centre, yaw, size) projected on the floor, counter-clockwise.
pub(crate) fn footprint(centre: [f64; 3], yaw_rad: f64, size: [f64; 3]) -> [[f64; 2]; 4] {
    let (s, c) = yaw_rad.sin_cos();
    let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
    [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]
        .map(|(x, y)| [centre[0] + c * x - s * y, centre[1] + s * x + c * y])
}

/// Whether two convex polygons overlap (separating axis test).
fn polygons_overlap(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> bool {
    for poly in [a, b] {
        for i in 0..4 {
            let (p, q) = (poly[i], poly[(i + 1) % 4]);
            let axis = [q[1] - p[1], p[0] - q[0]];
            let proj = |pts: &[[f64; 2]; 4]| {
                pts.iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                        let d = v[0] * axis[0] + v[1] * axis[1];
                        (lo.min(d), hi.max(d))
                    })
            };
            let (a0, a1) = proj(a);
            let (b0, b1) = proj(b);
            if a1 < b0 || b1 < a0 {
                return false;
            }
        }
    }
    true
}

impl Rig {
    /// Loads and validates a rig file; errors name the file and the field.
    pub fn load(path: &Path) -> Result<Rig> {
        Self::load_with_text(path).map(|(rig, _)| rig)
    }

    /// [`Rig::load`], with the file's text (the campaign keeps it, the rig check reads its
    /// `[hardware]`). Only a regular file of at most [`MAX_RIG_FILE_BYTES`] is read: a device
    /// (`/dev/zero`), folder or pipe given by mistake is an error, not an endless read.
    pub fn load_with_text(path: &Path) -> Result<(Rig, String)> {
        let io = |error| ArmError::Io {
            path: path.display().to_string(),
            error,
        };
        let meta = std::fs::metadata(path).map_err(io)?;
        let refuse = |why: String| io(std::io::Error::new(std::io::ErrorKind::InvalidInput, why));
        if !meta.is_file() {
            return Err(refuse(
                "not a regular file (a device, a folder or a pipe): give the rig's TOML file"
                    .into(),
            ));
        }
        if meta.len() > MAX_RIG_FILE_BYTES {
            return Err(refuse(format!(
                "{} bytes, too large for a rig file (at most {MAX_RIG_FILE_BYTES})",
                meta.len()
            )));
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        let rig = Self::from_toml(&text).map_err(|e| e.in_file(path))?;
        Ok((rig, text))
    }

    /// Parses and validates rig TOML text.
    pub fn from_toml(text: &str) -> Result<Rig> {
        let raw: RawRig = toml::from_str(text).map_err(|e| ArmError::Parse {
            file: None,
            message: e.to_string(),
        })?;
        Self::validate(raw)
    }

    /// The vertical extent (bottom, top) of an array's keep-out box (m).
    pub fn keepout_z(&self, array: &ArrayMount) -> (f64, f64) {
        let half = self.board.size_m[2] / 2.0;
        let bottom = if self.board.stand_to_floor {
            0.0
        } else {
            array.position_m[2] - half
        };
        (bottom, array.position_m[2] + half)
    }

    fn validate(raw: RawRig) -> Result<Rig> {
        let size = raw.testbed.size_m;
        for (i, v) in size.iter().enumerate() {
            if !(v.is_finite() && *v > 0.0 && *v <= 20.0) {
                return Err(invalid(
                    format!("testbed.size_m[{i}]"),
                    format!("must be in (0, 20] m, got {v}"),
                ));
            }
        }
        let inside = |p: [f64; 3]| (0..3).all(|i| p[i] >= 0.0 && p[i] <= size[i]);

        let a = &raw.arm;
        finite3("arm.base_position_m", a.base_position_m)?;
        if !inside(a.base_position_m) {
            return Err(invalid(
                "arm.base_position_m",
                format!("{:?} is outside the testbed {size:?} m", a.base_position_m),
            ));
        }
        angle_deg("arm.base_yaw_deg", a.base_yaw_deg)?;
        finite3("arm.tool_offset_m", a.tool_offset_m)?;
        if a.tool_offset_m.iter().map(|v| v * v).sum::<f64>().sqrt() > 0.3 {
            return Err(invalid(
                "arm.tool_offset_m",
                "must be within 0.3 m of ee_gripper_link",
            ));
        }
        let pose = NamedPose::parse(&a.park).ok_or_else(|| {
            invalid(
                "arm.park",
                format!("unknown pose `{}`; use `sleep` or `home`", a.park),
            )
        })?;
        if !(a.velocity_fraction > 0.0 && a.velocity_fraction <= 1.0) {
            return Err(invalid(
                "arm.velocity_fraction",
                format!("must be in (0, 1], got {}", a.velocity_fraction),
            ));
        }
        positive("arm.accel_rad_s2", a.accel_rad_s2)?;
        non_negative("arm.min_move_s", a.min_move_s)?;

        positive("dish.diameter_m", raw.dish.diameter_m)?;
        positive("dish.height_m", raw.dish.height_m)?;
        let c = &raw.clearance;
        for (name, v) in [
            ("clearance.wall_m", c.wall_m),
            ("clearance.floor_m", c.floor_m),
            ("clearance.ceiling_m", c.ceiling_m),
            ("clearance.array_m", c.array_m),
            ("clearance.base_radius_m", c.base_radius_m),
            ("clearance.base_height_m", c.base_height_m),
            ("clearance.link_radius_m", c.link_radius_m),
        ] {
            non_negative(name, v)?;
        }
        for (i, v) in raw.board.size_m.iter().enumerate() {
            positive(&format!("board.size_m[{i}]"), *v)?;
        }

        if raw.arrays.is_empty() {
            return Err(invalid("arrays", "at least one [[arrays]] entry is needed"));
        }
        let mut arrays: Vec<ArrayMount> = Vec::with_capacity(raw.arrays.len());
        for (i, ra) in raw.arrays.iter().enumerate() {
            let field = |f: &str| format!("arrays[{i}].{f}");
            finite3(&field("position_m"), ra.position_m)?;
            angle_deg(&field("yaw_deg"), ra.yaw_deg)?;
            if let Some(j) = arrays.iter().position(|m| m.id == ra.id) {
                return Err(invalid(
                    field("id"),
                    format!("id {} is already used by arrays[{j}]", ra.id),
                ));
            }
            arrays.push(ArrayMount {
                id: ra.id,
                position_m: ra.position_m,
                yaw_rad: ra.yaw_deg.to_radians(),
            });
        }
        let rig = Rig {
            testbed_m: size,
            base: BasePose {
                position_m: a.base_position_m,
                yaw_rad: a.base_yaw_deg.to_radians(),
            },
            tool_offset_m: a.tool_offset_m,
            park: Park {
                pose,
                joints: pose.joints(),
            },
            motion: MotionSettings {
                velocity_fraction: a.velocity_fraction,
                accel_rad_s2: a.accel_rad_s2,
                min_move_s: a.min_move_s,
            },
            dish: Dish {
                radius_m: raw.dish.diameter_m / 2.0,
                height_m: raw.dish.height_m,
            },
            clearance: Clearances {
                wall_m: c.wall_m,
                floor_m: c.floor_m,
                ceiling_m: c.ceiling_m,
                array_m: c.array_m,
                base_radius_m: c.base_radius_m,
                base_height_m: c.base_height_m,
                link_radius_m: c.link_radius_m,
            },
            board: Board {
                size_m: raw.board.size_m,
                stand_to_floor: raw.board.stand_to_floor,
            },
            arrays,
        };
        rig.check_array_placement()?;
        Ok(rig)
    }

    fn check_array_placement(&self) -> Result<()> {
        let size = self.testbed_m;
        let feet: Vec<_> = self
            .arrays
            .iter()
            .map(|m| footprint(m.position_m, m.yaw_rad, self.board.size_m))
            .collect();
        for (i, (m, foot)) in self.arrays.iter().zip(&feet).enumerate() {
            let (z0, z1) = self.keepout_z(m);
            let outside_xy = foot
                .iter()
                .any(|c| c[0] < 0.0 || c[0] > size[0] || c[1] < 0.0 || c[1] > size[1]);
            if outside_xy || z0 < 0.0 || z1 > size[2] {
                return Err(invalid(
                    format!("arrays[{i}].position_m"),
                    format!(
                        "array {} at {:?} does not fit inside the testbed {size:?} m (its board is {:?} m)",
                        m.id, m.position_m, self.board.size_m
                    ),
                ));
            }
            let b = self.base.position_m;
            let r = self.clearance.base_radius_m;
            let base_foot = footprint(b, 0.0, [2.0 * r, 2.0 * r, 0.0]);
            let base_top = b[2] + self.clearance.base_height_m;
            if polygons_overlap(foot, &base_foot) && z0 < base_top && z1 > b[2] {
                return Err(invalid(
                    format!("arrays[{i}].position_m"),
                    format!("array {} overlaps the arm's base", m.id),
                ));
            }
            for (j, (other, other_foot)) in self.arrays.iter().zip(&feet).enumerate().skip(i + 1) {
                let (w0, w1) = self.keepout_z(other);
                if polygons_overlap(foot, other_foot) && z0 < w1 && w0 < z1 {
                    return Err(invalid(
                        format!("arrays[{j}].position_m"),
                        format!("array {} overlaps array {} (arrays[{i}])", other.id, m.id),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[testbed]
size_m = [1.5, 1.0, 0.6]
[arm]
base_position_m = [0.75, 0.5, 0.0]
tool_offset_m = [0.06, 0.0, 0.0]
[[arrays]]
id = 0
position_m = [1.1, 0.5, 0.2]
yaw_deg = 0
[[arrays]]
id = 1
position_m = [0.4, 0.5, 0.2]
yaw_deg = 180
"#;

    fn err(text: &str) -> String {
        Rig::from_toml(text).unwrap_err().to_string()
    }

    #[test]
    fn good_rig_parses_with_defaults() {
        let rig = Rig::from_toml(GOOD).unwrap();
        assert_eq!(rig.arrays.len(), 2);
        assert!((rig.arrays[1].yaw_rad - std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(rig.park.pose, NamedPose::Sleep);
        assert_eq!(rig.dish.radius_m, 0.045);
    }

    #[test]
    fn unknown_field_is_named() {
        let e = err(&GOOD.replace("[testbed]", "[testbed]\ncolour = 1"));
        assert!(e.contains("colour"), "{e}");
    }

    #[test]
    fn negative_size_is_named() {
        let e = err(&GOOD.replace("[1.5, 1.0, 0.6]", "[1.5, -1.0, 0.6]"));
        assert!(e.contains("testbed.size_m[1]"), "{e}");
    }

    #[test]
    fn array_outside_the_testbed_is_named() {
        let e = err(&GOOD.replace("[1.1, 0.5, 0.2]", "[1.6, 0.5, 0.2]"));
        assert!(e.contains("arrays[0].position_m"), "{e}");
        // Too close to the wall for its board to fit.
        let e = err(&GOOD.replace("[1.1, 0.5, 0.2]", "[1.49, 0.5, 0.2]"));
        assert!(e.contains("arrays[0].position_m"), "{e}");
    }

    #[test]
    fn overlapping_arrays_are_named() {
        let e = err(&GOOD.replace("[0.4, 0.5, 0.2]", "[1.12, 0.52, 0.2]"));
        assert!(
            e.contains("arrays[1]") && e.contains("overlaps array 0"),
            "{e}"
        );
        let e = err(&GOOD.replace("id = 1", "id = 0"));
        assert!(e.contains("arrays[1].id"), "{e}");
    }

    #[test]
    fn bad_park_and_fraction_are_named() {
        let e = err(&GOOD.replace("tool_offset_m", "park = \"upright\"\ntool_offset_m"));
        assert!(e.contains("arm.park"), "{e}");
        let e = err(&GOOD.replace("tool_offset_m", "velocity_fraction = 1.5\ntool_offset_m"));
        assert!(e.contains("arm.velocity_fraction"), "{e}");
    }

    #[test]
    fn separating_axis_by_hand() {
        let a = footprint([0.0, 0.0, 0.0], 0.0, [1.0, 1.0, 1.0]);
        let b = footprint([0.9, 0.0, 0.0], 0.0, [1.0, 1.0, 1.0]);
        let c = footprint([1.2, 0.0, 0.0], 0.0, [1.0, 1.0, 1.0]);
        // Rotated 45 deg: its corner reaches 0.707 towards a; at 1.2 it still touches a's edge
        // at 0.5 (1.2 - 0.707 = 0.49).
        let d = footprint(
            [1.2, 0.0, 0.0],
            std::f64::consts::FRAC_PI_4,
            [1.0, 1.0, 1.0],
        );
        assert!(polygons_overlap(&a, &b));
        assert!(!polygons_overlap(&a, &c));
        assert!(polygons_overlap(&a, &d));
    }
}
