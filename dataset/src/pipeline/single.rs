//! Single-array windows (DESIGN section 7, steps 3-4): 30 consecutive grid samples of one array
//! while the sample is presented, labelled in that array's frame by `labeling`, and kept only if
//! the source was still (less than 5 cm over the 7 s ending at the window's last sample), its mean
//! distance lies in (0.1, 0.65) m and its bearing is more than 10 deg from the array's axes.
//! Every drop is counted by reason, per array.

use super::signal::{Series, TrialSignal};
use super::steps::{segment_starts, step};
use crate::config::WindowConfig;
use crate::recording::{Phase, RigInfo};
use crate::store::manifest::FilterCounts;
use crate::store::rows::SingleWindow;
use crate::store::table::FEATURES;
use scensory_labeling::{ArrayPose, Vec3, WindowLabel};
use std::collections::BTreeMap;

/// A trial's kept single-array windows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SingleWindows {
    /// Their labels, array after array, each array's in time order.
    pub windows: Vec<SingleWindow>,
    /// Where each begins in the trial's steps (`steps::steps`).
    pub first_steps: Vec<u64>,
    /// Filter counts, per array.
    pub counts: BTreeMap<u8, FilterCounts>,
}

/// Cuts, labels and filters the single-array windows of `signal`, using the array poses of
/// `rig`. Arrays the rig does not name are skipped.
pub fn single_windows(signal: &TrialSignal, rig: &RigInfo, s: &WindowConfig) -> SingleWindows {
    let mut out = SingleWindows::default();
    for (a, starts) in signal.arrays.iter().zip(segment_starts(signal)) {
        let Some(info) = rig.arrays.iter().find(|r| r.id == a.array_id) else {
            continue;
        };
        let pose = ArrayPose::new(a.array_id, Vec3::from_array(info.position_m), info.yaw_rad);
        // Every array the rig names is counted, even one without a window.
        out.counts.entry(a.array_id).or_default();
        for (seg, first) in a.segments.iter().zip(starts) {
            cut(seg, first, &pose, s, &mut out);
        }
    }
    out
}

/// A window cut from a recording without labels (what `predict` applies a model to): no source
/// pose is needed and no label filter applies.
#[derive(Debug, Clone, PartialEq)]
pub struct UnlabelledWindow {
    /// Array id.
    pub array_id: u8,
    /// Grid time of the first sample (ns).
    pub start_ns: u64,
    /// Grid time of the last sample (ns).
    pub end_ns: u64,
    /// `length x 9` values, time-major, as [`SingleWindow::features`] (unshifted).
    pub features: Vec<f32>,
    /// Its index among the windows a build keeps of the trial (so its row's `window_id`,
    /// [`crate::store::rows::single_window_id`]), when the build keeps it: see
    /// [`crate::cut_recording`].
    pub kept_index: Option<usize>,
}

/// Every window of every usable array of `signal` cut as [`single_windows`] cuts them (length,
/// stride, all rows presenting), without labelling or filtering them.
pub fn unlabelled_windows(signal: &TrialSignal, s: &WindowConfig) -> Vec<UnlabelledWindow> {
    let mut out = Vec::new();
    for a in &signal.arrays {
        for seg in &a.segments {
            for rows in presenting(seg, s) {
                out.push(UnlabelledWindow {
                    array_id: a.array_id,
                    start_ns: seg.time(*rows.start()).as_ns(),
                    end_ns: seg.time(*rows.end()).as_ns(),
                    features: window_features(seg, rows),
                    kept_index: None,
                });
            }
        }
    }
    out
}

/// The row ranges of `seg` that make a window: `s.length` rows every `s.stride`, every row in
/// the `present` phase.
fn presenting<'a>(
    seg: &'a Series,
    s: &WindowConfig,
) -> impl Iterator<Item = std::ops::RangeInclusive<usize>> + 'a {
    let (n, length) = (seg.raw.len(), s.length);
    let starts = if length == 0 || n < length {
        0..0
    } else {
        0..n - length + 1
    };
    starts
        .step_by(s.stride.max(1))
        .map(move |start| start..=start + length - 1)
        .filter(move |rows| {
            seg.phase[rows.clone()]
                .iter()
                .all(|p| *p == Some(Phase::Present))
        })
}

/// The features of `rows`: the seven gas channels as filtered, humidity and temperature as
/// received, step after step.
fn window_features(seg: &Series, rows: std::ops::RangeInclusive<usize>) -> Vec<f32> {
    let mut features = Vec::with_capacity(rows.clone().count() * FEATURES);
    for i in rows {
        features.extend(step(seg, i));
    }
    features
}

/// Cuts segment `seg` (whose first step is step `first` of the trial) into `out`.
fn cut(seg: &Series, first: usize, pose: &ArrayPose, s: &WindowConfig, out: &mut SingleWindows) {
    let c = out.counts.entry(pose.id).or_default();
    let n = seg.raw.len();
    let times: Vec<u64> = (0..n).map(|i| seg.time(i).as_ns()).collect();
    let positions: Vec<Vec3> = seg
        .source_m
        .iter()
        .map(|p| p.map_or(Vec3::new(f64::NAN, f64::NAN, f64::NAN), Vec3::from_array))
        .collect();
    for rows in presenting(seg, s) {
        let end = *rows.end();
        c.candidates += 1;
        // Also false where the series does not reach 7 s back or a pose is missing.
        if !s
            .rules
            .stable_pose
            .is_stable(&times, &positions, end)
            .unwrap_or(false)
        {
            c.unstable += 1;
            continue;
        }
        let Ok(label) = WindowLabel::from_samples(pose, &positions[rows.clone()]) else {
            c.unstable += 1;
            continue;
        };
        if !s.rules.distance_band.contains(label.mean_distance_m) {
            c.out_of_band += 1;
            continue;
        }
        let bin = match label.bin {
            Some(bin) if s.rules.passes_boundary(label.bearing_rad) => bin,
            _ => {
                c.boundary += 1;
                continue;
            }
        };
        c.kept += 1;
        out.first_steps.push((first + *rows.start()) as u64);
        out.windows.push(SingleWindow {
            array_id: pose.id,
            start_ns: times[end + 1 - s.length],
            end_ns: times[end],
            label,
            bin,
            source_bed_m: positions[end].to_array(),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::signal::{ArraySignal, TrialSignal};
    use crate::pipeline::steps::{gather, steps};
    use crate::recording::{ArrayInfo, PoseInfo};
    use scensory_labeling::DirectionBin;
    use scensory_labeling::Timestamp;

    fn rig() -> RigInfo {
        RigInfo {
            testbed_m: [1.5, 1.0, 0.6],
            arm_base: PoseInfo {
                position_m: [0.75, 0.5, 0.0],
                yaw_rad: 0.0,
            },
            tool_offset_m: [0.06, 0.0, 0.0],
            // Array 0 at (1.15, 0.5, 0.2) facing -x (yaw 180 deg): local x = -(bed x - 1.15).
            arrays: vec![ArrayInfo {
                id: 0,
                position_m: [1.15, 0.5, 0.2],
                yaw_rad: std::f64::consts::PI,
            }],
        }
    }

    /// 30 s presenting: the dish sits at `a` for 15 s, then jumps to `b`.
    fn signal(a: [f64; 3], b: [f64; 3]) -> TrialSignal {
        let n = 300;
        let series = Series {
            start: Timestamp::from_ns(1_000_000_000_000),
            raw: (0..n).map(|i| [i as f64; 9]).collect(),
            gas: (0..n).map(|i| [i as f64 + 0.5; 7]).collect(),
            interpolated: vec![false; n],
            source_m: (0..n).map(|i| Some(if i < 150 { a } else { b })).collect(),
            phase: (0..n)
                .map(|i| {
                    Some(if i < 20 {
                        Phase::Baseline
                    } else {
                        Phase::Present
                    })
                })
                .collect(),
        };
        TrialSignal {
            arrays: vec![ArraySignal {
                array_id: 0,
                segments: vec![series],
                short_segments: 0,
                baseline: [0.0; 7],
            }],
            unusable: Vec::new(),
            present: Timestamp::from_ns(1_002_000_000_000),
        }
    }

    #[test]
    fn labels_and_filters_by_hand() {
        // At (0.85, 0.35, 0.2): local (0.30, 0.15, 0) (yaw 180: x' = -(dx), y' = -(dy)),
        // bearing atan2(0.15, 0.30) = 26.6 deg, bin 1 (front-left), distance sqrt(0.1125).
        let sig = signal([0.85, 0.35, 0.2], [0.85, 0.5, 0.2]);
        let s = WindowConfig::default();
        let cut = single_windows(&sig, &rig(), &s);
        let (w, c) = (&cut.windows, cut.counts[&0]);
        // Windows start every 10 samples; the first presenting one starts at 20.
        assert_eq!(c.candidates, 26);
        assert_eq!(
            c.candidates,
            c.unstable + c.out_of_band + c.boundary + c.kept
        );
        // Stable needs 7 s (70 samples) of stillness behind the last sample: from index 69 on,
        // and again 70 samples after the jump at 150. On the axis (y' = 0) after the jump: boundary.
        let first = &w[0];
        assert_eq!(first.end_ns, 1_000_000_000_000 + 79 * 100_000_000);
        assert_eq!(first.bin, DirectionBin::FrontLeft);
        assert!((first.label.bearing_rad - 0.15f64.atan2(0.30)).abs() < 1e-12);
        assert!((first.label.target_distance_m - 0.1125f64.sqrt()).abs() < 1e-12);
        assert!(
            w.iter()
                .all(|x| x.end_ns < 1_000_000_000_000 + 150 * 100_000_000)
        );
        assert!(c.boundary > 0, "{c:?}");
        // Features: 30 rows x 9, time-major; gas preprocessed, humidity/temperature raw.
        assert_eq!(cut.first_steps[0], 50);
        let features = gather(&steps(&sig), &cut.first_steps[..1], 1, 30).unwrap_or_default();
        assert_eq!(features.len(), 270);
        assert_eq!(features[0], 50.5);
        assert_eq!(features[7], 50.0);
        assert_eq!(features[9], 51.5);
        for x in w {
            assert!(s.rules.passes_boundary(x.label.bearing_rad));
            assert!(s.rules.distance_band.contains(x.label.mean_distance_m));
        }
    }

    #[test]
    fn too_far_is_out_of_band() {
        // 0.7 m from the array.
        let sig = signal([0.45, 0.45, 0.2], [0.45, 0.45, 0.2]);
        let cut = single_windows(&sig, &rig(), &WindowConfig::default());
        assert!(cut.windows.is_empty() && cut.first_steps.is_empty());
        assert!(cut.counts[&0].out_of_band > 0);
    }

    #[test]
    fn unlabelled_windows_are_every_candidate_and_hold_the_kept_ones() {
        let sig = signal([0.85, 0.35, 0.2], [0.85, 0.5, 0.2]);
        let s = WindowConfig::default();
        let kept = single_windows(&sig, &rig(), &s);
        let all = unlabelled_windows(&sig, &s);
        // Every presenting window, filtered or not, with no poses needed.
        assert_eq!(all.len() as u64, kept.counts[&0].candidates);
        assert_eq!(all[0].start_ns, 1_000_000_000_000 + 20 * 100_000_000);
        let steps = steps(&sig);
        for (k, first) in kept.windows.iter().zip(&kept.first_steps) {
            let same = all
                .iter()
                .find(|u| u.start_ns == k.start_ns && u.array_id == k.array_id);
            let features = gather(&steps, &[*first], 1, s.length);
            assert_eq!(same.map(|u| u.features.clone()), features);
        }
        let mut blind = sig.clone();
        for seg in &mut blind.arrays[0].segments {
            seg.source_m.iter_mut().for_each(|p| *p = None);
        }
        assert_eq!(unlabelled_windows(&blind, &s), all);
    }
}
