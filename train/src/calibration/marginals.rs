//! The marginals a twin must share with the real rig (sim-physics.md section 7, step 7), from a
//! version's `samples` table: the 99th percentile of the baseline-corrected MOx channels while
//! the dish is presented, the largest HCHO reading, the humidity and temperature ranges, and the
//! shapes in time of the summed MOx response (autocorrelation time and rise while presented,
//! decay under the next purge's fan), and the MOx channels' noise in clean air. Measured rows
//! only: interpolated ones are the build's, not the sensors'.

use scensory_dataset::recording::Phase;
use scensory_dataset::store::StoredSamples;
use scensory_labeling::{HCHO, HUMIDITY, MOX_CHANNELS as MOX, TEMPERATURE};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Grid step (s).
const STEP_S: f64 = 0.1;
/// A response smaller than this (summed baseline-corrected MOx) has no shape worth timing.
const SHAPE_FLOOR: f32 = 0.2;
/// Autocorrelation is followed to this lag at most (s).
const MAX_LAG_S: f64 = 60.0;

/// The marginals of a version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Marginals {
    /// 99th percentile of the baseline-corrected MOx channels while presented.
    pub mox_p99: f64,
    /// Largest baseline-corrected HCHO reading while presented (ppb).
    pub hcho_max: f64,
    /// Median over trial-arrays and MOx channels of the raw channel's standard deviation over
    /// the trial's baseline phase (clean air, fan off): the sensors' noise. `None` in reports
    /// from before it was measured.
    #[serde(default)]
    pub mox_noise: Option<f64>,
    /// Relative humidity, lowest and highest (%).
    pub rh_pct: [f64; 2],
    /// Temperature, lowest and highest (degC).
    pub t_c: [f64; 2],
    /// Median over trial-arrays of the lag (s) at which the summed MOx response's
    /// autocorrelation during the presentation falls below 1/e.
    pub autocorr_s: Option<f64>,
    /// Median over trial-arrays of the time (s) from the presentation's start to 63 % of its
    /// largest summed MOx response.
    pub rise_s: Option<f64>,
    /// Median over trial-arrays of the time (s) from the start of the trial's purge until what
    /// the previous trial left (the summed MOx response above this trial's baseline) falls to
    /// 37 % of its value then: the box's recovery under the fan.
    pub decay_s: Option<f64>,
    /// Trial-arrays measured.
    pub series: usize,
}

impl Marginals {
    /// Every marginal as (key, value), in table order; the keys are the calibration figures'.
    pub fn entries(&self) -> [(&'static str, Option<f64>); 10] {
        let finite = |v: f64| Some(v).filter(|v| v.is_finite());
        [
            ("mox_p99", finite(self.mox_p99)),
            ("hcho_max", finite(self.hcho_max)),
            ("mox_noise", self.mox_noise),
            ("rh_min", finite(self.rh_pct[0])),
            ("rh_max", finite(self.rh_pct[1])),
            ("t_min", finite(self.t_c[0])),
            ("t_max", finite(self.t_c[1])),
            ("autocorr_s", self.autocorr_s),
            ("rise_s", self.rise_s),
            ("decay_s", self.decay_s),
        ]
    }
}

/// Collects what the marginals need, trial by trial, so that no trial's samples are held.
#[derive(Debug, Clone, Default)]
pub struct Tally {
    mox: Vec<f32>,
    hcho_max: Option<f32>,
    noise: Vec<f64>,
    rh: Option<[f32; 2]>,
    t: Option<[f32; 2]>,
    autocorr: Vec<f64>,
    rise: Vec<f64>,
    decay: Vec<f64>,
    series: usize,
}

fn widen(range: &mut Option<[f32; 2]>, v: f32) {
    if !v.is_finite() {
        return;
    }
    let r = range.get_or_insert([v, v]);
    *r = [r[0].min(v), r[1].max(v)];
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// The `q` quantile (0..=1) by linear interpolation between order statistics (numpy's default).
pub fn quantile(v: &mut [f32], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    let frac = pos - lo as f64;
    Some(f64::from(v[lo]) * (1.0 - frac) + f64::from(v[hi]) * frac)
}

/// The sample standard deviation of `x`; `None` for fewer than two values.
pub fn std_dev(x: &[f64]) -> Option<f64> {
    let n = x.len();
    if n < 2 {
        return None;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let ss: f64 = x.iter().map(|v| (v - mean) * (v - mean)).sum();
    Some((ss / (n - 1) as f64).sqrt())
}

/// The first lag (s) at which the autocorrelation of `x` (mean removed) is below 1/e; `None`
/// for a constant series or one that stays correlated past [`MAX_LAG_S`] or its own length.
pub fn autocorrelation_time(x: &[f64]) -> Option<f64> {
    let n = x.len();
    let mean = x.iter().sum::<f64>() / n.max(1) as f64;
    let d: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let c0: f64 = d.iter().map(|v| v * v).sum();
    if c0 <= 0.0 {
        return None;
    }
    let max_lag = ((MAX_LAG_S / STEP_S) as usize).min(n / 2);
    (1..=max_lag)
        .find(|&lag| {
            let c: f64 = d.iter().zip(&d[lag..]).map(|(a, b)| a * b).sum();
            c / c0 < (-1.0f64).exp()
        })
        .map(|lag| lag as f64 * STEP_S)
}

/// Time (s) from the first value until `x` first reaches 63 % of its largest value; `None`
/// when that value is below [`SHAPE_FLOOR`].
pub fn rise_time(x: &[f64]) -> Option<f64> {
    let peak = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if peak.is_nan() || peak < f64::from(SHAPE_FLOOR) {
        return None;
    }
    let level = (1.0 - (-1.0f64).exp()) * peak;
    x.iter()
        .position(|&v| v >= level)
        .map(|i| i as f64 * STEP_S)
}

/// Time (s) from the first value until `x` first falls to 37 % of it; `None` when the first
/// value is below [`SHAPE_FLOOR`] or it never falls that far.
pub fn decay_time(x: &[f64]) -> Option<f64> {
    let start = *x.first()?;
    if start.is_nan() || start < f64::from(SHAPE_FLOOR) {
        return None;
    }
    let level = (-1.0f64).exp() * start;
    x.iter()
        .position(|&v| v <= level)
        .map(|i| i as f64 * STEP_S)
}

impl Tally {
    /// Adds one trial's samples.
    pub fn add(&mut self, s: &StoredSamples) {
        // Per array, its measured rows in time order: (time, phase, summed MOx), and the raw
        // MOx channels of its baseline rows.
        let mut by_array: BTreeMap<u8, Vec<(u64, Option<Phase>, f64)>> = BTreeMap::new();
        let mut baseline: BTreeMap<u8, [Vec<f64>; MOX]> = BTreeMap::new();
        for i in 0..s.trial_id.len() {
            if s.interpolated[i] {
                continue;
            }
            widen(&mut self.rh, s.raw[i][HUMIDITY]);
            widen(&mut self.t, s.raw[i][TEMPERATURE]);
            if s.phase[i] == Some(Phase::Baseline) {
                let channels = baseline.entry(s.array_id[i]).or_default();
                for (c, v) in channels.iter_mut().zip(&s.raw[i][..MOX]) {
                    if v.is_finite() {
                        c.push(f64::from(*v));
                    }
                }
            }
            let gas = s.gas[i];
            if s.phase[i] == Some(Phase::Present) {
                self.mox.extend(gas[..MOX].iter().filter(|v| v.is_finite()));
                if gas[HCHO].is_finite() {
                    let m = self.hcho_max.get_or_insert(gas[HCHO]);
                    *m = m.max(gas[HCHO]);
                }
            }
            let sum: f32 = gas[..MOX].iter().sum();
            if sum.is_finite() {
                by_array.entry(s.array_id[i]).or_default().push((
                    s.time_ns[i],
                    s.phase[i],
                    f64::from(sum),
                ));
            }
        }
        for channels in baseline.values() {
            self.noise
                .extend(channels.iter().filter_map(|c| std_dev(c)));
        }
        for rows in by_array.values_mut() {
            rows.sort_by_key(|r| r.0);
            let present: Vec<f64> = rows
                .iter()
                .filter(|r| r.1 == Some(Phase::Present))
                .map(|r| r.2)
                .collect();
            if present.is_empty() {
                continue;
            }
            self.series += 1;
            self.autocorr.extend(autocorrelation_time(&present));
            self.rise.extend(rise_time(&present));
            let purge: Vec<f64> = rows
                .iter()
                .filter(|r| r.1 == Some(Phase::Purge))
                .map(|r| r.2)
                .collect();
            self.decay.extend(decay_time(&purge));
        }
    }

    /// The marginals of everything added; `None` when no presented sample was added.
    pub fn finish(mut self) -> Option<Marginals> {
        let mox_p99 = quantile(&mut self.mox, 0.99)?;
        let span = |r: Option<[f32; 2]>| r.map_or([f64::NAN; 2], |r| r.map(f64::from));
        Some(Marginals {
            mox_p99,
            hcho_max: self.hcho_max.map_or(f64::NAN, f64::from),
            mox_noise: median(self.noise),
            rh_pct: span(self.rh),
            t_c: span(self.t),
            autocorr_s: median(self.autocorr),
            rise_s: median(self.rise),
            decay_s: median(self.decay),
            series: self.series,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_as_numpy() {
        // numpy.percentile([1, 2, 3, 4, 10], 99) = 4 + 0.96 * 6 = 9.76; the median is 3.
        let mut v = [10.0, 1.0, 3.0, 2.0, 4.0];
        assert!((quantile(&mut v, 0.99).unwrap_or(0.0) - 9.76).abs() < 1e-9);
        assert_eq!(quantile(&mut v, 0.5), Some(3.0));
        assert_eq!(quantile(&mut [], 0.5), None);
    }

    #[test]
    fn standard_deviation_is_the_sample_one() {
        // numpy.std([2, 4, 4, 4, 5, 5, 7, 9], ddof=1) = sqrt(32 / 7).
        let x = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        assert!((std_dev(&x).unwrap_or(0.0) - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(std_dev(&[1.0]), None);
    }

    #[test]
    fn an_exponential_step_response_times_as_its_constant() {
        // 1 - exp(-t / 5 s) reaches 63 % at t = 5 s; exp(-t / 8 s) falls to 37 % at 8 s.
        let rise: Vec<f64> = (0..400)
            .map(|i| 1.0 - (-(i as f64) * STEP_S / 5.0).exp())
            .collect();
        let decay: Vec<f64> = (0..400)
            .map(|i| (-(i as f64) * STEP_S / 8.0).exp())
            .collect();
        assert!((rise_time(&rise).unwrap_or(0.0) - 5.0).abs() <= STEP_S + 1e-9);
        assert!((decay_time(&decay).unwrap_or(0.0) - 8.0).abs() <= STEP_S + 1e-9);
        // Too small to time.
        assert_eq!(rise_time(&[0.0, 0.1, 0.05]), None);
        assert_eq!(decay_time(&[0.1, 0.0]), None);
    }

    #[test]
    fn autocorrelation_time_of_an_ar1_series_is_near_its_constant() {
        // x_t = a x_(t-1) + noise with a = exp(-0.1 / 2): correlation time 2 s. A fixed
        // pseudo-random sequence (an LCG) stands in for the noise.
        let a = (-STEP_S / 2.0f64).exp();
        let mut state = 12345u64;
        let mut x = 0.0;
        let series: Vec<f64> = (0..20_000)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                let u = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                x = a * x + u;
                x
            })
            .collect();
        let t = autocorrelation_time(&series).unwrap_or(0.0);
        assert!((t - 2.0).abs() < 0.3, "{t}");
        assert_eq!(autocorrelation_time(&[1.0; 50]), None);
    }
}
