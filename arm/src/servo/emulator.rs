//! A byte-level emulated WidowX 200 servo bus, for testing the real driver without hardware.
//!
//! [`Emulator`] holds the seven servos of [`WX200_SERVOS`] (IDs 1-7, XM430-W350 and XL430-W250),
//! each with an X-series control table (EEPROM and RAM, with factory defaults except the baud
//! rate, which Interbotix ships at 1 Mbps). It answers ping, read, write, sync read, sync write
//! and reboot; packets for absent IDs get no answer, as on a real bus. The core,
//! [`Emulator::handle`], takes one packet's bytes and returns the reply bytes, so it is
//! transport-agnostic: [`Emulator::serve`] runs it on a `serial2::SerialPort` (tests use one end
//! of `SerialPort::pair()`, the collector a pty), [`EmulatorHandle::spawn`] does that in a
//! thread, and [`super::EmulatorTransport`] puts it straight behind the driver, in process.
//!
//! **Time.** The emulator stands in for a real-time device on a real-time line: it takes a
//! `std::time::Instant` with every packet. The serve loop passes `Instant::now()`;
//! [`super::EmulatorTransport`] passes its virtual clock. The simulated rig uses
//! `crate::motion` timing directly instead.
//!
//! **What is modelled.**
//! - Position: each servo has a shaft angle in raw encoder ticks. Present/Goal Position are
//!   `raw + homing` in normal mode and `4096 - (raw + homing)` in reverse mode (Drive Mode bit 0).
//!   That placement of the offset is what makes the Interbotix shadow calibration rule
//!   (offset = shadow - master in reverse mode) come out right.
//! - Profiles: a goal written with torque on starts a move from the present shaft angle. In
//!   time-based mode (Drive Mode bit 2) it takes Profile Velocity ms, with Profile Acceleration ms
//!   (capped at half) of acceleration and deceleration: the trapezoid of [`crate::Move::progress`].
//!   In velocity-based mode it runs linearly at Profile Velocity (0.229 rpm units). Profile
//!   Velocity 0 is a step. `Moving` is 1 while the profile runs; Present Velocity follows it.
//! - The shadow (ID 3) is mounted mirrored on the shoulder: its shaft is mechanically tied to the
//!   master's (`raw3 = 4096 - raw2 + mount offset`, the offset being an assembly error of
//!   [`SHADOW_MOUNT_OFFSET_TICKS`]). With Secondary ID 2 it takes RAM writes (and sync-write
//!   entries) addressed to ID 2 and never replies to them. Where its own profile wants the shaft
//!   elsewhere than the master drives it, both report a fighting current of
//!   [`FIGHT_CURRENT_PER_TICK`] units per tick (an uncalibrated shadow fights the master).
//! - EEPROM (addresses < 64) writes with torque on give an Access Error; so do writes to
//!   read-only registers and addresses outside the table. Changing Operating Mode resets Profile
//!   Velocity and Acceleration to 0, as on the real servo. Enabling torque sets Goal Position to
//!   Present Position. Reboot restores RAM defaults and clears hardware errors.
//!
//! **Not modelled**: gravity (torque off leaves the arm where it is), load currents other than
//! the shadow fight, ID/baud changes (stored, without effect), Status Return Level, return delay,
//! indirect addresses, reg write/action/bulk instructions (answered with Instruction Error).
//!
//! **Faults** ([`Faults`]): a missing motor (never answers), an overload at a servo's next goal
//! write (Hardware Error Status bit 5, alert bit in its status packets, torque drops), a
//! corrupted CRC on a servo's replies, and a length field cut to 1 in a servo's replies.

use super::control::{self, Model, addr, drive_mode};
use super::protocol::{
    BROADCAST_ID, Instruction, InstructionPacket, PacketError, StatusPacket, SyncWriteEntry,
    status_error, take_frame,
};
use super::{ServoSpec, WX200_SERVOS};
use crate::model::Joints;
use crate::motion::Move;
use serial2::SerialPort;
use std::collections::BTreeSet;
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The shadow's assembly error: its shaft sits this many ticks off the mirror of the master's.
pub const SHADOW_MOUNT_OFFSET_TICKS: f64 = 6.0;
/// Present Current units per tick of disagreement between the shadow and the master.
pub const FIGHT_CURRENT_PER_TICK: f64 = 20.0;
/// The firmware version the emulated servos report.
pub const FIRMWARE_VERSION: u8 = 48;

/// Faults to inject, by servo ID.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Faults {
    /// Servos that never answer and ignore every packet (unplugged).
    pub missing: BTreeSet<u8>,
    /// Servos that overload at their next goal position write (then the entry is consumed).
    pub overload_on_next_goal: BTreeSet<u8>,
    /// Servos whose replies carry a wrong CRC.
    pub corrupt_crc: BTreeSet<u8>,
    /// Servos whose replies carry a length field of 1, below any status packet's (line noise
    /// that spares the header; dynamixel2 0.9.1's reader panics on it).
    pub short_length: BTreeSet<u8>,
}

/// A running profile, in raw shaft ticks.
#[derive(Debug, Clone, Copy)]
struct Profile {
    from: f64,
    to: f64,
    start: Instant,
    timing: Move,
}

impl Profile {
    fn elapsed_s(&self, now: Instant) -> f64 {
        now.saturating_duration_since(self.start).as_secs_f64()
    }

    fn shaft_at(&self, now: Instant) -> f64 {
        let s = self.timing.progress(self.elapsed_s(now));
        self.from + s * (self.to - self.from)
    }

    /// Shaft velocity (ticks/s), by a central difference of the profile.
    fn velocity_at(&self, now: Instant) -> f64 {
        let t = self.elapsed_s(now);
        let h = 1e-4;
        let ds = self.timing.progress(t + h) - self.timing.progress((t - h).max(0.0));
        let dt = t + h - (t - h).max(0.0);
        ds / dt * (self.to - self.from)
    }

    fn running(&self, now: Instant) -> bool {
        self.elapsed_s(now) < self.timing.duration_s
    }
}

/// One emulated servo.
#[derive(Debug, Clone)]
struct Servo {
    spec: ServoSpec,
    table: [u8; control::TABLE_LEN],
    /// Raw shaft angle (ticks) when no profile runs. A shadow's real shaft follows its master
    /// (see `Emulator::shaft`); its own value and profile say where it *wants* the shaft.
    shaft: f64,
    profile: Option<Profile>,
}

impl Servo {
    fn new(spec: ServoSpec, shaft: f64) -> Servo {
        let mut s = Servo {
            spec,
            table: [0; control::TABLE_LEN],
            shaft,
            profile: None,
        };
        s.factory_eeprom();
        s.reset_ram();
        s
    }

    fn factory_eeprom(&mut self) {
        let xm = self.spec.model == Model::Xm430W350;
        self.set(addr::MODEL_NUMBER, 2, u32::from(self.spec.model.number()));
        self.set(addr::FIRMWARE_VERSION, 1, u32::from(FIRMWARE_VERSION));
        self.set(addr::ID, 1, u32::from(self.spec.id));
        self.set(addr::BAUD_RATE, 1, u32::from(control::BAUD_1M));
        self.set(addr::RETURN_DELAY_TIME, 1, 250);
        self.set(addr::DRIVE_MODE, 1, 0);
        self.set(
            addr::OPERATING_MODE,
            1,
            u32::from(control::operating_mode::POSITION),
        );
        self.set(addr::SECONDARY_ID, 1, u32::from(control::SECONDARY_ID_OFF));
        self.set(addr::PROTOCOL_TYPE, 1, 2);
        self.set(addr::HOMING_OFFSET, 4, 0);
        self.set(addr::MOVING_THRESHOLD, 4, 10);
        self.set(addr::TEMPERATURE_LIMIT, 1, if xm { 80 } else { 72 });
        self.set(addr::MAX_VOLTAGE_LIMIT, 2, if xm { 160 } else { 140 });
        self.set(addr::MIN_VOLTAGE_LIMIT, 2, if xm { 95 } else { 60 });
        self.set(addr::PWM_LIMIT, 2, 885);
        self.set(addr::CURRENT_LIMIT, 2, if xm { 1193 } else { 0 });
        self.set(addr::VELOCITY_LIMIT, 4, if xm { 350 } else { 265 });
        self.set(addr::MAX_POSITION_LIMIT, 4, 4095);
        self.set(addr::MIN_POSITION_LIMIT, 4, 0);
        self.set(addr::SHUTDOWN, 1, 0x34);
    }

    fn reset_ram(&mut self) {
        for b in self
            .table
            .get_mut(usize::from(control::EEPROM_END)..)
            .unwrap_or_default()
        {
            *b = 0;
        }
        self.set(addr::STATUS_RETURN_LEVEL, 1, 2);
        self.set(addr::PRESENT_INPUT_VOLTAGE, 2, 120);
        self.set(addr::PRESENT_TEMPERATURE, 1, 30);
        self.profile = None;
    }

    fn get(&self, address: u16, size: usize) -> u32 {
        let at = usize::from(address);
        let mut v = [0u8; 4];
        if let (Some(src), Some(dst)) = (self.table.get(at..at + size), v.get_mut(..size)) {
            dst.copy_from_slice(src);
        }
        u32::from_le_bytes(v)
    }

    fn set(&mut self, address: u16, size: usize, value: u32) {
        let at = usize::from(address);
        if let (Some(dst), Some(src)) = (
            self.table.get_mut(at..at + size),
            value.to_le_bytes().get(..size),
        ) {
            dst.copy_from_slice(src);
        }
    }

    fn torque_on(&self) -> bool {
        self.get(addr::TORQUE_ENABLE, 1) != 0
    }

    fn hardware_error(&self) -> u8 {
        self.get(addr::HARDWARE_ERROR_STATUS, 1) as u8
    }

    fn reverse(&self) -> bool {
        self.get(addr::DRIVE_MODE, 1) as u8 & drive_mode::REVERSE != 0
    }

    fn homing(&self) -> f64 {
        f64::from(self.get(addr::HOMING_OFFSET, 4) as i32)
    }

    /// Position register value of a shaft angle.
    fn value_from_shaft(&self, shaft: f64) -> f64 {
        let v = shaft + self.homing();
        if self.reverse() { 4096.0 - v } else { v }
    }

    /// Shaft angle of a position register value.
    fn shaft_from_value(&self, value: f64) -> f64 {
        let v = if self.reverse() {
            4096.0 - value
        } else {
            value
        };
        v - self.homing()
    }

    /// The ERR byte of this servo's replies: the alert bit while it has a hardware error.
    fn err_byte(&self, number: u8) -> u8 {
        if self.hardware_error() != 0 {
            number | status_error::ALERT
        } else {
            number
        }
    }
}

/// What kind of address a packet used to reach a servo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Via {
    /// Its own ID: act and reply.
    Primary,
    /// Broadcast: act, no reply (except ping).
    Broadcast,
    /// Its Secondary ID: RAM writes only, never a reply.
    Secondary,
}

/// The emulated WidowX 200 bus (see the module docs for what it models).
#[derive(Debug, Clone)]
pub struct Emulator {
    servos: Vec<Servo>,
    faults: Faults,
}

impl Emulator {
    /// The seven WidowX servos with factory EEPROM (at 1 Mbps), resting at the sleep pose, where
    /// a powered-off arm lies. No faults.
    pub fn wx200() -> Emulator {
        let rest = Joints::SLEEP;
        let servos = WX200_SERVOS
            .iter()
            .map(|spec| {
                let value = spec
                    .joint
                    .and_then(|j| rest.0.get(j))
                    .map_or(2048.0, |&q| f64::from(control::ServoTicks::from_rad(q).0));
                // The shaft is physical: mirrored mounts read 4096 - raw once reverse is set.
                let shaft = if spec.reverse { 4096.0 - value } else { value };
                Servo::new(*spec, shaft)
            })
            .collect();
        Emulator {
            servos,
            faults: Faults::default(),
        }
    }

    /// This emulator with `faults` injected.
    pub fn with_faults(mut self, faults: Faults) -> Emulator {
        self.faults = faults;
        self
    }

    /// The injected faults, to change them while the bus runs.
    pub fn faults_mut(&mut self) -> &mut Faults {
        &mut self.faults
    }

    /// Servo `id`'s control table as of `now` (present values refreshed).
    pub fn table(&mut self, id: u8, now: Instant) -> Option<[u8; control::TABLE_LEN]> {
        self.refresh(now);
        self.index(id)
            .and_then(|i| self.servos.get(i))
            .map(|s| s.table)
    }

    /// A register of servo `id` (`size` 1, 2 or 4 bytes, little-endian, unsigned), as of `now`.
    pub fn register(&mut self, id: u8, address: u16, size: usize, now: Instant) -> Option<u32> {
        self.refresh(now);
        let i = self.index(id)?;
        self.servos.get(i).map(|s| s.get(address, size))
    }

    fn index(&self, id: u8) -> Option<usize> {
        self.servos.iter().position(|s| s.spec.id == id)
    }

    fn present(&self, i: usize) -> bool {
        self.servos
            .get(i)
            .is_some_and(|s| !self.faults.missing.contains(&s.spec.id))
    }

    /// The raw shaft angle of servo `i` at `now`; a shadow's follows its master's.
    fn shaft(&self, i: usize, now: Instant) -> f64 {
        let Some(s) = self.servos.get(i) else {
            return 0.0;
        };
        if let Some(master) = s.spec.follows.and_then(|m| self.index(m)) {
            return 4096.0 - self.own_shaft(master, now) + SHADOW_MOUNT_OFFSET_TICKS;
        }
        self.own_shaft(i, now)
    }

    fn own_shaft(&self, i: usize, now: Instant) -> f64 {
        self.servos.get(i).map_or(0.0, |s| match &s.profile {
            Some(p) => p.shaft_at(now),
            None => s.shaft,
        })
    }

    fn shaft_velocity(&self, i: usize, now: Instant) -> f64 {
        let Some(s) = self.servos.get(i) else {
            return 0.0;
        };
        if let Some(master) = s.spec.follows.and_then(|m| self.index(m)) {
            return -self.shaft_velocity(master, now);
        }
        s.profile.as_ref().map_or(0.0, |p| p.velocity_at(now))
    }

    /// Ticks by which the shadow's own profile disagrees with where the master holds its shaft.
    fn fight_ticks(&self, now: Instant) -> f64 {
        let Some(shadow) = self.servos.iter().position(|s| s.spec.follows.is_some()) else {
            return 0.0;
        };
        let Some(s) = self.servos.get(shadow) else {
            return 0.0;
        };
        let master_on = s
            .spec
            .follows
            .and_then(|m| self.index(m))
            .and_then(|m| self.servos.get(m))
            .is_some_and(Servo::torque_on);
        if !(s.torque_on() && master_on) {
            return 0.0;
        }
        self.own_shaft(shadow, now) - self.shaft(shadow, now)
    }

    /// Brings every Present register (and Moving) up to `now`; finished profiles settle.
    pub fn refresh(&mut self, now: Instant) {
        let fight = self.fight_ticks(now);
        let fight_units = (fight * FIGHT_CURRENT_PER_TICK)
            .round()
            .clamp(-1193.0, 1193.0) as i32;
        for i in 0..self.servos.len() {
            let shaft = self.shaft(i, now);
            let velocity_ticks = self.shaft_velocity(i, now);
            let Some(s) = self.servos.get_mut(i) else {
                continue;
            };
            let running = s.profile.as_ref().is_some_and(|p| p.running(now));
            if !running && let Some(p) = s.profile.take() {
                s.shaft = p.to;
            }
            let value = s.value_from_shaft(shaft).round() as i32;
            let sign = if s.reverse() { -1.0 } else { 1.0 };
            let velocity = control::velocity_from_rad_s(
                sign * velocity_ticks * std::f64::consts::TAU / 4096.0,
            );
            let current = if s.spec.id == 2 || s.spec.follows.is_some() {
                fight_units
            } else {
                0
            };
            s.set(addr::PRESENT_POSITION, 4, value as u32);
            s.set(addr::PRESENT_VELOCITY, 4, velocity as u32);
            s.set(addr::PRESENT_CURRENT, 2, u32::from(current as i16 as u16));
            s.set(addr::MOVING, 1, u32::from(running));
            // Moving Status: bit 1 profile ongoing, bit 0 in position.
            s.set(
                addr::MOVING_STATUS,
                1,
                if running { 0x02 | 0x30 } else { 0x01 },
            );
        }
    }

    // --------------------------------------------------------------------------------------
    // Packet handling
    // --------------------------------------------------------------------------------------

    /// Handles one instruction packet's bytes at `now`: the reply bytes (several status packets
    /// for a sync read or broadcast ping), or `None` when nothing answers.
    pub fn handle(&mut self, now: Instant, packet: &[u8]) -> Option<Vec<u8>> {
        self.refresh(now);
        let replies = match InstructionPacket::decode(packet) {
            Ok((p, _)) => self.execute(now, &p),
            Err(e) => self.reject(packet, &e),
        };
        self.refresh(now);
        let bytes: Vec<u8> = replies
            .into_iter()
            .flat_map(|r| self.encode_reply(&r))
            .collect();
        (!bytes.is_empty()).then_some(bytes)
    }

    /// A packet that does not decode: the addressed servo (if the header and ID are readable)
    /// answers with the matching error number, as the firmware does.
    fn reject(&self, packet: &[u8], error: &PacketError) -> Vec<StatusPacket> {
        let number = match error {
            PacketError::CrcMismatch { .. } => status_error::CRC,
            PacketError::UnknownInstruction { .. } => status_error::INSTRUCTION,
            PacketError::LengthMismatch { .. } => status_error::DATA_LENGTH,
            _ => return Vec::new(),
        };
        let Some(&id) = packet.get(4) else {
            return Vec::new();
        };
        match self.index(id).filter(|&i| self.present(i)) {
            Some(i) => self.status(i, number, Vec::new()).into_iter().collect(),
            None => Vec::new(),
        }
    }

    fn status(&self, i: usize, number: u8, params: Vec<u8>) -> Option<StatusPacket> {
        self.servos.get(i).map(|s| StatusPacket {
            id: s.spec.id,
            error: s.err_byte(number),
            params,
        })
    }

    fn encode_reply(&self, reply: &StatusPacket) -> Vec<u8> {
        let mut bytes = reply.encode();
        if self.faults.corrupt_crc.contains(&reply.id)
            && let Some(last) = bytes.last_mut()
        {
            *last ^= 0x5A;
        }
        if self.faults.short_length.contains(&reply.id)
            && let Some(len) = bytes.get_mut(5..7)
        {
            len.copy_from_slice(&[1, 0]);
        }
        bytes
    }

    /// Servos a packet for `id` reaches, and how.
    fn targets(&self, id: u8) -> Vec<(usize, Via)> {
        (0..self.servos.len())
            .filter(|&i| self.present(i))
            .filter_map(|i| {
                let s = self.servos.get(i)?;
                let secondary = s.get(addr::SECONDARY_ID, 1) as u8;
                if id == BROADCAST_ID {
                    Some((i, Via::Broadcast))
                } else if s.spec.id == id {
                    Some((i, Via::Primary))
                } else if secondary <= super::protocol::MAX_DEVICE_ID && secondary == id {
                    Some((i, Via::Secondary))
                } else {
                    None
                }
            })
            .collect()
    }

    fn execute(&mut self, now: Instant, p: &InstructionPacket) -> Vec<StatusPacket> {
        match &p.instruction {
            Instruction::SyncRead {
                address,
                length,
                ids,
            } if p.id == BROADCAST_ID => self.sync_read(*address, *length, ids),
            Instruction::SyncWrite {
                address,
                length: _,
                entries,
            } if p.id == BROADCAST_ID => {
                self.sync_write(now, *address, entries);
                Vec::new()
            }
            Instruction::SyncRead { .. } | Instruction::SyncWrite { .. } => Vec::new(),
            instruction => {
                let mut replies = Vec::new();
                for (i, via) in self.targets(p.id) {
                    let reply = self.execute_one(now, i, via, instruction);
                    let answers = match via {
                        Via::Primary => true,
                        // Broadcast ping is answered by everyone; nothing else is.
                        Via::Broadcast => matches!(instruction, Instruction::Ping),
                        Via::Secondary => false,
                    };
                    if answers && let Some(r) = reply {
                        replies.push(r);
                    }
                }
                replies
            }
        }
    }

    fn execute_one(
        &mut self,
        now: Instant,
        i: usize,
        via: Via,
        instruction: &Instruction,
    ) -> Option<StatusPacket> {
        match instruction {
            Instruction::Ping => {
                let s = self.servos.get(i)?;
                let mut params = s.spec.model.number().to_le_bytes().to_vec();
                params.push(FIRMWARE_VERSION);
                self.status(i, 0, params)
            }
            Instruction::Read { address, length } if via != Via::Secondary => {
                match self.read_range(i, *address, *length) {
                    Ok(data) => self.status(i, 0, data),
                    Err(number) => self.status(i, number, Vec::new()),
                }
            }
            Instruction::Read { .. } => None,
            Instruction::Write { address, data } => {
                let number = self.write(now, i, via, *address, data).err().unwrap_or(0);
                self.status(i, number, Vec::new())
            }
            Instruction::Reboot if via != Via::Secondary => {
                // The reply goes out before the servo restarts.
                let reply = self.status(i, 0, Vec::new());
                self.reboot(now, i);
                reply
            }
            Instruction::Reboot | Instruction::SyncRead { .. } | Instruction::SyncWrite { .. } => {
                None
            }
        }
    }

    fn read_range(&self, i: usize, address: u16, length: u16) -> Result<Vec<u8>, u8> {
        let at = usize::from(address);
        let s = self.servos.get(i).ok_or(status_error::RESULT_FAIL)?;
        s.table
            .get(at..at + usize::from(length))
            .map(<[u8]>::to_vec)
            .ok_or(status_error::ACCESS)
    }

    fn sync_read(&self, address: u16, length: u16, ids: &[u8]) -> Vec<StatusPacket> {
        ids.iter()
            .filter_map(|&id| self.index(id).filter(|&i| self.present(i)))
            .filter_map(|i| match self.read_range(i, address, length) {
                Ok(data) => self.status(i, 0, data),
                Err(number) => self.status(i, number, Vec::new()),
            })
            .collect()
    }

    fn sync_write(&mut self, now: Instant, address: u16, entries: &[SyncWriteEntry]) {
        for entry in entries {
            for (i, via) in self.targets(entry.id) {
                // Errors of a sync write have nobody to be reported to, as on the real bus.
                self.write(now, i, via, address, &entry.data).ok();
            }
        }
    }

    /// Writes `data` at `address` of servo `i`; `Err` is the status error number.
    fn write(
        &mut self,
        now: Instant,
        i: usize,
        via: Via,
        address: u16,
        data: &[u8],
    ) -> Result<(), u8> {
        let at = usize::from(address);
        let end = at + data.len();
        let s = self.servos.get(i).ok_or(status_error::RESULT_FAIL)?;
        if end > control::TABLE_LEN {
            return Err(status_error::ACCESS);
        }
        let read_only = |a: usize| {
            a < usize::from(addr::ID)
                || a == usize::from(addr::HARDWARE_ERROR_STATUS)
                || a >= usize::from(addr::REALTIME_TICK)
        };
        if (at..end).any(read_only) {
            return Err(status_error::ACCESS);
        }
        let eeprom = at < usize::from(control::EEPROM_END);
        if eeprom && via == Via::Secondary {
            // A Secondary ID reaches RAM only; the EEPROM part is silently not written.
            return Ok(());
        }
        if eeprom && s.torque_on() {
            return Err(status_error::ACCESS);
        }
        let old_mode = s.get(addr::OPERATING_MODE, 1);
        let old_torque = s.torque_on();
        let hardware_error = s.hardware_error();
        let touches = |a: u16, size: usize| at < usize::from(a) + size && usize::from(a) < end;
        let mut new = s.clone();
        if let Some(dst) = new.table.get_mut(at..end) {
            dst.copy_from_slice(data);
        }
        if touches(addr::OPERATING_MODE, 1) && new.get(addr::OPERATING_MODE, 1) != old_mode {
            new.set(addr::PROFILE_ACCELERATION, 4, 0);
            new.set(addr::PROFILE_VELOCITY, 4, 0);
        }
        if touches(addr::TORQUE_ENABLE, 1) {
            let on = new.torque_on();
            if on && hardware_error != 0 {
                // Shut down: only a reboot restores torque.
                new.set(addr::TORQUE_ENABLE, 1, 0);
            } else if on && !old_torque {
                let present = new.get(addr::PRESENT_POSITION, 4);
                new.set(addr::GOAL_POSITION, 4, present);
                new.shaft = self.shaft(i, now);
            } else if !on {
                new.shaft = self.shaft(i, now);
                new.profile = None;
            }
        }
        let goal_written = touches(addr::GOAL_POSITION, 4);
        if let Some(slot) = self.servos.get_mut(i) {
            *slot = new;
        }
        if goal_written {
            self.goal_written(now, i);
        }
        Ok(())
    }

    /// A goal position arrived: clamp it to the limits and start the profile (or trip a fault).
    fn goal_written(&mut self, now: Instant, i: usize) {
        // A shadow's move starts where the master holds its shaft.
        let start = self.shaft(i, now);
        let Some(s) = self.servos.get_mut(i) else {
            return;
        };
        let id = s.spec.id;
        let min = f64::from(s.get(addr::MIN_POSITION_LIMIT, 4) as i32);
        let max = f64::from(s.get(addr::MAX_POSITION_LIMIT, 4) as i32);
        let goal = f64::from(s.get(addr::GOAL_POSITION, 4) as i32).clamp(min, max.max(min));
        if self.faults.overload_on_next_goal.remove(&id) {
            let shutdown = s.get(addr::SHUTDOWN, 1) as u8;
            let errors = s.hardware_error() | control::HardwareErrors::OVERLOAD;
            s.set(addr::HARDWARE_ERROR_STATUS, 1, u32::from(errors));
            if shutdown & control::HardwareErrors::OVERLOAD != 0 {
                s.set(addr::TORQUE_ENABLE, 1, 0);
                s.shaft = start;
                s.profile = None;
            }
            return;
        }
        if !s.torque_on() {
            return;
        }
        let to = s.shaft_from_value(goal);
        let pv = f64::from(s.get(addr::PROFILE_VELOCITY, 4));
        let pa = f64::from(s.get(addr::PROFILE_ACCELERATION, 4));
        let time_based = s.get(addr::DRIVE_MODE, 1) as u8 & drive_mode::TIME_BASED != 0;
        let (duration_s, accel_s) = if pv == 0.0 {
            (0.0, 0.0)
        } else if time_based {
            (pv / 1000.0, pa.min(pv / 2.0) / 1000.0)
        } else {
            // Velocity-based: linear at Profile Velocity (0.229 rpm units).
            let ticks_per_s = pv * control::RPM_PER_VELOCITY_UNIT / 60.0 * 4096.0;
            ((to - start).abs() / ticks_per_s, 0.0)
        };
        s.shaft = start;
        s.profile = Some(Profile {
            from: start,
            to,
            start: now,
            timing: Move {
                from: Joints::HOME,
                to: Joints::HOME,
                duration_s,
                accel_s,
            },
        });
    }

    fn reboot(&mut self, now: Instant, i: usize) {
        let shaft = self.shaft(i, now);
        if let Some(s) = self.servos.get_mut(i) {
            s.shaft = shaft;
            s.reset_ram();
        }
    }

    // --------------------------------------------------------------------------------------
    // Serving a serial port
    // --------------------------------------------------------------------------------------

    /// Serves `port` until `stop` is set or the other end closes: reads bytes, frames packets
    /// (skipping line noise), and writes the replies. Time is `Instant::now()` at each packet.
    pub fn serve(
        shared: &Mutex<Emulator>,
        port: &mut SerialPort,
        stop: &AtomicBool,
    ) -> io::Result<()> {
        port.set_read_timeout(Duration::from_millis(5))?;
        let mut buffer = Vec::new();
        let mut chunk = [0u8; 256];
        while !stop.load(Ordering::Relaxed) {
            match port.read(&mut chunk) {
                Ok(n) => buffer.extend_from_slice(chunk.get(..n).unwrap_or_default()),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::Interrupted
                    ) =>
                {
                    continue;
                }
                // EIO: the other end of the pseudo-terminal was closed; the line is gone.
                Err(e) if e.raw_os_error() == Some(5) => return Ok(()),
                Err(e) => return Err(e),
            }
            while let Some(packet) = take_frame(&mut buffer) {
                let reply = lock(shared).handle(Instant::now(), &packet);
                if let Some(bytes) = reply {
                    port.write_all(&bytes)?;
                }
            }
        }
        Ok(())
    }
}

fn lock(shared: &Mutex<Emulator>) -> MutexGuard<'_, Emulator> {
    // A panic in another holder leaves the tables as they were; keep serving them.
    shared
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// An emulator serving one end of a serial line from its own thread.
#[derive(Debug)]
pub struct EmulatorHandle {
    emulator: Arc<Mutex<Emulator>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<()>>>,
}

impl EmulatorHandle {
    /// Serves `port` with `emulator` in a new thread.
    pub fn spawn(emulator: Emulator, mut port: SerialPort) -> EmulatorHandle {
        let emulator = Arc::new(Mutex::new(emulator));
        let stop = Arc::new(AtomicBool::new(false));
        let (e, s) = (Arc::clone(&emulator), Arc::clone(&stop));
        let thread = std::thread::spawn(move || Emulator::serve(&e, &mut port, &s));
        EmulatorHandle {
            emulator,
            stop,
            thread: Some(thread),
        }
    }

    /// Runs `f` on the emulator (to inspect tables or inject faults) while the bus is idle.
    pub fn with<R>(&self, f: impl FnOnce(&mut Emulator) -> R) -> R {
        f(&mut lock(&self.emulator))
    }

    /// Stops the thread and returns how serving ended.
    pub fn stop(mut self) -> io::Result<()> {
        self.join()
    }

    fn join(&mut self) -> io::Result<()> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(io::Error::other("emulator thread panicked")),
            None => Ok(()),
        }
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        // Best effort: `stop()` is the way to see how serving ended.
        self.join().ok();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::OrPanic;
    use crate::servo::protocol::Instruction as I;

    fn send(emu: &mut Emulator, now: Instant, id: u8, instruction: I) -> Vec<StatusPacket> {
        let bytes = InstructionPacket { id, instruction }.encode();
        let mut reply = emu.handle(now, &bytes).unwrap_or_default();
        let mut out = Vec::new();
        while !reply.is_empty() {
            let (p, n) = StatusPacket::decode(&reply).or_panic();
            out.push(p);
            reply.drain(..n);
        }
        out
    }

    fn write(
        emu: &mut Emulator,
        now: Instant,
        id: u8,
        address: u16,
        data: &[u8],
    ) -> Vec<StatusPacket> {
        send(
            emu,
            now,
            id,
            I::Write {
                address,
                data: data.to_vec(),
            },
        )
    }

    #[test]
    fn ping_models_and_absent_ids() {
        let mut emu = Emulator::wx200();
        let now = Instant::now();
        let r = send(&mut emu, now, 1, I::Ping);
        assert_eq!(r[0].params, vec![0xFC, 0x03, FIRMWARE_VERSION]);
        let r = send(&mut emu, now, 7, I::Ping);
        assert_eq!(u16::from_le_bytes([r[0].params[0], r[0].params[1]]), 1060);
        assert!(send(&mut emu, now, 9, I::Ping).is_empty());
        assert_eq!(send(&mut emu, now, BROADCAST_ID, I::Ping).len(), 7);
        emu.faults_mut().missing.insert(4);
        assert!(send(&mut emu, now, 4, I::Ping).is_empty());
    }

    #[test]
    fn eeprom_is_locked_while_torque_is_on() {
        let mut emu = Emulator::wx200();
        let now = Instant::now();
        assert_eq!(
            write(&mut emu, now, 1, addr::TORQUE_ENABLE, &[1])[0].error,
            0
        );
        assert_eq!(
            write(&mut emu, now, 1, addr::DRIVE_MODE, &[4])[0].error,
            status_error::ACCESS
        );
        assert_eq!(
            write(&mut emu, now, 1, addr::MODEL_NUMBER, &[1, 2])[0].error,
            status_error::ACCESS
        );
    }

    #[test]
    fn time_based_profile_moves_over_profile_velocity_ms() {
        let mut emu = Emulator::wx200();
        let t0 = Instant::now();
        write(&mut emu, t0, 1, addr::DRIVE_MODE, &[drive_mode::TIME_BASED]);
        write(&mut emu, t0, 1, addr::TORQUE_ENABLE, &[1]);
        write(
            &mut emu,
            t0,
            1,
            addr::PROFILE_ACCELERATION,
            &100u32.to_le_bytes(),
        );
        write(
            &mut emu,
            t0,
            1,
            addr::PROFILE_VELOCITY,
            &1000u32.to_le_bytes(),
        );
        write(&mut emu, t0, 1, addr::GOAL_POSITION, &3048u32.to_le_bytes());
        let at = |emu: &mut Emulator, ms| {
            let t = t0 + Duration::from_millis(ms);
            (
                emu.register(1, addr::PRESENT_POSITION, 4, t).or_panic(),
                emu.register(1, addr::MOVING, 1, t).or_panic(),
            )
        };
        assert_eq!(at(&mut emu, 0), (2048, 1));
        assert_eq!(at(&mut emu, 500), (2548, 1));
        let (p, m) = at(&mut emu, 950);
        assert!(p > 3000 && p < 3048 && m == 1, "{p}");
        assert_eq!(at(&mut emu, 1001), (3048, 0));
    }

    #[test]
    fn shadow_follows_ram_writes_only_and_never_replies() {
        let mut emu = Emulator::wx200();
        let now = Instant::now();
        assert!(write(&mut emu, now, 3, addr::SECONDARY_ID, &[2])[0].error == 0);
        // Only ID 2 replies; the shadow takes the RAM write silently.
        assert_eq!(
            write(&mut emu, now, 2, addr::PROFILE_VELOCITY, &[7, 0, 0, 0]).len(),
            1
        );
        assert_eq!(emu.register(3, addr::PROFILE_VELOCITY, 4, now), Some(7));
        write(&mut emu, now, 2, addr::RETURN_DELAY_TIME, &[0]);
        assert_eq!(emu.register(3, addr::RETURN_DELAY_TIME, 1, now), Some(250));
    }

    #[test]
    fn an_uncalibrated_shadow_fights_its_master() {
        let mut emu = Emulator::wx200();
        let t0 = Instant::now();
        for id in [2, 3] {
            write(&mut emu, t0, id, addr::DRIVE_MODE, &[u8::from(id == 3)]);
        }
        write(&mut emu, t0, 3, addr::SECONDARY_ID, &[2]);
        for id in [2, 3] {
            write(&mut emu, t0, id, addr::TORQUE_ENABLE, &[1]);
        }
        // Homing offset 0: the shadow reads its mounting error off the master's position.
        let master = emu.register(2, addr::PRESENT_POSITION, 4, t0).or_panic() as i32;
        let shadow = emu.register(3, addr::PRESENT_POSITION, 4, t0).or_panic() as i32;
        assert_eq!(f64::from(master - shadow), SHADOW_MOUNT_OFFSET_TICKS);
        // A goal for ID 2 reaches both; they disagree by the offset and fight over it.
        write(&mut emu, t0, 2, addr::GOAL_POSITION, &2048u32.to_le_bytes());
        let current = emu.register(3, addr::PRESENT_CURRENT, 2, t0).or_panic() as u16 as i16;
        let expected = SHADOW_MOUNT_OFFSET_TICKS * FIGHT_CURRENT_PER_TICK;
        assert_eq!(f64::from(current).abs(), expected);
    }

    #[test]
    fn overload_fault_sets_alert_and_drops_torque() {
        let mut emu = Emulator::wx200();
        let now = Instant::now();
        emu.faults_mut().overload_on_next_goal.insert(4);
        write(&mut emu, now, 4, addr::TORQUE_ENABLE, &[1]);
        let r = write(
            &mut emu,
            now,
            4,
            addr::GOAL_POSITION,
            &2000u32.to_le_bytes(),
        );
        assert_eq!(r[0].error, status_error::ALERT);
        assert_eq!(
            emu.register(4, addr::HARDWARE_ERROR_STATUS, 1, now),
            Some(0x20)
        );
        assert_eq!(emu.register(4, addr::TORQUE_ENABLE, 1, now), Some(0));
        send(&mut emu, now, 4, I::Reboot);
        assert_eq!(
            emu.register(4, addr::HARDWARE_ERROR_STATUS, 1, now),
            Some(0)
        );
    }

    #[test]
    fn corrupt_crc_and_garbage_framing() {
        let mut emu = Emulator::wx200();
        emu.faults_mut().corrupt_crc.insert(5);
        let now = Instant::now();
        let bytes = InstructionPacket {
            id: 5,
            instruction: I::Ping,
        }
        .encode();
        let reply = emu.handle(now, &bytes).or_panic();
        assert!(matches!(
            StatusPacket::decode(&reply),
            Err(PacketError::CrcMismatch { .. })
        ));
        let mut stream = vec![0x00, 0xFF, 0x13];
        stream.extend_from_slice(&bytes);
        stream.extend_from_slice(&bytes[..5]);
        assert_eq!(take_frame(&mut stream), Some(bytes.clone()));
        assert_eq!(take_frame(&mut stream), None);
        assert_eq!(stream, bytes[..5].to_vec());
    }
}
