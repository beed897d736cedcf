//! Simulated seconds per wall second for the full six-array example rig on one core
//! (budget, DESIGN section 9: at least 1000x real time).
//!
//! Run: `cargo bench -p scensory-sim --bench sim`. Three loads, one simulated hour each:
//! clean air with the fan cycling (purge and baseline phases), a culture presented without pause
//! (the costliest phase: every puff is live), and that again with the exact field evaluation the
//! shortcuts are measured against.
#![allow(clippy::print_stdout)]

use scensory_arm::Rig;
use scensory_labeling::Timestamp;
use scensory_sim::{SimConfig, World};
use std::time::Instant;

const POINTS: [[f64; 3]; 6] = [
    [0.95, 0.50, 0.25],
    [0.75, 0.72, 0.20],
    [0.55, 0.50, 0.30],
    [0.75, 0.30, 0.25],
    [1.05, 0.36, 0.20],
    [0.45, 0.65, 0.25],
];

fn drain(w: &mut World) -> usize {
    (0..w.array_ids().len()).map(|i| w.drain(i).len()).sum()
}

fn run(
    label: &str,
    config: SimConfig,
    present: bool,
    seconds: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    let rig = Rig::from_toml(include_str!("../../examples/rig.toml"))?;
    let mut w = World::new(&rig, config, 7, Timestamp::from_ns(0))?;
    let mut samples = 0;
    let mut puffs = 0usize;
    let mut ticks = 0usize;
    let start = Instant::now();
    if present {
        w.place("t508", "bench", POINTS[0])?;
    }
    let mut i = 0;
    while w.time_s() < seconds {
        if present {
            i = (i + 1) % POINTS.len();
            let travel = w.move_stand(POINTS[i], 0.15)?;
            w.advance_s(travel + 15.0);
        } else {
            // Clean air: 5 min purge, 1 min baseline.
            w.set_fan(!w.fan_on());
            w.advance_s(if w.fan_on() { 300.0 } else { 60.0 });
        }
        samples += drain(&mut w);
        puffs += w.air().puff_count();
        ticks += 1;
    }
    let wall = start.elapsed().as_secs_f64();
    let sim = w.time_s();
    println!(
        "{label:<34} {sim:>7.0} sim s in {wall:>6.3} s wall = {:>7.0}x real time, {:>9.0} samples/s, ~{} live puffs",
        sim / wall,
        samples as f64 / wall,
        puffs / ticks.max(1)
    );
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("simulated testbed, six arrays at 10 Hz, physics at 20 Hz, one core");
    run(
        "clean air, fan cycling",
        SimConfig::default(),
        false,
        3600.0,
    )?;
    run(
        "culture presented, fast field",
        SimConfig::default(),
        true,
        3600.0,
    )?;
    let exact = SimConfig {
        exact_field: true,
        ..SimConfig::default()
    };
    run("culture presented, exact field", exact, true, 600.0)
}
