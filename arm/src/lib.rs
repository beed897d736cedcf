//! Where the dish can go: the WidowX 200 that carries the culture through the testbed.
//!
//! This crate knows the arm and the cell it works in, and nothing of sensors or labels. Its API
//! is the items re-exported here, plus three public modules for what fewer callers need:
//!
//! - The arm ([`model`]): the WidowX 200 URDF shipped in `urdf/wx200.urdf`, loaded with
//!   `urdf-rs` into a `k` chain that ends at the dish mount (a fixed tool offset in
//!   `ee_gripper_link`); forward kinematics, joint limits, named poses ([`ArmModel`],
//!   [`Joints`], [`NamedPose`]).
//! - Inverse kinematics for a level dish (5 DOF: position, and pitch and roll held at zero; the
//!   yaw follows from the position), from several seeds, with a reason when a target cannot be
//!   reached ([`ArmModel::ik`], [`Unreachable`]).
//! - Move timing like the servos' time-based trapezoid profile, and the interpolated joint path
//!   ([`Move`], [`MotionLimits`]).
//! - The rig file (`rig.toml`; [`rig`]): testbed, arm base, tool offset, arrays ([`Rig`]).
//! - Clearance: the dish and the arm's links against the floor, walls, ceiling, every array's
//!   keep-out box and the arm's own base, sampled along whole paths ([`Workcell`],
//!   [`Collision`]).
//! - Plans: waypoint generators (`list`, `grid`, `stratified`), ordering and routing
//!   ([`Planner`], [`Plan`], [`Waypoint`]); the stratified draw's balancer, whose pool and
//!   tallies many draws can share ([`Pool`], [`Tally`]).
//! - The servo bus ([`servo`]): Protocol 2.0 packets, the X-series control table, a byte-level
//!   emulated WidowX bus, and the driver ([`servo::WidowX`]) over a byte-level transport (the
//!   serial line, or the emulator in process).
//!
//! Everything fails with one error type, [`ArmError`] ([`Result`]).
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

mod balance;
mod clearance;
mod error;
mod ik;
pub mod model;
mod motion;
mod plan;
pub mod rig;
pub mod servo;

pub use balance::{Candidate, Pool, Tally};
pub use clearance::{Collision, Obstacle, PATH_STEP_RAD, Part, Workcell};
pub use error::{ArmError, PlanFailure, ReplyProblem, Result, RouteTarget, TransportError};
pub use ik::{IK_LEVEL_TOLERANCE_RAD, IK_POSITION_TOLERANCE_M, Unreachable};
pub use k::nalgebra;
pub use model::{
    ArmModel, Fk, JOINT_NAMES, JointLimit, Joints, NamedPose, WX200_URDF, pitch_roll_rad,
};
pub use motion::{MotionLimits, Move};
pub use plan::{
    GridOutcome, MAX_GRID_HEIGHTS, MAX_GRID_POINTS, MAX_POOL, MAX_STRATIFIED, Plan, Planner,
    StratifiedOutcome, Waypoint,
};
pub use rig::{MotionSettings, Rig};
