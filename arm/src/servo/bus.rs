//! The real WidowX 200 driver over the `dynamixel2` crate (Protocol 2.0, 1 Mbps).
//!
//! [`WidowX`] owns a `dynamixel2::Bus` and brings the arm up the way the Interbotix driver does
//! (`ref/widowx200-dynamixel.md`, "Startup sequence"): ping IDs 1-7 and check their models,
//! torque off, write the EEPROM settings (return delay 0, drive modes with the reversed shadow
//! and its Secondary ID, position limits from the URDF), calibrate the shadow's homing offset,
//! set operating modes and time-based profiles (after the mode, which resets them), torque on.
//! A [`WidowX`] only exists brought up: the constructors do it.
//!
//! Traps of `dynamixel2` 0.9.1 that this module works around (each one checked on a PTY; the
//! tests in `arm/tests/servo_bus.rs` pin them down):
//! - `sync_read*` (non-callback) silently drops motors that do not answer, and once one motor is
//!   silent the following replies fail the per-slot ID check and are dropped too.
//! - Its byte unstuffing (and stuffing) misses `FF FF FD` when a third `FF` comes before it: a
//!   reply holding `FF FF FF FD` (a small negative Present Velocity followed by a Present
//!   Position whose low byte is `FD`, e.g. 2045) comes back one byte long, stuffing byte included,
//!   and is refused. A single 1-, 2- or 4-byte register cannot hold that pattern; the 10-byte
//!   state read can.
//! - Its reader computes `LEN - 2` unchecked: a status reply whose length field is 0 or 1 (line
//!   noise that spares the header) panics with "attempt to subtract with overflow" (bus.rs:251)
//!   wherever overflow checks are on, our test and dev builds included.
//! - A status error (`ReadError::MotorError`) and a CRC error carry no motor ID.
//! - The alert bit is not an error there.
//! - `sync_write` asserts (panics) when an entry's length differs from the count.
//!
//! So `dynamixel2` frames, stuffs, checksums and sends every instruction (sync writes included;
//! every entry is built with the count it is sent with, and no value this driver sends holds
//! `FF FF FF FD`), but this module reads every status reply itself, from a clone of the port,
//! with this crate's [`super::protocol`] decoder (correct unstuffing, no panics, the ID of every
//! reply). Sync-read replies are matched to the motors asked in bus order and every motor that
//! is missing or answers badly is named; the alert bit of every reply is checked and Hardware
//! Error Status read.
//!
//! What it is not: motion planning (see [`crate::motion`] for timing a move) or a simulator
//! (see [`super::emulator`], which this driver is tested against).

use super::control::{
    self, HardwareErrors, ServoTicks, addr, amps_from_current, drive_mode, operating_mode,
    position_limit_ticks, rad_s_from_velocity,
};
use super::protocol::{
    BROADCAST_ID, PacketError, StatusPacket, instruction, status_error, take_frame,
};
use super::{ServoSpec, WX200_SERVOS, joint_name, servo_spec};
use crate::model::{ArmModel, JointLimit, Joints};
use crate::{ArmError, ReplyProblem, Result};
use dynamixel2::Bus;
use dynamixel2::instructions::SyncWriteData;
use serial2::SerialPort;
use std::path::Path;
use std::time::{Duration, Instant};

/// How the bus is run; the defaults are Interbotix's (modes.yaml, wx200.yaml).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusSettings {
    /// Profile Velocity written at bring-up: the default move time (ms).
    pub profile_velocity_ms: u32,
    /// Profile Acceleration written at bring-up: the default acceleration time (ms).
    pub profile_acceleration_ms: u32,
    /// Ping attempts per motor at bring-up.
    pub ping_attempts: u32,
    /// How far (rad, any joint) from the sleep pose torque off is still allowed.
    pub sleep_tolerance_rad: f64,
    /// How long a reply may take ([`REPLY_TIMEOUT`]; an emulator on a busy machine needs more).
    pub reply_timeout: Duration,
}

impl Default for BusSettings {
    fn default() -> Self {
        Self {
            profile_velocity_ms: 2000,
            profile_acceleration_ms: 300,
            ping_attempts: 3,
            sleep_tolerance_rad: 0.05,
            reply_timeout: REPLY_TIMEOUT,
        }
    }
}

/// One servo's present state, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoReading {
    /// Motor ID.
    pub id: u8,
    /// Joint name.
    pub joint: &'static str,
    /// Present Position as read.
    pub ticks: ServoTicks,
    /// Present Position (rad).
    pub position_rad: f64,
    /// Present Velocity (rad/s).
    pub velocity_rad_s: f64,
    /// Present Current (A); a relative load on the XL430 (see [`amps_from_current`]).
    pub current_a: f64,
}

/// The arm's state as the servo bus reports it, from one sync read. (Named for the bus: the
/// collector's `ArmState` is the engine's view, stamped and with a `moving` flag.)
#[derive(Debug, Clone, PartialEq)]
pub struct BusState {
    /// The five joint angles (rad).
    pub joints: Joints,
    /// Joint velocities (rad/s), in [`crate::JOINT_NAMES`] order.
    pub velocity_rad_s: [f64; 5],
    /// Joint currents (A), in [`crate::JOINT_NAMES`] order.
    pub current_a: [f64; 5],
    /// Every servo read (the five joints and the shoulder shadow), in ID order.
    pub servos: Vec<ServoReading>,
}

/// The arm servos a move writes: the five joints (the shadow follows ID 2 by Secondary ID).
fn joint_servos() -> impl Iterator<Item = &'static ServoSpec> {
    WX200_SERVOS.iter().filter(|s| s.joint.is_some())
}

/// The servos [`WidowX::state`] reads: the joints and the shadow (not the gripper).
fn state_ids() -> Vec<u8> {
    WX200_SERVOS
        .iter()
        .filter(|s| s.joint.is_some() || s.follows.is_some())
        .map(|s| s.id)
        .collect()
}

/// Present Current (2) + Present Velocity (4) + Present Position (4), from address 126.
const STATE_LEN: u16 = 10;
/// Velocity Limit written to every servo (131 × 0.229 rpm ≈ π rad/s).
const VELOCITY_LIMIT: u32 = 131;

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
    )
}

/// One slot of a sync read: a decoded reply, or one that did not decode.
#[derive(Debug)]
enum Slot {
    Reply(StatusPacket),
    Failed(PacketError),
}

/// How long a reply may take after the instruction or the previous reply, by default:
/// dynamixel2's 34 ms margin (two USB latency timers and some) plus a reply's transfer time at
/// 1 Mbps, rounded up.
pub const REPLY_TIMEOUT: Duration = Duration::from_millis(35);

/// `dynamixel2`'s bus with its read and write buffers.
type DxlBus = Bus<Vec<u8>, Vec<u8>>;

/// One servo as a ping found it ([`WidowX::identify`]).
#[derive(Debug)]
pub struct Identity {
    /// Motor ID.
    pub id: u8,
    /// Joint (or servo) name.
    pub joint: &'static str,
    /// The model the WidowX 200 puts at this ID.
    pub expected: control::Model,
    /// The model number it answered with, or why it did not (a wrong model is an error too).
    pub found: Result<u16>,
}

/// The WidowX 200 on its servo bus, brought up and ready to move.
#[derive(Debug)]
pub struct WidowX {
    bus: DxlBus,
    /// A clone of the bus's port: every status reply is read from it (see the module docs).
    raw: SerialPort,
    limits: [JointLimit; 5],
    /// Register position limits per joint (ticks), from the URDF.
    tick_limits: [(u32, u32); 5],
    settings: BusSettings,
    torque_on: bool,
}

impl WidowX {
    /// The bus speed of the WidowX 200.
    pub const BAUD_RATE: u32 = 1_000_000;

    /// Opens the port at `path` at 1 Mbps and brings the arm up.
    pub fn open(path: impl AsRef<Path>, settings: BusSettings) -> Result<WidowX> {
        let path = path.as_ref();
        let port = SerialPort::open(path, Self::BAUD_RATE).map_err(|error| ArmError::Port {
            port: path.display().to_string(),
            error,
        })?;
        Self::from_port(port, settings)
    }

    /// Brings the arm up on an opened port (set to 1 Mbps first; a pseudo-terminal in tests).
    pub fn from_port(port: SerialPort, settings: BusSettings) -> Result<WidowX> {
        let (bus, raw) = Self::bus_of(port)?;
        Self::bring_up(bus, raw, settings)
    }

    /// The bus over `port` at 1 Mbps, and the clone every reply is read from.
    fn bus_of(mut port: SerialPort) -> Result<(DxlBus, SerialPort)> {
        let port_error = |error| ArmError::Port {
            port: "serial port".into(),
            error,
        };
        let mut config = port.get_configuration().map_err(port_error)?;
        config.set_baud_rate(Self::BAUD_RATE).map_err(port_error)?;
        port.set_configuration(&config).map_err(port_error)?;
        let raw = port.try_clone().map_err(port_error)?;
        let bus = Bus::new(port).map_err(|e| ArmError::Port {
            port: "serial port".into(),
            error: std::io::Error::other(e.to_string()),
        })?;
        Ok((bus, raw))
    }

    /// Pings every servo of the WidowX 200 on the port at `path` and checks its model, writing
    /// nothing: the first step of a technician's bring-up check. Only opening the port can fail;
    /// each servo's own problem is in its [`Identity::found`].
    pub fn identify(path: impl AsRef<Path>, settings: BusSettings) -> Result<Vec<Identity>> {
        let path = path.as_ref();
        let port = SerialPort::open(path, Self::BAUD_RATE).map_err(|error| ArmError::Port {
            port: path.display().to_string(),
            error,
        })?;
        Self::identify_on(port, settings)
    }

    /// [`WidowX::identify`] on an opened port (set to 1 Mbps first).
    pub fn identify_on(port: SerialPort, settings: BusSettings) -> Result<Vec<Identity>> {
        let (bus, raw) = Self::bus_of(port)?;
        let mut arm = Self::unconfigured(bus, raw, settings)?;
        Ok(WX200_SERVOS
            .iter()
            .map(|spec| Identity {
                id: spec.id,
                joint: spec.name,
                expected: spec.model,
                found: arm.ping_checked(spec).map(|()| spec.model.number()),
            })
            .collect())
    }

    /// Whether torque is on on every servo (as far as this driver switched it).
    pub fn torque_on(&self) -> bool {
        self.torque_on
    }

    /// Hands back the serial port.
    pub fn into_serial_port(self) -> SerialPort {
        self.bus.into_serial_port()
    }

    // --------------------------------------------------------------------------------------
    // Bring-up
    // --------------------------------------------------------------------------------------

    fn bring_up(bus: DxlBus, raw: SerialPort, settings: BusSettings) -> Result<WidowX> {
        let mut arm = Self::unconfigured(bus, raw, settings)?;
        for spec in &WX200_SERVOS {
            arm.ping_checked(spec)?;
        }
        for spec in &WX200_SERVOS {
            arm.write_u8(spec.id, addr::TORQUE_ENABLE, 0, "torque off for EEPROM")?;
        }
        for spec in &WX200_SERVOS {
            arm.write_eeprom(spec)?;
        }
        arm.calibrate_shadow()?;
        for spec in &WX200_SERVOS {
            arm.set_mode_and_profiles(spec)?;
        }
        arm.set_torque_all(true)?;
        Ok(arm)
    }

    /// The driver on a bus nothing has been written to yet.
    fn unconfigured(bus: DxlBus, raw: SerialPort, settings: BusSettings) -> Result<WidowX> {
        let model = ArmModel::wx200([0.0; 3])?;
        let limits = *model.limits();
        let mut tick_limits = [(0, 4095); 5];
        for (t, l) in tick_limits.iter_mut().zip(&limits) {
            *t = position_limit_ticks(l);
        }
        Ok(WidowX {
            bus,
            raw,
            limits,
            tick_limits,
            settings,
            torque_on: false,
        })
    }

    fn ping_checked(&mut self, spec: &ServoSpec) -> Result<()> {
        let mut last = None;
        for _ in 0..self.settings.ping_attempts.max(1) {
            match self.ping(spec.id, "ping at bring-up") {
                Ok(model) if model != spec.model.number() => {
                    return Err(ArmError::WrongModel {
                        id: spec.id,
                        joint: spec.name,
                        expected: spec.model,
                        expected_number: spec.model.number(),
                        found: model,
                    });
                }
                Ok(_) => return Ok(()),
                // A hardware error is not cured by asking again.
                Err(e @ ArmError::Hardware { .. }) => return Err(e),
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or(ArmError::NoResponse {
            id: spec.id,
            joint: spec.name,
            during: "ping at bring-up".into(),
        }))
    }

    /// Drive Mode as the Interbotix driver leaves it: reverse bit from the mounting, plus the
    /// time-based profile bit for the position-controlled arm servos (not the PWM gripper).
    fn drive_mode_of(spec: &ServoSpec) -> u8 {
        let reverse = if spec.reverse { drive_mode::REVERSE } else { 0 };
        let time = if Self::is_gripper(spec) {
            0
        } else {
            drive_mode::TIME_BASED
        };
        reverse | time
    }

    fn is_gripper(spec: &ServoSpec) -> bool {
        spec.joint.is_none() && spec.follows.is_none()
    }

    /// Register position limits of a servo: its joint's (the shadow takes its master's); the
    /// gripper turns freely.
    fn tick_limits_of(&self, spec: &ServoSpec) -> (u32, u32) {
        let joint = spec
            .joint
            .or_else(|| spec.follows.and_then(servo_spec).and_then(|m| m.joint));
        joint
            .and_then(|j| self.tick_limits.get(j))
            .copied()
            .unwrap_or((0, 4095))
    }

    fn write_eeprom(&mut self, spec: &ServoSpec) -> Result<()> {
        let id = spec.id;
        let during = "EEPROM settings";
        self.write_u8(id, addr::RETURN_DELAY_TIME, 0, during)?;
        self.write_u8(id, addr::DRIVE_MODE, Self::drive_mode_of(spec), during)?;
        let secondary = spec.follows.unwrap_or(control::SECONDARY_ID_OFF);
        self.write_u8(id, addr::SECONDARY_ID, secondary, during)?;
        self.write_u32(id, addr::VELOCITY_LIMIT, VELOCITY_LIMIT, during)?;
        let (min, max) = self.tick_limits_of(spec);
        self.write_u32(id, addr::MAX_POSITION_LIMIT, max, during)?;
        self.write_u32(id, addr::MIN_POSITION_LIMIT, min, during)
    }

    /// Sets the shadow's Homing Offset so that it reads what its master reads (Interbotix rule:
    /// master - shadow in normal mode, shadow - master in reverse mode, ros2-devel 6fda4d4).
    fn calibrate_shadow(&mut self) -> Result<()> {
        for shadow in WX200_SERVOS.iter().filter(|s| s.follows.is_some()) {
            let Some(master) = shadow.follows else {
                continue;
            };
            let during = "shadow calibration";
            let master_pos = self.read_u32(master, addr::PRESENT_POSITION, during)? as i32;
            self.write_u32(shadow.id, addr::HOMING_OFFSET, 0, during)?;
            let shadow_pos = self.read_u32(shadow.id, addr::PRESENT_POSITION, during)? as i32;
            let mode = self.read_u8(shadow.id, addr::DRIVE_MODE, during)?;
            let offset = if mode & drive_mode::REVERSE != 0 {
                shadow_pos - master_pos
            } else {
                master_pos - shadow_pos
            };
            self.write_u32(shadow.id, addr::HOMING_OFFSET, offset as u32, during)?;
        }
        Ok(())
    }

    fn set_mode_and_profiles(&mut self, spec: &ServoSpec) -> Result<()> {
        let id = spec.id;
        let during = "operating mode";
        let mode = if Self::is_gripper(spec) {
            operating_mode::PWM
        } else {
            operating_mode::POSITION
        };
        // A mode change resets the profiles, so they are written after it, every time.
        if self.read_u8(id, addr::OPERATING_MODE, during)? != mode {
            self.write_u8(id, addr::OPERATING_MODE, mode, during)?;
        }
        if mode == operating_mode::POSITION {
            self.write_profiles(id)?;
        }
        Ok(())
    }

    fn write_profiles(&mut self, id: u8) -> Result<()> {
        let during = "profiles";
        let (v, a) = (
            self.settings.profile_velocity_ms,
            self.settings.profile_acceleration_ms,
        );
        self.write_u32(id, addr::PROFILE_VELOCITY, v, during)?;
        self.write_u32(id, addr::PROFILE_ACCELERATION, a, during)
    }

    // --------------------------------------------------------------------------------------
    // Commands
    // --------------------------------------------------------------------------------------

    /// Moves the five joints to `joints` (rad) in `duration_s`, with `accel_s` of acceleration
    /// and of deceleration (time-based profile; whole ms, accel at most half the duration).
    /// Writes the profiles in one sync write, then the goals in one sync write; returns without
    /// waiting (poll [`WidowX::state`]).
    pub fn move_to(&mut self, joints: &Joints, duration_s: f64, accel_s: f64) -> Result<()> {
        if !self.torque_on {
            return Err(ArmError::TorqueOff);
        }
        let (duration_ms, accel_ms) = profile_ms(duration_s, accel_s)?;
        let goals = self.goal_ticks(joints)?;
        let mut profile = Vec::new();
        let mut goal = Vec::new();
        for (spec, &ticks) in joint_servos().zip(&goals) {
            // Profile Acceleration (108) and Profile Velocity (112) are adjacent: one write.
            let mut data = [0u8; 8];
            for (d, s) in data.iter_mut().zip(
                accel_ms
                    .to_le_bytes()
                    .into_iter()
                    .chain(duration_ms.to_le_bytes()),
            ) {
                *d = s;
            }
            profile.push(SyncWriteData {
                motor_id: spec.id,
                data,
            });
            goal.push(SyncWriteData {
                motor_id: spec.id,
                data: ticks.to_le_bytes(),
            });
        }
        self.bus
            .sync_write(addr::PROFILE_ACCELERATION, 8, &profile)
            .map_err(|e| ArmError::Write {
                during: "sync write of profiles".into(),
                error: Box::new(e),
            })?;
        self.bus
            .sync_write(addr::GOAL_POSITION, 4, &goal)
            .map_err(|e| ArmError::Write {
                during: "sync write of goal positions".into(),
                error: Box::new(e),
            })
    }

    /// Goal ticks of the joints, in [`joint_servos`] order, checked against the URDF limits and
    /// clamped into the register limits (flooring can put a limit half a tick inside the URDF's).
    fn goal_ticks(&self, joints: &Joints) -> Result<[u32; 5]> {
        let mut out = [0u32; 5];
        for (i, ((&q, limit), &(min, max))) in joints
            .0
            .iter()
            .zip(&self.limits)
            .zip(&self.tick_limits)
            .enumerate()
        {
            let name = crate::JOINT_NAMES.get(i).copied().unwrap_or("joint");
            if !(q.is_finite() && limit.contains(q)) {
                return Err(ArmError::InvalidValue {
                    field: format!("joints.{name}"),
                    reason: format!(
                        "{q} rad is outside [{:.5}, {:.5}]",
                        limit.lower_rad, limit.upper_rad
                    ),
                });
            }
            let t = ServoTicks::from_rad(q).0.clamp(min as i32, max as i32);
            if let Some(o) = out.get_mut(i) {
                *o = t as u32;
            }
        }
        Ok(out)
    }

    /// The arm's state from one sync read of Present Current/Velocity/Position of the five joint
    /// servos and the shadow. Fails naming the motor when one does not answer, answers badly,
    /// or reports a hardware error (then with the decoded Hardware Error Status).
    pub fn state(&mut self) -> Result<BusState> {
        let ids = state_ids();
        let replies = self.sync_read_all(&ids, addr::PRESENT_CURRENT, STATE_LEN, "state")?;
        let mut servos = Vec::with_capacity(ids.len());
        for (id, alert, data) in replies {
            self.check_alert(id, alert)?;
            servos.push(reading(id, &data));
        }
        let mut state = BusState {
            joints: Joints([0.0; 5]),
            velocity_rad_s: [0.0; 5],
            current_a: [0.0; 5],
            servos,
        };
        for r in &state.servos {
            if let Some(j) = servo_spec(r.id).and_then(|s| s.joint) {
                if let Some(q) = state.joints.0.get_mut(j) {
                    *q = r.position_rad;
                }
                if let Some(v) = state.velocity_rad_s.get_mut(j) {
                    *v = r.velocity_rad_s;
                }
                if let Some(c) = state.current_a.get_mut(j) {
                    *c = r.current_a;
                }
            }
        }
        Ok(state)
    }

    /// Switches torque on every servo. Off is refused unless the arm is at the sleep pose
    /// (within [`BusSettings::sleep_tolerance_rad`]): anywhere else it would collapse.
    pub fn set_torque(&mut self, on: bool) -> Result<()> {
        if !on {
            let state = self.state()?;
            let (worst, deviation) = state
                .joints
                .0
                .iter()
                .zip(&Joints::SLEEP.0)
                .map(|(q, s)| (q - s).abs())
                .enumerate()
                .fold((0, 0.0), |acc, (i, d)| if d > acc.1 { (i, d) } else { acc });
            if deviation > self.settings.sleep_tolerance_rad {
                return Err(ArmError::NotAtSleep {
                    joint: crate::JOINT_NAMES.get(worst).copied().unwrap_or("joint"),
                    deviation_rad: deviation,
                    tolerance_rad: self.settings.sleep_tolerance_rad,
                });
            }
        }
        self.set_torque_all(on)
    }

    fn set_torque_all(&mut self, on: bool) -> Result<()> {
        let during = if on { "torque on" } else { "torque off" };
        for spec in &WX200_SERVOS {
            self.write_u8(spec.id, addr::TORQUE_ENABLE, u8::from(on), during)?;
        }
        self.torque_on = on;
        Ok(())
    }

    /// Reboots servo `id` (clears a hardware error). Its RAM returns to defaults, so the profiles
    /// are written again; its torque stays off, and [`WidowX::torque_on`] becomes false until
    /// [`WidowX::set_torque`]`(true)`.
    pub fn reboot(&mut self, id: u8) -> Result<()> {
        let spec = servo_spec(id).ok_or_else(|| ArmError::InvalidValue {
            field: "id".into(),
            reason: format!("the WidowX 200 has no motor {id} (IDs 1-7)"),
        })?;
        // The status reply comes before the restart and may still carry the alert bit: the
        // error it reports is the one being cleared.
        self.transact(id, instruction::REBOOT, &[], 0, "reboot")?;
        self.torque_on = false;
        // The servo restarts after replying; wait until it answers again.
        let mut answered = Err(ArmError::NoResponse {
            id,
            joint: spec.name,
            during: "ping after reboot".into(),
        });
        for _ in 0..10 {
            answered = self.ping(id, "ping after reboot").map(|_| ());
            if answered.is_ok() {
                break;
            }
        }
        answered?;
        if !Self::is_gripper(spec) {
            self.write_profiles(id)?;
        }
        Ok(())
    }

    /// Hardware Error Status of servo `id`, decoded.
    pub fn hardware_errors(&mut self, id: u8) -> Result<HardwareErrors> {
        let raw = self.read_u8(id, addr::HARDWARE_ERROR_STATUS, "hardware error status")?;
        Ok(HardwareErrors(raw))
    }

    // --------------------------------------------------------------------------------------
    // Bus helpers: every reply's alert bit is checked
    // --------------------------------------------------------------------------------------

    fn check_alert(&mut self, id: u8, alert: bool) -> Result<()> {
        if !alert {
            return Ok(());
        }
        // Read the register without the alert check (its reply carries the alert bit too).
        let params = read_params(addr::HARDWARE_ERROR_STATUS, 1);
        let (_, data) =
            self.transact(id, instruction::READ, &params, 1, "hardware error status")?;
        Err(ArmError::Hardware {
            id,
            joint: joint_name(id),
            errors: HardwareErrors(data.first().copied().unwrap_or(0)),
        })
    }

    /// Sends one instruction to `id` (framed by dynamixel2) and reads its status reply here:
    /// `(alert, params)`, the params `expect` bytes long. No alert check.
    fn transact(
        &mut self,
        id: u8,
        code: u8,
        params: &[u8],
        expect: u16,
        during: &str,
    ) -> Result<(bool, Vec<u8>)> {
        self.send(id, code, params, during)?;
        let slots = self.read_replies(1).map_err(|error| ArmError::Read {
            during: during.to_string(),
            error: Box::new(error),
        })?;
        let mut replies = match_slots(&[id], slots, expect, during)?;
        match replies.pop() {
            Some((_, alert, data)) => Ok((alert, data)),
            None => Err(ArmError::NoResponse {
                id,
                joint: joint_name(id),
                during: during.to_string(),
            }),
        }
    }

    /// [`WidowX::transact`], then the alert check.
    fn request(
        &mut self,
        id: u8,
        code: u8,
        params: &[u8],
        expect: u16,
        during: &str,
    ) -> Result<Vec<u8>> {
        let (alert, data) = self.transact(id, code, params, expect, during)?;
        self.check_alert(id, alert)?;
        Ok(data)
    }

    fn send(&mut self, id: u8, code: u8, params: &[u8], during: &str) -> Result<()> {
        self.bus
            .write_instruction(id, code, params.len(), |buffer| {
                for (d, s) in buffer.iter_mut().zip(params) {
                    *d = *s;
                }
            })
            .map_err(|e| ArmError::Write {
                during: during.to_string(),
                error: Box::new(e),
            })
    }

    /// Pings `id`: its model number.
    fn ping(&mut self, id: u8, during: &str) -> Result<u16> {
        let data = self.request(id, instruction::PING, &[], 3, during)?;
        let at = |i: usize| data.get(i).copied().unwrap_or(0);
        Ok(u16::from_le_bytes([at(0), at(1)]))
    }

    fn write_u8(&mut self, id: u8, address: u16, value: u8, during: &str) -> Result<()> {
        let mut params = address.to_le_bytes().to_vec();
        params.push(value);
        self.request(id, instruction::WRITE, &params, 0, during)
            .map(|_| ())
    }

    fn write_u32(&mut self, id: u8, address: u16, value: u32, during: &str) -> Result<()> {
        let mut params = address.to_le_bytes().to_vec();
        params.extend_from_slice(&value.to_le_bytes());
        self.request(id, instruction::WRITE, &params, 0, during)
            .map(|_| ())
    }

    fn read_u8(&mut self, id: u8, address: u16, during: &str) -> Result<u8> {
        let data = self.request(id, instruction::READ, &read_params(address, 1), 1, during)?;
        Ok(data.first().copied().unwrap_or(0))
    }

    fn read_u32(&mut self, id: u8, address: u16, during: &str) -> Result<u32> {
        let data = self.request(id, instruction::READ, &read_params(address, 4), 4, during)?;
        let at = |i: usize| data.get(i).copied().unwrap_or(0);
        Ok(u32::from_le_bytes([at(0), at(1), at(2), at(3)]))
    }

    /// One sync read, with every requested motor accounted for: `(id, alert, data)` in request
    /// order, or an error naming the first motor that did not answer or answered badly.
    fn sync_read_all(
        &mut self,
        ids: &[u8],
        address: u16,
        count: u16,
        during: &str,
    ) -> Result<Vec<(u8, bool, Vec<u8>)>> {
        let mut params = Vec::with_capacity(4 + ids.len());
        params.extend_from_slice(&address.to_le_bytes());
        params.extend_from_slice(&count.to_le_bytes());
        params.extend_from_slice(ids);
        self.send(
            BROADCAST_ID,
            instruction::SYNC_READ,
            &params,
            &format!("sync read ({during})"),
        )?;
        let slots = self
            .read_replies(ids.len())
            .map_err(|error| ArmError::Read {
                during: format!("sync read ({during})"),
                error: Box::new(error),
            })?;
        let during = format!("sync read ({during}) of IDs {ids:?}");
        match_slots(ids, slots, count, &during)
    }
}

impl WidowX {
    /// Reads up to `n` status packets off the port, each within the reply timeout of the one
    /// before; stops early at silence (the missing motors are named by [`match_slots`]).
    fn read_replies(&mut self, n: usize) -> std::io::Result<Vec<Slot>> {
        let mut slots = Vec::with_capacity(n);
        let mut buffer = Vec::new();
        let mut chunk = [0u8; 256];
        let timeout = self.settings.reply_timeout;
        let mut deadline = Instant::now() + timeout;
        while slots.len() < n {
            if let Some(frame) = take_frame(&mut buffer) {
                slots.push(match StatusPacket::decode(&frame) {
                    Ok((p, _)) => Slot::Reply(p),
                    Err(e) => Slot::Failed(e),
                });
                deadline = Instant::now() + timeout;
                continue;
            }
            let Some(left) = deadline.checked_duration_since(Instant::now()) else {
                break;
            };
            // Poll timeouts are whole ms: round up so a short remainder still waits.
            self.raw
                .set_read_timeout(left.max(Duration::from_millis(1)))?;
            match self.raw.read(&mut chunk) {
                Ok(k) => buffer.extend_from_slice(chunk.get(..k).unwrap_or_default()),
                Err(e) if is_timeout(&e) => break,
                Err(e) => return Err(e),
            }
        }
        Ok(slots)
    }
}

/// Attributes sync-read replies to the motors asked, in order: a motor skipped by a later ID's
/// reply did not answer; a failed reply belongs to the first motor not yet accounted for.
fn match_slots(
    ids: &[u8],
    slots: Vec<Slot>,
    count: u16,
    during: &str,
) -> Result<Vec<(u8, bool, Vec<u8>)>> {
    let mut next = 0usize;
    let mut out = Vec::with_capacity(ids.len());
    let missing = |id: u8| ArmError::NoResponse {
        id,
        joint: joint_name(id),
        during: during.to_string(),
    };
    for slot in slots {
        let pending = ids.get(next..).unwrap_or_default();
        match slot {
            Slot::Reply(reply) => {
                let (id, alert) = (reply.id, reply.alert());
                let Some(skip) = pending.iter().position(|&p| p == id) else {
                    let expected = pending.first().copied().unwrap_or(id);
                    return Err(ArmError::BadReply {
                        id: expected,
                        joint: joint_name(expected),
                        during: during.to_string(),
                        reason: ReplyProblem::OtherId { got: id },
                    });
                };
                if let Some(&silent) = pending.get(..skip).and_then(<[u8]>::first) {
                    return Err(missing(silent));
                }
                if reply.error_number() != 0 {
                    return Err(ArmError::Refused {
                        id,
                        joint: joint_name(id),
                        during: during.to_string(),
                        number: reply.error_number(),
                        name: status_error::name(reply.error_number()),
                    });
                }
                let data = reply.params;
                if data.len() != usize::from(count) {
                    return Err(ArmError::BadReply {
                        id,
                        joint: joint_name(id),
                        during: during.to_string(),
                        reason: ReplyProblem::DataLength {
                            got: data.len(),
                            expected: count,
                        },
                    });
                }
                out.push((id, alert, data));
                next += skip + 1;
            }
            Slot::Failed(e) => {
                // A reply that does not decode has no trustworthy ID: it is the next one due.
                let id = pending.first().copied().unwrap_or(0);
                return Err(ArmError::BadReply {
                    id,
                    joint: joint_name(id),
                    during: during.to_string(),
                    reason: ReplyProblem::Packet(e),
                });
            }
        }
    }
    match ids.get(next) {
        Some(&silent) => Err(missing(silent)),
        None => Ok(out),
    }
}

/// Parameters of a read: address and length, little-endian.
fn read_params(address: u16, length: u16) -> [u8; 4] {
    let [a0, a1] = address.to_le_bytes();
    let [l0, l1] = length.to_le_bytes();
    [a0, a1, l0, l1]
}

/// Decodes one state reply (Present Current, Velocity, Position from address 126).
fn reading(id: u8, data: &[u8]) -> ServoReading {
    let at = |i: usize| data.get(i).copied().unwrap_or(0);
    let current = i16::from_le_bytes([at(0), at(1)]);
    let velocity = i32::from_le_bytes([at(2), at(3), at(4), at(5)]);
    let position = i32::from_le_bytes([at(6), at(7), at(8), at(9)]);
    let ticks = ServoTicks(position);
    ServoReading {
        id,
        joint: joint_name(id),
        ticks,
        position_rad: ticks.to_rad(),
        velocity_rad_s: rad_s_from_velocity(velocity),
        current_a: amps_from_current(current),
    }
}

/// Checks and converts a move's timing to the profile registers (ms).
fn profile_ms(duration_s: f64, accel_s: f64) -> Result<(u32, u32)> {
    let bad = |field: &str, reason: String| ArmError::InvalidValue {
        field: field.into(),
        reason,
    };
    let max_s = f64::from(control::MAX_PROFILE_MS) / 1000.0;
    if !(duration_s.is_finite() && duration_s >= 0.001 && duration_s <= max_s) {
        return Err(bad(
            "duration_s",
            format!("must be in [0.001, {max_s}] s, got {duration_s}"),
        ));
    }
    if !(accel_s.is_finite() && accel_s >= 0.0 && accel_s <= duration_s / 2.0) {
        return Err(bad(
            "accel_s",
            format!(
                "must be in [0, duration_s / 2 = {}] s, got {accel_s}",
                duration_s / 2.0
            ),
        ));
    }
    let duration_ms = (duration_s * 1000.0).round() as u32;
    let accel_ms = ((accel_s * 1000.0).round() as u32).min(duration_ms / 2);
    Ok((duration_ms, accel_ms))
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::OrPanic;

    fn reply(id: u8) -> Slot {
        Slot::Reply(StatusPacket {
            id,
            error: 0,
            params: vec![0; 10],
        })
    }

    #[test]
    fn sync_read_slots_name_the_silent_motor() {
        let ids = [1, 2, 3, 4];
        let all = match_slots(&ids, vec![reply(1), reply(2), reply(3), reply(4)], 10, "t");
        assert_eq!(all.or_panic().len(), 4);
        let e = match_slots(&ids, vec![reply(1), reply(3), reply(4)], 10, "t").unwrap_err();
        assert!(
            matches!(
                e,
                ArmError::NoResponse {
                    id: 2,
                    joint: "shoulder",
                    ..
                }
            ),
            "{e}"
        );
        let e = match_slots(&ids, vec![reply(1), reply(2), reply(3)], 10, "t").unwrap_err();
        assert!(
            matches!(
                e,
                ArmError::NoResponse {
                    id: 4,
                    joint: "elbow",
                    ..
                }
            ),
            "{e}"
        );
        let crc = Slot::Failed(PacketError::CrcMismatch {
            offset: 19,
            expected: 2,
            got: 1,
        });
        let e = match_slots(&ids, vec![reply(1), crc], 10, "t").unwrap_err();
        assert!(e.to_string().contains("motor 2 (shoulder)"), "{e}");
        assert!(e.to_string().contains("CRC mismatch"), "{e}");
        let refused = Slot::Reply(StatusPacket {
            id: 1,
            error: status_error::ACCESS,
            params: vec![],
        });
        let e = match_slots(&ids, vec![refused], 10, "t").unwrap_err();
        assert!(e.to_string().contains("motor 1 (waist) refused"), "{e}");
    }

    #[test]
    fn profile_timing_is_checked() {
        assert_eq!(profile_ms(2.0, 0.3).or_panic(), (2000, 300));
        assert!(profile_ms(0.0, 0.0).is_err());
        assert!(profile_ms(1.0, 0.6).is_err());
        assert!(profile_ms(40.0, 0.0).is_err());
        assert!(profile_ms(f64::NAN, 0.0).is_err());
    }

    #[test]
    fn drive_modes_match_the_interbotix_effective_values() {
        let modes: Vec<u8> = WX200_SERVOS.iter().map(WidowX::drive_mode_of).collect();
        assert_eq!(modes, vec![4, 4, 5, 5, 5, 4, 0]);
    }
}
