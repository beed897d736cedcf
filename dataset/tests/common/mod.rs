//! Fixtures shared by the dataset crate's integration tests: a six-array rig and synthetic
//! trial recordings with known poses, written through the real recorder.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use scensory_dataset::recording::{
    ArrayInfo, Mirror, PoseInfo, Recorder, RigInfo, TrialInfo, msg, ros_time,
};
use scensory_labeling::Timestamp;
use std::path::{Path, PathBuf};

const T0: u64 = 1_800_000_000_000_000_000;
const CENTRE: [f64; 2] = [0.75, 0.5];

/// Six arrays on a 0.4 m circle about the testbed centre, each facing it.
pub fn rig() -> RigInfo {
    RigInfo {
        testbed_m: [1.5, 1.0, 0.6],
        arm_base: PoseInfo {
            position_m: [0.75, 0.0, 0.0],
            yaw_rad: 0.0,
        },
        tool_offset_m: [0.06, 0.0, 0.0],
        arrays: (0..6u8)
            .map(|id| {
                let a = f64::from(id) * std::f64::consts::PI / 3.0 + 0.3;
                ArrayInfo {
                    id,
                    position_m: [CENTRE[0] + 0.4 * a.cos(), CENTRE[1] + 0.4 * a.sin(), 0.2],
                    yaw_rad: a + std::f64::consts::PI,
                }
            })
            .collect(),
    }
}

/// A trial: 30 s of baseline, then 120 s presenting at three points held 40 s each; the gas
/// rises near the dish. `skip` names an array that never reports.
pub fn write_trial(dir: &Path, id: &str, day: u32, species: &str, skip: Option<u8>) -> PathBuf {
    let trial = TrialInfo::new(id, species, &format!("{species}-a"), day);
    write_recording(&dir.join(format!("{id}.mcap")), &trial, skip)
}

/// [`write_trial`]'s recording at `path`, with `trial` as its metadata.
pub fn write_recording(path: &Path, trial: &TrialInfo, skip: Option<u8>) -> PathBuf {
    let (id, day) = (trial.trial_id.as_str(), trial.day);
    let rig = rig();
    let start = Timestamp::from_ns(T0 + u64::from(day) * 86_400_000_000_000);
    let mut r = Recorder::create(path, start, trial, &rig, &[], &Mirror::none()).unwrap();
    let at = |s: f64| start.plus_ns((s * 1e9) as u64);
    let event = |kind: &str, phase: &str, t: Timestamp| msg::TrialEvent {
        stamp: ros_time(t),
        kind: kind.into(),
        phase: phase.into(),
        waypoint: -1,
        ..Default::default()
    };
    r.event(at(0.0), &event("phase_start", "baseline", at(0.0)))
        .unwrap();
    let seed = id.bytes().map(f64::from).sum::<f64>();
    let points = [
        [0.55 + seed % 7.0 * 0.01, 0.35, 0.2],
        [0.95, 0.62 + seed % 5.0 * 0.01, 0.2],
        [0.62, 0.68, 0.2],
    ];
    for k in 0..1500u64 {
        let s = k as f64 / 10.0;
        let t = at(s);
        if k == 300 {
            r.event(t, &event("phase_end", "baseline", t)).unwrap();
            r.event(t, &event("phase_start", "present", t)).unwrap();
        }
        let dish = (k >= 300).then(|| points[((k - 300) / 400).min(2) as usize]);
        let p = dish.unwrap_or([0.75, 0.05, 0.3]);
        r.source_pose(t, p).unwrap();
        for a in &rig.arrays {
            if Some(a.id) == skip {
                continue;
            }
            let d = ((p[0] - a.position_m[0]).powi(2) + (p[1] - a.position_m[1]).powi(2)).sqrt();
            let odour = if dish.is_some() {
                (-3.0 * d).exp()
            } else {
                0.0
            };
            let values: [f64; 9] = std::array::from_fn(|c| match c {
                7 => 21.0,
                8 => 28.0,
                _ => {
                    1.0 + odour * (1.0 + c as f64 * 0.1)
                        + 0.01 * ((k as f64 + seed) * 0.7 + c as f64).sin()
                }
            });
            r.array_sample(t.plus_ns(3_000_000), a.id, k as u32, &values)
                .unwrap();
        }
    }
    let end = at(150.0);
    r.event(end, &event("phase_end", "present", end)).unwrap();
    r.finish().unwrap()
}
