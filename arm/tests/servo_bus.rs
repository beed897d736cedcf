//! The real WidowX driver end to end against the emulated servo bus, over a pseudo-terminal
//! pair (`serial2::SerialPort::pair()`), with the emulator serving the other end in a thread:
//! the real serial path ([`scensory_arm::servo::SerialTransport`]). Also checked here against
//! the outside world: our instruction frames against `dynamixel2`'s bytes, and its traps.

// Test helpers panic on failure by design: a failed setup is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_arm::servo::SHADOW_MOUNT_OFFSET_TICKS;
use scensory_arm::servo::control::addr;
use scensory_arm::servo::protocol::{
    BROADCAST_ID, Instruction, InstructionPacket, StatusPacket, SyncWriteEntry, frame_len,
};
use scensory_arm::servo::{
    BusSettings, Emulator, EmulatorHandle, Faults, ServoTicks, WX200_SERVOS, WidowX,
};
use scensory_arm::{ArmError, Joints};
use serial2::SerialPort;
use std::time::{Duration, Instant};

/// One tick, in rad: the resolution of the position registers.
const TICK_RAD: f64 = std::f64::consts::TAU / 4096.0;

fn start(faults: Faults) -> (EmulatorHandle, Result<WidowX, ArmError>) {
    let (driver_end, servo_end) = SerialPort::pair().expect("a pseudo-terminal pair");
    let emulator = EmulatorHandle::spawn(Emulator::wx200().with_faults(faults), servo_end);
    // A generous reply timeout: the emulator thread shares a busy CI machine with other tests.
    let settings = BusSettings {
        reply_timeout: Duration::from_millis(400),
        ..BusSettings::default()
    };
    let arm = WidowX::from_port(driver_end, settings);
    (emulator, arm)
}

fn brought_up() -> (EmulatorHandle, WidowX) {
    let (emulator, arm) = start(Faults::default());
    (emulator, arm.expect("bring-up"))
}

fn register(emu: &EmulatorHandle, id: u8, address: u16, size: usize) -> u32 {
    emu.with(|e| e.register(id, address, size, Instant::now()))
        .unwrap_or_else(|| panic!("no servo {id}"))
}

/// Polls `state()` until the joints are within a tick of `goal`; returns the time it took.
fn wait_until_at(arm: &mut WidowX, goal: &Joints, since: Instant, limit: Duration) -> Duration {
    loop {
        let state = arm.state().expect("state");
        if state.joints.max_abs_diff(goal) <= TICK_RAD {
            return since.elapsed();
        }
        assert!(
            since.elapsed() < limit,
            "not at {goal:?} after {limit:?}: {:?}",
            state.joints
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn bring_up_leaves_the_eeprom_as_specified() {
    let (emu, mut arm) = brought_up();
    let ids: Vec<u8> = WX200_SERVOS.iter().map(|s| s.id).collect();
    let all = |address, size| -> Vec<u32> {
        ids.iter()
            .map(|&id| register(&emu, id, address, size))
            .collect()
    };
    assert_eq!(all(addr::RETURN_DELAY_TIME, 1), vec![0; 7]);
    assert_eq!(all(addr::DRIVE_MODE, 1), vec![4, 4, 5, 5, 5, 4, 0]);
    assert_eq!(
        all(addr::SECONDARY_ID, 1),
        vec![255, 255, 2, 255, 255, 255, 255]
    );
    assert_eq!(all(addr::VELOCITY_LIMIT, 4), vec![131; 7]);
    assert_eq!(
        all(addr::MIN_POSITION_LIMIT, 4),
        vec![0, 819, 819, 819, 910, 0, 0]
    );
    assert_eq!(
        all(addr::MAX_POSITION_LIMIT, 4),
        vec![4095, 3333, 3333, 3106, 3447, 4095, 4095]
    );
    assert_eq!(all(addr::OPERATING_MODE, 1), vec![3, 3, 3, 3, 3, 3, 16]);
    assert_eq!(
        all(addr::PROFILE_VELOCITY, 4),
        vec![2000, 2000, 2000, 2000, 2000, 2000, 0]
    );
    assert_eq!(
        all(addr::PROFILE_ACCELERATION, 4),
        vec![300, 300, 300, 300, 300, 300, 0]
    );
    assert_eq!(all(addr::TORQUE_ENABLE, 1), vec![1; 7]);
    // Shadow calibration cancels the shadow's mounting error (reverse mode: shadow - master).
    let homing = register(&emu, 3, addr::HOMING_OFFSET, 4) as i32;
    assert_eq!(f64::from(homing), -SHADOW_MOUNT_OFFSET_TICKS);
    assert_eq!(register(&emu, 1, addr::HOMING_OFFSET, 4), 0);

    let state = arm.state().expect("state");
    assert!(
        state.joints.max_abs_diff(&Joints::SLEEP) <= TICK_RAD,
        "{state:?}"
    );
    let ticks = |id| state.servos.iter().find(|r| r.id == id).map(|r| r.ticks);
    assert_eq!(ticks(3), ticks(2), "the shadow reads what its master reads");
    assert!(arm.torque_on());
    emu.stop().expect("emulator ran cleanly");
}

#[test]
fn a_move_reaches_its_goal_within_the_profile_time() {
    let (emu, mut arm) = brought_up();
    let goal = Joints([0.3, -0.5, 0.4, 0.2, -0.6]);
    let (duration_s, accel_s) = (0.4, 0.1);
    let t0 = Instant::now();
    arm.move_to(&goal, duration_s, accel_s).expect("move");

    // Halfway through, the arm is on its way: between start and goal, and moving. (Checked
    // only if this thread woke in time: the machine may be busy, and the profile's exact timing
    // is the emulator unit tests' business, on an injected clock.)
    std::thread::sleep(Duration::from_millis(200));
    let mid = arm.state().expect("state mid-move");
    if t0.elapsed() < Duration::from_millis(300) {
        assert!(mid.joints.max_abs_diff(&goal) > 0.1, "{mid:?}");
        assert!(mid.joints.max_abs_diff(&Joints::SLEEP) > 0.1, "{mid:?}");
        assert!(mid.velocity_rad_s.iter().any(|v| v.abs() > 0.5), "{mid:?}");
    }

    // It gets there, and not before the profile time (a busy machine can only make it late).
    let took = wait_until_at(&mut arm, &goal, t0, Duration::from_secs(5));
    assert!(
        took.as_secs_f64() >= duration_s - 0.05,
        "too early: {took:?}"
    );
    // Within a tick of the goal the profile may still be in its last millisecond; once the
    // profile time is over the arm stands still.
    let over = Duration::from_secs_f64(duration_s + 0.01);
    std::thread::sleep(over.saturating_sub(t0.elapsed()));
    let end = arm.state().expect("state at goal");
    assert!(end.joints.max_abs_diff(&goal) <= TICK_RAD, "{end:?}");
    assert!(end.velocity_rad_s.iter().all(|v| *v == 0.0), "{end:?}");
    // The calibrated shadow agrees with its master all the way: no fighting current.
    let shadow = end.servos.iter().find(|r| r.id == 3).expect("shadow read");
    assert_eq!(shadow.current_a, 0.0);
    assert_eq!(
        Some(shadow.ticks),
        end.servos.iter().find(|r| r.id == 2).map(|r| r.ticks)
    );
    assert_eq!(register(&emu, 2, addr::MOVING, 1), 0);
}

#[test]
fn a_missing_motor_at_bring_up_is_named() {
    let mut faults = Faults::default();
    faults.missing.insert(4);
    let (_emu, arm) = start(faults);
    let e = arm.expect_err("bring-up without the elbow servo");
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
    assert!(
        e.to_string().contains("motor 4 (elbow) did not answer"),
        "{e}"
    );
}

#[test]
fn identify_pings_every_servo_and_names_the_silent_one_without_writing() {
    let (driver_end, servo_end) = SerialPort::pair().expect("a pseudo-terminal pair");
    let mut faults = Faults::default();
    faults.missing.insert(6);
    let emu = EmulatorHandle::spawn(Emulator::wx200().with_faults(faults), servo_end);
    let settings = BusSettings {
        reply_timeout: Duration::from_millis(400),
        ping_attempts: 1,
        ..BusSettings::default()
    };
    let found = WidowX::identify_on(driver_end, settings).unwrap();
    assert_eq!(found.len(), WX200_SERVOS.len());
    for id in &found {
        match (id.id, &id.found) {
            (6, Err(e)) => assert!(
                e.to_string()
                    .contains("motor 6 (wrist_rotate) did not answer"),
                "{e}"
            ),
            (6, Ok(m)) => panic!("the silent servo answered with model {m}"),
            (_, Ok(m)) => assert_eq!(*m, id.expected.number(), "servo {}", id.id),
            (_, Err(e)) => panic!("servo {}: {e}", id.id),
        }
    }
    // Nothing was written: torque is still off everywhere, return delay still the factory's.
    for spec in &WX200_SERVOS {
        if spec.id != 6 {
            assert_eq!(register(&emu, spec.id, addr::TORQUE_ENABLE, 1), 0);
            assert_eq!(register(&emu, spec.id, addr::RETURN_DELAY_TIME, 1), 250);
        }
    }
}

#[test]
fn a_motor_lost_after_bring_up_is_named_by_state() {
    let (emu, mut arm) = brought_up();
    // dynamixel2's sync_read would drop it (and the motors after it) without a word.
    emu.with(|e| e.faults_mut().missing.insert(2));
    let e = arm.state().expect_err("state without the shoulder");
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
}

#[test]
fn an_overload_names_the_joint_and_clears_by_reboot() {
    let (emu, mut arm) = brought_up();
    emu.with(|e| e.faults_mut().overload_on_next_goal.insert(4));
    arm.move_to(&Joints([0.0, -1.5, 1.2, 0.6, 0.0]), 0.2, 0.05)
        .expect("move");
    let e = arm.state().expect_err("state with an overloaded elbow");
    assert!(
        matches!(
            e,
            ArmError::Hardware {
                id: 4,
                joint: "elbow",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("overload"), "{e}");
    assert_eq!(register(&emu, 4, addr::TORQUE_ENABLE, 1), 0);

    arm.reboot(4).expect("reboot");
    assert!(!arm.torque_on());
    assert!(matches!(
        arm.move_to(&Joints::SLEEP, 0.2, 0.05),
        Err(ArmError::TorqueOff)
    ));
    arm.set_torque(true).expect("torque on");
    arm.state().expect("state after reboot");
    assert_eq!(register(&emu, 4, addr::PROFILE_VELOCITY, 4), 2000);
}

#[test]
fn a_bad_crc_is_an_error_naming_the_motor() {
    let (emu, mut arm) = brought_up();
    emu.with(|e| e.faults_mut().corrupt_crc.insert(5));
    let e = arm.state().expect_err("state with a garbled reply");
    assert!(
        matches!(
            e,
            ArmError::BadReply {
                id: 5,
                joint: "wrist_angle",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("CRC mismatch"), "{e}");

    let mut faults = Faults::default();
    faults.corrupt_crc.insert(6);
    let (_emu, arm) = start(faults);
    let e = arm.expect_err("bring-up with a garbled wrist_rotate");
    assert!(e.to_string().contains("motor 6 (wrist_rotate)"), "{e}");
    assert!(e.to_string().contains("CRC mismatch"), "{e}");
}

#[test]
fn torque_off_only_at_the_sleep_pose() {
    let (_emu, mut arm) = brought_up();
    let t0 = Instant::now();
    arm.move_to(&Joints::HOME, 0.2, 0.05).expect("move home");
    wait_until_at(&mut arm, &Joints::HOME, t0, Duration::from_millis(500));
    let e = arm.set_torque(false).expect_err("torque off at home");
    assert!(matches!(e, ArmError::NotAtSleep { .. }), "{e}");
    assert!(arm.torque_on());

    let t0 = Instant::now();
    arm.move_to(&Joints::SLEEP, 0.2, 0.05)
        .expect("move to sleep");
    wait_until_at(&mut arm, &Joints::SLEEP, t0, Duration::from_millis(500));
    arm.set_torque(false).expect("torque off at sleep");
    assert!(!arm.torque_on());
}

#[test]
fn moves_outside_the_limits_are_refused() {
    let (_emu, mut arm) = brought_up();
    let e = arm
        .move_to(&Joints([0.0, 2.5, 0.0, 0.0, 0.0]), 1.0, 0.2)
        .expect_err("shoulder past its limit");
    assert!(e.to_string().contains("joints.shoulder"), "{e}");
    assert!(arm.move_to(&Joints::HOME, 1.0, 0.6).is_err());
}

/// The waist angle of register tick `t`.
fn waist_at(t: i32) -> Joints {
    let mut q = Joints::SLEEP;
    q.0[0] = ServoTicks(t).to_rad();
    q
}

#[test]
fn state_survives_replies_that_need_unusual_unstuffing() {
    // Moving the waist slowly down through tick 2045 (0x07FD) makes its reply hold Present
    // Velocity -3 (FD FF FF FF) then Present Position FD 07 00 00: "FF FF FF FD", stuffed as
    // FF FF FF FD FD. dynamixel2 0.9.1 does not unstuff that (see the next test).
    let (_emu, mut arm) = brought_up();
    let t0 = Instant::now();
    arm.move_to(&waist_at(2055), 0.05, 0.0).expect("move");
    wait_until_at(&mut arm, &waist_at(2055), t0, Duration::from_millis(300));
    std::thread::sleep(Duration::from_millis(60));
    let t0 = Instant::now();
    arm.move_to(&waist_at(2035), 0.4, 0.0).expect("slow move");
    let mut hits = 0;
    while t0.elapsed() < Duration::from_millis(420) {
        let state = arm.state().expect("every state read decodes");
        let waist = &state.servos[0];
        assert!(waist.ticks.0 >= 2035 && waist.ticks.0 <= 2055, "{waist:?}");
        if waist.ticks.0 == 2045 && waist.velocity_rad_s < 0.0 {
            hits += 1;
        }
    }
    eprintln!("state reads holding the FF FF FF FD pattern: {hits}");
    assert!(hits > 0, "the FF FF FF FD pattern was never read");
}

#[test]
fn dynamixel2_trap_ff_ff_ff_fd_is_not_unstuffed() {
    // Documents one reason the driver frames and parses packets itself (servo/bus.rs); if a
    // dynamixel2 upgrade fixes it, this fails.
    let (driver_end, servo_end) = SerialPort::pair().unwrap();
    let data = [0x00, 0x00, 0xFD, 0xFF, 0xFF, 0xFF, 0xFD, 0x07, 0x00, 0x00];
    let reply = StatusPacket {
        id: 1,
        error: 0,
        params: data.to_vec(),
    }
    .encode();
    assert_eq!(
        StatusPacket::decode(&reply).unwrap().0.params,
        data.to_vec()
    );
    // dynamixel2 waits 35 ms for a reply: on a busy machine the replying thread can miss that,
    // so a timeout is retried rather than taken for the trap's absence.
    let mut bus = dynamixel2::Bus::new(driver_end).unwrap();
    let servo_end = std::sync::Arc::new(std::sync::Mutex::new(servo_end));
    let mut got = None;
    for _ in 0..20 {
        let (end, reply) = (servo_end.clone(), reply.clone());
        let servo = std::thread::spawn(move || {
            let mut end = end.lock().unwrap();
            end.set_read_timeout(Duration::from_secs(2)).unwrap();
            let mut buf = [0u8; 64];
            let n = end.read(&mut buf).unwrap();
            assert!(n > 0);
            end.write_all(&reply).unwrap();
            // Keep the line open until the driver has read.
            std::thread::sleep(Duration::from_millis(100));
        });
        let r = bus.read(1, 126, 10);
        servo.join().unwrap();
        let text = format!("{r:?}").to_lowercase();
        if !(text.contains("timed out") || text.contains("timedout")) {
            got = Some(r);
            break;
        }
    }
    let got = got.expect("a reply within dynamixel2's timeout in 20 tries");
    // It keeps the stuffing byte, so a valid 10-byte reply reads as 11 bytes and is refused.
    let e = got.expect_err("dynamixel2 0.9.1 mis-unstuffs FF FF FF FD");
    assert!(
        format!("{e:?}").contains("actual: 11, expected: Exact(10)"),
        "{e:?}"
    );
}

#[test]
fn a_reply_with_a_short_length_field_is_an_error_not_a_panic() {
    // dynamixel2 0.9.1's reader panics on this (LEN - 2 overflows); the driver reads replies
    // with its own decoder.
    let mut faults = Faults::default();
    faults.short_length.insert(7);
    let (_emu, arm) = start(faults);
    let e = arm.expect_err("bring-up with a garbled gripper reply");
    assert!(
        matches!(
            e,
            ArmError::BadReply {
                id: 7,
                joint: "gripper",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("length mismatch at byte 5"), "{e}");

    let (emu, mut arm) = brought_up();
    emu.with(|e| e.faults_mut().short_length.insert(1));
    let e = arm.state().expect_err("state with a garbled waist reply");
    assert!(e.to_string().contains("motor 1 (waist)"), "{e}");
}

/// What `dynamixel2` 0.9.1 writes for `packet`: its `Bus::write_instruction` on one end of a
/// pseudo-terminal pair, read back from the other end up to the frame's length field.
fn dynamixel2_frame(
    bus: &mut dynamixel2::Bus<Vec<u8>, Vec<u8>>,
    far: &mut SerialPort,
    packet: &InstructionPacket,
) -> Vec<u8> {
    let params = packet.instruction.params();
    bus.write_instruction(packet.id, packet.instruction.code(), params.len(), |b| {
        b.copy_from_slice(&params)
    })
    .unwrap();
    let mut got = Vec::new();
    let mut chunk = [0u8; 256];
    while frame_len(&got).is_none_or(|n| got.len() < n) {
        let n = far.read(&mut chunk).expect("dynamixel2's bytes");
        got.extend_from_slice(&chunk[..n]);
    }
    got
}

#[test]
fn instruction_frames_match_dynamixel2s() {
    // The driver frames its instructions itself; here each kind it sends is checked, byte for
    // byte, against what dynamixel2 (the reference implementation the design first named)
    // writes for the same ID, code and parameters.
    let (driver_end, mut far) = SerialPort::pair().unwrap();
    far.set_read_timeout(Duration::from_secs(2)).unwrap();
    let mut bus = dynamixel2::Bus::new(driver_end).unwrap();
    let packet = |id, instruction| InstructionPacket { id, instruction };
    let entry = |id, data: &[u8]| SyncWriteEntry {
        id,
        data: data.to_vec(),
    };
    let same = [
        packet(1, Instruction::Ping),
        packet(
            4,
            Instruction::Read {
                address: 126,
                length: 10,
            },
        ),
        packet(
            3,
            Instruction::Write {
                address: 20,
                data: (-6i32).to_le_bytes().to_vec(),
            },
        ),
        packet(
            7,
            Instruction::Write {
                address: 64,
                data: vec![1],
            },
        ),
        packet(2, Instruction::Reboot),
        packet(
            BROADCAST_ID,
            Instruction::SyncRead {
                address: 126,
                length: 10,
                ids: vec![1, 2, 3, 4, 5, 6],
            },
        ),
        packet(
            BROADCAST_ID,
            Instruction::SyncWrite {
                address: 108,
                length: 8,
                entries: vec![
                    entry(1, &[100, 0, 0, 0, 0x90, 1, 0, 0]),
                    entry(2, &[100, 0, 0, 0, 0x90, 1, 0, 0]),
                ],
            },
        ),
        // A parameter run holding a header, `FF FF FD`: both stuff it.
        packet(
            1,
            Instruction::Write {
                address: 116,
                data: vec![0xFF, 0xFF, 0xFD, 0x00],
            },
        ),
    ];
    for p in &same {
        assert_eq!(dynamixel2_frame(&mut bus, &mut far, p), p.encode(), "{p:?}");
    }
    // `FF FF FF FD`: the protocol stuffs an FD after it; dynamixel2 0.9.1 does not (the trap the
    // module docs of servo/bus.rs name), so its frame is one byte shorter.
    let trap = packet(
        1,
        Instruction::Write {
            address: 116,
            data: vec![0xFF, 0xFF, 0xFF, 0xFD],
        },
    );
    let ours = trap.encode();
    assert!(
        ours.windows(5).any(|w| w == [0xFF, 0xFF, 0xFF, 0xFD, 0xFD]),
        "{ours:02X?}"
    );
    assert_eq!(
        dynamixel2_frame(&mut bus, &mut far, &trap).len(),
        ours.len() - 1
    );
}
