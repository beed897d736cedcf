//! One module per command; `run` dispatches.

mod arm;
mod calibrate;
mod campaign;
mod collect;
mod dataset;
mod demo;
mod emulate;
mod fit;
mod live;
mod localize;
mod perceive;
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
use scensory_dataset::legacy;
use scensory_dataset::recording::Recording;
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
        Command::Perceive(args) => perceive::run(args),
        Command::Localize(args) => localize::run(args),
    }
}

/// Loads the rig named by `--rig`, or the built-in example.
fn load_rig(arg: &RigArg) -> Result<Rig> {
    Ok(match &arg.rig {
        Some(path) => Rig::load(path)?,
        None => Rig::from_toml(EXAMPLE_RIG).map_err(|e| e.in_file("examples/rig.toml".as_ref()))?,
    })
}

/// How `dataset build` and `predict` read an input recording: natively, or with `topic_map`
/// as a legacy bag whose arrays stand where `rig` (default: the example rig) puts them.
fn recording_reader(
    topic_map: Option<&std::path::Path>,
    rig: Option<std::path::PathBuf>,
) -> Result<impl Fn(&std::path::Path) -> scensory_dataset::Result<Recording> + Sync> {
    let legacy = match topic_map {
        Some(path) => Some((
            legacy::TopicMap::load(path)?,
            scensory_collector::rig_info(&load_rig(&RigArg { rig })?),
        )),
        None => None,
    };
    Ok(move |p: &std::path::Path| match &legacy {
        Some((map, rig)) => legacy::read(p, map, rig),
        None => Recording::read(p),
    })
}

/// The rig's arrays as labeling poses.
fn array_poses(rig: &Rig) -> Vec<ArrayPose> {
    rig.arrays
        .iter()
        .map(|m| ArrayPose::new(m.id, Vec3::from_array(m.position_m), m.yaw_rad))
        .collect()
}
