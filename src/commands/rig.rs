//! `scensory rig check`: the technician's bring-up check of the real rig (or its emulators),
//! as a table of items with PASS / FAIL.

use crate::Outcome;
use crate::cli::{RigCheckArgs, RigCommand};
use crate::output::json;
use anyhow::Result;
use scensory_arm::Rig;
use scensory_rig::Hardware;
use scensory_rig::check::{self, CheckSettings};
use scensory_rig::clock::SystemClock;
use std::sync::Arc;

pub fn run(cmd: RigCommand) -> Result<Outcome> {
    match cmd {
        RigCommand::Check(args) => check(args),
    }
}

fn check(args: RigCheckArgs) -> Result<Outcome> {
    let (rig, text) = Rig::load_with_text(&args.rig)?;
    let hardware = Hardware::from_rig_toml(&text, &args.rig, &rig)?;
    if !args.json {
        tell!(
            "checking {} servos, {} arrays ({} s each) and the fan",
            scensory_arm::servo::WX200_SERVOS.len(),
            hardware.arrays.len(),
            args.read_s
        );
    }
    let report = check::run(
        &hardware,
        CheckSettings {
            read_s: args.read_s,
        },
        Arc::new(SystemClock),
    );
    if args.json {
        json(&serde_json::json!({ "passed": report.passed(), "items": report.items }))?;
    } else {
        let width = report.items.iter().map(|i| i.item.len()).max().unwrap_or(4);
        say!("{:<width$}  {:<6}  detail", "item", "result")?;
        for i in &report.items {
            let result = if i.pass { "PASS" } else { "FAIL" };
            say!("{:<width$}  {result:<6}  {}", i.item, i.detail)?;
        }
        let failed = report.items.iter().filter(|i| !i.pass).count();
        if failed == 0 {
            say!("all {} items passed", report.items.len())?;
        } else {
            say!("{failed} of {} items FAILED", report.items.len())?;
        }
    }
    Ok(if report.passed() {
        Outcome::Done
    } else {
        Outcome::Failed
    })
}
