//! The real [`Arm`]: a WidowX 200 on its Dynamixel bus ([`scensory_arm::servo::WidowX`]), as
//! the run engine sees it. This adapter only translates: units and the bring-up live in the arm
//! crate's driver, and the engine decides when to move.
//!
//! The bus has no "move finished" bit in the state read, so a move counts as running until its
//! profile time has passed on the injected clock and every joint has come to rest.

use crate::clock::Clock;
use crate::{Arm, ArmState, RigError};
use scensory_arm::ArmError;
use scensory_arm::Joints;
use scensory_arm::servo::{BusSettings, WidowX};
use scensory_labeling::Timestamp;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Joint speed (rad/s) below which a joint is at rest: a few ticks per read at 0.229 rpm.
const REST_RAD_S: f64 = 0.05;

/// A brought-up WidowX behind the engine's [`Arm`] trait.
pub struct ServoArm {
    arm: WidowX,
    /// The bus's device, for error messages.
    port: PathBuf,
    clock: Arc<dyn Clock>,
    /// When the last move's profile ends.
    move_end: Option<Timestamp>,
}

impl ServoArm {
    /// Opens the bus at `port` and brings the arm up (torque on where it stands).
    pub fn open(
        port: &Path,
        settings: BusSettings,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, RigError> {
        let arm = WidowX::open(port, settings).map_err(|e| rig_error(e, port))?;
        Ok(Self::new(arm, port, clock))
    }

    /// Wraps an arm already brought up on `port`.
    pub fn new(arm: WidowX, port: &Path, clock: Arc<dyn Clock>) -> Self {
        Self {
            arm,
            port: port.to_path_buf(),
            clock,
            move_end: None,
        }
    }

    /// The driver, for what the engine does not need (rebooting a servo, hardware errors).
    pub fn driver(&mut self) -> &mut WidowX {
        &mut self.arm
    }
}

impl std::fmt::Debug for ServoArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServoArm")
            .field("port", &self.port)
            .field("move_end", &self.move_end)
            .finish_non_exhaustive()
    }
}

/// A servo bus error as a rig error naming the bus's port (the driver's error names the motor).
fn rig_error(error: ArmError, port: &Path) -> RigError {
    RigError::Servo {
        port: port.to_path_buf(),
        error: Box::new(error),
    }
}

impl Arm for ServoArm {
    fn move_to(&mut self, target: Joints, duration_s: f64, accel_s: f64) -> Result<(), RigError> {
        self.arm
            .move_to(&target, duration_s, accel_s)
            .map_err(|e| rig_error(e, &self.port))?;
        let ns = (duration_s.max(0.0) * 1e9) as u64;
        self.move_end = Some(self.clock.now().plus_ns(ns));
        Ok(())
    }

    fn state(&mut self) -> Result<ArmState, RigError> {
        let s = self.arm.state().map_err(|e| rig_error(e, &self.port))?;
        let stamp = self.clock.now();
        let profiled = self.move_end.is_some_and(|end| stamp < end);
        let turning = s.velocity_rad_s.iter().any(|v| v.abs() > REST_RAD_S);
        Ok(ArmState {
            stamp,
            positions: s.joints,
            velocities: s.velocity_rad_s,
            moving: profiled || turning,
            torque: self.arm.torque_on(),
        })
    }

    fn set_torque(&mut self, on: bool) -> Result<(), RigError> {
        self.arm
            .set_torque(on)
            .map_err(|e| rig_error(e, &self.port))
    }
}
