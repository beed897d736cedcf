//! The paper's signal preprocessing (DESIGN section 7, steps 1-2), as pure functions on one
//! array's stream, defined so that any implementation can be checked against pandas and scipy:
//!
//! 1. [`align`]: timestamps floored to a 100 ms grid; gaps up to 0.5 s interpolated linearly,
//!    longer gaps split the stream into segments.
//! 2. Per segment and gas channel: [`trailing_mean`] over the last 10 samples (pandas
//!    `rolling(10, min_periods=1).mean()`), then [`savgol`] with window 41 and order 2 (scipy
//!    `savgol_filter(x, 41, 2)`, mode `interp`), then [`subtract_baseline`] (the mean of the 5
//!    filtered samples just before `present`).
//!
//! The Savitzky-Golay filter is written out here: the one Rust crate for it (`savgol-rs` 0.1,
//! a single release) pulls a second nalgebra and is not maintained. Order 2 has closed-form
//! least-squares coefficients, and `interp` edges are the same fit evaluated off-centre.

use scensory_labeling::Timestamp;

/// The grid step (ns): the arrays' 10 Hz.
pub const GRID_NS: u64 = 100_000_000;

/// One array's samples on the grid: a run with no gap longer than the interpolation limit.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Grid time of the first sample.
    pub start: Timestamp,
    /// One row per grid step, channels in DESIGN order.
    pub values: Vec<[f64; 9]>,
    /// Rows that were interpolated, not received.
    pub interpolated: Vec<bool>,
}

impl Segment {
    /// Grid time of row `i`.
    pub fn time(&self, i: usize) -> Timestamp {
        self.start.plus_ns(i as u64 * GRID_NS)
    }
}

/// Puts `samples` (receipt time, values; in time order) on the 100 ms grid. A grid cell that
/// receives two samples keeps the first; runs of up to `max_gap_cells` empty cells are filled by
/// linear interpolation; a longer run ends the segment.
pub fn align(samples: &[(Timestamp, [f64; 9])], max_gap_cells: usize) -> Vec<Segment> {
    let mut segments: Vec<Segment> = Vec::new();
    let mut last_cell: Option<u64> = None;
    for (t, v) in samples {
        let cell = t.as_ns() / GRID_NS;
        match (last_cell, segments.last_mut()) {
            // Same cell (or out of order): the first sample in a cell stands.
            (Some(last), Some(_)) if cell <= last => {}
            (Some(last), Some(seg)) if cell - last - 1 <= max_gap_cells as u64 => {
                let missing = (cell - last - 1) as usize;
                if let Some(prev) = seg.values.last().copied() {
                    for k in 1..=missing {
                        let f = k as f64 / (missing + 1) as f64;
                        seg.values
                            .push(std::array::from_fn(|c| prev[c] + f * (v[c] - prev[c])));
                        seg.interpolated.push(true);
                    }
                }
                seg.values.push(*v);
                seg.interpolated.push(false);
                last_cell = Some(cell);
            }
            _ => {
                segments.push(Segment {
                    start: Timestamp::from_ns(cell * GRID_NS),
                    values: vec![*v],
                    interpolated: vec![false],
                });
                last_cell = Some(cell);
            }
        }
    }
    segments
}

/// Trailing mean over the last `n` values; the first `n - 1` average what there is.
pub fn trailing_mean(x: &[f64], n: usize) -> Vec<f64> {
    let rows: Vec<[f64; 1]> = x.iter().map(|&v| [v]).collect();
    trailing_mean_rows(&rows, n)
        .into_iter()
        .map(|[v]| v)
        .collect()
}

/// [`trailing_mean`] of each of `C` channels at once (rows of a segment), with the same
/// arithmetic per channel, so the same bits.
pub fn trailing_mean_rows<const C: usize>(x: &[[f64; C]], n: usize) -> Vec<[f64; C]> {
    let n = n.max(1);
    let mut out = Vec::with_capacity(x.len());
    let mut sum = [0.0; C];
    for (i, v) in x.iter().enumerate() {
        for (s, v) in sum.iter_mut().zip(v) {
            *s += v;
        }
        if i >= n {
            for (s, old) in sum.iter_mut().zip(&x[i - n]) {
                *s -= old;
            }
        }
        let k = (i + 1).min(n) as f64;
        out.push(sum.map(|s| s / k));
    }
    out
}

/// The least-squares quadratic through `y` (at abscissae 0, 1, ..., len - 1), evaluated at `at`.
/// Abscissae are centred for conditioning.
fn quadratic_fit_at(y: &[f64], at: impl Iterator<Item = usize>) -> Vec<f64> {
    let n = y.len() as f64;
    let mid = (n - 1.0) / 2.0;
    // With centred u, sum u = sum u^3 = 0: the normal equations split into a 1x1 (slope) and a
    // 2x2 (constant and curvature) system.
    let (mut s2, mut s4, mut sy, mut suy, mut su2y) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, &v) in y.iter().enumerate() {
        let u = i as f64 - mid;
        s2 += u * u;
        s4 += u * u * u * u;
        sy += v;
        suy += u * v;
        su2y += u * u * v;
    }
    let b = if s2 > 0.0 { suy / s2 } else { 0.0 };
    let det = n * s4 - s2 * s2;
    let (a, c) = if det.abs() > 0.0 {
        ((sy * s4 - s2 * su2y) / det, (n * su2y - s2 * sy) / det)
    } else {
        (sy / n, 0.0)
    };
    at.map(|i| {
        let u = i as f64 - mid;
        a + b * u + c * u * u
    })
    .collect()
}

/// Savitzky-Golay smoothing with an odd `window` and polynomial order 2, scipy's `interp` edges:
/// the centre of every full window is the window's least-squares quadratic at its middle; the
/// first and last `window / 2` values are the first and last window's fit at their positions.
/// `None` when `x` is shorter than the window (such segments are dropped).
pub fn savgol(x: &[f64], window: usize) -> Option<Vec<f64>> {
    let rows: Vec<[f64; 1]> = x.iter().map(|&v| [v]).collect();
    savgol_rows(&rows, window).map(|y| y.into_iter().map(|[v]| v).collect())
}

/// [`savgol`] of each of `C` channels at once (rows of a segment), with the same arithmetic
/// per channel, so the same bits: the filter runs over a segment's seven gas channels
/// together, which lets the compiler keep them in vector registers.
pub fn savgol_rows<const C: usize>(x: &[[f64; C]], window: usize) -> Option<Vec<[f64; C]>> {
    if window.is_multiple_of(2) || window < 3 || x.len() < window {
        return None;
    }
    let half = window / 2;
    // Centre coefficients of the quadratic fit: (3(3m^2 + 3m - 1) - 15 k^2) / ((2m+3)(2m+1)(2m-1))
    // for m = half, k = -m..=m (the classic closed form).
    let m = half as f64;
    let norm = (2.0 * m + 3.0) * (2.0 * m + 1.0) * (2.0 * m - 1.0);
    let coeffs: Vec<f64> = (0..window)
        .map(|j| {
            let k = j as f64 - m;
            (3.0 * (3.0 * m * m + 3.0 * m - 1.0) - 15.0 * k * k) / norm
        })
        .collect();
    let mut out = vec![[0.0; C]; x.len()];
    for i in half..x.len() - half {
        // A float sum starts from -0.0 (`Iterator::sum`'s, which this once was).
        let mut acc = [-0.0; C];
        for (c, row) in coeffs.iter().zip(&x[i - half..=i + half]) {
            for (a, v) in acc.iter_mut().zip(row) {
                *a += c * v;
            }
        }
        out[i] = acc;
    }
    let tail_start = x.len() - window;
    for ch in 0..C {
        let column = |rows: &[[f64; C]]| rows.iter().map(|r| r[ch]).collect::<Vec<f64>>();
        let head = quadratic_fit_at(&column(&x[..window]), 0..half);
        for (o, v) in out.iter_mut().zip(head) {
            o[ch] = v;
        }
        let tail = quadratic_fit_at(&column(&x[tail_start..]), window - half..window);
        for (o, v) in out[x.len() - half..].iter_mut().zip(tail) {
            o[ch] = v;
        }
    }
    Some(out)
}

/// The causal form of [`savgol`] (what a live stream can compute): the weights that give, from
/// the last `window` values, their least-squares quadratic evaluated at the newest one. It is
/// the same fit as the `interp` tail of [`savgol`], so on the last sample of a series the two
/// agree; `None` for an even window or one shorter than 3.
pub fn savgol_newest_weights(window: usize) -> Option<Vec<f64>> {
    if window.is_multiple_of(2) || window < 3 {
        return None;
    }
    // The fit is linear in the values: the weights are its response to each unit impulse.
    let mut impulse = vec![0.0; window];
    let weights = (0..window)
        .map(|j| {
            impulse[j] = 1.0;
            let w = quadratic_fit_at(&impulse, std::iter::once(window - 1))
                .first()
                .copied()
                .unwrap_or(0.0);
            impulse[j] = 0.0;
            w
        })
        .collect();
    Some(weights)
}

/// Subtracts the mean of the `n` values just before index `before` (the clean air before the
/// trial's `present`); `None` if there are fewer than `n` of them.
pub fn subtract_baseline(x: &mut [f64], before: usize, n: usize) -> Option<f64> {
    if n == 0 || before < n || before > x.len() {
        return None;
    }
    let base = x[before - n..before].iter().sum::<f64>() / n as f64;
    for v in x.iter_mut() {
        *v -= base;
    }
    Some(base)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_ns(ms * 1_000_000)
    }

    #[test]
    fn trailing_mean_matches_pandas_min_periods_one() {
        // pandas: Series([1, 2, 3, 4, 5, 6]).rolling(3, min_periods=1).mean()
        assert_eq!(
            trailing_mean(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3),
            [1.0, 1.5, 2.0, 3.0, 4.0, 5.0]
        );
    }

    #[test]
    fn savgol_keeps_quadratics_exactly_and_matches_the_five_point_table() {
        // Any quadratic passes through an order-2 filter unchanged, edges included.
        let x: Vec<f64> = (0..60)
            .map(|i| 0.5 + 0.1 * i as f64 - 0.003 * (i * i) as f64)
            .collect();
        let Some(y) = savgol(&x, 41) else {
            panic!("60 samples fill a 41 window")
        };
        for (a, b) in x.iter().zip(&y) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        // The 5-point quadratic smoother is (-3, 12, 17, 12, -3) / 35.
        let impulse = [0.0, 0.0, 0.0, 0.0, 35.0, 0.0, 0.0, 0.0, 0.0];
        let Some(y) = savgol(&impulse, 5) else {
            panic!("9 samples fill a 5 window")
        };
        for (got, want) in y[2..7].iter().zip([-3.0, 12.0, 17.0, 12.0, -3.0]) {
            assert!((got - want).abs() < 1e-9, "{y:?}");
        }
        assert!(savgol(&x[..40], 41).is_none(), "too short for the window");
        assert!(savgol(&x, 40).is_none(), "even window");
    }

    #[test]
    fn channels_filtered_together_are_each_filtered_alone_to_the_bit() {
        // Three channels of different shapes through the row-wise filters, against each channel
        // through the one-channel ones: centre, head and tail, every bit.
        let rows: Vec<[f64; 3]> = (0..60)
            .map(|i| {
                let t = f64::from(i);
                [(t * 0.37).sin() * 1e3, t * t / 7.0 - 3.0, -0.0]
            })
            .collect();
        let together = savgol_rows(&trailing_mean_rows(&rows, 10), 41).unwrap_or_default();
        assert_eq!(together.len(), 60);
        for c in 0..3 {
            let x: Vec<f64> = rows.iter().map(|r| r[c]).collect();
            let alone = savgol(&trailing_mean(&x, 10), 41).unwrap_or_default();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let column: Vec<f64> = together.iter().map(|r| r[c]).collect();
            assert_eq!(bits(&column), bits(&alone), "channel {c}");
        }
        assert_eq!(savgol_rows(&rows[..40], 41), None);
    }

    #[test]
    fn newest_weights_are_the_end_point_table_and_the_offline_tail() {
        // The 5-point quadratic evaluated at its newest point is (3, -5, -3, 9, 31) / 35.
        let Some(w) = savgol_newest_weights(5) else {
            panic!("5 is a window")
        };
        for (got, want) in w.iter().zip([3.0, -5.0, -3.0, 9.0, 31.0]) {
            assert!((got * 35.0 - want).abs() < 1e-9, "{w:?}");
        }
        // On the last sample of any series the causal value is the offline filter's.
        let x: Vec<f64> = (0..70)
            .map(|i| (i as f64 * 0.37).sin() + 0.01 * i as f64)
            .collect();
        let Some(w) = savgol_newest_weights(41) else {
            panic!("41 is a window")
        };
        for end in 41..=70 {
            let Some(off) = savgol(&x[..end], 41) else {
                panic!("{end} samples fill 41")
            };
            let live: f64 = w.iter().zip(&x[end - 41..end]).map(|(a, b)| a * b).sum();
            assert!(
                (live - off[end - 1]).abs() < 1e-9,
                "{end}: {live} vs {}",
                off[end - 1]
            );
        }
        assert!(savgol_newest_weights(4).is_none() && savgol_newest_weights(1).is_none());
    }

    #[test]
    fn baseline_is_the_mean_of_the_five_before_present() {
        let mut x = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 10.0];
        assert_eq!(subtract_baseline(&mut x, 6, 5), Some(4.0));
        assert_eq!(x, [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 6.0]);
        assert_eq!(subtract_baseline(&mut x, 4, 5), None);
    }

    #[test]
    fn align_floors_fills_short_gaps_and_splits_long_ones() {
        let v = |x: f64| [x; 9];
        let samples = vec![
            (t(1_003), v(1.0)),
            (t(1_099), v(9.0)), // same 100 ms cell: dropped
            (t(1_150), v(2.0)),
            (t(1_420), v(5.0)), // two empty cells: interpolated
            (t(2_500), v(7.0)), // 10 empty cells: a new segment
            (t(2_610), v(8.0)),
        ];
        let segs = align(&samples, 5);
        assert_eq!(segs.len(), 2);
        assert_eq!(segs[0].start, t(1_000));
        let first: Vec<f64> = segs[0].values.iter().map(|r| r[0]).collect();
        assert_eq!(first, [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(segs[0].interpolated, [false, false, true, true, false]);
        assert_eq!(segs[0].time(4), t(1_400));
        assert_eq!(segs[1].start, t(2_500));
        assert_eq!(segs[1].values.len(), 2);
    }
}
