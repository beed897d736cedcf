//! The WidowX 200 as a `k` chain built from the URDF shipped in this crate, with the dish mount
//! as a fixed tool frame at its end: joint vectors, limits, forward kinematics, named poses.

use crate::{ArmError, Result};
use k::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

/// The WidowX 200 URDF (kinematics only), as shipped in `arm/urdf/wx200.urdf`.
pub const WX200_URDF: &str = include_str!("../urdf/wx200.urdf");

/// Names of the five arm joints, in the order of [`Joints`].
pub const JOINT_NAMES: [&str; 5] = ["waist", "shoulder", "elbow", "wrist_angle", "wrist_rotate"];

/// A vector of the five arm joint angles (rad), in [`JOINT_NAMES`] order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Joints(pub [f64; 5]);

impl Joints {
    /// All zeros: the home pose.
    pub const HOME: Joints = Joints([0.0; 5]);
    /// The Interbotix sleep pose (`sleep_positions` of wx200.yaml).
    pub const SLEEP: Joints = Joints([0.0, -1.88, 1.5, 0.8, 0.0]);

    /// The largest absolute per-joint difference (rad).
    pub fn max_abs_diff(&self, other: &Joints) -> f64 {
        self.0
            .iter()
            .zip(other.0.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }

    /// `self + s (other - self)`, joint by joint.
    pub fn lerp(&self, other: &Joints, s: f64) -> Joints {
        let mut out = self.0;
        for (o, (a, b)) in out.iter_mut().zip(self.0.iter().zip(other.0.iter())) {
            *o = a + s * (b - a);
        }
        Joints(out)
    }

    /// Sum of the three pitch joints (shoulder + elbow + wrist_angle): the gripper's pitch
    /// below horizontal (rad). Zero means the dish is level.
    pub fn pitch_rad(&self) -> f64 {
        self.0[1] + self.0[2] + self.0[3]
    }
}

/// A named pose of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NamedPose {
    /// All joints zero: arm stretched forward, gripper level.
    Home,
    /// Folded onto its base; the only pose where torque may be switched off.
    Sleep,
}

impl NamedPose {
    /// The pose's joints.
    pub fn joints(self) -> Joints {
        match self {
            NamedPose::Home => Joints::HOME,
            NamedPose::Sleep => Joints::SLEEP,
        }
    }

    /// Parses `home` or `sleep`.
    pub fn parse(name: &str) -> Option<NamedPose> {
        match name {
            "home" => Some(NamedPose::Home),
            "sleep" => Some(NamedPose::Sleep),
            _ => None,
        }
    }
}

/// A joint's limits from the URDF.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointLimit {
    /// Lower position limit (rad).
    pub lower_rad: f64,
    /// Upper position limit (rad).
    pub upper_rad: f64,
    /// Velocity limit (rad/s).
    pub velocity_rad_s: f64,
}

impl JointLimit {
    /// Whether `q` lies within the position limits.
    pub fn contains(&self, q: f64) -> bool {
        q >= self.lower_rad && q <= self.upper_rad
    }
}

/// Forward kinematics of one pose, in the arm base frame (`base_link`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fk {
    /// `ee_gripper_link` in the base frame.
    pub base_from_ee: Isometry3<f64>,
    /// The dish centre (ee_gripper_link composed with the tool offset) in the base frame.
    pub base_from_dish: Isometry3<f64>,
    /// Points along the arm's links, shoulder to gripper, for clearance checks (base frame).
    pub link_points: [Point3<f64>; 4],
}

/// Planar geometry of the arm read off the chain at the zero pose; it seeds the numeric IK.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PlanarGeometry {
    /// Shoulder axis height above base_link (m).
    pub shoulder_z: f64,
    /// Shoulder -> elbow vector at zero, (x, z) (m).
    pub upper: (f64, f64),
    /// Elbow -> wrist_angle axis at zero, (x, z) (m).
    pub fore: (f64, f64),
    /// Wrist_angle axis -> dish centre in the gripper frame, (x, y, z) (m).
    pub wrist_to_dish: (f64, f64, f64),
}

/// The WidowX 200 with a dish mount: URDF chain, limits and kinematics.
///
/// Methods take `&mut self` because a `k` chain keeps its joint state inside: one model is one
/// arm's working copy, not to be shared between threads.
pub struct ArmModel {
    // The full tree keeps every node alive (and gives every link's frame); `chain` is the
    // serial part from base to the dish.
    tree: k::Chain<f64>,
    pub(crate) chain: k::SerialChain<f64>,
    link_nodes: [k::Node<f64>; 4],
    ee_node: k::Node<f64>,
    limits: [JointLimit; 5],
    tool_offset_m: Vector3<f64>,
    pub(crate) geometry: PlanarGeometry,
}

impl std::fmt::Debug for ArmModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArmModel")
            .field("limits", &self.limits)
            .field("tool_offset_m", &self.tool_offset_m)
            .finish_non_exhaustive()
    }
}

fn node<'a>(tree: &'a k::Chain<f64>, name: &str) -> Result<&'a k::Node<f64>> {
    tree.find(name)
        .ok_or_else(|| ArmError::urdf(format!("joint `{name}` is missing")))
}

impl ArmModel {
    /// The WidowX 200 of [`WX200_URDF`] with the dish centre at `tool_offset_m` in
    /// `ee_gripper_link`.
    pub fn wx200(tool_offset_m: [f64; 3]) -> Result<Self> {
        Self::from_urdf(WX200_URDF, tool_offset_m)
    }

    /// An arm from URDF text; it must have the five [`JOINT_NAMES`] and `ee_gripper`.
    pub fn from_urdf(urdf: &str, tool_offset_m: [f64; 3]) -> Result<Self> {
        if tool_offset_m.iter().any(|v| !v.is_finite()) {
            return Err(ArmError::InvalidValue {
                field: "tool_offset_m".into(),
                reason: format!("must be finite, got {tool_offset_m:?}"),
            });
        }
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| ArmError::Urdf {
            reason: e.to_string(),
            parse_error: Some(e),
        })?;
        let mut limits = [JointLimit {
            lower_rad: 0.0,
            upper_rad: 0.0,
            velocity_rad_s: 0.0,
        }; 5];
        for (limit, name) in limits.iter_mut().zip(JOINT_NAMES) {
            let joint = robot
                .joints
                .iter()
                .find(|j| j.name == name)
                .ok_or_else(|| ArmError::urdf(format!("joint `{name}` is missing")))?;
            let l = &joint.limit;
            if !(l.lower < l.upper && l.velocity > 0.0) {
                return Err(ArmError::urdf(format!(
                    "joint `{name}` needs lower < upper and velocity > 0"
                )));
            }
            *limit = JointLimit {
                lower_rad: l.lower,
                upper_rad: l.upper,
                velocity_rad_s: l.velocity,
            };
        }
        let tree = k::Chain::<f64>::from(&robot);
        let ee_node = node(&tree, "ee_gripper")?.clone();
        let tool_offset = Vector3::from(tool_offset_m);
        let dish: k::Node<f64> = k::NodeBuilder::new()
            .name("dish")
            .translation(Translation3::from(tool_offset))
            .into_node();
        dish.set_parent(&ee_node);
        let chain = k::SerialChain::from_end(&dish);
        if chain.dof() != 5 {
            return Err(ArmError::urdf(format!(
                "the chain to ee_gripper_link has {} movable joints, expected 5",
                chain.dof()
            )));
        }
        let link_nodes = [
            node(&tree, "shoulder")?.clone(),
            node(&tree, "elbow")?.clone(),
            node(&tree, "wrist_angle")?.clone(),
            ee_node.clone(),
        ];
        let mut model = Self {
            tree,
            chain,
            link_nodes,
            ee_node,
            limits,
            tool_offset_m: tool_offset,
            geometry: PlanarGeometry {
                shoulder_z: 0.0,
                upper: (0.0, 0.0),
                fore: (0.0, 0.0),
                wrist_to_dish: (0.0, 0.0, 0.0),
            },
        };
        let zero = model.fk(&Joints::HOME)?;
        let [s, e, w, _] = zero.link_points;
        let d = zero.base_from_dish.translation.vector;
        model.geometry = PlanarGeometry {
            shoulder_z: s.z,
            upper: (e.x - s.x, e.z - s.z),
            fore: (w.x - e.x, w.z - e.z),
            wrist_to_dish: (d.x - w.x, d.y - w.y, d.z - w.z),
        };
        Ok(model)
    }

    /// The joint limits, in [`JOINT_NAMES`] order.
    pub fn limits(&self) -> &[JointLimit; 5] {
        &self.limits
    }

    /// The tool offset (dish centre in `ee_gripper_link`, m).
    pub fn tool_offset_m(&self) -> [f64; 3] {
        [
            self.tool_offset_m.x,
            self.tool_offset_m.y,
            self.tool_offset_m.z,
        ]
    }

    /// The first joint outside its limits, as an error; `Ok` if all are within.
    pub fn check_limits(&self, q: &Joints) -> Result<()> {
        for ((name, limit), &v) in JOINT_NAMES.iter().zip(&self.limits).zip(&q.0) {
            if !v.is_finite() {
                return Err(ArmError::InvalidValue {
                    field: (*name).into(),
                    reason: format!("joint angle must be finite, got {v}"),
                });
            }
            if !limit.contains(v) {
                return Err(ArmError::JointLimit {
                    joint: name,
                    value_rad: v,
                    lower_rad: limit.lower_rad,
                    upper_rad: limit.upper_rad,
                });
            }
        }
        Ok(())
    }

    /// Forward kinematics of `q`, which must be within the joint limits.
    pub fn fk(&mut self, q: &Joints) -> Result<Fk> {
        self.check_limits(q)?;
        self.chain.set_joint_positions_unchecked(&q.0);
        Ok(self.read_fk())
    }

    /// Every URDF link's pose in the base frame at `q`, the root link first: what
    /// `robot_state_publisher` would put on `/tf` (the live view draws the arm with it).
    pub fn link_frames(&mut self, q: &Joints) -> Result<Vec<(String, Isometry3<f64>)>> {
        self.check_limits(q)?;
        self.chain.set_joint_positions_unchecked(&q.0);
        self.tree.update_transforms();
        Ok(self
            .tree
            .iter()
            .filter_map(|n| {
                let name = n.link().as_ref()?.name.clone();
                Some((name, n.world_transform()?))
            })
            .collect())
    }

    /// FK of the chain's current joint state (after `set_joint_positions*`).
    pub(crate) fn read_fk(&self) -> Fk {
        self.chain.update_transforms();
        let origin = |n: &k::Node<f64>| {
            n.world_transform()
                .map_or(Point3::origin(), |t| Point3::from(t.translation.vector))
        };
        Fk {
            base_from_ee: self
                .ee_node
                .world_transform()
                .unwrap_or_else(Isometry3::identity),
            base_from_dish: self.chain.end_transform(),
            link_points: [
                origin(&self.link_nodes[0]),
                origin(&self.link_nodes[1]),
                origin(&self.link_nodes[2]),
                origin(&self.link_nodes[3]),
            ],
        }
    }
}

/// Pitch (rotation about the local y axis, positive nose-down) and roll of a pose, from its
/// rotation: the two angles a level dish keeps at zero (rad).
pub fn pitch_roll_rad(rotation: &UnitQuaternion<f64>) -> (f64, f64) {
    // Tool x axis and y axis in the base frame: pitch is the x axis' dip below horizontal, roll
    // the y axis' rise above it.
    let x = rotation * Vector3::x();
    let y = rotation * Vector3::y();
    let pitch = (-x.z).atan2((x.x * x.x + x.y * x.y).sqrt());
    let roll = y.z.atan2((y.x * y.x + y.y * y.y).sqrt());
    (pitch, roll)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> ArmModel {
        ArmModel::wx200([0.0, 0.0, 0.0]).unwrap()
    }

    #[test]
    fn home_matches_the_facts_file() {
        let fk = model().fk(&Joints::HOME).unwrap();
        let p = fk.base_from_ee.translation.vector;
        assert!(
            (p - Vector3::new(0.408575, 0.0, 0.31065)).norm() < 1e-9,
            "{p}"
        );
        let (pitch, roll) = pitch_roll_rad(&fk.base_from_ee.rotation);
        assert!(pitch.abs() < 1e-12 && roll.abs() < 1e-12);
    }

    #[test]
    fn sleep_within_2mm_of_the_facts_file() {
        let fk = model().fk(&Joints::SLEEP).unwrap();
        let p = fk.base_from_ee.translation.vector;
        // Facts file: ~(0.125, 0, 0.107), pitch ~0.42 rad down. Hand-computed from the URDF
        // offsets: wrist at (-0.0201, 0.1719); ee = wrist + 0.158575 (cos 0.42, -sin 0.42).
        assert!((p - Vector3::new(0.125, 0.0, 0.107)).norm() < 0.002, "{p}");
        let (pitch, _) = pitch_roll_rad(&fk.base_from_ee.rotation);
        assert!((pitch - 0.42).abs() < 1e-9);
    }

    #[test]
    fn link_frames_name_every_urdf_link_and_agree_with_fk() {
        let mut m = model();
        let frames = m.link_frames(&Joints::HOME).unwrap();
        assert_eq!(frames.len(), 13, "the URDF's 13 links");
        assert_eq!(frames[0].0, "wx200/base_link");
        assert!(
            frames[0].1.translation.vector.norm() < 1e-12,
            "the root is the base"
        );
        let ee = frames
            .iter()
            .find(|(n, _)| n == "wx200/ee_gripper_link")
            .unwrap()
            .1;
        let fk = m.fk(&Joints::HOME).unwrap().base_from_ee;
        assert!((ee.translation.vector - fk.translation.vector).norm() < 1e-12);
        // The waist turns the forearm about the base's z axis: same distance, another place.
        let turned = m.link_frames(&Joints([1.0, 0.0, 0.0, 0.0, 0.0])).unwrap();
        let upper = |f: &[(String, Isometry3<f64>)]| {
            f.iter()
                .find(|(n, _)| n == "wx200/forearm_link")
                .unwrap()
                .1
                .translation
                .vector
        };
        let (a, b) = (upper(&frames), upper(&turned));
        assert!(
            (a.norm() - b.norm()).abs() < 1e-12 && (a - b).norm() > 1e-6,
            "{a} {b}"
        );
        assert!(m.link_frames(&Joints([0.0, 2.5, 0.0, 0.0, 0.0])).is_err());
    }

    #[test]
    fn tool_offset_moves_the_dish_along_the_gripper() {
        let mut m = ArmModel::wx200([0.05, 0.0, -0.01]).unwrap();
        let fk = m.fk(&Joints::HOME).unwrap();
        let d = fk.base_from_dish.translation.vector;
        assert!(
            (d - Vector3::new(0.458575, 0.0, 0.30065)).norm() < 1e-9,
            "{d}"
        );
        let g = m.geometry;
        assert!((g.shoulder_z - 0.11065).abs() < 1e-12);
        assert!((g.upper.0 - 0.05).abs() < 1e-12 && (g.upper.1 - 0.2).abs() < 1e-12);
        assert!((g.wrist_to_dish.0 - 0.208575).abs() < 1e-12);
    }

    #[test]
    fn out_of_limit_joint_is_named() {
        let err = model().fk(&Joints([0.0, 2.5, 0.0, 0.0, 0.0])).unwrap_err();
        assert!(err.to_string().contains("shoulder"), "{err}");
        let err = model()
            .fk(&Joints([f64::NAN, 0.0, 0.0, 0.0, 0.0]))
            .unwrap_err();
        assert!(err.to_string().contains("waist"), "{err}");
    }

    #[test]
    fn bad_urdf_is_an_error() {
        assert!(ArmModel::from_urdf("<robot name='x'></robot>", [0.0; 3]).is_err());
        assert!(ArmModel::from_urdf("not xml", [0.0; 3]).is_err());
    }
}
