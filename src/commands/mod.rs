//! One module per command; `run` dispatches.

mod arm;
mod campaign;
mod collect;
mod dataset;
mod demo;
mod emulate;
mod plan;
mod predict;
mod rig;
mod sim;
mod train;
mod waypoints;

use crate::Outcome;
use crate::cli::{Cli, Command, RigArg};
use anyhow::Result;
use scensory_arm::Rig;
use scensory_labeling::{ArrayPose, Vec3};

/// The example rig, built in so the commands work from any directory.
const EXAMPLE_RIG: &str = include_str!("../../examples/rig.toml");

/// Runs the parsed command.
pub fn run(cli: Cli) -> Result<Outcome> {
    match cli.command {
        Command::Arm(cmd) => arm::run(cmd),
        Command::Waypoints(args) => waypoints::run(args),
        Command::Sim(cmd) => sim::run(cmd),
        Command::Plan(args) => plan::run(args),
        Command::Collect(args) => collect::run(args),
        Command::Campaign(cmd) => campaign::run(cmd),
        Command::Dataset(cmd) => dataset::run(cmd),
        Command::Demo(args) => demo::run(args),
        Command::Emulate(cmd) => emulate::run(cmd),
        Command::Rig(cmd) => rig::run(cmd),
        Command::Train(args) => train::run(args),
        Command::Predict(args) => predict::run(args),
    }
}

/// Loads the rig named by `--rig`, or the built-in example.
fn load_rig(arg: &RigArg) -> Result<Rig> {
    Ok(match &arg.rig {
        Some(path) => Rig::load(path)?,
        None => Rig::from_toml(EXAMPLE_RIG).map_err(|e| e.in_file("examples/rig.toml".as_ref()))?,
    })
}

/// The rig's arrays as labeling poses.
fn array_poses(rig: &Rig) -> Vec<ArrayPose> {
    rig.arrays
        .iter()
        .map(|m| ArrayPose::new(m.id, Vec3::from_array(m.position_m), m.yaw_rad))
        .collect()
}
