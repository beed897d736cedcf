//! The causal form of the dataset's preprocessing (DESIGN section 7, steps 1-2) for one live
//! array: every sample in, at most a few grid rows out, each with the window that ends at it.
//! It uses the dataset build's own filters (`scensory_dataset::pipeline::preprocess`), so the
//! only differences from the offline windows are the ones causality forces:
//!
//! - **Grid**: receipt times floored to 100 ms; the first sample in a cell stands; a gap of up
//!   to `max_gap_s` is filled by linear interpolation when the next sample arrives (as offline);
//!   a longer gap restarts the filters, and no window spans it.
//! - **Trailing mean** over the last `mean_samples`: the offline filter is causal already, so
//!   the values are the same once as many samples are in.
//! - **Savitzky-Golay** (window 41, order 2) evaluated at the *newest* sample
//!   ([`savgol_newest_weights`]): the least-squares quadratic of the last 41 smoothed values at
//!   its end, where offline each sample is its window's centre, 20 samples (2 s) later. The live
//!   value follows a rise sooner in time but noisier (an end-point fit weighs its last samples
//!   most); the note of issue 26 and the README give the measured difference on a recording.
//! - **Baseline**: offline, the mean of the 5 filtered samples just before `present`; live,
//!   the mean of the last `baseline_samples` filtered samples of a start-up interval
//!   (`startup_s`, in clean air: nothing is predicted before it ends). After it the baseline
//!   tracks slow drift asymmetrically: it follows the filtered signal down with `drift_down_s`
//!   (a baseline caught high, on a residue, comes down within a minute) and up with
//!   `drift_up_s` (an hour: MOx baseline drift is percent per hour, while a culture present
//!   for ten minutes must not be absorbed; at an hour it loses 15 % of a 10-minute plume).

use crate::range::positive;
use crate::{PerceptionError, Result};
use scensory_dataset::PreprocessConfig;
use scensory_dataset::pipeline::preprocess::{GRID_NS, savgol_newest_weights, trailing_mean};
use scensory_dataset::store::FEATURES;
use scensory_labeling::{GAS_CHANNELS, Timestamp};
use std::collections::VecDeque;

/// How a live stream is preprocessed: the dataset build's settings (from the run that will
/// score it), the window length, and the live-only start-up and drift tracking.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// The build's grid, smoothing and baseline settings.
    pub preprocess: PreprocessConfig,
    /// Samples per window.
    pub window: usize,
    /// Clean air at the start (s): the filters warm up and the baseline is taken from its end.
    pub startup_s: f64,
    /// Time constant (s) of the baseline following the signal down.
    pub drift_down_s: f64,
    /// Time constant (s) of the baseline following the signal up.
    pub drift_up_s: f64,
}

impl LiveConfig {
    /// The defaults for a build's settings and window: 10 s start-up, 60 s down, 1 h up.
    pub fn new(preprocess: PreprocessConfig, window: usize) -> Self {
        Self {
            preprocess,
            window,
            startup_s: 10.0,
            drift_down_s: 60.0,
            drift_up_s: 3600.0,
        }
    }

    /// Grid rows the filters need before their first value.
    pub fn warmup_rows(&self) -> usize {
        self.preprocess.mean_samples.max(1) + self.preprocess.savgol_window - 1
    }

    fn startup_rows(&self) -> usize {
        (self.startup_s * 1e9 / GRID_NS as f64).ceil() as usize
    }

    /// Checks the settings: a start-up long enough to warm the filters and take the
    /// baseline, positive time constants, a usable window.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| PerceptionError::Config {
            field: field.into(),
            reason,
        };
        let p = &self.preprocess;
        if savgol_newest_weights(p.savgol_window).is_none() {
            return Err(bad(
                "preprocess.savgol_window",
                format!("must be odd and at least 3, got {}", p.savgol_window),
            ));
        }
        if p.baseline_samples == 0 {
            return Err(bad(
                "preprocess.baseline_samples",
                "must be at least 1".into(),
            ));
        }
        if self.window == 0 || self.window > 10_000 {
            return Err(bad(
                "window",
                format!("must be 1 to 10000 samples, got {}", self.window),
            ));
        }
        let need = self.warmup_rows() + p.baseline_samples;
        let seconds = need as f64 * GRID_NS as f64 / 1e9;
        if !(self.startup_s.is_finite() && self.startup_s <= 86_400.0) || self.startup_rows() < need
        {
            return Err(bad(
                "startup_s",
                format!(
                    "must be {seconds:.1} s (the filters' warm-up and the baseline) to a day, got {}",
                    self.startup_s
                ),
            ));
        }
        positive("drift_down_s", self.drift_down_s)?;
        positive("drift_up_s", self.drift_up_s)
    }
}

/// One grid row of a live stream.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveRow {
    /// Grid time.
    pub stamp: Timestamp,
    /// The nine channels as received (interpolated across a short gap).
    pub raw: [f64; 9],
    /// Filled by interpolation, not received.
    pub interpolated: bool,
    /// The seven gas channels smoothed and baseline-subtracted; `None` during the start-up
    /// and while the filters warm up after a long gap.
    pub gas: Option<[f64; GAS_CHANNELS]>,
    /// The window ending at this row (`window x 9` values, time-major, as the dataset stores a
    /// window before its shift: filtered gas, then humidity and temperature as received), once
    /// `window` filtered rows follow one another.
    pub window: Option<Vec<f32>>,
}

/// One array's live preprocessing. See the module docs.
#[derive(Debug, Clone)]
pub struct LiveStream {
    config: LiveConfig,
    weights: Vec<f64>,
    max_gap_cells: u64,
    last: Option<(u64, [f64; 9])>,
    /// The last `mean_samples` raw gas values, per channel.
    raw: [VecDeque<f64>; GAS_CHANNELS],
    /// The last `savgol_window` trailing means, per channel.
    smooth: [VecDeque<f64>; GAS_CHANNELS],
    /// Rows since the filters (re)started.
    rows: usize,
    /// Rows since the stream started (the start-up counts these).
    since_start: usize,
    /// The last `baseline_samples` filtered values of the start-up.
    startup_tail: VecDeque<[f64; GAS_CHANNELS]>,
    baseline: Option<[f64; GAS_CHANNELS]>,
    window: VecDeque<[f32; FEATURES]>,
}

impl LiveStream {
    /// A stream preprocessed with `config` (checked).
    pub fn new(config: LiveConfig) -> Result<Self> {
        config.validate()?;
        let weights = savgol_newest_weights(config.preprocess.savgol_window).unwrap_or_default();
        Ok(Self {
            max_gap_cells: config.preprocess.max_gap_cells() as u64,
            weights,
            last: None,
            raw: Default::default(),
            smooth: Default::default(),
            rows: 0,
            since_start: 0,
            startup_tail: VecDeque::new(),
            baseline: None,
            window: VecDeque::new(),
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &LiveConfig {
        &self.config
    }

    /// The baseline subtracted now, once the start-up is over.
    pub fn baseline(&self) -> Option<[f64; GAS_CHANNELS]> {
        self.baseline
    }

    /// Takes one sample (receipt time, the nine channels) and gives the grid rows it completes:
    /// none for a second sample in a cell or one out of order, one normally, more after a short
    /// gap (the interpolated rows first).
    pub fn push(&mut self, stamp: Timestamp, values: [f64; 9]) -> Vec<LiveRow> {
        let cell = stamp.as_ns() / GRID_NS;
        let mut out = Vec::new();
        match self.last {
            Some((last, _)) if cell <= last => return out,
            Some((last, prev)) if cell - last - 1 <= self.max_gap_cells => {
                let missing = cell - last - 1;
                for k in 1..=missing {
                    let f = k as f64 / (missing + 1) as f64;
                    let v = std::array::from_fn(|c| prev[c] + f * (values[c] - prev[c]));
                    out.push(self.row(last + k, v, true));
                }
            }
            Some(_) => self.restart(),
            None => {}
        }
        out.push(self.row(cell, values, false));
        self.last = Some((cell, values));
        out
    }

    /// After a long gap: the filters start again; the baseline (or the start-up) goes on.
    fn restart(&mut self) {
        for q in self.raw.iter_mut().chain(self.smooth.iter_mut()) {
            q.clear();
        }
        self.rows = 0;
        self.window.clear();
        if self.baseline.is_none() {
            self.since_start = 0;
            self.startup_tail.clear();
        }
    }

    fn row(&mut self, cell: u64, raw: [f64; 9], interpolated: bool) -> LiveRow {
        let filtered = self.filter(&raw);
        self.rows += 1;
        self.since_start += 1;
        let gas = filtered.and_then(|f| self.subtract_baseline(f));
        let window = match gas {
            Some(g) => {
                let mut step = [0f32; FEATURES];
                for (s, v) in step.iter_mut().zip(g) {
                    *s = v as f32;
                }
                step[GAS_CHANNELS] = raw[7] as f32;
                step[GAS_CHANNELS + 1] = raw[8] as f32;
                self.window.push_back(step);
                if self.window.len() > self.config.window {
                    self.window.pop_front();
                }
                (self.window.len() == self.config.window)
                    .then(|| self.window.iter().flatten().copied().collect())
            }
            None => {
                self.window.clear();
                None
            }
        };
        LiveRow {
            stamp: Timestamp::from_ns(cell * GRID_NS),
            raw,
            interpolated,
            gas,
            window,
        }
    }

    /// The trailing mean, then the end-point Savitzky-Golay value, per gas channel; `None`
    /// until the filters hold enough rows.
    fn filter(&mut self, raw: &[f64; 9]) -> Option<[f64; GAS_CHANNELS]> {
        let p = &self.config.preprocess;
        let mut out = [0.0; GAS_CHANNELS];
        for c in 0..GAS_CHANNELS {
            let q = &mut self.raw[c];
            q.push_back(raw[c]);
            if q.len() > p.mean_samples.max(1) {
                q.pop_front();
            }
            let held: Vec<f64> = q.iter().copied().collect();
            let mean = trailing_mean(&held, p.mean_samples)
                .last()
                .copied()
                .unwrap_or(raw[c]);
            // The trailing mean is exact once a full run of samples is in; before, it
            // averages what there is, as offline.
            let s = &mut self.smooth[c];
            s.push_back(mean);
            if s.len() > p.savgol_window {
                s.pop_front();
            }
            out[c] = self.weights.iter().zip(s.iter()).map(|(w, v)| w * v).sum();
        }
        (self.rows + 1 >= self.config.warmup_rows()).then_some(out)
    }

    /// The start-up's baseline (taken when it ends), then the drift tracking.
    fn subtract_baseline(&mut self, f: [f64; GAS_CHANNELS]) -> Option<[f64; GAS_CHANNELS]> {
        let Some(mut b) = self.baseline else {
            self.startup_tail.push_back(f);
            if self.startup_tail.len() > self.config.preprocess.baseline_samples {
                self.startup_tail.pop_front();
            }
            if self.since_start >= self.config.startup_rows() {
                let n = self.startup_tail.len().max(1) as f64;
                let mut b = [0.0; GAS_CHANNELS];
                for v in &self.startup_tail {
                    for (acc, x) in b.iter_mut().zip(v) {
                        *acc += x / n;
                    }
                }
                self.baseline = Some(b);
            }
            return None;
        };
        let dt = GRID_NS as f64 / 1e9;
        let (down, up) = (
            1.0 - (-dt / self.config.drift_down_s).exp(),
            1.0 - (-dt / self.config.drift_up_s).exp(),
        );
        let mut out = [0.0; GAS_CHANNELS];
        for c in 0..GAS_CHANNELS {
            let d = f[c] - b[c];
            out[c] = d;
            b[c] += d * if d < 0.0 { down } else { up };
        }
        self.baseline = Some(b);
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use scensory_dataset::pipeline::preprocess::savgol;

    fn config(window: usize) -> LiveConfig {
        LiveConfig::new(PreprocessConfig::default(), window)
    }

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_ns(ms * 1_000_000)
    }

    /// Channel `c` of sample `i`: a smooth rise with a ripple, different per channel.
    fn signal(i: usize, c: usize) -> f64 {
        let x = i as f64;
        0.2 + 0.01 * c as f64
            + 0.3 / (1.0 + (-(x - 150.0) / 20.0).exp())
            + 0.01 * (x * 0.7 + c as f64).sin()
    }

    fn sample(i: usize) -> [f64; 9] {
        let mut v = [0.0; 9];
        for (c, x) in v.iter_mut().enumerate().take(GAS_CHANNELS) {
            *x = signal(i, c);
        }
        v[7] = 40.0;
        v[8] = 30.0;
        v
    }

    #[test]
    fn filtered_values_are_the_offline_filters_at_each_series_end() {
        // With no gaps, each live value is the offline trailing mean + Savitzky-Golay of the
        // series so far, at its last sample, less the start-up's baseline.
        let mut s = LiveStream::new(config(30)).unwrap();
        let rows: Vec<LiveRow> = (0..260)
            .flat_map(|i| s.push(t(i as u64 * 100 + 30), sample(i)))
            .collect();
        assert_eq!(rows.len(), 260);
        assert!(s.baseline().is_some());
        // The start-up is 100 rows: no filtered value before row 100.
        assert!(rows[..100].iter().all(|r| r.gas.is_none()));
        let mut first_baseline = None;
        for end in [101usize, 150, 259] {
            let x: Vec<f64> = (0..=end).map(|i| signal(i, 2)).collect();
            let m = trailing_mean(&x, 10);
            let off = savgol(&m, 41).unwrap();
            // The baseline: the mean of filtered rows 95..=99 (each at its own series end).
            let b = *first_baseline.get_or_insert_with(|| {
                (95..100)
                    .map(|k| savgol(&trailing_mean(&x[..=k], 10), 41).unwrap()[k])
                    .sum::<f64>()
                    / 5.0
            });
            let live = rows[end].gas.unwrap()[2];
            // Drift tracking moves the baseline a little after the start-up: up at most
            // (1 - e^(-0.1/3600)) of each row's excess.
            let tol = 1e-9 + 0.3 * (end - 100) as f64 * (1.0 - (-0.1f64 / 3600.0).exp());
            assert!(
                (live - (off[end] - b)).abs() < tol,
                "{end}: {live} vs {}",
                off[end] - b
            );
        }
    }

    #[test]
    fn windows_follow_the_start_up_and_hold_the_last_rows() {
        let mut s = LiveStream::new(config(30)).unwrap();
        let rows: Vec<LiveRow> = (0..200)
            .flat_map(|i| s.push(t(i as u64 * 100), sample(i)))
            .collect();
        let first = rows.iter().position(|r| r.window.is_some()).unwrap();
        // Row 100 is the first filtered one after the start-up, so 30 of them end at 129.
        assert_eq!(first, 129);
        let w = rows[150].window.as_ref().unwrap();
        assert_eq!(w.len(), 30 * FEATURES);
        // Its last step is row 150's gas, humidity and temperature.
        let last = &w[29 * FEATURES..];
        assert_eq!(last[0], rows[150].gas.unwrap()[0] as f32);
        assert_eq!((last[7], last[8]), (40.0, 30.0));
        // Its first step is row 121's.
        assert_eq!(w[3], rows[121].gas.unwrap()[3] as f32);
    }

    #[test]
    fn short_gaps_are_interpolated_and_long_ones_restart_the_filters() {
        let mut s = LiveStream::new(config(30)).unwrap();
        for i in 0..150 {
            s.push(t(i * 100), sample(i as usize));
        }
        // 0.4 s missing (4 cells): filled, the window goes on.
        let rows = s.push(t(154 * 100), sample(154));
        assert_eq!(rows.len(), 5);
        assert!(rows[..4].iter().all(|r| r.interpolated) && !rows[4].interpolated);
        assert!(
            (rows[1].raw[0] - (sample(149)[0] + 2.0 / 5.0 * (sample(154)[0] - sample(149)[0])))
                .abs()
                < 1e-12
        );
        assert!(rows[4].window.is_some());
        // A second sample in the same cell, or an older one, gives nothing.
        assert!(s.push(t(154 * 100 + 50), sample(154)).is_empty());
        assert!(s.push(t(100 * 100), sample(100)).is_empty());
        // 2 s missing: the filters start again, the baseline stays, no window for 50 + 29 rows.
        let before = s.baseline();
        let mut rows = Vec::new();
        for i in 175..300 {
            rows.extend(s.push(t(i * 100), sample(i as usize)));
        }
        assert_eq!(s.baseline().is_some(), before.is_some());
        let first_gas = rows.iter().position(|r| r.gas.is_some()).unwrap();
        assert_eq!(
            first_gas, 49,
            "the trailing mean and the 41 window warm up again"
        );
        let first_window = rows.iter().position(|r| r.window.is_some()).unwrap();
        assert_eq!(first_window, 49 + 29);
    }

    #[test]
    fn the_baseline_comes_down_fast_and_goes_up_slowly() {
        let mut s = LiveStream::new(config(30)).unwrap();
        let flat = |level: f64| {
            let mut v = [level; 9];
            v[7] = 40.0;
            v[8] = 30.0;
            v
        };
        let mut i = 0u64;
        let mut run = |s: &mut LiveStream, level: f64, n: u64| {
            let mut last = None;
            for _ in 0..n {
                last = s.push(t(i * 100), flat(level)).pop();
                i += 1;
            }
            last
        };
        run(&mut s, 1.0, 200);
        assert!((s.baseline().unwrap()[0] - 1.0).abs() < 1e-9);
        // A step up of 0.5 for 10 minutes: the baseline absorbs 1 - e^(-600/3600) of it at most.
        let up = run(&mut s, 1.5, 6000).unwrap().gas.unwrap()[0];
        assert!(
            up > 0.5 * (-600.0f64 / 3600.0).exp() - 0.01 && up < 0.5,
            "{up}"
        );
        // Back down to 0.8: after 5 minutes (5 time constants) the baseline is there.
        let down = run(&mut s, 0.8, 3000).unwrap().gas.unwrap()[0];
        assert!(down.abs() < 0.02, "{down}");
    }

    #[test]
    fn settings_that_cannot_work_are_refused_naming_the_field() {
        let mut c = config(30);
        c.startup_s = 4.0;
        let e = LiveStream::new(c).unwrap_err().to_string();
        assert!(e.contains("startup_s") && e.contains("5.5 s"), "{e}");
        let mut c = config(30);
        c.drift_up_s = 0.0;
        assert!(
            LiveStream::new(c)
                .unwrap_err()
                .to_string()
                .contains("drift_up_s")
        );
        let c = config(0);
        assert!(
            LiveStream::new(c)
                .unwrap_err()
                .to_string()
                .contains("window")
        );
        let mut c = config(30);
        c.preprocess.savgol_window = 40;
        assert!(
            LiveStream::new(c)
                .unwrap_err()
                .to_string()
                .contains("savgol_window")
        );
    }
}
