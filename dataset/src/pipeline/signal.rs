//! One trial's recording -> every array's aligned, preprocessed signal, with the source pose and
//! the phase of each grid sample (DESIGN section 7, steps 1-2): what the `samples` table holds
//! and the windows are cut from.
//!
//! The baseline of each array is taken once, from the segment that holds the clean air just
//! before `present`, and subtracted from all its segments; an array without those samples (or
//! with no segment long enough to filter) is reported unusable, not guessed.

use super::preprocess::{GRID_NS, Segment, align, savgol_rows, trailing_mean_rows};
use crate::config::PreprocessConfig;
use crate::recording::{EventKind, Phase, Recording};
use crate::store::rows::features;
use crate::store::table::{arrow_err, samples_schema};
use crate::{DatasetError, Result};
use arrow::array::{
    ArrayRef, BooleanArray, Float64Array, StringArray, TimestampNanosecondArray, UInt8Array,
    UInt32Array,
};
use arrow::record_batch::RecordBatch;
use scensory_labeling::{GAS_CHANNELS, Timestamp};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// One continuous run of an array's samples on the 100 ms grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Grid time of the first row.
    pub start: Timestamp,
    /// The nine channels as received (interpolated across short gaps).
    pub raw: Vec<[f64; 9]>,
    /// The seven gas channels smoothed and baseline-subtracted.
    pub gas: Vec<[f64; GAS_CHANNELS]>,
    /// Rows filled by interpolation.
    pub interpolated: Vec<bool>,
    /// The dish centre in `bed` nearest in time (m), if the recording has poses.
    pub source_m: Vec<Option<[f64; 3]>>,
    /// The phase in force, if any.
    pub phase: Vec<Option<Phase>>,
}

impl Series {
    /// Grid time of row `i`.
    pub fn time(&self, i: usize) -> Timestamp {
        self.start.plus_ns(i as u64 * GRID_NS)
    }
}

/// One array's preprocessed trial.
#[derive(Debug, Clone, PartialEq)]
pub struct ArraySignal {
    /// Array id.
    pub array_id: u8,
    /// Its segments, in time order (those long enough to filter).
    pub segments: Vec<Series>,
    /// Segments dropped for being shorter than the filter window.
    pub short_segments: usize,
    /// The subtracted baseline per gas channel.
    pub baseline: [f64; GAS_CHANNELS],
}

/// A trial's preprocessed arrays, and the arrays that could not be used and why.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSignal {
    /// Usable arrays, by id.
    pub arrays: Vec<ArraySignal>,
    /// Arrays left out, with the reason.
    pub unusable: Vec<(u8, String)>,
    /// When `present` began.
    pub present: Timestamp,
}

/// Phase intervals from the recording's events: (start, end, phase).
fn phase_spans(rec: &Recording) -> Vec<(Timestamp, Timestamp, Phase)> {
    let mut spans = Vec::new();
    let mut open: Option<(Timestamp, Phase)> = None;
    for (t, e) in &rec.events {
        let Some(p) = e.trial_phase() else {
            continue;
        };
        match e.event_kind() {
            Some(EventKind::PhaseStart) => {
                if let Some((s, q)) = open.take() {
                    spans.push((s, *t, q));
                }
                open = Some((*t, p));
            }
            Some(EventKind::PhaseEnd) => {
                if let Some((s, q)) = open.take() {
                    spans.push((s, *t, q));
                }
            }
            _ => {}
        }
    }
    if let Some((s, q)) = open {
        spans.push((s, Timestamp::from_ns(u64::MAX), q));
    }
    spans
}

fn phase_at(spans: &[(Timestamp, Timestamp, Phase)], t: Timestamp) -> Option<Phase> {
    spans
        .iter()
        .rev()
        .find(|(s, e, _)| *s <= t && t < *e)
        .map(|s| s.2)
}

fn nearest_pose(poses: &[(Timestamp, [f64; 3])], t: Timestamp) -> Option<[f64; 3]> {
    let i = poses.partition_point(|(pt, _)| *pt < t);
    let after = poses.get(i);
    let before = i.checked_sub(1).and_then(|j| poses.get(j));
    match (before, after) {
        (Some(b), Some(a)) => Some(if t.seconds_since(b.0) <= a.0.seconds_since(t) {
            b.1
        } else {
            a.1
        }),
        (Some(x), None) | (None, Some(x)) => Some(x.1),
        (None, None) => None,
    }
}

/// Preprocesses every array of `rec` (read from `file`, for errors).
pub fn trial_signal(rec: &Recording, file: &Path, s: &PreprocessConfig) -> Result<TrialSignal> {
    let spans = phase_spans(rec);
    let present = spans
        .iter()
        .find(|sp| sp.2 == Phase::Present)
        .map(|sp| sp.0)
        .ok_or_else(|| DatasetError::Format {
            file: file.to_path_buf(),
            message: "no `present` phase: the trial never presented its sample".into(),
        })?;
    let mut by_array: BTreeMap<u8, Vec<(Timestamp, [f64; 9])>> = BTreeMap::new();
    for (t, m) in &rec.samples {
        by_array
            .entry(m.array_id)
            .or_default()
            .push((*t, m.values()));
    }
    let expected: Vec<u8> = rec
        .rig
        .as_ref()
        .map(|r| r.arrays.iter().map(|a| a.id).collect())
        .unwrap_or_else(|| by_array.keys().copied().collect());
    let max_gap_cells = s.max_gap_cells();
    let present_cell = present.as_ns() / GRID_NS;
    let mut out = TrialSignal {
        arrays: Vec::new(),
        unusable: Vec::new(),
        present,
    };
    for id in expected {
        let Some(samples) = by_array.get(&id) else {
            out.unusable
                .push((id, "no samples in the recording".into()));
            continue;
        };
        let mut short = 0;
        let mut filtered: Vec<(Segment, Vec<[f64; GAS_CHANNELS]>)> = Vec::new();
        for seg in align(samples, max_gap_cells) {
            let x: Vec<[f64; GAS_CHANNELS]> = seg
                .values
                .iter()
                .map(|r| std::array::from_fn(|c| r[c]))
                .collect();
            match savgol_rows(&trailing_mean_rows(&x, s.mean_samples), s.savgol_window) {
                Some(gas) => filtered.push((seg, gas)),
                None => short += 1,
            }
        }
        // The baseline: the segment that holds the cells just before `present`.
        let mut baseline = None;
        for (seg, gas) in &filtered {
            let first = seg.start.as_ns() / GRID_NS;
            let last = first + seg.values.len() as u64;
            let Some(before) = present_cell.checked_sub(first) else {
                continue;
            };
            if before >= s.baseline_samples as u64 && present_cell <= last {
                let before = before as usize;
                let n = s.baseline_samples;
                baseline = Some(std::array::from_fn(|c| {
                    gas[before - n..before].iter().map(|r| r[c]).sum::<f64>() / n as f64
                }));
            }
        }
        let Some(baseline) = baseline else {
            out.unusable.push((
                id,
                format!(
                    "no {} filtered samples just before `present` (a gap there, or a segment shorter than {})",
                    s.baseline_samples, s.savgol_window
                ),
            ));
            continue;
        };
        let segments = filtered
            .into_iter()
            .map(|(seg, mut gas)| {
                for row in &mut gas {
                    for (v, b) in row.iter_mut().zip(&baseline) {
                        *v -= b;
                    }
                }
                let times: Vec<Timestamp> = (0..seg.values.len()).map(|i| seg.time(i)).collect();
                Series {
                    start: seg.start,
                    source_m: times.iter().map(|&t| nearest_pose(&rec.poses, t)).collect(),
                    phase: times.iter().map(|&t| phase_at(&spans, t)).collect(),
                    raw: seg.values,
                    gas,
                    interpolated: seg.interpolated,
                }
            })
            .collect();
        out.arrays.push(ArraySignal {
            array_id: id,
            segments,
            short_segments: short,
            baseline,
        });
    }
    Ok(out)
}

/// The rows of `signal` as a batch of [`samples_schema`].
pub(crate) fn samples_batch(
    trial_id: &str,
    signal: &TrialSignal,
    file: &Path,
) -> Result<RecordBatch> {
    let (mut array, mut segment, mut time, mut phase, mut interp) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut raw, mut gas, mut xs, mut ys, mut zs) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for a in &signal.arrays {
        for (k, s) in a.segments.iter().enumerate() {
            for i in 0..s.raw.len() {
                array.push(a.array_id);
                segment.push(k as u32);
                time.push(i64::try_from(s.time(i).as_ns()).unwrap_or(i64::MAX));
                phase.push(s.phase[i].map(Phase::as_str));
                interp.push(s.interpolated[i]);
                raw.extend(s.raw[i].iter().map(|&v| v as f32));
                gas.extend(s.gas[i].iter().map(|&v| v as f32));
                let p = s.source_m[i];
                xs.push(p.map(|p| p[0]));
                ys.push(p.map(|p| p[1]));
                zs.push(p.map(|p| p[2]));
            }
        }
    }
    let n = array.len();
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from(vec![trial_id; n])),
        Arc::new(UInt8Array::from(array)),
        Arc::new(UInt32Array::from(segment)),
        Arc::new(TimestampNanosecondArray::from(time).with_timezone("UTC")),
        Arc::new(StringArray::from(phase)),
        Arc::new(BooleanArray::from(interp)),
        features(raw, 9, file)?,
        features(gas, 7, file)?,
        Arc::new(Float64Array::from(xs)),
        Arc::new(Float64Array::from(ys)),
        Arc::new(Float64Array::from(zs)),
    ];
    RecordBatch::try_new(samples_schema(), columns).map_err(arrow_err(file))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::preprocess::{savgol, trailing_mean};
    use crate::recording::{msg, ros_time};

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_ns(1_700_000_000_000_000_000 + ms * 1_000_000)
    }

    fn event(ms: u64, kind: &str, phase: &str) -> (Timestamp, msg::TrialEvent) {
        (
            t(ms),
            msg::TrialEvent {
                stamp: ros_time(t(ms)),
                kind: kind.into(),
                phase: phase.into(),
                waypoint: -1,
                ..Default::default()
            },
        )
    }

    fn sample(ms: u64, id: u8, gas: f32) -> (Timestamp, msg::ArraySample) {
        (
            t(ms),
            msg::ArraySample {
                stamp: ros_time(t(ms)),
                array_id: id,
                seq: (ms / 100) as u32,
                gas: [gas; 7],
                humidity: 15.0,
                temperature: 28.0,
            },
        )
    }

    /// 20 s of baseline at 1.0, then `present` at 20 s with the signal at 3.0 for 20 s; array 1
    /// loses 2 s of samples in the middle of `present`; array 2 is silent.
    fn recording() -> Recording {
        let mut rec = Recording {
            events: vec![
                event(0, "phase_start", "baseline"),
                event(20_000, "phase_end", "baseline"),
                event(20_000, "phase_start", "present"),
                event(40_000, "phase_end", "present"),
            ],
            poses: vec![(t(20_000), [0.9, 0.5, 0.2]), (t(30_000), [0.7, 0.5, 0.2])],
            ..Recording::default()
        };
        for ms in (0..40_000).step_by(100) {
            let v = if ms < 20_000 { 1.0 } else { 3.0 };
            rec.samples.push(sample(ms + 7, 0, v));
            if !(29_000..31_000).contains(&ms) {
                rec.samples.push(sample(ms + 7, 1, v));
            }
        }
        rec.rig = Some(crate::recording::RigInfo {
            testbed_m: [1.5, 1.0, 0.6],
            arm_base: crate::recording::PoseInfo {
                position_m: [0.75, 0.5, 0.0],
                yaw_rad: 0.0,
            },
            tool_offset_m: [0.06, 0.0, 0.0],
            arrays: (0..3)
                .map(|id| crate::recording::ArrayInfo {
                    id,
                    position_m: [0.0; 3],
                    yaw_rad: 0.0,
                })
                .collect(),
        });
        rec
    }

    #[test]
    fn baseline_phases_poses_and_gaps() -> Result<()> {
        let out = trial_signal(
            &recording(),
            Path::new("r.mcap"),
            &PreprocessConfig::default(),
        )?;
        assert_eq!(out.present, t(20_000));
        assert_eq!(
            out.unusable,
            [(2, "no samples in the recording".to_string())]
        );
        let a0 = &out.arrays[0];
        assert_eq!(a0.segments.len(), 1);
        // The baseline is the filtered signal's mean over the 5 cells before present (the
        // centred Savitzky-Golay window already sees some of the step there, as in the paper).
        let x: Vec<f64> = (0..400).map(|i| if i < 200 { 1.0 } else { 3.0 }).collect();
        let y = savgol(&trailing_mean(&x, 10), 41).unwrap_or_default();
        let want = y[195..200].iter().sum::<f64>() / 5.0;
        assert!(
            (a0.baseline[0] - want).abs() < 1e-12,
            "{:?} vs {want}",
            a0.baseline
        );
        assert!(want > 1.0 && want < 1.5);
        let s = &a0.segments[0];
        assert_eq!(s.gas.len(), 400);
        assert!((s.gas[100][0] - (1.0 - want)).abs() < 1e-9);
        assert!((s.gas[350][0] - (3.0 - want)).abs() < 1e-9);
        assert_eq!(s.phase[199], Some(Phase::Baseline));
        assert_eq!(s.phase[200], Some(Phase::Present));
        assert_eq!(
            s.source_m[100],
            Some([0.9, 0.5, 0.2]),
            "nearest is the first pose"
        );
        assert_eq!(s.source_m[260], Some([0.7, 0.5, 0.2]));
        // Array 1: a 2 s gap splits it (longer than 0.5 s).
        let a1 = &out.arrays[1];
        assert_eq!(a1.segments.len(), 2);
        assert_eq!(
            a1.segments[1].start,
            Timestamp::from_ns(t(31_000).as_ns() / GRID_NS * GRID_NS)
        );
        Ok(())
    }

    #[test]
    fn no_present_is_an_error_naming_the_file() {
        let mut rec = recording();
        rec.events.retain(|(_, e)| e.phase != "present");
        let e = trial_signal(
            &rec,
            Path::new("d01-s01.mcap"),
            &PreprocessConfig::default(),
        );
        let msg = e.err().map(|e| e.to_string()).unwrap_or_default();
        assert!(
            msg.contains("d01-s01.mcap") && msg.contains("present"),
            "{msg}"
        );
    }

    #[test]
    fn a_gap_right_before_present_leaves_the_array_out() -> Result<()> {
        let mut rec = recording();
        rec.samples
            .retain(|(t0, m)| m.array_id != 0 || !(t(18_000)..t(20_000)).contains(t0));
        let out = trial_signal(&rec, Path::new("r.mcap"), &PreprocessConfig::default())?;
        assert!(
            out.unusable
                .iter()
                .any(|(id, why)| *id == 0 && why.contains("before `present`"))
        );
        assert!(out.arrays.iter().all(|a| a.array_id != 0));
        Ok(())
    }
}
