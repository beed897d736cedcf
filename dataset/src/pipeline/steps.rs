//! A trial's steps: every grid step of every usable array, in `samples` order (array, segment,
//! step), as the windows read it: nine float32 values, the seven filtered gas channels and
//! humidity and temperature as received. A kept window is its first step in each array it
//! reads, and its features are gathered from the steps only when the second pass writes it.
//! Windows overlap (by default 30 steps every 10, so a step is in three windows of each of its
//! array's tables), so the build spills a trial's steps once rather than every window's features.

use super::signal::{Series, TrialSignal};
use crate::store::table::FEATURES;

/// Step `i` of `seg` as a window reads it.
pub(crate) fn step(seg: &Series, i: usize) -> [f32; FEATURES] {
    let mut out = [0.0; FEATURES];
    for (o, &v) in out.iter_mut().zip(&seg.gas[i]) {
        *o = v as f32;
    }
    out[FEATURES - 2] = seg.raw[i][7] as f32;
    out[FEATURES - 1] = seg.raw[i][8] as f32;
    out
}

/// Every step of `signal`, `FEATURES` values each, in `samples` order.
pub(crate) fn steps(signal: &TrialSignal) -> Vec<f32> {
    let mut out = Vec::new();
    for a in &signal.arrays {
        for seg in &a.segments {
            out.reserve(seg.raw.len() * FEATURES);
            for i in 0..seg.raw.len() {
                out.extend(step(seg, i));
            }
        }
    }
    out
}

/// The index in [`steps`] of the first step of each segment, by array (in `signal`'s order).
pub(crate) fn segment_starts(signal: &TrialSignal) -> Vec<Vec<usize>> {
    let mut next = 0;
    signal
        .arrays
        .iter()
        .map(|a| {
            a.segments
                .iter()
                .map(|seg| {
                    let first = next;
                    next += seg.raw.len();
                    first
                })
                .collect()
        })
        .collect()
}

/// The features of windows of `length` steps over `arrays` arrays whose first steps are
/// `firsts` (`arrays` a window, in the window's array order): time, then array, then channel,
/// window after window, unshifted. `None` when a window reaches past the steps.
pub(crate) fn gather(
    steps: &[f32],
    firsts: &[u64],
    arrays: usize,
    length: usize,
) -> Option<Vec<f32>> {
    let arrays = arrays.max(1);
    let mut out = Vec::with_capacity(firsts.len() * length * FEATURES);
    for window in firsts.chunks_exact(arrays) {
        for t in 0..length {
            for &first in window {
                let at = usize::try_from(first)
                    .ok()?
                    .checked_add(t)?
                    .checked_mul(FEATURES)?;
                out.extend_from_slice(steps.get(at..at.checked_add(FEATURES)?)?);
            }
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use scensory_labeling::Timestamp;

    fn series(n: usize, base: f64) -> Series {
        Series {
            start: Timestamp::from_ns(0),
            source_m: vec![None; n],
            phase: vec![None; n],
            raw: (0..n)
                .map(|i| std::array::from_fn(|c| base + i as f64 + c as f64 / 2.0))
                .collect(),
            gas: (0..n)
                .map(|i| std::array::from_fn(|c| -(base + i as f64) - c as f64 / 4.0))
                .collect(),
            interpolated: vec![false; n],
        }
    }

    #[test]
    fn a_step_is_the_filtered_gas_then_humidity_and_temperature_as_received() {
        let s = series(3, 10.0);
        assert_eq!(
            step(&s, 2),
            [
                -12.0, -12.25, -12.5, -12.75, -13.0, -13.25, -13.5, 15.5, 16.0
            ]
        );
    }

    #[test]
    fn windows_gather_their_steps_time_then_array() {
        // Two arrays of 4 steps each: steps 0-3 and 4-7. A single-array window of 2 steps at
        // step 5, and a two-array window of 2 steps at steps 1 and 5.
        let steps: Vec<f32> = (0..8)
            .flat_map(|i| [i as f32; FEATURES].into_iter())
            .collect();
        let single = gather(&steps, &[5], 1, 2).unwrap_or_default();
        assert_eq!(single, [[5.0; FEATURES], [6.0; FEATURES]].concat());
        let multi = gather(&steps, &[1, 5], 2, 2).unwrap_or_default();
        let want = [
            [1.0; FEATURES],
            [5.0; FEATURES],
            [2.0; FEATURES],
            [6.0; FEATURES],
        ]
        .concat();
        assert_eq!(multi, want);
        // Past the end: refused, not cut short.
        assert_eq!(gather(&steps, &[7], 1, 2), None);
        assert_eq!(gather(&steps, &[u64::MAX], 1, 2), None);
    }
}
