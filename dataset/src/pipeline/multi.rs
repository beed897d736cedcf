//! Multi-array windows (DESIGN section 7, steps 3-4): 30 grid cells at which every array of the
//! rig has a sample, all while presenting, labelled in `bed` about the testbed centre, and kept
//! only if the bearing of the mean source position clears the axes by the boundary margin.
//! A trial with any array unusable gives none, and says which.

use super::signal::{Series, TrialSignal};
use super::steps::segment_starts;
use crate::config::WindowConfig;
use crate::recording::{Phase, RigInfo};
use crate::store::manifest::MultiCounts;
use crate::store::rows::MultiWindow;
use scensory_labeling::{BedBins, DirectionBin, Vec3};

/// A trial's multi-array windows, or why there are none.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MultiWindows {
    /// Kept windows, in time order.
    pub windows: Vec<MultiWindow>,
    /// Where each begins in the trial's steps (`steps::steps`), one step per array in rig
    /// order, window after window.
    pub first_steps: Vec<u64>,
    /// Filter counts.
    pub counts: MultiCounts,
    /// Why the trial has no multi-array windows at all (an array missing or unusable).
    pub missing: Option<String>,
}

/// The cells an array covers: one per segment, with the segment and the trial step of its
/// first row.
struct Covered<'a> {
    first: u64,
    last: u64,
    series: &'a Series,
    step: usize,
}

/// The cells an array covers, given its segments and their first steps.
fn coverage<'a>(segments: &'a [Series], starts: &[usize]) -> Vec<Covered<'a>> {
    segments
        .iter()
        .zip(starts)
        .filter_map(|(s, &step)| {
            let first = s.start.as_ns() / super::preprocess::GRID_NS;
            let n = s.raw.len() as u64;
            n.checked_sub(1).map(|k| Covered {
                first,
                last: first + k,
                series: s,
                step,
            })
        })
        .collect()
}

/// Intersects sorted, disjoint interval lists.
fn intersect(a: &[(u64, u64)], b: &[(u64, u64)]) -> Vec<(u64, u64)> {
    let (mut i, mut j, mut out) = (0, 0, Vec::new());
    while let (Some(&(a0, a1)), Some(&(b0, b1))) = (a.get(i), b.get(j)) {
        let (lo, hi) = (a0.max(b0), a1.min(b1));
        if lo <= hi {
            out.push((lo, hi));
        }
        if a1 < b1 { i += 1 } else { j += 1 }
    }
    out
}

/// Cell `cell` of the array whose coverage is `cov`: its segment, row there and trial step.
fn row<'a>(cov: &[Covered<'a>], cell: u64) -> Option<(&'a Series, usize, usize)> {
    let k = cov.partition_point(|c| c.last < cell);
    cov.get(k).filter(|c| c.first <= cell).map(|c| {
        let i = (cell - c.first) as usize;
        (c.series, i, c.step + i)
    })
}

/// Cuts, labels and filters the multi-array windows of `signal`, for the arrays of `rig`.
pub fn multi_windows(signal: &TrialSignal, rig: &RigInfo, s: &WindowConfig) -> MultiWindows {
    let mut out = MultiWindows::default();
    if rig.arrays.len() < 2 {
        out.missing = Some(format!(
            "the rig names {} array; multi-array windows need two or more",
            rig.arrays.len()
        ));
        return out;
    }
    let starts = segment_starts(signal);
    let mut covs = Vec::new();
    for info in &rig.arrays {
        let Some((a, starts)) = signal
            .arrays
            .iter()
            .zip(&starts)
            .find(|(a, _)| a.array_id == info.id)
        else {
            let why = signal
                .unusable
                .iter()
                .find(|(id, _)| *id == info.id)
                .map_or("not in the recording", |(_, why)| why.as_str());
            out.missing = Some(format!("array {} unusable: {why}", info.id));
            return out;
        };
        covs.push(coverage(&a.segments, starts));
    }
    let Some(first) = covs.first() else {
        return out;
    };
    let mut common: Vec<(u64, u64)> = first.iter().map(|c| (c.first, c.last)).collect();
    for c in &covs[1..] {
        let iv: Vec<(u64, u64)> = c.iter().map(|c| (c.first, c.last)).collect();
        common = intersect(&common, &iv);
    }
    let bins = BedBins::testbed_centre(rig.testbed_m);
    let len = s.length as u64;
    for (lo, hi) in common {
        let mut start = lo;
        while len > 0 && start + len - 1 <= hi {
            let cells = start..start + len;
            start += s.stride.max(1) as u64;
            // Every cell is covered by every array (it lies in the intersection), each array's
            // cells by one of its segments.
            let rows: Vec<Vec<(&Series, usize, usize)>> = cells
                .clone()
                .map(|c| covs.iter().filter_map(|cov| row(cov, c)).collect())
                .collect();
            if rows.iter().any(|r| r.len() != covs.len()) {
                continue;
            }
            // The phase and the pose are the trial's, the same in every array's rows.
            let lead: Vec<(&Series, usize)> = rows
                .iter()
                .filter_map(|r| r.first().map(|&(s, i, _)| (s, i)))
                .collect();
            if lead.len() != rows.len()
                || !lead
                    .iter()
                    .all(|(s, i)| s.phase[*i] == Some(Phase::Present))
            {
                continue;
            }
            out.counts.candidates += 1;
            let positions: Option<Vec<Vec3>> = lead
                .iter()
                .map(|(s, i)| s.source_m[*i].map(Vec3::from_array))
                .collect();
            let Some(positions) = positions.filter(|p| p.iter().all(|v| v.is_finite())) else {
                out.counts.no_pose += 1;
                continue;
            };
            let n = positions.len() as f64;
            let mean = positions
                .iter()
                .fold(Vec3::default(), |acc, &p| acc + bins.relative(p))
                * (1.0 / n);
            let bearing = scensory_labeling::bearing_rad(mean);
            let bin = match DirectionBin::from_bearing(bearing) {
                Some(bin) if s.rules.passes_boundary(bearing) => bin,
                _ => {
                    out.counts.boundary += 1;
                    continue;
                }
            };
            let Some(firsts) = rows.first() else {
                continue;
            };
            out.first_steps
                .extend(firsts.iter().map(|&(_, _, step)| step as u64));
            let last = positions.last().copied().unwrap_or_default();
            out.counts.kept += 1;
            out.windows.push(MultiWindow {
                start_ns: cells.start * super::preprocess::GRID_NS,
                end_ns: (cells.end - 1) * super::preprocess::GRID_NS,
                bin,
                bearing_rad: bearing,
                mean_relative_m: mean.to_array(),
                distance_m: bins.relative(last).norm(),
                source_bed_m: last.to_array(),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::signal::ArraySignal;
    use crate::pipeline::steps::{gather, steps};
    use crate::recording::{ArrayInfo, PoseInfo};
    use scensory_labeling::Timestamp;

    const T0: u64 = 1_000_000_000_000;

    fn rig(n: u8) -> RigInfo {
        RigInfo {
            testbed_m: [1.5, 1.0, 0.6],
            arm_base: PoseInfo {
                position_m: [0.75, 0.5, 0.0],
                yaw_rad: 0.0,
            },
            tool_offset_m: [0.06, 0.0, 0.0],
            arrays: (0..n)
                .map(|id| ArrayInfo {
                    id,
                    position_m: [0.0, 0.0, 0.2],
                    yaw_rad: 0.0,
                })
                .collect(),
        }
    }

    /// `n` cells from cell `first`, all presenting, the source at `p`; values encode
    /// (array, cell).
    fn series(id: u8, first: u64, n: usize, p: [f64; 3]) -> Series {
        Series {
            start: Timestamp::from_ns(first * super::super::preprocess::GRID_NS),
            raw: (0..n)
                .map(|i| [f64::from(id) * 1000.0 + i as f64; 9])
                .collect(),
            gas: (0..n)
                .map(|i| [f64::from(id) + i as f64 * 0.5; 7])
                .collect(),
            interpolated: vec![false; n],
            source_m: vec![Some(p); n],
            phase: vec![Some(Phase::Present); n],
        }
    }

    fn signal(segments: Vec<(u8, Vec<Series>)>) -> TrialSignal {
        TrialSignal {
            arrays: segments
                .into_iter()
                .map(|(id, segments)| ArraySignal {
                    array_id: id,
                    segments,
                    short_segments: 0,
                    baseline: [0.0; 7],
                })
                .collect(),
            unusable: Vec::new(),
            present: Timestamp::from_ns(T0),
        }
    }

    #[test]
    fn windows_cover_only_cells_every_array_has() {
        // Source at (1.0, 0.75): relative (0.25, 0.25) about the centre (0.75, 0.5): 45 deg,
        // front-left, distance sqrt(0.125) in the plane (z 0.2 off the floor origin too).
        let p = [1.0, 0.75, 0.2];
        let base = T0 / super::super::preprocess::GRID_NS;
        // Array 0: cells 0..100; array 1: 10..60 and 70..100 (a long gap).
        let sig = signal(vec![
            (0, vec![series(0, base, 100, p)]),
            (
                1,
                vec![series(1, base + 10, 50, p), series(1, base + 70, 30, p)],
            ),
        ]);
        let m = multi_windows(&sig, &rig(2), &WindowConfig::default());
        assert_eq!(m.missing, None);
        // Common runs: 10..=59 (50 cells: starts 10, 20, 30) and 70..=99 (30 cells: start 70).
        let starts: Vec<u64> = m
            .windows
            .iter()
            .map(|w| (w.start_ns - T0) / 100_000_000)
            .collect();
        assert_eq!(starts, [10, 20, 30, 70]);
        assert_eq!(m.counts.kept, 4);
        let w = &m.windows[0];
        assert_eq!(w.bin, DirectionBin::FrontLeft);
        assert!((w.bearing_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!((w.distance_m - (0.125f64 + 0.04).sqrt()).abs() < 1e-12);
        // The trial's steps: array 0's 100, then array 1's 50 and 30. Each window begins at its
        // first cell's step in each array.
        assert_eq!(m.first_steps, [10, 100, 20, 110, 30, 120, 70, 150]);
        // 30 x 2 x 9, time-major then array: row 0 = array 0 cell 10, then array 1 cell 10.
        let features = gather(&steps(&sig), &m.first_steps[..2], 2, 30).unwrap_or_default();
        assert_eq!(features.len(), 30 * 2 * 9);
        assert_eq!(features[0], 5.0);
        assert_eq!(features[7], 10.0);
        assert_eq!(features[9], 1.0);
        assert_eq!(features[9 + 7], 1000.0);
        assert_eq!(features[18], 5.5);
    }

    #[test]
    fn axis_bearings_and_missing_arrays_give_no_windows() {
        let base = T0 / super::super::preprocess::GRID_NS;
        // On the centre's x axis: boundary.
        let at = [1.2, 0.5, 0.2];
        let sig = signal(vec![
            (0, vec![series(0, base, 60, at)]),
            (1, vec![series(1, base, 60, at)]),
        ]);
        let m = multi_windows(&sig, &rig(2), &WindowConfig::default());
        assert!(m.windows.is_empty());
        assert_eq!((m.counts.candidates, m.counts.boundary), (4, 4));
        let m = multi_windows(&sig, &rig(1), &WindowConfig::default());
        assert!(m.missing.is_some_and(|w| w.contains("names 1 array")));
        let mut sig = signal(vec![(0, vec![series(0, base, 60, [1.0, 0.75, 0.2])])]);
        sig.unusable.push((1, "no samples in the recording".into()));
        let m = multi_windows(&sig, &rig(2), &WindowConfig::default());
        assert!(m.windows.is_empty());
        assert_eq!(
            m.missing.as_deref(),
            Some("array 1 unusable: no samples in the recording")
        );
    }
}
