//! The mobile robot's seam: what a source-seeking controller asks of a base carrying a sensor
//! array on an arm. The mobile twin (`scensory-sim`'s room) implements it, and a bridge to a
//! real robot would; the array itself is an [`crate::ArrayLink`] as on the testbed.
//!
//! Contract: calls never block; a motion is started and then watched through
//! [`Robot::busy`] and [`Robot::pose`], waiting is the caller's business through its clock. A
//! new motion replaces the one in progress. Poses are the base's odometry in the map frame
//! (they drift, as odometry does); headings are counterclockwise from the map's x axis (rad).
//!
//! A ROS 2 bridge maps it onto the standard interfaces (not built here):
//! - [`Robot::pose`]: the `map -> base_link` transform from tf2 (AMCL or odometry), or
//!   `nav_msgs/Odometry` on `/odom`;
//! - [`Robot::go_to`]: a Nav2 `NavigateToPose` action goal (the controller plans its own
//!   collision-aware path and sends its waypoints one by one, or hands Nav2 the final goal);
//! - [`Robot::rotate_to`]: Nav2's `Spin` behaviour by the heading difference;
//! - [`Robot::extend_array`]: the arm's `control_msgs/FollowJointTrajectory` action (on a
//!   Stretch, the lift and telescoping arm joints to a stored pose);
//! - [`Robot::stop`]: cancel every goal and publish a zero `geometry_msgs/Twist` on `/cmd_vel`;
//! - [`Robot::busy`]: whether a goal is active (the actions' status).

use crate::RigError;
use scensory_labeling::Timestamp;

/// The base's planar pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasePose {
    /// When it was read.
    pub stamp: Timestamp,
    /// x in the map frame (m).
    pub x: f64,
    /// y in the map frame (m).
    pub y: f64,
    /// Heading (rad, counterclockwise from the map's x axis).
    pub heading: f64,
}

/// A mobile base with an arm-mounted sensor array. See the module docs for the contract.
pub trait Robot {
    /// The base's pose now (odometry).
    fn pose(&mut self) -> Result<BasePose, RigError>;

    /// Drives to `(x, y)` in the map frame: turns toward it, then drives straight, within the
    /// base's speed and turn limits. Refused (`Unsafe`) while the array is extended.
    fn go_to(&mut self, x: f64, y: f64) -> Result<(), RigError>;

    /// Turns in place to `heading` (rad), the shorter way.
    fn rotate_to(&mut self, heading: f64) -> Result<(), RigError>;

    /// Extends the array ahead of the base (`true`) or retracts it.
    fn extend_array(&mut self, extended: bool) -> Result<(), RigError>;

    /// Stops every motion now.
    fn stop(&mut self) -> Result<(), RigError>;

    /// Whether a motion started by the calls above is still in progress.
    fn busy(&mut self) -> Result<bool, RigError>;
}
