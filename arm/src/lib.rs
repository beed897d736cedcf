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
//!   emulated WidowX bus, and the driver ([`servo::WidowX`]) over a byte-level transport (the
//!   serial line, or the emulator in process).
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
mod error;
pub mod ik;
pub mod model;
pub mod motion;
pub mod plan;
pub mod rig;
pub mod servo;

pub use clearance::{Collision, Workcell};
pub use error::{ArmError, PlanFailure, ReplyProblem, Result, RouteTarget, TransportError};
pub use ik::Unreachable;
pub use k::nalgebra;
pub use model::{ArmModel, Fk, JOINT_NAMES, Joints, NamedPose};
pub use motion::{MotionLimits, Move};
pub use plan::{Plan, Planner, Waypoint};
pub use rig::Rig;
