//! `scensory arm fk` and `scensory arm ik`.

use super::load_rig;
use crate::Outcome;
use crate::cli::{ArmCommand, FkArgs, Frame, IkArgs};
use crate::output::{json, xyz};
use anyhow::Result;
use scensory_arm::model::pitch_roll_rad;
use scensory_arm::nalgebra::{Isometry3, Point3};
use scensory_arm::{JOINT_NAMES, Joints, Planner, Unreachable};
use serde::Serialize;

pub fn run(cmd: ArmCommand) -> Result<Outcome> {
    match cmd {
        ArmCommand::Fk(args) => fk(args),
        ArmCommand::Ik(args) => ik(args),
    }
}

/// A pose as printed: position and the gripper's pitch/roll/yaw.
#[derive(Serialize)]
struct PoseOut {
    position_m: [f64; 3],
    pitch_rad: f64,
    roll_rad: f64,
    yaw_rad: f64,
}

impl PoseOut {
    fn new(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let (pitch, roll) = pitch_roll_rad(&iso.rotation);
        let x = iso.rotation * scensory_arm::nalgebra::Vector3::x();
        Self {
            position_m: [t.x, t.y, t.z],
            pitch_rad: pitch,
            roll_rad: roll,
            yaw_rad: x.y.atan2(x.x),
        }
    }
}

#[derive(Serialize)]
struct FkOut {
    joint_names: [&'static str; 5],
    joints_rad: [f64; 5],
    ee_gripper_in_base: PoseOut,
    dish_in_base: PoseOut,
    dish_in_bed: PoseOut,
    /// `null` when the pose is clear, else the first clearance violation.
    collision: Option<scensory_arm::Collision>,
}

fn fk(args: FkArgs) -> Result<Outcome> {
    let rig = load_rig(&args.rig)?;
    let mut q = [
        args.waist,
        args.shoulder,
        args.elbow,
        args.wrist_angle,
        args.wrist_rotate,
    ];
    if args.deg {
        q = q.map(f64::to_radians);
    }
    let q = Joints(q);
    let mut planner = Planner::new(&rig)?;
    let fk = planner.model().fk(&q)?;
    let bed_from_dish = planner.workcell().bed_from_base() * fk.base_from_dish;
    let collision = planner.workcell().check_pose(&fk).err();
    let out = FkOut {
        joint_names: JOINT_NAMES,
        joints_rad: q.0,
        ee_gripper_in_base: PoseOut::new(&fk.base_from_ee),
        dish_in_base: PoseOut::new(&fk.base_from_dish),
        dish_in_bed: PoseOut::new(&bed_from_dish),
        collision,
    };
    if args.json {
        json(&out)?;
    } else {
        let deg = |r: f64| r.to_degrees();
        let e = &out.ee_gripper_in_base;
        say!(
            "ee_gripper_link (base frame): {} m  pitch {:.1} deg  roll {:.1} deg",
            xyz(e.position_m),
            deg(e.pitch_rad),
            deg(e.roll_rad)
        )?;
        say!(
            "dish centre (base frame):     {} m",
            xyz(out.dish_in_base.position_m)
        )?;
        say!(
            "dish centre (bed frame):      {} m",
            xyz(out.dish_in_bed.position_m)
        )?;
        match &out.collision {
            None => say!("clearance: ok")?,
            Some(c) => say!("clearance: {c}")?,
        }
    }
    Ok(Outcome::Done)
}

#[derive(Serialize)]
struct IkOut {
    reachable: bool,
    frame: &'static str,
    target_m: [f64; 3],
    target_in_bed_m: [f64; 3],
    #[serde(skip_serializing_if = "Option::is_none")]
    joint_names: Option<[&'static str; 5]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    joints_rad: Option<[f64; 5]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    position_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    unreachable: Option<Unreachable>,
}

fn ik(args: IkArgs) -> Result<Outcome> {
    let rig = load_rig(&args.rig)?;
    let mut planner = Planner::new(&rig)?;
    let target = [args.x, args.y, args.z];
    let in_bed = match args.frame {
        Frame::Bed => target,
        Frame::Base => {
            let p = planner.workcell().bed_from_base() * Point3::from(target);
            [p.x, p.y, p.z]
        }
    };
    let frame = match args.frame {
        Frame::Bed => "bed",
        Frame::Base => "base",
    };
    let result = planner.reach(in_bed, &Joints::HOME);
    let mut out = IkOut {
        reachable: result.is_ok(),
        frame,
        target_m: target,
        target_in_bed_m: in_bed,
        joint_names: None,
        joints_rad: None,
        position_error_m: None,
        unreachable: None,
    };
    match result {
        Ok(q) => {
            let (dish, _) = planner.dish_in_bed(&q)?;
            let err = ((dish[0] - in_bed[0]).powi(2)
                + (dish[1] - in_bed[1]).powi(2)
                + (dish[2] - in_bed[2]).powi(2))
            .sqrt();
            out.joint_names = Some(JOINT_NAMES);
            out.joints_rad = Some(q.0);
            out.position_error_m = Some(err);
            if args.json {
                json(&out)?;
            } else {
                for (name, v) in JOINT_NAMES.iter().zip(q.0) {
                    say!("{name:>12}  {v:+.5} rad  {:+8.2} deg", v.to_degrees())?;
                }
                say!("FK check: dish within {:.2e} m of the target", err)?;
            }
            Ok(Outcome::Done)
        }
        Err(reason) => {
            tell!("unreachable: {} ({frame} frame)", reason);
            out.unreachable = Some(reason);
            if args.json {
                json(&out)?;
            }
            Ok(Outcome::Refused)
        }
    }
}
