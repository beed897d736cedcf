//! The training loop for the burn models: seeded, batched AdamW, the plateau scheduler and early
//! stopping on a validation metric with the best epoch's weights restored, and a history row per
//! epoch. One loop serves two objectives: classification ([`fit`]: class-weighted cross-entropy
//! on validation accuracy, or the direction recipe of `recipe`) and regression
//! ([`fit_regressor`]: MSE on validation MAE, the distance recipe).
//!
//! The optimiser is the paper's PyTorch one: AdamW with epsilon 1e-8 (burn's default is 1e-5)
//! and, where the recipe clips, `clip_grad_norm_`'s rule: every gradient scaled by
//! `max_norm / (norm + 1e-6)` when the global L2 norm over all of them exceeds `max_norm`
//! ([`clip_global_norm`]; burn's own clipping clips each parameter's gradient on its own).
//!
//! Each batch may be split into shards ([`FitConfig::shards`]) whose forward and backward
//! passes run on parallel threads, each on a fork of the model, their gradients summed: the
//! losses are shares of the batch's, so the update is the batch's own (up to float rounding).
//!
//! Determinism: the backend RNG (initialisation, dropout) is seeded with the run seed and the
//! batch order comes from a ChaCha8 stream of the same seed, so on the CPU `flex` backend a seed
//! gives the same weights and metrics every time. Each shard draws its dropout masks from a
//! stream of its own, seeded in shard order from the backend RNG, and the shards' gradients are
//! summed in shard order, so the result does not depend on the number of threads either. The
//! backend RNG may be process-wide, so one [`fit`] runs at a time in a process (a lock held from
//! seeding to the end); parallel test threads cannot interleave their draws. Not here: the test split (the caller evaluates it once,
//! with [`predict`], after `fit` returns) and the random forest (`baselines::rf`).

use crate::models::{Classifier, Regressor, dropout};
use crate::recipe::{self, Recipe};
use crate::schedule::{EarlyStopping, Mode, ReduceLrOnPlateau, Verdict};
use crate::{Result, TrainError};

use burn::module::{ModuleVisitor, Param};
use burn::nn::loss::{CrossEntropyLoss, CrossEntropyLossConfig, MseLoss, Reduction};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::Mutex;
use std::time::Instant;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Holds the process-wide backend RNG: seeding or drawing from it outside a [`fit`] (as tests
/// do, a module's random initial values included) takes this first, so it never shifts the
/// draws of a fit, or of a test that reseeds it, on another thread.
pub(crate) fn backend_rng() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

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
    /// Gradient clipping by the global L2 norm over all gradients, as PyTorch's
    /// `clip_grad_norm_` (`None`: none).
    pub grad_clip: Option<f32>,
    /// Early-stopping patience (epochs).
    pub patience: usize,
    /// Halve the rate on a validation-accuracy plateau (factor 0.5, patience 3).
    pub plateau: bool,
    /// Weight the loss by inverse class frequency in the training split (standard recipe only).
    pub class_weights: bool,
    /// The sampling and loss recipe (`standard` for runs recorded before recipes existed).
    #[serde(default)]
    pub recipe: Recipe,
    /// Parts each batch is split into, trained on parallel threads (1 for runs recorded before
    /// shards existed). Only for models whose samples do not interact within a batch: a
    /// BatchNorm's statistics would be a shard's, not the batch's.
    #[serde(default = "one")]
    pub shards: usize,
}

fn one() -> usize {
    1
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
            recipe: Recipe::Standard,
            shards: 1,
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

/// A `[rows, classes]` tensor's values, row-major; `model` names the caller in the error.
pub(crate) fn to_f32(t: Tensor<2>, model: &str) -> Result<Vec<f32>> {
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

/// Rows scored at once when nothing is trained (validation, test, prediction).
pub(crate) const EVAL_BATCH: usize = 256;

/// `f` of every `EVAL_BATCH` rows of `0..n`, the batches on parallel threads, the results in
/// row order.
fn per_eval_batch<T: Send>(n: usize, f: impl Fn(&[usize]) -> Result<T> + Sync) -> Result<Vec<T>> {
    let all: Vec<usize> = (0..n).collect();
    all.par_chunks(EVAL_BATCH).map(&f).collect()
}

/// Predicted labels for every row of `s` (the model in validation mode).
pub fn predict<M: Classifier>(
    model: &M,
    s: &Samples,
    classes: usize,
    device: &Device,
) -> Result<Vec<usize>> {
    let parts = per_eval_batch(s.len(), |idx| {
        let (x, _) = batch_tensors(s, idx, device);
        Ok(argmax_rows(&to_f32(model.logits(x), "predict")?, classes))
    })?;
    Ok(parts.concat())
}

/// How the loop trains on a batch and scores the validation split: the classification objective
/// (with or without the direction recipe) and the regression one. Keeps one loop for both.
trait Objective<M> {
    /// Fills `order` with the epoch's training samples, in batch order.
    fn order(&self, rng: &mut ChaCha8Rng, order: &mut Vec<usize>) -> Result<()>;
    /// The part of `batch`'s loss (one element) that its sub-slice `shard` makes up (the parts
    /// of a batch's shards sum to its loss), and the batch's factor its gradients are scaled by.
    fn shard_loss(
        &self,
        model: &M,
        shard: &[usize],
        batch: &[usize],
        device: &Device,
    ) -> (Tensor<1>, f32);
    /// Validation loss and the selection metric.
    fn validate(&self, model: &M, device: &Device) -> Result<(f64, f64)>;
}

/// Shuffles `order` (every training sample once).
fn shuffle(rng: &mut ChaCha8Rng, order: &mut [usize]) {
    order.shuffle(rng);
}

/// The classifiers' objective.
struct Classify<'a> {
    train: &'a Samples<'a>,
    validation: &'a Samples<'a>,
    classes: usize,
    /// The standard loss (train and plain devices); unused by the direction recipe.
    ce: (CrossEntropyLoss, CrossEntropyLoss),
    /// Its class weights, in label order (`None`: unweighted).
    weights: Option<Vec<f32>>,
    /// The direction recipe's sampler weights (`Some` selects the recipe).
    sampler: Option<Vec<f64>>,
}

impl<'a> Classify<'a> {
    fn new(
        config: &FitConfig,
        train: &'a Samples<'a>,
        validation: &'a Samples<'a>,
        classes: usize,
        device: &Device,
    ) -> Self {
        let plain = device.clone().without_autodiff();
        let weights = (config.class_weights && config.recipe == Recipe::Standard)
            .then(|| class_weights(train.labels, classes));
        let loss_config = CrossEntropyLossConfig::new().with_weights(weights.clone());
        Self {
            train,
            validation,
            classes,
            ce: (
                loss_config.init(&plain.clone().autodiff()),
                loss_config.init(&plain),
            ),
            weights,
            sampler: (config.recipe == Recipe::Direction)
                .then(|| recipe::sampler_weights(train.labels)),
        }
    }
}

impl<M: Classifier> Objective<M> for Classify<'_> {
    fn order(&self, rng: &mut ChaCha8Rng, order: &mut Vec<usize>) -> Result<()> {
        match &self.sampler {
            Some(w) => *order = recipe::draw_epoch(w, rng)?,
            None => shuffle(rng, order),
        }
        Ok(())
    }

    fn shard_loss(
        &self,
        model: &M,
        shard: &[usize],
        batch: &[usize],
        device: &Device,
    ) -> (Tensor<1>, f32) {
        let (x, y) = batch_tensors(self.train, shard, device);
        let logits = model.logits(x);
        let labels = |idx: &[usize]| -> Vec<u8> {
            idx.iter()
                .map(|&i| self.train.labels.get(i).copied().unwrap_or(0))
                .collect()
        };
        match self.sampler {
            Some(_) => {
                let (targets, all) = (labels(shard), labels(batch));
                // The reference multiplies every gradient by this factor after backward and
                // before clipping; scaling the loss before backward gives the same gradients.
                (
                    recipe::bin_specific_share(logits, &targets, &all),
                    recipe::grad_multiplier(&all),
                )
            }
            None => {
                // The weighted mean over the shard, times the shard's share of the batch's
                // total weight, is its part of the batch's weighted mean.
                let weight = |idx: &[usize]| -> f64 {
                    labels(idx)
                        .iter()
                        .map(|&l| match &self.weights {
                            Some(w) => f64::from(w.get(usize::from(l)).copied().unwrap_or(1.0)),
                            None => 1.0,
                        })
                        .sum()
                };
                let loss = self.ce.0.forward(logits, y);
                let share = (weight(shard) / weight(batch).max(f64::MIN_POSITIVE)) as f32;
                let part = if share == 1.0 {
                    loss
                } else {
                    loss.mul_scalar(share)
                };
                (part, 1.0)
            }
        }
    }

    /// Validation loss and accuracy (both sample-weighted over the evaluation batches).
    fn validate(&self, model: &M, device: &Device) -> Result<(f64, f64)> {
        let s = self.validation;
        let parts = per_eval_batch(s.len(), |idx| {
            let (x, y) = batch_tensors(s, idx, device);
            let logits = model.logits(x);
            let l: f32 = match self.sampler {
                Some(_) => {
                    let targets: Vec<u8> = idx
                        .iter()
                        .map(|&i| s.labels.get(i).copied().unwrap_or(0))
                        .collect();
                    recipe::bin_specific_loss(logits.clone(), &targets).into_scalar()
                }
                None => self.ce.1.forward(logits.clone(), y).into_scalar(),
            };
            let pred = argmax_rows(&to_f32(logits, "validation")?, self.classes);
            let correct = pred
                .iter()
                .zip(idx)
                .filter(|(p, i)| s.labels.get(**i).is_some_and(|&l| usize::from(l) == **p))
                .count();
            Ok((f64::from(l) * idx.len() as f64, correct))
        })?;
        // Summed in batch order, so the threads do not change the rounding.
        let (mut total, mut correct) = (0.0f64, 0usize);
        for (loss, right) in parts {
            total += loss;
            correct += right;
        }
        let n = s.len().max(1) as f64;
        Ok((total / n, correct as f64 / n))
    }
}

/// What the generic loop reports per epoch.
struct Row {
    epoch: usize,
    train_loss: f64,
    val_loss: f64,
    metric: f64,
    lr: f64,
    samples_per_s: f64,
}

/// A freshly initialised model to load saved weights into. Its random initial values are drawn
/// under the same lock as [`fit`]'s, so building it never shifts the draws of a fit running on
/// another thread (the backend RNG is process-wide); the values themselves are overwritten.
pub fn blank<M>(init: impl FnOnce(&Device) -> M, device: &Device) -> M {
    let _guard = backend_rng();
    init(device)
}

/// The seeded loop shared by classification and regression: AdamW (with clipping), the plateau
/// schedule and early stopping on the objective's metric (both in `mode`), the best weights kept.
#[allow(clippy::too_many_arguments)]
fn train_loop<M: Module + Sync + 'static, O: Objective<M> + Sync>(
    init: impl FnOnce(&Device) -> M,
    config: &FitConfig,
    objective: &O,
    n_train: usize,
    mut plateau: ReduceLrOnPlateau,
    mut stopping: EarlyStopping,
    seed: u64,
    device: &Device,
    mut on_epoch: impl FnMut(&Row),
) -> Result<(M, usize)> {
    let _guard = backend_rng();
    let plain = device.clone().without_autodiff();
    let ad = plain.clone().autodiff();
    plain.seed(seed);
    ad.seed(seed);
    let mut model = init(&ad);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut optim = AdamWConfig::new()
        .with_weight_decay(config.weight_decay as f32)
        .with_epsilon(ADAM_EPSILON)
        .init();
    let mut best: Option<(usize, M)> = None;
    let mut order: Vec<usize> = (0..n_train).collect();

    for epoch in 0..config.epochs {
        let lr = plateau.lr();
        let started = Instant::now();
        objective.order(&mut rng, &mut order)?;
        let mut loss_sum = 0.0f64;
        let mut batches = 0usize;
        for idx in order.chunks(config.batch) {
            let (value, mut grads) = batch_step(&model, objective, idx, config.shards, &ad);
            if let Some(max_norm) = config.grad_clip {
                clip_global_norm(&model, &mut grads, max_norm);
            }
            if !value.is_finite() {
                return Err(TrainError::Model {
                    model: "fit".into(),
                    message: format!("epoch {epoch}: the training loss is {value}"),
                });
            }
            loss_sum += f64::from(value);
            batches += 1;
            model = optim.step(lr, model, grads);
        }
        let seconds = started.elapsed().as_secs_f64();
        let snapshot = model.valid();
        let (val_loss, metric) = objective.validate(&snapshot, &plain)?;
        on_epoch(&Row {
            epoch,
            train_loss: loss_sum / batches.max(1) as f64,
            val_loss,
            metric,
            lr,
            samples_per_s: order.len() as f64 / seconds.max(1e-9),
        });
        if config.plateau {
            plateau.step(metric);
        }
        match stopping.observe(epoch, metric) {
            Verdict::Improved => best = Some((epoch, snapshot)),
            Verdict::Wait => {}
            Verdict::Stop => break,
        }
    }
    Ok(match best {
        Some((epoch, m)) => (m, epoch),
        None => (model.valid(), 0),
    })
}

/// One batch's loss and gradients: `batch` split into `shards` parts (as even as can be), each
/// part's forward and backward pass run in parallel on a fork of `model` (fresh autodiff
/// leaves, so the graphs stay apart) with a dropout stream of its own, the gradients summed in
/// shard order.
fn batch_step<M: Module + Sync, O: Objective<M> + Sync>(
    model: &M,
    objective: &O,
    batch: &[usize],
    shards: usize,
    device: &Device,
) -> (f32, GradientsParams) {
    let size = batch.len().div_ceil(shards.max(1)).max(1);
    let parts: Vec<(&[usize], u64)> = batch
        .chunks(size)
        .map(|shard| (shard, dropout::backend_seed(device)))
        .collect();
    let results: Vec<(f32, GradientsParams)> = parts
        .into_par_iter()
        .map(|(shard, seed)| {
            dropout::with_stream(seed, || {
                let fork = model.clone().fork(device);
                let (loss, factor) = objective.shard_loss(&fork, shard, batch, device);
                let value: f32 = loss.clone().into_scalar();
                let loss = if factor == 1.0 {
                    loss
                } else {
                    loss.mul_scalar(factor)
                };
                (value, GradientsParams::from_grads(loss.backward(), &fork))
            })
        })
        .collect();
    let mut total = 0.0f32;
    let mut sum = GradientsParams::new();
    for (value, mut grads) in results {
        total += value;
        model.visit(&mut AddGrads {
            into: &mut sum,
            from: &mut grads,
        });
    }
    (total, sum)
}

/// PyTorch's Adam epsilon (the paper's optimiser); burn's default is 1e-5.
const ADAM_EPSILON: f32 = 1e-8;

/// Scales every gradient of `model`'s parameters in `grads` by `max_norm / (norm + 1e-6)` when
/// their global L2 norm exceeds `max_norm`: PyTorch's `clip_grad_norm_`. Returns the norm.
fn clip_global_norm<M: Module>(model: &M, grads: &mut GradientsParams, max_norm: f32) -> f64 {
    let mut squares = SumSquares { grads, sum: 0.0 };
    model.visit(&mut squares);
    let norm = squares.sum.sqrt();
    let coef = f64::from(max_norm) / (norm + 1e-6);
    if coef < 1.0 {
        model.visit(&mut ScaleGrads {
            grads,
            factor: coef as f32,
        });
    }
    norm
}

/// Sums the squares of the gradients of the parameters visited.
struct SumSquares<'a> {
    grads: &'a GradientsParams,
    sum: f64,
}

impl ModuleVisitor for SumSquares<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let sum: f32 = g.square().sum().into_scalar();
            self.sum += f64::from(sum);
        }
    }
}

/// Multiplies the gradient of each parameter visited by `factor`.
struct ScaleGrads<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for ScaleGrads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// Adds `from`'s gradient of each parameter visited into `into`.
struct AddGrads<'a> {
    into: &'a mut GradientsParams,
    from: &'a mut GradientsParams,
}

impl ModuleVisitor for AddGrads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.from.remove::<D>(param.id) {
            let g = match self.into.remove::<D>(param.id) {
                Some(sum) => sum + g,
                None => g,
            };
            self.into.register(param.id, g);
        }
    }
}

fn check_sizes(config: &FitConfig, n_train: usize, n_val: usize) -> Result<()> {
    if config.batch == 0 {
        return Err(TrainError::Config {
            field: "batch".into(),
            message: "must be at least 1".into(),
        });
    }
    if n_train == 0 || n_val == 0 {
        return Err(TrainError::Config {
            field: "data".into(),
            message: "training and validation need at least one window each".into(),
        });
    }
    Ok(())
}

/// Trains the model `init` builds (on the autodiff version of `device`, after seeding) on
/// `train`, selecting on `validation`; `on_epoch` sees each epoch as it ends. With
/// [`Recipe::Direction`] the epochs are drawn by the direction sampler and the loss is the
/// bin-specific one (training and validation), with its gradient multiplier.
#[allow(clippy::too_many_arguments)]
pub fn fit<M: Classifier + 'static>(
    init: impl FnOnce(&Device) -> M,
    config: &FitConfig,
    train: &Samples,
    validation: &Samples,
    classes: usize,
    seed: u64,
    device: &Device,
    mut on_epoch: impl FnMut(&Epoch),
) -> Result<Fitted<M>> {
    check_sizes(config, train.len(), validation.len())?;
    let objective = Classify::new(config, train, validation, classes, device);
    let mut history = Vec::new();
    let (model, best_epoch) = train_loop(
        init,
        config,
        &objective,
        train.len(),
        ReduceLrOnPlateau::paper(config.lr),
        EarlyStopping::new(config.patience.max(1)),
        seed,
        device,
        |r| {
            let row = Epoch {
                epoch: r.epoch,
                train_loss: r.train_loss,
                val_loss: r.val_loss,
                val_accuracy: r.metric,
                lr: r.lr,
                samples_per_s: r.samples_per_s,
            };
            on_epoch(&row);
            history.push(row);
        },
    )?;
    Ok(Fitted {
        model,
        history,
        best_epoch,
    })
}

/// Inputs and regression targets of one split: `x` holds `y.len() * dim` values.
#[derive(Debug, Clone, Copy)]
pub struct Targets<'a> {
    /// Row after row.
    pub x: &'a [f32],
    /// Values per row.
    pub dim: usize,
    /// One target per row.
    pub y: &'a [f32],
}

impl Targets<'_> {
    fn batch(&self, idx: &[usize], device: &Device) -> (Tensor<2>, Tensor<1>) {
        let mut x = Vec::with_capacity(idx.len() * self.dim);
        for &i in idx {
            x.extend_from_slice(self.x.get(i * self.dim..(i + 1) * self.dim).unwrap_or(&[]));
        }
        let y: Vec<f32> = idx
            .iter()
            .map(|&i| self.y.get(i).copied().unwrap_or(0.0))
            .collect();
        (
            Tensor::<2>::from_data(TensorData::new(x, [idx.len(), self.dim]), device),
            Tensor::<1>::from_data(TensorData::new(y, [idx.len()]), device),
        )
    }
}

/// One epoch of a regressor's history.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RegressionEpoch {
    /// 0-based.
    pub epoch: usize,
    /// Mean training MSE over the epoch's batches.
    pub train_loss: f64,
    /// Validation MSE (sample-weighted).
    pub val_loss: f64,
    /// Validation MAE (the selection metric).
    pub val_mae: f64,
    /// The rate this epoch trained with.
    pub lr: f64,
    /// Training samples per second this epoch.
    pub samples_per_s: f64,
}

/// A trained regressor and how it got there.
#[derive(Debug)]
pub struct FittedRegressor<M> {
    /// The best epoch's weights (lowest validation MAE).
    pub model: M,
    /// Every epoch run.
    pub history: Vec<RegressionEpoch>,
    /// The epoch whose weights `model` holds.
    pub best_epoch: usize,
}

/// The regressors' objective: MSE, selected on validation MAE.
struct Regress<'a> {
    train: &'a Targets<'a>,
    validation: &'a Targets<'a>,
}

impl<M: Regressor> Objective<M> for Regress<'_> {
    fn order(&self, rng: &mut ChaCha8Rng, order: &mut Vec<usize>) -> Result<()> {
        shuffle(rng, order);
        Ok(())
    }

    fn shard_loss(
        &self,
        model: &M,
        shard: &[usize],
        batch: &[usize],
        device: &Device,
    ) -> (Tensor<1>, f32) {
        let (x, y) = self.train.batch(shard, device);
        let mse = MseLoss::new().forward(model.predict(x), y, Reduction::Mean);
        let share = shard.len() as f32 / batch.len().max(1) as f32;
        (
            if share == 1.0 {
                mse
            } else {
                mse.mul_scalar(share)
            },
            1.0,
        )
    }

    fn validate(&self, model: &M, device: &Device) -> Result<(f64, f64)> {
        let predicted = regress(model, self.validation, device)?;
        let (mut se, mut ae) = (0.0f64, 0.0f64);
        for (p, t) in predicted.iter().zip(self.validation.y) {
            let d = f64::from(*p) - f64::from(*t);
            se += d * d;
            ae += d.abs();
        }
        let n = predicted.len().max(1) as f64;
        Ok((se / n, ae / n))
    }
}

/// Predictions for every row of `s` (the model in validation mode).
pub fn regress<M: Regressor>(model: &M, s: &Targets, device: &Device) -> Result<Vec<f32>> {
    let parts = per_eval_batch(s.y.len(), |idx| {
        let (x, _) = s.batch(idx, device);
        model
            .predict(x)
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| TrainError::Model {
                model: "regress".into(),
                message: format!("reading predictions: {e:?}"),
            })
    })?;
    Ok(parts.concat())
}

/// Trains the regressor `init` builds on `train` with MSE, the plateau schedule (mode min, factor
/// 0.5, patience 5) and early stopping (min_delta 1e-6) on validation MAE, the best weights
/// restored: the paper's distance recipe (`config.plateau` and `config.patience` apply).
#[allow(clippy::too_many_arguments)]
pub fn fit_regressor<M: Regressor + 'static>(
    init: impl FnOnce(&Device) -> M,
    config: &FitConfig,
    train: &Targets,
    validation: &Targets,
    seed: u64,
    device: &Device,
    mut on_epoch: impl FnMut(&RegressionEpoch),
) -> Result<FittedRegressor<M>> {
    check_sizes(config, train.y.len(), validation.y.len())?;
    let objective = Regress { train, validation };
    let mut history = Vec::new();
    let (model, best_epoch) = train_loop(
        init,
        config,
        &objective,
        train.y.len(),
        ReduceLrOnPlateau::new(config.lr, 0.5, 5, 1e-4, 0.0).with_mode(Mode::Min),
        EarlyStopping::min(config.patience.max(1), EarlyStopping::PAPER_MIN_DELTA),
        seed,
        device,
        |r| {
            let row = RegressionEpoch {
                epoch: r.epoch,
                train_loss: r.train_loss,
                val_loss: r.val_loss,
                val_mae: r.metric,
                lr: r.lr,
                samples_per_s: r.samples_per_s,
            };
            on_epoch(&row);
            history.push(row);
        },
    )?;
    Ok(FittedRegressor {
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
    fn gradients_are_clipped_by_their_global_norm_as_clip_grad_norm_does() {
        let _rng = backend_rng();
        let device = Device::flex();
        let linear = nn::LinearConfig::new(2, 1).init(&device);
        let grads_of = |w: [f32; 2], b: f32| {
            let mut g = GradientsParams::new();
            g.register(
                linear.weight.id,
                Tensor::<2>::from_data(TensorData::new(w.to_vec(), [2, 1]), &device),
            );
            if let Some(bias) = &linear.bias {
                g.register(
                    bias.id,
                    Tensor::<1>::from_data(TensorData::new(vec![b], [1]), &device),
                );
            }
            g
        };
        let values = |g: &GradientsParams| {
            let mut c = Collect(g, Vec::new());
            linear.visit(&mut c);
            c.1.concat()
        };
        // Weight gradient (3, 0) and bias 4: global norm 5, where each tensor's own norm is
        // 3 and 4. Clipped to 1: all scaled by 1 / (5 + 1e-6), so (0.6, 0, 0.8), not each
        // tensor to norm 1 (1, 0, 1) as per-parameter clipping gives.
        let mut g = grads_of([3.0, 0.0], 4.0);
        let norm = clip_global_norm(&linear, &mut g, 1.0);
        assert!((norm - 5.0).abs() < 1e-9);
        let v = values(&g);
        let want = [0.6, 0.0, 0.8];
        assert_eq!(v.len(), 3);
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{v:?}");
        }
        // Under the bound: untouched.
        let mut g = grads_of([0.3, 0.0], 0.4);
        clip_global_norm(&linear, &mut g, 1.0);
        assert_eq!(values(&g), [0.3, 0.0, 0.4]);
    }

    #[test]
    fn argmax_takes_the_first_maximum() {
        assert_eq!(argmax_rows(&[0.1, 0.9, 0.5, 2.0, 2.0, 1.0], 3), vec![1, 0]);
    }

    /// Every parameter's gradient, in visiting order.
    struct Collect<'a>(&'a GradientsParams, Vec<Vec<f32>>);

    /// Asserts that `a` and `b` hold the same gradient for every parameter of `model` (more than
    /// 1000 values, within 1e-5 relative); returns `a`'s, flattened.
    fn assert_same_gradients<M: Module>(
        model: &M,
        a: &GradientsParams,
        b: &GradientsParams,
        what: &str,
    ) -> Vec<f32> {
        let (mut ca, mut cb) = (Collect(a, Vec::new()), Collect(b, Vec::new()));
        model.visit(&mut ca);
        model.visit(&mut cb);
        assert_eq!(ca.1.len(), cb.1.len());
        for (p, q) in ca.1.iter().zip(&cb.1) {
            assert_eq!(p.len(), q.len());
        }
        let (a, b) = (ca.1.concat(), cb.1.concat());
        assert!(a.len() > 1000, "{what}: {} gradient values", a.len());
        for (u, v) in a.iter().zip(&b) {
            assert!((u - v).abs() < 1e-5 * (1.0 + u.abs()), "{what}: {u} vs {v}");
        }
        a
    }

    impl ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let g = self
                .0
                .get::<D>(param.id)
                .map(|g| g.into_data().try_to_vec::<f32>());
            self.1.push(g.and_then(|g| g.ok()).unwrap_or_default());
        }
    }

    #[test]
    fn shards_of_a_batch_give_the_batch_loss_and_gradient() {
        use crate::models::species::SpeciesConfig;
        let _rng = backend_rng();
        let ad = Device::flex().autodiff();
        ad.seed(5);
        // No dropout, so that both ways run the same network. 11 windows of 30 x 9 with uneven
        // class counts (3, 4, 4: unequal class weights), four of them in bin 1; three shards of
        // 4, 4 and 3 windows.
        let n = 11;
        let x: Vec<f32> = (0..n * 270)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect();
        let labels: Vec<u8> = vec![0, 1, 2, 1, 2, 0, 1, 2, 0, 1, 2];
        let train = Samples {
            x: &x,
            dim: 270,
            labels: &labels,
        };
        let model = SpeciesConfig::new(4)
            .with_hidden(8)
            .with_heads(2)
            .with_dropout(0.0)
            .with_encoding_dropout(0.0)
            .init(&ad);
        let batch: Vec<usize> = (0..n).collect();
        for recipe in [Recipe::Standard, Recipe::Direction] {
            let config = FitConfig {
                recipe,
                ..FitConfig::default()
            };
            let objective = Classify::new(&config, &train, &train, 4, &ad);
            let (whole, g1) = batch_step(&model, &objective, &batch, 1, &ad);
            let (sharded, g3) = batch_step(&model, &objective, &batch, 3, &ad);
            assert!(
                (whole - sharded).abs() < 1e-5,
                "{recipe:?}: {whole} vs {sharded}"
            );
            let a = assert_same_gradients(&model, &g1, &g3, &format!("{recipe:?}"));
            assert!(a.iter().any(|g| g.abs() > 1e-4));
        }
    }

    #[test]
    fn shards_of_a_regression_batch_give_its_mse_and_gradient() {
        use crate::models::distance::DistanceConfig;
        let _rng = backend_rng();
        let ad = Device::flex().autodiff();
        ad.seed(6);
        let n = 7;
        let x: Vec<f32> = (0..n * 270)
            .map(|i| ((i * 53 % 97) as f32 / 48.0) - 1.0)
            .collect();
        let y: Vec<f32> = (0..n).map(|i| 0.1 + 0.03 * i as f32).collect();
        let train = Targets {
            x: &x,
            dim: 270,
            y: &y,
        };
        let model = DistanceConfig::new()
            .with_hidden(8)
            .with_layers(1)
            .with_heads(2)
            .with_heads2(2)
            .with_dropout(0.0)
            .with_input_dropout(0.0)
            .init(&ad);
        let objective = Regress {
            train: &train,
            validation: &train,
        };
        let batch: Vec<usize> = (0..n).collect();
        let (whole, g1) = batch_step(&model, &objective, &batch, 1, &ad);
        let (sharded, g2) = batch_step(&model, &objective, &batch, 2, &ad);
        // Relative: at a loss of 60, one f32 ulp is 4e-6, and the shards sum in another order.
        assert!(
            (whole - sharded).abs() <= 1e-6 * whole.abs().max(1.0),
            "{whole} vs {sharded}"
        );
        assert_same_gradients(&model, &g1, &g2, "regression");
    }
}
