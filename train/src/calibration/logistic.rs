//! The calibration's second reference model (sim-physics.md section 7, step 2a): a multinomial
//! logistic regression on per-channel window features, standardised on the training rows.
//! smartcore's L-BFGS fit; the L2 penalty keeps separable folds finite.

use crate::{Result, TrainError};
use scensory_labeling::MOX_CHANNELS as MOX;
use smartcore::linalg::basic::matrix::DenseMatrix;
use smartcore::linear::logistic_regression::{LogisticRegression, LogisticRegressionParameters};

/// L2 penalty.
const ALPHA: f64 = 1.0;

/// Features per window of `channels` channels.
pub fn dim(channels: usize) -> usize {
    4 * channels + MOX.min(channels)
}

/// Section 7's features of one time-major window: per channel the mean, the maximum, the
/// least-squares slope per step and last minus first, laid out `[mean x C, max x C, slope x C,
/// last-first x C]`, then each MOx channel's share of the MOx total (positive means only: a
/// channel below its baseline contributes nothing; the total floored at 1e-3).
pub fn features(window: &[f32], channels: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; dim(channels)];
    let steps = window.len().checked_div(channels).unwrap_or(0);
    if steps == 0 {
        return out;
    }
    let t_mean = (steps as f64 - 1.0) / 2.0;
    let t_var: f64 = (0..steps).map(|t| (t as f64 - t_mean).powi(2)).sum();
    let mut means = vec![0.0f64; channels];
    for c in 0..channels {
        let v: Vec<f64> = (0..steps)
            .map(|t| f64::from(window[t * channels + c]))
            .collect();
        let mean = v.iter().sum::<f64>() / steps as f64;
        let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let cov: f64 = v
            .iter()
            .enumerate()
            .map(|(t, x)| (t as f64 - t_mean) * (x - mean))
            .sum();
        let slope = if t_var > 0.0 { cov / t_var } else { 0.0 };
        let change = v[steps - 1] - v[0];
        for (k, value) in [mean, max, slope, change].into_iter().enumerate() {
            out[k * channels + c] = value as f32;
        }
        means[c] = mean;
    }
    let mox = MOX.min(channels);
    let total: f64 = means[..mox]
        .iter()
        .map(|m| m.max(0.0))
        .sum::<f64>()
        .max(1e-3);
    for c in 0..mox {
        out[4 * channels + c] = (means[c].max(0.0) / total) as f32;
    }
    out
}

/// A fitted, standardised logistic regression.
#[derive(Debug)]
pub struct Logistic {
    model: LogisticRegression<f64, u32, DenseMatrix<f64>, Vec<u32>>,
    mean: Vec<f64>,
    scale: Vec<f64>,
}

fn failed(e: smartcore::error::Failed) -> TrainError {
    TrainError::Model {
        model: "logistic regression".into(),
        message: e.to_string(),
    }
}

impl Logistic {
    /// Fits on `x` (`dim` features per row) with labels `y`.
    pub fn fit(x: &[f32], dim: usize, y: &[u8]) -> Result<Self> {
        let rows = x.len().checked_div(dim).unwrap_or(0);
        let mut mean = vec![0.0; dim];
        let mut scale = vec![0.0; dim];
        for j in 0..dim {
            let col = || (0..rows).map(|r| f64::from(x[r * dim + j]));
            let m = col().sum::<f64>() / rows.max(1) as f64;
            let var = col().map(|v| (v - m) * (v - m)).sum::<f64>() / rows.max(1) as f64;
            mean[j] = m;
            scale[j] = if var > 0.0 { var.sqrt() } else { 1.0 };
        }
        let m = standardised(x, &mean, &scale)?;
        let labels: Vec<u32> = y.iter().map(|&v| u32::from(v)).collect();
        let params = LogisticRegressionParameters::default().with_alpha(ALPHA);
        let model = LogisticRegression::fit(&m, &labels, params).map_err(failed)?;
        Ok(Self { model, mean, scale })
    }

    /// The predicted label of every row of `x`.
    pub fn predict(&self, x: &[f32]) -> Result<Vec<usize>> {
        if x.is_empty() {
            return Ok(Vec::new());
        }
        let p = self
            .model
            .predict(&standardised(x, &self.mean, &self.scale)?)
            .map_err(failed)?;
        Ok(p.into_iter().map(|v| v as usize).collect())
    }
}

/// `x` (rows of `mean.len()` features) centred and scaled per feature.
fn standardised(x: &[f32], mean: &[f64], scale: &[f64]) -> Result<DenseMatrix<f64>> {
    let dim = mean.len();
    let rows = x.len().checked_div(dim).unwrap_or(0);
    let values: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(i, &v)| (f64::from(v) - mean[i % dim]) / scale[i % dim])
        .collect();
    DenseMatrix::new(rows, dim, values, false).map_err(failed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn section_seven_features_by_hand() {
        // One channel over three steps, 1, 2, 6: mean 3, max 6, slope: t - 1 = -1, 0, 1 against
        // x - 3 = -2, -1, 3 gives 5 / 2 = 2.5; last - first 5; its MOx share 3 / 3 = 1.
        let f = features(&[1.0, 2.0, 6.0], 1);
        assert_eq!(f, vec![3.0, 6.0, 2.5, 5.0, 1.0]);
        // Two channels, one below baseline: the other holds the whole share.
        let f = features(&[2.0, -1.0, 2.0, -1.0], 2);
        assert_eq!(&f[8..], &[1.0, 0.0]);
    }

    #[test]
    fn separates_three_clusters() -> Result<()> {
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..60u8 {
            let c = i % 3;
            let j = f32::from(i) * 0.01;
            x.extend([f32::from(c) * 4.0 + j, 10.0 - f32::from(c) * 3.0 - j]);
            y.push(c);
        }
        let lr = Logistic::fit(&x, 2, &y)?;
        assert_eq!(lr.predict(&[0.1, 9.9, 4.1, 7.0, 8.0, 4.0])?, vec![0, 1, 2]);
        Ok(())
    }
}
