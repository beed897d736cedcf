//! `scensory emulate`: the byte-level emulators of the rig's devices, each on a pseudo-terminal
//! with a stable name, running in real time until Ctrl-C.

use super::load_rig;
use crate::Outcome;
use crate::cli::{
    ArrayFaultArgs, EmulateArrayArgs, EmulateCommand, EmulateRigArgs, EmulateServosArgs,
};
use anyhow::Result;
use scensory_arm::servo::{Emulator, Faults};
use scensory_rig::clock::{Clock, SystemClock};
use scensory_sim::emulate::{
    ArrayEmulator, ArrayEmulatorConfig, EmulatedSource, RigEmulator, RigEmulatorConfig,
    ServoEmulator,
};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

static STOP: AtomicBool = AtomicBool::new(false);

pub fn run(cmd: EmulateCommand) -> Result<Outcome> {
    // A second handler cannot be installed; a failure only means Ctrl-C kills at once (the
    // names are then left behind, and replaced by the next run).
    let _ = ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst));
    match cmd {
        EmulateCommand::Servos(args) => servos(args),
        EmulateCommand::Array(args) => array(args),
        EmulateCommand::Rig(args) => rig(args),
    }
}

fn wait_for_stop() {
    while !STOP.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(50));
    }
    tell!("stopping");
}

fn servos(args: EmulateServosArgs) -> Result<Outcome> {
    let faults = Faults {
        missing: args.missing.iter().copied().collect(),
        overload_on_next_goal: args.overload.iter().copied().collect(),
        ..Faults::default()
    };
    let bus = ServoEmulator::start(Emulator::wx200().with_faults(faults), args.link.as_deref())?;
    say!("servos {}", bus.path().display())?;
    tell!("WidowX 200 servo bus (IDs 1-7, 1 Mbps) emulated; Ctrl-C stops");
    wait_for_stop();
    Ok(Outcome::Done)
}

fn array_config(id: u8, link: PathBuf, faults: &ArrayFaultArgs) -> ArrayEmulatorConfig {
    ArrayEmulatorConfig {
        seed: faults.seed,
        drop_after: faults.drop_after.map(Duration::from_secs_f64),
        away_for: Duration::from_secs_f64(faults.away_for),
        garbage_rate: faults.garbage_rate,
        ..ArrayEmulatorConfig::new(id, link)
    }
}

fn array(args: EmulateArrayArgs) -> Result<Outcome> {
    let rig = load_rig(&args.rig)?;
    let link = args
        .link
        .unwrap_or_else(|| PathBuf::from(format!("/tmp/scensory-array{}", args.id)));
    let clock: Arc<dyn Clock> = Arc::new(SystemClock);
    let mut config = array_config(args.id, link, &args.faults);
    if let (Some(species), Some(at)) = (args.species, args.at) {
        config.source = EmulatedSource::Species { species, at };
    }
    let emulator = ArrayEmulator::start(&rig, config, clock)?;
    say!("array{} {}", args.id, emulator.path().display())?;
    tell!("array {} streaming $SCN at 10 Hz; Ctrl-C stops", args.id);
    wait_for_stop();
    let stats = emulator.stop()?;
    tell!(
        "sent {} sentences ({} bad checksums, {} garbage), {} drops",
        stats.sent,
        stats.bad_checksum,
        stats.garbage,
        stats.drops
    );
    Ok(Outcome::Done)
}

fn rig(args: EmulateRigArgs) -> Result<Outcome> {
    let rig = load_rig(&args.rig)?;
    let config = RigEmulatorConfig {
        seed: args.faults.seed,
        arrays: array_config(0, args.links.join("array0"), &args.faults),
        without: args.without.clone(),
        servo_faults: Faults {
            overload_on_next_goal: args.overload.iter().copied().collect(),
            ..Faults::default()
        },
        ..RigEmulatorConfig::new(&args.links)
    };
    let emulated = RigEmulator::start(&rig, &config, Arc::new(SystemClock))?;
    let paths = emulated.paths();
    if args.json {
        let map: serde_json::Map<String, serde_json::Value> = paths
            .iter()
            .map(|(name, path)| (name.clone(), path.display().to_string().into()))
            .collect();
        say!("{}", serde_json::to_string(&map)?)?;
    } else {
        for (name, path) in &paths {
            say!("{name:<8} {}", path.display())?;
        }
    }
    tell!(
        "emulated rig up under {} ({} arrays); Ctrl-C stops",
        args.links.display(),
        emulated.arrays.len()
    );
    wait_for_stop();
    Ok(Outcome::Done)
}
