//! Where the dish can go: the WidowX 200 that carries the culture through the testbed.
//!
//! This crate knows the arm and the cell it works in, and nothing of sensors or labels:
//!
//! - [`model`]: the WidowX 200 URDF shipped in `urdf/wx200.urdf`, loaded with `urdf-rs` into a
//!   `k` chain that ends at the dish mount (a fixed tool offset in `ee_gripper_link`); forward
//!   kinematics, joint limits, named poses ([`ArmModel`], [`Joints`]).
//! - [`ik`]: inverse kinematics for a level dish (5 DOF: position, and pitch and roll held at
//!   zero; the yaw follows from the position), from several seeds, with a reason when a target
//!   cannot be reached ([`Unreachable`]).
//! - [`motion`]: move timing like the servos' time-based trapezoid profile, and the interpolated
//!   joint path ([`Move`]).
//! - [`rig`]: the rig file (`rig.toml`): testbed, arm base, tool offset, arrays ([`Rig`]).
//! - [`clearance`]: the dish and the arm's links against the floor, walls, ceiling, every array's
//!   keep-out box and the arm's own base, sampled along whole paths ([`Workcell`]).
//! - [`plan`]: waypoint generators (`list`, `grid`, `stratified`), ordering and routing
//!   ([`Planner`], [`Plan`]).
//!
//! - [`servo`]: the servo bus: Protocol 2.0 packets, the X-series control table, a byte-level
//!   emulated WidowX bus, and the real driver over `dynamixel2` ([`servo::WidowX`]).
//!
//! It does not compute labels (that is `scensory-labeling`'s; the stratified generator takes the
//! coverage cells as a function).
//!
//! ```
//! use scensory_arm::{ArmModel, Joints};
//! let mut arm = ArmModel::wx200([0.0, 0.0, 0.0]).unwrap();
//! let home = arm.fk(&Joints::HOME).unwrap();
//! assert!((home.base_from_ee.translation.vector.x - 0.408575).abs() < 1e-9);
//! ```

pub mod clearance;
pub mod ik;
pub mod model;
pub mod motion;
pub mod plan;
pub mod rig;
pub mod servo;

pub use clearance::{Collision, Workcell};
pub use ik::Unreachable;
pub use k::nalgebra;
pub use model::{ArmModel, Fk, JOINT_NAMES, Joints, NamedPose};
pub use motion::{MotionLimits, Move};
pub use plan::{Plan, Planner, Waypoint};
pub use rig::Rig;

use std::path::Path;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ArmError {
    /// The URDF could not be read or lacks what the arm needs.
    #[error("URDF: {0}")]
    Urdf(String),
    /// A joint angle outside its limits.
    #[error(
        "joint `{joint}` = {value_rad:.4} rad is outside its limits [{lower_rad:.4}, {upper_rad:.4}]"
    )]
    JointLimit {
        /// The joint.
        joint: &'static str,
        /// The angle given (rad).
        value_rad: f64,
        /// Lower limit (rad).
        lower_rad: f64,
        /// Upper limit (rad).
        upper_rad: f64,
    },
    /// A value that is out of its domain; `field` is its path in the config or API.
    #[error("{field}: {reason}")]
    InvalidValue {
        /// The field path, e.g. `arrays[2].position_m`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A config file that does not parse (the message carries line and column).
    #[error("{}{message}", file.as_deref().map(|f| format!("{f}: ")).unwrap_or_default())]
    Parse {
        /// The file, when known.
        file: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// A config value that is invalid, in a named file.
    // The inner error is part of the message, not a `source`: `{:#}` chains would say it twice.
    #[error("{file}: {error}")]
    InFile {
        /// The file.
        file: String,
        /// The error.
        error: Box<ArmError>,
    },
    /// A file could not be read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        error: std::io::Error,
    },
    /// A plan could not be made.
    #[error("plan: {0}")]
    Plan(String),
}

impl ArmError {
    /// This error, said to come from `path`.
    pub fn in_file(self, path: &Path) -> ArmError {
        let file = path.display().to_string();
        match self {
            ArmError::Parse { message, .. } => ArmError::Parse {
                file: Some(file),
                message,
            },
            e @ (ArmError::Io { .. } | ArmError::InFile { .. }) => e,
            e => ArmError::InFile {
                file,
                error: Box::new(e),
            },
        }
    }
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, ArmError>;
