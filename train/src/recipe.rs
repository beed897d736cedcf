//! The paper's single-array direction recipe (reference `training/main_task2_loc.py`, facts 4.6
//! "task2 loc extras"), as small pure pieces the training loop calls: the difficulty-weighted
//! sampler ([`sampler_weights`], [`draw_epoch`]), the bin-specific loss ([`bin_specific_loss`])
//! and the gradient multiplier ([`grad_multiplier`]). Bin 1 is the "most difficult" bin of the
//! reference; the tables below are its constants.
//!
//! Not here: the loop that uses them (`fit`, when `FitConfig::recipe` is
//! [`Recipe::Direction`]) and the reference's second best-checkpoint signal (bin-1 accuracy),
//! which the paper's Methods do not describe; we select on validation accuracy only.

use crate::{Result, TrainError};
use burn::prelude::*;
use rand::distr::Distribution;
use rand::distr::weighted::WeightedIndex;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which training recipe a run used (recorded in `run.json` through the fit config).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Recipe {
    /// Shuffled epochs and the (optionally class-weighted) cross-entropy.
    #[default]
    Standard,
    /// The direction recipe: weighted sampler, bin-specific loss, gradient scaling.
    Direction,
}

/// Sampler difficulty per bin (the reference's `difficulty_based` strategy).
pub const DIFFICULTY: [f64; 4] = [1.0, 2.0, 1.5, 1.5];
/// `BinSpecificLoss` weight per target bin.
pub const LOSS_WEIGHTS: [f32; 4] = [1.0, 1.2, 1.1, 1.0];
/// Weight of the mean L2 norm of the bin-1 logits in the loss.
pub const BIN1_LOGIT_NORM: f32 = 0.1;
/// Gradient multiplier per target bin (averaged over a batch).
pub const GRAD_SCALE: [f32; 4] = [1.0, 1.1, 1.0, 1.0];

fn at<T: Copy>(table: &[T; 4], bin: u8, fallback: T) -> T {
    table.get(usize::from(bin)).copied().unwrap_or(fallback)
}

/// Per-sample sampler weights: `(1 / count of the sample's bin in labels) * DIFFICULTY[bin]`
/// (unnormalised, as `WeightedRandomSampler` takes them).
pub fn sampler_weights(labels: &[u8]) -> Vec<f64> {
    let mut counts = [0usize; 4];
    for &l in labels {
        if let Some(c) = counts.get_mut(usize::from(l)) {
            *c += 1;
        }
    }
    labels
        .iter()
        .map(|&l| {
            let count = counts.get(usize::from(l)).copied().unwrap_or(0).max(1);
            at(&DIFFICULTY, l, 1.0) / count as f64
        })
        .collect()
}

/// One epoch's sample order: `weights.len()` indices drawn with replacement, each with
/// probability proportional to its weight, from `rng` (so a seed fixes the epoch).
pub fn draw_epoch(weights: &[f64], rng: &mut ChaCha8Rng) -> Result<Vec<usize>> {
    let dist = WeightedIndex::new(weights).map_err(|e| TrainError::Config {
        field: "fit.recipe (direction sampler)".into(),
        message: format!("cannot sample from the training bins: {e}"),
    })?;
    Ok((0..weights.len()).map(|_| dist.sample(rng)).collect())
}

/// The batch mean of `GRAD_SCALE[target]`: the factor every gradient of the batch is multiplied
/// by before clipping (1 for an empty batch).
pub fn grad_multiplier(targets: &[u8]) -> f32 {
    if targets.is_empty() {
        return 1.0;
    }
    targets
        .iter()
        .map(|&t| at(&GRAD_SCALE, t, 1.0))
        .sum::<f32>()
        / targets.len() as f32
}

/// `BinSpecificLoss` of logits `[n, 4]` for `targets` (bins, on the host): the mean over the batch
/// of `CE_i * LOSS_WEIGHTS[target_i]`, plus `BIN1_LOGIT_NORM` times the mean L2 norm of the
/// logit rows whose target is bin 1 (the term is absent when the batch has none). Returns a
/// one-element tensor.
pub fn bin_specific_loss(logits: Tensor<2>, targets: &[u8]) -> Tensor<1> {
    bin_specific_share(logits, targets, targets)
}

/// The part of `batch`'s [`bin_specific_loss`] that the shard `targets` (with its logits) makes
/// up: both means are taken over the whole batch, so the shares of a batch's shards sum to its
/// loss.
pub fn bin_specific_share(logits: Tensor<2>, targets: &[u8], batch: &[u8]) -> Tensor<1> {
    let device = logits.device();
    let n = targets.len();
    let y: Vec<i64> = targets.iter().map(|&t| i64::from(t)).collect();
    let y = Tensor::<2, Int>::from_data(TensorData::new(y, [n, 1]), &device);
    let w: Vec<f32> = targets.iter().map(|&t| at(&LOSS_WEIGHTS, t, 1.0)).collect();
    let w = Tensor::<1>::from_data(TensorData::new(w, [n]), &device);
    let log_p = burn::tensor::activation::log_softmax(logits.clone(), 1);
    let ce: Tensor<1> = log_p.gather(1, y).squeeze_dim(1).neg();
    let loss = (ce * w).sum().div_scalar(batch.len().max(1) as f32);
    let bin1: Vec<i64> = targets
        .iter()
        .enumerate()
        .filter(|(_, t)| **t == 1)
        .map(|(i, _)| i as i64)
        .collect();
    if bin1.is_empty() {
        return loss;
    }
    let batch_bin1 = batch.iter().filter(|t| **t == 1).count().max(1);
    let rows = bin1.len();
    let idx = Tensor::<1, Int>::from_data(TensorData::new(bin1, [rows]), &device);
    let norms: Tensor<1> = logits
        .select(0, idx)
        .square()
        .sum_dim(1)
        .sqrt()
        .squeeze_dim(1);
    loss + norms.sum().mul_scalar(BIN1_LOGIT_NORM / batch_bin1 as f32)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn sampler_weights_are_inverse_bin_count_times_difficulty() {
        // Counts: bin 0 twice, bin 1 once, bin 2 once, bin 3 twice.
        // Weights: 1.0/2 = 0.5, 0.5, 2.0/1 = 2.0, 1.5/1 = 1.5, 1.5/2 = 0.75, 0.75; sum 6.0.
        let w = sampler_weights(&[0, 0, 1, 2, 3, 3]);
        assert_eq!(w, vec![0.5, 0.5, 2.0, 1.5, 0.75, 0.75]);
        // Normalised: 1/12, 1/12, 1/3, 1/4, 1/8, 1/8; per bin 1/6, 1/3, 1/4, 1/4.
        let total: f64 = w.iter().sum();
        let p: Vec<f64> = w.iter().map(|v| v / total).collect();
        let expect = [1.0 / 12.0, 1.0 / 12.0, 1.0 / 3.0, 0.25, 0.125, 0.125];
        for (a, b) in p.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{p:?}");
        }
    }

    #[test]
    fn the_sampler_draws_bin_1_about_twice_as_often_as_bin_0() {
        // 50 windows of bin 0 and 50 of bin 1: bin 1 weighs 2/50 a window, bin 0 1/50, so bin 1
        // should make about 2/3 of the draws.
        let labels: Vec<u8> = (0..100).map(|i| u8::from(i >= 50)).collect();
        let w = sampler_weights(&labels);
        let mut rng = ChaCha8Rng::seed_from_u64(860);
        let (mut zeros, mut ones) = (0usize, 0usize);
        for _ in 0..100 {
            let draw = draw_epoch(&w, &mut rng).unwrap();
            assert_eq!(draw.len(), 100);
            for i in draw {
                if labels[i] == 1 {
                    ones += 1;
                } else {
                    zeros += 1;
                }
            }
        }
        let ratio = ones as f64 / zeros as f64;
        assert!((1.8..2.2).contains(&ratio), "bin 1 / bin 0 draws: {ratio}");
        // The same seed draws the same epoch.
        let a = draw_epoch(&w, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let b = draw_epoch(&w, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn an_empty_training_set_cannot_be_sampled() {
        let e = draw_epoch(&[], &mut ChaCha8Rng::seed_from_u64(1)).unwrap_err();
        assert!(e.to_string().contains("direction sampler"), "{e}");
    }

    #[test]
    fn the_gradient_multiplier_is_the_batch_mean_of_the_table() {
        // (1.0 + 1.1 + 1.1 + 1.0) / 4 = 1.05.
        assert!((grad_multiplier(&[0, 1, 1, 3]) - 1.05).abs() < 1e-6);
        assert_eq!(grad_multiplier(&[0, 2, 3]), 1.0);
        assert_eq!(grad_multiplier(&[]), 1.0);
    }

    #[test]
    fn the_bin_specific_loss_matches_a_hand_computation() {
        let device = Device::flex();
        // Row 0: logits [0, 0, 0, 0], target 0 -> CE = ln 4 = 1.386294, weight 1.0.
        // Row 1: logits [3, 4, 0, 0], target 1 -> CE = ln(e^3 + e^4 + 2) - 4
        //        = ln(20.085537 + 54.598150 + 2) - 4 = ln 76.683687 - 4 = 0.339689, weight 1.2
        //        -> 0.407627; its L2 norm is sqrt(9 + 16) = 5.
        // Row 2: logits [0, 0, ln 2, 0], target 2 -> CE = ln 5 - ln 2 = 0.916291, weight 1.1
        //        -> 1.007920.
        // Mean of the weighted CE: (1.386294 + 0.407627 + 1.007920) / 3 = 0.933947.
        // Bin-1 term: 0.1 * mean(5) = 0.5. Total 1.433947.
        let l2 = std::f32::consts::LN_2;
        let logits = Tensor::<2>::from_data(
            TensorData::new(
                vec![0.0, 0.0, 0.0, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0, l2, 0.0],
                [3, 4],
            ),
            &device,
        );
        let v: f32 = bin_specific_loss(logits.clone(), &[0, 1, 2]).into_scalar();
        assert!((v - 1.433947).abs() < 1e-4, "{v}");
        // Shards keep the batch's means: rows 0-1 make up (1.386294 + 0.407627) / 3 + 0.1 * 5 / 1
        // = 1.097974 of it, row 2 1.007920 / 3 = 0.335973; together 1.433947.
        let rows = |r: Vec<i64>| {
            let k = r.len();
            logits.clone().select(
                0,
                Tensor::<1, Int>::from_data(TensorData::new(r, [k]), &device),
            )
        };
        let a: f32 = bin_specific_share(rows(vec![0, 1]), &[0, 1], &[0, 1, 2]).into_scalar();
        let b: f32 = bin_specific_share(rows(vec![2]), &[2], &[0, 1, 2]).into_scalar();
        assert!((a - 1.097974).abs() < 1e-4, "{a}");
        assert!((b - 0.335973).abs() < 1e-4, "{b}");
        // Without a bin-1 target the norm term is absent: rows 0 and 2 with targets 0 and 2
        // give (1.386294 + 1.007920) / 2 = 1.197107.
        let two = logits.select(
            0,
            Tensor::<1, Int>::from_data(TensorData::new(vec![0i64, 2], [2]), &device),
        );
        let v: f32 = bin_specific_loss(two, &[0, 2]).into_scalar();
        assert!((v - 1.197107).abs() < 1e-4, "{v}");
    }
}
