//! The bring-up check a technician runs before a campaign (`scensory rig check`): ping and
//! identify every servo, bring the arm up and read its joints, read every array for a few
//! seconds (rate, value ranges, bad lines), and switch the fan on and off. Every item passes or
//! fails on its own, so one absent array does not hide the state of the rest.
//!
//! What it is not: a calibration, or a test of the arrays' sensitivity (clean air only).

use crate::clock::Clock;
use crate::hardware::Hardware;
use crate::qc::{Qc, SAMPLE_HZ};
use crate::{ArrayLink, SerialArrayLink, SerialArrayOptions, ServoArm};
use scensory_arm::JOINT_NAMES;
use scensory_arm::servo::WidowX;
use serde::Serialize;
use std::sync::Arc;

/// The least share of the nominal 10 Hz an array must deliver.
const MIN_RATE_SHARE: f64 = 0.8;
/// The most bad lines (garbage or bad checksum) per line received an array may have.
const MAX_BAD_SHARE: f64 = 0.05;

/// One line of the check's table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckItem {
    /// What was checked, e.g. `servo 2 (shoulder)`, `array 3`, `fan`.
    pub item: String,
    /// Whether it passed.
    pub pass: bool,
    /// What was seen (or why it failed).
    pub detail: String,
}

/// The whole check.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CheckReport {
    /// Every item, in the order checked.
    pub items: Vec<CheckItem>,
}

impl CheckReport {
    /// Whether every item passed.
    pub fn passed(&self) -> bool {
        self.items.iter().all(|i| i.pass)
    }

    fn add(&mut self, item: impl Into<String>, pass: bool, detail: impl Into<String>) {
        self.items.push(CheckItem {
            item: item.into(),
            pass,
            detail: detail.into(),
        });
    }
}

/// How long to read the arrays (s); `rig check` uses 5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckSettings {
    /// Seconds of array data read.
    pub read_s: f64,
}

impl Default for CheckSettings {
    fn default() -> Self {
        Self { read_s: 5.0 }
    }
}

/// Runs the check on `hw`, timing the array read with `clock`.
pub fn run(hw: &Hardware, settings: CheckSettings, clock: Arc<dyn Clock>) -> CheckReport {
    let mut report = CheckReport::default();
    check_servos(hw, &clock, &mut report);
    check_arrays(hw, settings, &clock, &mut report);
    check_fan(hw, clock, &mut report);
    report
}

fn check_servos(hw: &Hardware, clock: &Arc<dyn Clock>, report: &mut CheckReport) {
    let port = &hw.servos.port;
    let identities = match WidowX::identify(port, hw.servos.settings) {
        Ok(ids) => ids,
        Err(e) => {
            report.add(
                format!("servo bus {}", port.display()),
                false,
                e.to_string(),
            );
            return;
        }
    };
    let mut all = true;
    for id in identities {
        let item = format!("servo {} ({})", id.id, id.joint);
        match id.found {
            Ok(number) => report.add(item, true, format!("{} (model {number})", id.expected)),
            Err(e) => {
                all = false;
                report.add(item, false, e.to_string());
            }
        }
    }
    if !all {
        report.add(
            "joint positions",
            false,
            "not read: a servo did not identify",
        );
        return;
    }
    let read = ServoArm::open(port, hw.servos.settings, Arc::clone(clock)).and_then(|mut arm| {
        use crate::Arm;
        arm.state()
    });
    match read {
        Ok(state) => {
            let joints: Vec<String> = JOINT_NAMES
                .iter()
                .zip(state.positions.0)
                .map(|(name, q)| format!("{name} {:.1}", q.to_degrees()))
                .collect();
            report.add(
                "joint positions",
                true,
                format!("{} deg (arm brought up, torque on)", joints.join(", ")),
            );
        }
        Err(e) => report.add("joint positions", false, e.to_string()),
    }
}

fn check_arrays(
    hw: &Hardware,
    settings: CheckSettings,
    clock: &Arc<dyn Clock>,
    report: &mut CheckReport,
) {
    // Open every array first and read them together: five seconds each, not thirty.
    let mut links = Vec::new();
    for a in &hw.arrays {
        let item = format!("array {} ({})", a.id, a.port.display());
        match SerialArrayLink::open(
            &a.port,
            a.baud,
            a.framing,
            SerialArrayOptions::default(),
            Arc::clone(clock),
        ) {
            Ok(link) => links.push((item, link)),
            Err(e) => report.add(item, false, e.to_string()),
        }
    }
    if links.is_empty() {
        return;
    }
    let ids: Vec<u8> = links.iter().map(|(_, l)| l.array_id()).collect();
    let mut qc = Qc::new(&ids);
    let start = clock.now();
    let end = start.plus_ns((settings.read_s.max(0.1) * 1e9) as u64);
    let mut next = start;
    // Whatever arrived before the start is not part of the measured rate.
    for (_, link) in &mut links {
        link.poll().ok();
    }
    let mut errors: Vec<Option<String>> = vec![None; links.len()];
    while next < end {
        next = next.plus_ns(100_000_000);
        clock.sleep_until(next);
        for ((_, link), error) in links.iter_mut().zip(&mut errors) {
            match link.poll() {
                Ok(samples) => {
                    for s in samples {
                        qc.sample(s.array_id, s.seq, &s.values);
                    }
                }
                Err(e) => *error = Some(e.to_string()),
            }
        }
    }
    qc.finish(start, clock.now());
    for (((item, link), error), a) in links.iter().zip(errors).zip(&qc.arrays) {
        let c = link.counters();
        let rate = a.samples as f64 / qc.duration_s.max(1e-9);
        let bad = c.garbage + c.bad_checksum;
        let lines = (c.received + bad + c.non_finite + c.wrong_id).max(1);
        let mut fails = Vec::new();
        if let Some(e) = error {
            fails.push(e);
        }
        if rate < MIN_RATE_SHARE * SAMPLE_HZ {
            fails.push(format!(
                "{rate:.1} Hz (needs at least {:.0} Hz)",
                MIN_RATE_SHARE * SAMPLE_HZ
            ));
        }
        if a.out_of_range > 0 {
            fails.push(format!("{} values out of range", a.out_of_range));
        }
        if bad as f64 > MAX_BAD_SHARE * lines as f64 {
            fails.push(format!("{bad} bad lines of {lines}"));
        }
        if c.wrong_id > 0 {
            fails.push(format!("{} sentences from another array id", c.wrong_id));
        }
        let seen = format!(
            "{rate:.1} Hz, {} samples, {} bad checksums, {} garbage, {} gaps, {} saturated",
            a.samples, c.bad_checksum, c.garbage, a.gaps, a.saturated
        );
        if fails.is_empty() {
            report.add(item.clone(), true, seen);
        } else {
            report.add(item.clone(), false, format!("{}; {seen}", fails.join("; ")));
        }
    }
}

fn check_fan(hw: &Hardware, clock: Arc<dyn Clock>, report: &mut CheckReport) {
    let toggled = hw.open_fan(clock).and_then(|mut fan| {
        fan.set(true)?;
        fan.set(false)?;
        Ok(())
    });
    match toggled {
        Ok(()) => report.add("fan", true, "switched on, then off"),
        Err(e) => report.add("fan", false, e.to_string()),
    }
}
