//! A simulated trial recorded through `dataset::recording`, read back by the stock Python MCAP
//! readers (`mcap`, `mcap-ros2-support`; `.ci/run` installs them) and by our own reader: every
//! channel decodes, arrays stream at 10 Hz, stamps are monotonic, metadata and attachments are
//! there; and a perception log (array samples and predictions) decodes the same way.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_arm::{JOINT_NAMES, Planner, Rig};
use scensory_dataset::recording::{
    AttachmentFile, Mirror, Recorder, Recording, TrialInfo, msg, topic,
};
use scensory_labeling::Timestamp;
use scensory_rig::clock::{Clock, SimClock};
use scensory_rig::{Arm, ArrayLink, Fan, LoadRequest, Operator};
use scensory_sim::{SimConfig, SimRig};
use std::path::Path;
use std::process::Command;

const RIG: &str = include_str!("../examples/rig.toml");

/// Purge 20 s, baseline 10 s, load, two waypoints with 5 s dwell, unload: every phase, every
/// topic, recorded at 10 Hz through the seams.
fn record_trial(path: &Path) -> f64 {
    let rig = Rig::from_toml(RIG).unwrap();
    let start = Timestamp::from_ns(1_765_000_000_000_000_000);
    let clock = SimClock::new(start);
    let sim = SimRig::new(&rig, SimConfig::default(), 3, clock.clone()).unwrap();
    let (mut arm, mut fan, mut op) = (sim.arm(), sim.fan(), sim.operator());
    let mut links = sim.arrays().unwrap();
    let mut planner = Planner::new(&rig).unwrap();
    let trial = TrialInfo {
        campaign: Some("interop".into()),
        simulated: Some(true),
        ..TrialInfo::new("d0-t000", "p513", "", 0)
    };
    let attachments = vec![
        AttachmentFile {
            name: "rig.toml".into(),
            media_type: "application/toml".into(),
            data: RIG.as_bytes().to_vec(),
        },
        AttachmentFile {
            name: "wx200.urdf".into(),
            media_type: "application/xml".into(),
            data: scensory_arm::model::WX200_URDF.as_bytes().to_vec(),
        },
    ];
    let mut rec = Recorder::create(
        path,
        start,
        &trial,
        &scensory_collector::rig_info(&rig),
        &attachments,
        &Mirror::none(),
    )
    .unwrap();
    let event = |kind: &str, phase: &str, waypoint: i32, t: Timestamp| msg::TrialEvent {
        stamp: scensory_dataset::recording::ros_time(t),
        trial_id: "d0-t000".into(),
        kind: kind.into(),
        phase: phase.into(),
        waypoint,
        detail: "{}".into(),
    };
    let mut run_for = |rec: &mut Recorder, seconds: f64, arm: &mut dyn Arm| {
        let end = clock.now().plus_s(seconds);
        while clock.now() < end {
            clock.sleep_until(clock.now().plus_ns(100_000_000));
            for l in links.iter_mut() {
                for s in l.poll().unwrap() {
                    rec.array_sample(s.stamp, s.array_id, s.seq, &s.values)
                        .unwrap();
                }
            }
            let st = arm.state().unwrap();
            rec.joint_state(st.stamp, &JOINT_NAMES, &st.positions.0, &st.velocities)
                .unwrap();
            if let Some(p) = sim.with_world(|w| w.dish_position()).unwrap() {
                rec.source_pose(st.stamp, p).unwrap();
            }
        }
    };
    rec.event(clock.now(), &event("phase_start", "purge", -1, clock.now()))
        .unwrap();
    fan.set(true).unwrap();
    rec.fan(clock.now(), true).unwrap();
    run_for(&mut rec, 20.0, &mut arm);
    fan.set(false).unwrap();
    rec.fan(clock.now(), false).unwrap();
    rec.event(
        clock.now(),
        &event("phase_start", "baseline", -1, clock.now()),
    )
    .unwrap();
    run_for(&mut rec, 10.0, &mut arm);
    rec.event(clock.now(), &event("phase_start", "load", -1, clock.now()))
        .unwrap();
    op.load(&LoadRequest {
        trial_id: "d0-t000".into(),
        species: "p513".into(),
        sample_id: "plate-1".into(),
        culture_age_days: None,
    })
    .unwrap();
    rec.event(
        clock.now(),
        &event("phase_start", "present", -1, clock.now()),
    )
    .unwrap();
    let mut at = rig.park.joints;
    for (i, p) in [[0.95, 0.55, 0.25], [0.75, 0.3, 0.25]]
        .into_iter()
        .enumerate()
    {
        let q = planner.reach(p, &at).unwrap();
        let mv = planner.timed(at, q).unwrap();
        arm.move_to(q, mv.duration_s, mv.accel_s).unwrap();
        run_for(&mut rec, mv.duration_s, &mut arm);
        rec.event(
            clock.now(),
            &event("waypoint_arrive", "present", i as i32, clock.now()),
        )
        .unwrap();
        run_for(&mut rec, 5.0, &mut arm);
        at = q;
    }
    rec.event(
        clock.now(),
        &event("phase_start", "unload", -1, clock.now()),
    )
    .unwrap();
    let back = planner.timed(at, rig.park.joints).unwrap();
    arm.move_to(rig.park.joints, back.duration_s, back.accel_s)
        .unwrap();
    run_for(&mut rec, back.duration_s, &mut arm);
    op.unload().unwrap();
    rec.event(clock.now(), &event("phase_end", "unload", -1, clock.now()))
        .unwrap();
    let seconds = clock.now().seconds_since(start);
    let done = rec.finish().unwrap();
    assert_eq!(done, path);
    seconds
}

/// `tests/interop/check_mcap.py`'s summary of `path`: every message decoded by the stock
/// Python readers.
fn python_readers(path: &Path) -> serde_json::Value {
    let out = Command::new("python3")
        .arg("tests/interop/check_mcap.py")
        .arg(path)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "the Python readers failed (install them with `python3 -m pip install mcap mcap-ros2-support`):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_simulated_trial_decodes_with_the_stock_python_readers() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d0-t000.mcap");
    let seconds = record_trial(&path);
    assert!(path.exists() && !dir.path().join("d0-t000.mcap.part").exists());

    let v = python_readers(&path);
    assert_eq!(v["profile"], "ros2");
    assert_eq!(v["monotonic"], true);
    let counts = &v["counts"];
    for id in 0..6u8 {
        let n = counts[topic::array(id)].as_f64().unwrap();
        let expect = seconds * 10.0;
        assert!(
            (n / expect - 1.0).abs() < 0.01,
            "array {id}: {n} samples in {seconds:.1} s"
        );
        assert_eq!(v["first"][topic::array(id)][0], id);
    }
    for t in [
        topic::JOINT_STATES,
        topic::SOURCE_POSE,
        topic::FAN,
        topic::EVENTS,
        topic::TF_STATIC,
    ] {
        assert!(counts[t].as_u64().unwrap() > 0, "{t}");
    }
    assert_eq!(v["first"][topic::TF_STATIC].as_array().unwrap().len(), 7);
    assert_eq!(v["first"][topic::JOINT_STATES][0], "waist");
    assert_eq!(v["metadata"]["scensory.trial"]["species"], "p513");
    assert_eq!(
        v["metadata"]["scensory.rig"]["arrays"]
            .as_array()
            .unwrap()
            .len(),
        6
    );
    assert_eq!(
        v["attachments"],
        serde_json::json!(["rig.toml", "wx200.urdf"])
    );
    assert!(
        v["chunks"].as_u64().unwrap() >= 5,
        "chunks close at phase boundaries and every 10 s"
    );

    // Our reader agrees.
    let rec = Recording::read(&path).unwrap();
    assert_eq!(
        rec.counts[&topic::array(2)] as u64,
        counts[topic::array(2)].as_u64().unwrap()
    );
    let phases: Vec<&str> = rec
        .events
        .iter()
        .filter(|(_, e)| e.kind == "phase_start")
        .map(|(_, e)| e.phase.as_str())
        .collect();
    assert_eq!(phases, ["purge", "baseline", "load", "present", "unload"]);
    assert_eq!(rec.rig.unwrap().arrays[3].id, 3);
    assert!(
        rec.poses
            .iter()
            .all(|(_, p)| p.iter().all(|x| x.is_finite()))
    );
}

#[test]
fn recordings_are_byte_identical_for_one_seed() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    record_trial(&a);
    record_trial(&b);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn a_perception_log_decodes_with_the_stock_python_readers() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("perceive.mcap");
    let mut log =
        scensory_dataset::recording::PerceptionRecorder::create(&path, &Mirror::none()).unwrap();
    for i in 0..50u32 {
        let t = Timestamp::from_ns(1_000_000_000 + u64::from(i) * 100_000_000);
        log.array_sample(t, 4, i, &[0.5, 0.4, 0.3, 0.2, 0.1, 0.6, 0.02, 41.0, 30.5])
            .unwrap();
        let p = msg::Prediction {
            stamp: scensory_dataset::recording::ros_time(t),
            array_id: 4,
            species: "p513".into(),
            species_probability: 0.75,
            direction_bin: 2,
            // A forest's direction has no probability.
            direction_probability: f32::NAN,
            distance_m: 0.25,
        };
        log.prediction(t, &p).unwrap();
    }
    assert_eq!(log.finish().unwrap(), path);
    let v = python_readers(&path);
    assert_eq!(v["profile"], "ros2");
    assert_eq!(v["counts"][topic::PREDICTIONS], 50);
    assert_eq!(v["counts"][topic::array(4)], 50);
    assert_eq!(
        v["first"][topic::PREDICTIONS],
        serde_json::json!([4, "p513", 0.75, 2, null, 0.25])
    );
    assert_eq!(v["first"][topic::array(4)][1], 0);
}
