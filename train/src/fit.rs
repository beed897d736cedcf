//! The training loop for the burn classifiers: seeded, batched AdamW with class-weighted
//! cross-entropy, the plateau scheduler on validation accuracy, early stopping with the best
//! epoch's weights restored, and a history row per epoch.
//!
//! Determinism: the backend RNG (initialisation, dropout) is seeded with the run seed and the
//! batch order comes from a ChaCha8 stream of the same seed, so on the CPU `flex` backend a seed
//! gives the same weights and metrics every time. The backend RNG may be process-wide, so one
//! [`fit`] runs at a time in a process (a lock held from seeding to the end); parallel test
//! threads cannot interleave their draws. Not here: the test split (the caller evaluates it once,
//! with [`predict`], after `fit` returns) and the random forest (`baselines::rf`).

use crate::models::Classifier;
use crate::schedule::{EarlyStopping, ReduceLrOnPlateau, Verdict};
use crate::{Result, TrainError};
use burn::grad_clipping::GradientClippingConfig;
use burn::nn::loss::{CrossEntropyLoss, CrossEntropyLossConfig};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;
use std::time::Instant;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Loop settings; the defaults are the paper's single-array species recipe.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitConfig {
    /// Most epochs.
    pub epochs: usize,
    /// Batch size.
    pub batch: usize,
    /// Initial learning rate.
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Gradient clipping by global norm (`None`: none).
    pub grad_clip: Option<f32>,
    /// Early-stopping patience (epochs).
    pub patience: usize,
    /// Halve the rate on a validation-accuracy plateau (factor 0.5, patience 3).
    pub plateau: bool,
    /// Weight the loss by inverse class frequency in the training split.
    pub class_weights: bool,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            epochs: 500,
            batch: 32,
            lr: 1e-4,
            weight_decay: 1e-4,
            grad_clip: Some(1.0),
            patience: EarlyStopping::PAPER_PATIENCE,
            plateau: true,
            class_weights: true,
        }
    }
}

/// Inputs and labels of one split, flattened: `x` holds `labels.len() * dim` values.
#[derive(Debug, Clone, Copy)]
pub struct Samples<'a> {
    /// Row after row.
    pub x: &'a [f32],
    /// Values per row.
    pub dim: usize,
    /// Class labels.
    pub labels: &'a [u8],
}

impl Samples<'_> {
    fn len(&self) -> usize {
        self.labels.len()
    }

    fn rows(&self, idx: &[usize]) -> Vec<f32> {
        let mut out = Vec::with_capacity(idx.len() * self.dim);
        for &i in idx {
            out.extend_from_slice(self.x.get(i * self.dim..(i + 1) * self.dim).unwrap_or(&[]));
        }
        out
    }
}

/// One epoch of the history.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Epoch {
    /// 0-based.
    pub epoch: usize,
    /// Mean training loss over the epoch's batches.
    pub train_loss: f64,
    /// Validation loss (sample-weighted mean).
    pub val_loss: f64,
    /// Validation accuracy (sample-weighted).
    pub val_accuracy: f64,
    /// The rate this epoch trained with.
    pub lr: f64,
    /// Training samples per second this epoch.
    pub samples_per_s: f64,
}

/// A trained model and how it got there.
#[derive(Debug)]
pub struct Fitted<M> {
    /// The best epoch's weights (on the plain, non-autodiff device).
    pub model: M,
    /// Every epoch run.
    pub history: Vec<Epoch>,
    /// The epoch whose weights `model` holds.
    pub best_epoch: usize,
}

/// Inverse-frequency class weights, in label order: `n / (classes * count)` (1 for a class with
/// no training rows).
pub fn class_weights(labels: &[u8], classes: usize) -> Vec<f32> {
    let mut counts = vec![0usize; classes];
    for &l in labels {
        if let Some(c) = counts.get_mut(usize::from(l)) {
            *c += 1;
        }
    }
    counts
        .iter()
        .map(|&c| {
            if c == 0 {
                1.0
            } else {
                labels.len() as f32 / (classes * c) as f32
            }
        })
        .collect()
}

fn batch_tensors(s: &Samples, idx: &[usize], device: &Device) -> (Tensor<2>, Tensor<1, Int>) {
    let x = Tensor::<2>::from_data(TensorData::new(s.rows(idx), [idx.len(), s.dim]), device);
    let y: Vec<i64> = idx
        .iter()
        .map(|&i| s.labels.get(i).copied().map_or(0, i64::from))
        .collect();
    let y = Tensor::<1, Int>::from_data(TensorData::new(y, [idx.len()]), device);
    (x, y)
}

fn to_f32(t: Tensor<2>, model: &str) -> Result<Vec<f32>> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| TrainError::Model {
            model: model.into(),
            message: format!("reading logits: {e:?}"),
        })
}

fn argmax_rows(logits: &[f32], classes: usize) -> Vec<usize> {
    logits
        .chunks_exact(classes.max(1))
        .map(|row| {
            row.iter()
                .enumerate()
                .fold((0, f32::NEG_INFINITY), |best, (i, &v)| {
                    if v > best.1 { (i, v) } else { best }
                })
                .0
        })
        .collect()
}

/// Predicted labels for every row of `s` (the model in validation mode, batches of 256).
pub fn predict<M: Classifier>(
    model: &M,
    s: &Samples,
    classes: usize,
    device: &Device,
) -> Result<Vec<usize>> {
    let mut out = Vec::with_capacity(s.len());
    let all: Vec<usize> = (0..s.len()).collect();
    for idx in all.chunks(256) {
        let (x, _) = batch_tensors(s, idx, device);
        out.extend(argmax_rows(&to_f32(model.logits(x), "predict")?, classes));
    }
    Ok(out)
}

/// Validation loss and accuracy.
fn evaluate<M: Classifier>(
    model: &M,
    s: &Samples,
    loss: &CrossEntropyLoss,
    classes: usize,
    device: &Device,
) -> Result<(f64, f64)> {
    let all: Vec<usize> = (0..s.len()).collect();
    let (mut total, mut correct) = (0.0f64, 0usize);
    for idx in all.chunks(256) {
        let (x, y) = batch_tensors(s, idx, device);
        let logits = model.logits(x);
        let l: f32 = loss.forward(logits.clone(), y).into_scalar();
        total += f64::from(l) * idx.len() as f64;
        let pred = argmax_rows(&to_f32(logits, "validation")?, classes);
        correct += pred
            .iter()
            .zip(idx)
            .filter(|(p, i)| s.labels.get(**i).is_some_and(|&l| usize::from(l) == **p))
            .count();
    }
    let n = s.len().max(1) as f64;
    Ok((total / n, correct as f64 / n))
}

/// Trains the model `init` builds (on the autodiff version of `device`, after seeding) on
/// `train`, selecting on `validation`; `on_epoch` sees each epoch as it ends.
#[allow(clippy::too_many_arguments)]
pub fn fit<M: Classifier>(
    init: impl FnOnce(&Device) -> M,
    config: &FitConfig,
    train: &Samples,
    validation: &Samples,
    classes: usize,
    seed: u64,
    device: &Device,
    mut on_epoch: impl FnMut(&Epoch),
) -> Result<Fitted<M>> {
    if config.batch == 0 {
        return Err(TrainError::Config {
            field: "batch".into(),
            message: "must be at least 1".into(),
        });
    }
    if train.len() == 0 || validation.len() == 0 {
        return Err(TrainError::Config {
            field: "data".into(),
            message: "training and validation need at least one window each".into(),
        });
    }
    let _guard = ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let plain = device.clone().without_autodiff();
    let ad = plain.clone().autodiff();
    plain.seed(seed);
    ad.seed(seed);
    let mut model = init(&ad);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);

    let weights = config
        .class_weights
        .then(|| class_weights(train.labels, classes));
    let loss_config = CrossEntropyLossConfig::new().with_weights(weights);
    let train_loss = loss_config.init(&ad);
    let val_loss = loss_config.init(&plain);
    let mut optim_config = AdamWConfig::new().with_weight_decay(config.weight_decay as f32);
    if let Some(clip) = config.grad_clip {
        optim_config = optim_config.with_grad_clipping(Some(GradientClippingConfig::Norm(clip)));
    }
    let mut optim = optim_config.init();
    let mut plateau = ReduceLrOnPlateau::paper(config.lr);
    let mut stopping = EarlyStopping::new(config.patience.max(1));
    let mut best: Option<(usize, M)> = None;
    let mut history = Vec::new();
    let mut order: Vec<usize> = (0..train.len()).collect();

    for epoch in 0..config.epochs {
        let lr = plateau.lr();
        let started = Instant::now();
        order.shuffle(&mut rng);
        let mut loss_sum = 0.0f64;
        let mut batches = 0usize;
        for idx in order.chunks(config.batch) {
            let (x, y) = batch_tensors(train, idx, &ad);
            let loss = train_loss.forward(model.logits(x), y);
            let value: f32 = loss.clone().into_scalar();
            if !value.is_finite() {
                return Err(TrainError::Model {
                    model: "fit".into(),
                    message: format!("epoch {epoch}: the training loss is {value}"),
                });
            }
            loss_sum += f64::from(value);
            batches += 1;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(lr, model, grads);
        }
        let seconds = started.elapsed().as_secs_f64();
        let snapshot = model.valid();
        let (vl, va) = evaluate(&snapshot, validation, &val_loss, classes, &plain)?;
        let row = Epoch {
            epoch,
            train_loss: loss_sum / batches.max(1) as f64,
            val_loss: vl,
            val_accuracy: va,
            lr,
            samples_per_s: train.len() as f64 / seconds.max(1e-9),
        };
        on_epoch(&row);
        history.push(row);
        if config.plateau {
            plateau.step(va);
        }
        match stopping.observe(epoch, va) {
            Verdict::Improved => best = Some((epoch, snapshot)),
            Verdict::Wait => {}
            Verdict::Stop => break,
        }
    }
    let (best_epoch, model) = match best {
        Some(b) => b,
        None => (0, model.valid()),
    };
    Ok(Fitted {
        model,
        history,
        best_epoch,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_weights_are_inverse_frequency_in_label_order() {
        // 6 labels, 3 classes: counts 3, 2, 1 -> 6/(3*3), 6/(3*2), 6/(3*1).
        let w = class_weights(&[0, 0, 0, 1, 1, 2], 3);
        assert_eq!(w, vec![6.0 / 9.0, 1.0, 2.0]);
        // An absent class gets 1.
        assert_eq!(class_weights(&[0, 0], 2), vec![0.5, 1.0]);
    }

    #[test]
    fn argmax_takes_the_first_maximum() {
        assert_eq!(argmax_rows(&[0.1, 0.9, 0.5, 2.0, 2.0, 1.0], 3), vec![1, 0]);
    }
}
