//! Recorder throughput against the rig's real data rate (budget, DESIGN section 9: at least
//! 100x). One simulated hour of a trial's streams: six arrays at 10 Hz, joint states and the
//! source pose at 10 Hz, a phase event a minute, written to a real file with zstd chunks.
//!
//! Run: `cargo bench -p scensory-dataset --bench recording`.
#![allow(clippy::print_stdout)]

use scensory_dataset::recording::{
    ArrayInfo, EventKind, Mirror, Phase, PoseInfo, Recorder, RigInfo, TrialInfo, msg,
};
use scensory_labeling::Timestamp;
use std::time::Instant;

const JOINTS: [&str; 5] = ["waist", "shoulder", "elbow", "wrist_angle", "wrist_rotate"];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rig = RigInfo {
        testbed_m: [1.5, 1.0, 0.6],
        arm_base: PoseInfo {
            position_m: [0.75, 0.5, 0.0],
            yaw_rad: 0.0,
        },
        tool_offset_m: [0.06, 0.0, 0.0],
        arrays: (0..6u8)
            .map(|id| ArrayInfo {
                id,
                position_m: [0.3 + 0.15 * f64::from(id), 0.5, 0.2],
                yaw_rad: 0.0,
            })
            .collect(),
    };
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("bench.mcap");
    let start = Timestamp::from_ns(1_765_000_000_000_000_000);
    let seconds = 3600u64;
    let ticks = seconds * 10;
    let wall = Instant::now();
    let mut rec = Recorder::create(
        &path,
        start,
        &TrialInfo::new("bench", "bench", "", 0),
        &rig,
        &[],
        &Mirror::none(),
    )?;
    for n in 0..ticks {
        let t = start.plus_ns(n * 100_000_000);
        let x = n as f64 * 1e-3;
        for id in 0..6u8 {
            let v = [
                0.4 + x.sin(),
                0.2,
                0.5,
                0.6,
                0.4,
                0.3,
                12.0,
                15.0 + x.cos(),
                30.0,
            ];
            rec.array_sample(t, id, n as u32, &v)?;
        }
        let q = [x.sin(), -1.0, 1.2, 0.3, 0.0];
        rec.joint_state(t, &JOINTS, &q, &[0.0; 5])?;
        rec.source_pose(t, [0.9, 0.5 + 0.1 * x.sin(), 0.25])?;
        if n % 600 == 0 {
            let e = msg::TrialEvent::new(
                t,
                "bench",
                EventKind::PhaseStart,
                Phase::Present,
                None,
                &serde_json::json!({}),
            );
            rec.event(t, &e)?;
        }
    }
    let (messages, bytes) = (rec.messages(), rec.message_bytes());
    let path = rec.finish()?;
    let secs = wall.elapsed().as_secs_f64();
    let file = std::fs::metadata(&path)?.len();
    let real_rate = messages as f64 / seconds as f64;
    println!(
        "recorder, one simulated hour of a trial ({messages} messages, {:.1} MB encoded, {:.1} MB on disk)",
        bytes as f64 / 1e6,
        file as f64 / 1e6
    );
    println!(
        "  {:.0} messages/s, {:.1} MB/s encoded, in {secs:.2} s: {:.0}x the rig's real rate ({real_rate:.0} messages/s)",
        messages as f64 / secs,
        bytes as f64 / 1e6 / secs,
        messages as f64 / secs / real_rate
    );
    Ok(())
}
