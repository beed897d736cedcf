//! A training run: one task, one model, several seeds, written to a run directory that traces
//! the model to its data:
//!
//! ```text
//! <out>/run.json            dataset name, version, manifest id and hash, task, model, the
//!                           resolved config, the seeds, the test trials
//! <out>/seed-<N>/history.csv  epoch, train_loss, val_loss, val_accuracy, lr, samples_per_s
//! <out>/seed-<N>/model.bpk    the restored best weights (burn record, burnpack)
//! <out>/seed-<N>/model.rf.json  the fitted forest (random-forest runs, instead)
//! <out>/seed-<N>/curves.png   loss and validation accuracy per epoch, best epoch marked
//! <out>/inputs.json         the scaler and window shape the model takes (for `predict`)
//! <out>/metrics.json        test metrics per seed and mean ± std over seeds
//! <out>/report.md           the paper's Table 1 layout, per-class scores, confusion matrix
//! <out>/confusion.png       the row-normalised confusion matrix summed over seeds
//! ```
//!
//! A distance run (`distance::train`, one regressor per species) has the same `run.json`, its
//! own `metrics.json` (per species and seed, and per species over seeds) and `report.md` (the
//! paper's Table 2 layout), and per species a folder in each seed's:
//! `<out>/seed-<N>/<species>/model.bpk` and `<out>/seed-<N>/<species>/history.csv` (epoch,
//! train_loss, val_loss, val_mae, lr, samples_per_s).
//!
//! The test split is read once, after the first seed has trained, and every seed is scored on
//! it once. A run directory is never overwritten. Not here: the training loop (`fit`) or the
//! command line (`scensory train`).

use crate::baselines::rf::{RandomForest, RfConfig};
use crate::data::{Dataset, Scaling, Shape, Table, Windows};
use crate::device::Compute;
use crate::features::static_features_all;
use crate::fit::{self, Epoch, FitConfig, RegressionEpoch, Samples};
use crate::metrics::{ClassMetrics, Confusion, MeanStd};
use crate::models::Classifier;
use crate::models::direction::DirectionConfig;
use crate::models::drosophila::DrosophilaConfig;
use crate::models::mlp::MlpConfig;
use crate::models::multi::{MultiDirectionConfig, MultiSpeciesConfig};
use crate::models::species::SpeciesConfig;
use crate::recipe::Recipe;
use crate::{Result, TrainError};
use burn::prelude::*;
use scensory_dataset::store::DatasetRef;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The paper's five seeds.
pub const PAPER_SEEDS: [u64; 5] = [860, 6265, 15795, 54886, 76820];

/// What is predicted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// The species (classes: the dataset's species names).
    Species,
    /// The direction bin (classes: bins 0..=3).
    Direction,
    /// The source distance (m), one regressor per species (`distance::train`).
    Distance,
    /// The species, from one synchronized window of every array (`windows_multi`).
    MultiSpecies,
    /// The direction bin about the testbed centre, from every array at once (`windows_multi`).
    MultiDirection,
}

/// Which model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// The paper's model for the task (TCN + attention for species, BiLSTM + attention for
    /// direction).
    Scensory,
    /// The static-feature MLP baseline.
    Mlp,
    /// The static-feature random forest baseline.
    Rf,
    /// The Drosophila-inspired denoise-aggregate-MLP baseline (`models::drosophila`).
    Drosophila,
}

impl Task {
    /// The name on the command line (`--task`).
    pub fn name(self) -> &'static str {
        match self {
            Task::Species => "species",
            Task::Direction => "direction",
            Task::Distance => "distance",
            Task::MultiSpecies => "multi-species",
            Task::MultiDirection => "multi-direction",
        }
    }

    /// The name in reports.
    pub fn label(self) -> &'static str {
        match self {
            Task::Species => "Species",
            Task::Direction => "Directions",
            Task::Distance => "Distance",
            Task::MultiSpecies => "Multi-array species",
            Task::MultiDirection => "Multi-array directions",
        }
    }

    /// The window table the task reads.
    pub fn table(self) -> Table {
        match self {
            Task::Species | Task::Direction | Task::Distance => Table::WindowsSingle,
            Task::MultiSpecies | Task::MultiDirection => Table::WindowsMulti,
        }
    }

    /// Whether the classes are the direction bins (else the species).
    pub fn is_direction(self) -> bool {
        matches!(self, Task::Direction | Task::MultiDirection)
    }
}

impl ModelKind {
    /// The name on the command line (`--model`).
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Scensory => "scensory",
            ModelKind::Mlp => "mlp",
            ModelKind::Rf => "rf",
            ModelKind::Drosophila => "drosophila",
        }
    }

    /// The name in reports.
    pub fn label(self) -> &'static str {
        match self {
            ModelKind::Scensory => "Scensory",
            ModelKind::Mlp => "Static MLP",
            ModelKind::Rf => "Random Forest",
            ModelKind::Drosophila => "Drosophila",
        }
    }
}

/// Model widths (the defaults are the paper's; tests shrink them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sizes {
    /// Hidden width (TCN/attention for species, LSTM units for direction and distance, MLP
    /// units).
    pub hidden: usize,
    /// Attention heads (for distance: the first attention's; the second has half as many).
    pub heads: usize,
    /// Stacked BiLSTM layers (direction, distance).
    pub lstm_layers: usize,
}

impl Default for Sizes {
    fn default() -> Self {
        Self {
            hidden: 64,
            heads: 4,
            lstm_layers: 3,
        }
    }
}

/// Everything a run is parameterised by (recorded in `run.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// What is predicted.
    pub task: Task,
    /// Which model.
    pub model: ModelKind,
    /// One training per seed.
    pub seeds: Vec<u64>,
    /// The loop (burn models).
    pub fit: FitConfig,
    /// The forest (random forest).
    pub rf: RfConfig,
    /// Model widths.
    pub sizes: Sizes,
    /// A channel left out of every window (`train ablate`), as an index into the nine.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drop_channel: Option<usize>,
    /// Where the burn models train (runs from before devices were recorded trained on the CPU).
    #[serde(default)]
    pub device: Compute,
}

impl RunConfig {
    /// The paper's recipe for `task` and `model` (ref/reference-code-facts.md 4.6): batch 32
    /// for species, 64 for direction and distance; lr 1e-4 for the paper's classifiers, 1e-3
    /// for the distance regressor and the MLP and Drosophila baselines (the paper gives none for
    /// them); the
    /// direction recipe (weighted sampler, bin-specific loss, gradient scaling) for the paper's
    /// direction model; for distance the reference's widths (128 LSTM units, 2 layers, 8 + 4
    /// heads). The multi-array models train as the reference's task 1 did: Adam without weight
    /// decay (AdamW with none is Adam), no schedule, no clipping, plain cross-entropy, lr 1e-4
    /// for species (8 heads) and 1e-5 for direction.
    pub fn paper(task: Task, model: ModelKind) -> Self {
        let mut fit = FitConfig {
            batch: match task {
                Task::Species | Task::MultiSpecies => 32,
                Task::Direction | Task::Distance | Task::MultiDirection => 64,
            },
            // Two shards per batch train on two threads (fit::FitConfig::shards); the
            // multi-array models' BatchNorm needs the whole batch.
            shards: match task {
                Task::MultiSpecies | Task::MultiDirection => 1,
                Task::Species | Task::Direction | Task::Distance => 2,
            },
            ..FitConfig::default()
        };
        if matches!(model, ModelKind::Mlp | ModelKind::Drosophila) || task == Task::Distance {
            fit.lr = 1e-3;
        }
        let mut sizes = Sizes::default();
        match (task, model) {
            (Task::Direction, ModelKind::Scensory) => fit.recipe = Recipe::Direction,
            (Task::Distance, ModelKind::Scensory) => {
                sizes = Sizes {
                    hidden: 128,
                    heads: 8,
                    lstm_layers: 2,
                };
            }
            (Task::MultiSpecies | Task::MultiDirection, ModelKind::Scensory) => {
                fit.weight_decay = 0.0;
                fit.plateau = false;
                fit.grad_clip = None;
                fit.class_weights = false;
                if task == Task::MultiDirection {
                    fit.lr = 1e-5;
                } else {
                    sizes.heads = 8;
                }
            }
            _ => {}
        }
        Self {
            task,
            model,
            seeds: PAPER_SEEDS.to_vec(),
            fit,
            rf: RfConfig::default(),
            sizes,
            drop_channel: None,
            device: Compute::Cpu,
        }
    }
}

/// `run.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The software.
    pub tool: String,
    /// Dataset name.
    pub dataset: String,
    /// Dataset version.
    pub version: u32,
    /// `NAME@vN`.
    pub manifest_id: String,
    /// BLAKE3 of the version's `manifest.json`.
    pub manifest_blake3: String,
    /// Class names in label order.
    pub classes: Vec<String>,
    /// The resolved configuration.
    pub config: RunConfig,
    /// Windows per split (train, validation, test).
    pub windows: [usize; 3],
    /// The test trials, sorted: two runs compare only on the same ones.
    pub test_trials: Vec<String>,
}

/// Seeds as a report lists them: `860, 6265`.
pub(crate) fn seed_list(seeds: &[u64]) -> String {
    seeds
        .iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

impl RunRecord {
    /// The report line naming the dataset, its manifest hash, the window counts, the test
    /// trials and the seeds (without the closing full stop).
    pub(crate) fn dataset_line(&self) -> String {
        format!(
            "Dataset `{}` (manifest BLAKE3 `{}`); windows train/validation/test {}/{}/{}; {} test trial(s); seeds {}",
            self.manifest_id,
            self.manifest_blake3,
            self.windows[0],
            self.windows[1],
            self.windows[2],
            self.test_trials.len(),
            seed_list(&self.config.seeds)
        )
    }

    /// The record of a run of `config` on `data` (whose manifest hashes to `manifest_blake3`),
    /// scored on the test windows `test`.
    pub(crate) fn new(
        data: &Dataset,
        manifest_blake3: String,
        classes: &[String],
        config: &RunConfig,
        test: &Windows,
    ) -> Self {
        let mut test_trials: Vec<String> = test.trial_id.clone();
        test_trials.sort();
        test_trials.dedup();
        Self {
            tool: format!("scensory-train {}", env!("CARGO_PKG_VERSION")),
            dataset: data.manifest.name.clone(),
            version: data.manifest.version,
            manifest_id: data.manifest.id(),
            manifest_blake3,
            classes: classes.to_vec(),
            config: config.clone(),
            windows: [data.train().len(), data.validation().len(), test.len()],
            test_trials,
        }
    }
}

/// BLAKE3 of `data`'s `manifest.json`, read when a run starts.
pub(crate) fn manifest_hash(data: &Dataset) -> Result<String> {
    let file = data.dir.join("manifest.json");
    let bytes = std::fs::read(&file).map_err(io(&file))?;
    Ok(blake3::hash(&bytes).to_hex().to_string())
}

/// The mean of per-epoch training rates (0 with none: a forest).
pub(crate) fn mean_rate(rates: impl ExactSizeIterator<Item = f64>) -> f64 {
    let n = rates.len();
    if n == 0 {
        0.0
    } else {
        rates.sum::<f64>() / n as f64
    }
}

/// One seed's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedResult {
    /// The seed.
    pub seed: u64,
    /// Epochs run (0 for the random forest).
    pub epochs: usize,
    /// The restored epoch (0-based).
    pub best_epoch: usize,
    /// Mean training samples per second over the epochs.
    pub samples_per_s: f64,
    /// Test scores.
    pub test: ClassMetrics,
}

/// Mean ± std over seeds of the headline numbers and the per-class ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Accuracy.
    pub accuracy: MeanStd,
    /// Macro precision.
    pub macro_precision: MeanStd,
    /// Macro recall.
    pub macro_recall: MeanStd,
    /// Macro F1.
    pub macro_f1: MeanStd,
    /// Per-class precision, label order.
    pub precision: Vec<MeanStd>,
    /// Per-class recall, label order.
    pub recall: Vec<MeanStd>,
    /// Per-class F1, label order.
    pub f1: Vec<MeanStd>,
    /// Confusion counts summed over seeds.
    pub confusion: Confusion,
}

/// `metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMetrics {
    /// Per seed.
    pub seeds: Vec<SeedResult>,
    /// Over seeds.
    pub summary: Summary,
}

/// Hooks for a progress display.
pub trait Progress {
    /// A seed starts (at most `epochs` epochs).
    fn seed_started(&mut self, _seed: u64, _epochs: usize) {}
    /// An epoch ended.
    fn epoch(&mut self, _seed: u64, _epoch: &Epoch) {}
    /// A seed is scored.
    fn seed_finished(&mut self, _result: &SeedResult) {}
    /// An epoch of a distance regressor ended (a distance run calls `seed_started` once per
    /// species and seed).
    fn distance_epoch(&mut self, _seed: u64, _species: &str, _epoch: &RegressionEpoch) {}
    /// A species' regressor of a seed is scored.
    fn distance_finished(&mut self, _result: &crate::distance::SpeciesSeed) {}
    /// Run `index` of `total` of an ablation starts (`label`: which channels it has).
    fn ablation_step(&mut self, _label: &str, _index: usize, _total: usize) {}
}

/// No display.
#[derive(Debug, Default)]
pub struct Silent;

impl Progress for Silent {}

pub(crate) fn io(file: &Path) -> impl Fn(std::io::Error) -> TrainError + '_ {
    move |error| TrainError::Io {
        file: file.to_path_buf(),
        error,
    }
}

pub(crate) fn write(file: &Path, text: &str) -> Result<()> {
    std::fs::write(file, text).map_err(io(file))
}

pub(crate) fn json<T: Serialize>(file: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| TrainError::Format {
        file: file.to_path_buf(),
        message: e.to_string(),
    })?;
    write(file, &(text + "\n"))
}

/// The labels of `w` for `task`.
fn labels(w: &Windows, task: Task) -> &[u8] {
    if task.is_direction() {
        &w.bin
    } else {
        &w.species
    }
}

/// The model inputs of windows of `shape`: the scaled windows, or their static features (for
/// a multi-array window, those of every array's channels).
pub(crate) fn inputs(features: &[f32], shape: Shape, model: ModelKind) -> (Vec<f32>, usize) {
    match model {
        ModelKind::Scensory | ModelKind::Drosophila => (features.to_vec(), shape.values()),
        ModelKind::Mlp | ModelKind::Rf => (
            static_features_all(features, shape.values(), shape.per_step()),
            crate::features::PER_CHANNEL * shape.per_step(),
        ),
    }
}

/// What to do with a run's burn classifier once it is built (train it, or load weights into
/// it and apply it). A visitor, since every model is its own type.
pub(crate) trait WithClassifier {
    /// What it gives.
    type Out;
    /// Called with the model's initialiser and its input width.
    fn with<M: Classifier + 'static>(
        self,
        init: impl FnOnce(&Device) -> M,
        dim: usize,
    ) -> Self::Out;
}

/// Builds the burn classifier a run of `config` trains on windows of `shape` with `classes`
/// classes and hands it to `f`; `None` for the forest, and an error for distance (its
/// regressors are trained by `distance::train`).
pub(crate) fn with_classifier<F: WithClassifier>(
    config: &RunConfig,
    shape: Shape,
    classes: usize,
    f: F,
) -> Result<Option<F::Out>> {
    let sz = &config.sizes;
    let k = classes;
    let (_, dim) = inputs(&[], shape, config.model);
    let out = match (config.model, config.task) {
        (_, Task::Distance) => {
            return Err(TrainError::Config {
                field: "task".into(),
                message: "distance is a regression task: train it with `distance::train`".into(),
            });
        }
        (ModelKind::Rf, _) => return Ok(None),
        (ModelKind::Mlp, _) => {
            let c = MlpConfig::new(dim, k).with_hidden(sz.hidden);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Drosophila, _) => {
            let c = DrosophilaConfig::new(k)
                .with_steps(shape.steps)
                .with_channels(shape.per_step())
                .with_glomeruli(sz.hidden);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Scensory, Task::Species) => {
            let c = species_config(sz, k, shape.steps, shape.channels);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Scensory, Task::Direction) => {
            let c = DirectionConfig::new()
                .with_classes(k)
                .with_hidden(sz.hidden)
                .with_heads(sz.heads)
                .with_layers(sz.lstm_layers)
                .with_steps(shape.steps)
                .with_channels(shape.channels);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Scensory, Task::MultiSpecies) => {
            let c = MultiSpeciesConfig::new(k)
                .with_arrays(shape.arrays)
                .with_steps(shape.steps)
                .with_channels(shape.channels)
                .with_hidden(sz.hidden)
                .with_heads(sz.heads);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Scensory, Task::MultiDirection) => {
            let c = MultiDirectionConfig::new()
                .with_classes(k)
                .with_arrays(shape.arrays)
                .with_steps(shape.steps)
                .with_channels(shape.channels);
            f.with(|d| c.init(d), dim)
        }
    };
    Ok(Some(out))
}

/// Predicts the labels of a split.
type Scorer = Box<dyn Fn(&Samples) -> Result<Vec<usize>>>;

/// A trained model of any kind, ready to score.
enum Trained {
    Burn(Scorer),
    Forest(RandomForest),
}

/// Saves burn weights to `file`.
pub(crate) fn save<M: Module>(model: M, file: &Path) -> Result<()> {
    model.save_file(file).map_err(|e| TrainError::Format {
        file: file.to_path_buf(),
        message: format!("writing weights: {e}"),
    })
}

/// Loads weights saved by a run into `model` (built with the run's config); a damaged or
/// mismatched file is an error naming it.
pub fn load_weights<M: Module>(model: M, file: &Path) -> Result<M> {
    if !file.exists() {
        return Err(TrainError::Io {
            file: file.to_path_buf(),
            error: std::io::Error::from(std::io::ErrorKind::NotFound),
        });
    }
    model.try_load_file(file).map_err(|e| TrainError::Format {
        file: file.to_path_buf(),
        message: format!("not a weights file for this model: {e}"),
    })
}

/// The species model a run with `sizes` and `classes` trains (to load its weights into).
pub fn species_config(
    sizes: &Sizes,
    classes: usize,
    steps: usize,
    channels: usize,
) -> SpeciesConfig {
    SpeciesConfig::new(classes)
        .with_hidden(sizes.hidden)
        .with_heads(sizes.heads)
        .with_steps(steps)
        .with_channels(channels)
}

/// Trains the visited classifier and saves its best weights in the seed's folder.
struct Fit<'a> {
    config: &'a RunConfig,
    train: &'a Samples<'a>,
    validation: &'a Samples<'a>,
    classes: usize,
    seed: u64,
    dir: &'a Path,
    progress: &'a mut dyn Progress,
}

impl WithClassifier for Fit<'_> {
    type Out = Result<(Trained, Vec<Epoch>, usize)>;

    fn with<M: Classifier + 'static>(
        self,
        init: impl FnOnce(&Device) -> M,
        _dim: usize,
    ) -> Self::Out {
        let device = self.config.device.device()?;
        let (seed, classes) = (self.seed, self.classes);
        let progress = self.progress;
        let fitted = fit::fit(
            init,
            &self.config.fit,
            self.train,
            self.validation,
            classes,
            seed,
            &device,
            |e| progress.epoch(seed, e),
        )?;
        save(fitted.model.clone(), &self.dir.join("model.bpk"))?;
        let model = fitted.model;
        let score = move |s: &Samples| fit::predict(&model, s, classes, &device);
        Ok((
            Trained::Burn(Box::new(score)),
            fitted.history,
            fitted.best_epoch,
        ))
    }
}

fn history_csv(history: &[Epoch]) -> String {
    let mut out = String::from("epoch,train_loss,val_loss,val_accuracy,lr,samples_per_s\n");
    for e in history {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{:.1}",
            e.epoch, e.train_loss, e.val_loss, e.val_accuracy, e.lr, e.samples_per_s
        );
    }
    out
}

/// A run needs seeds, a device this build has and a folder that holds no run yet.
pub(crate) fn check_run(config: &RunConfig, out: &Path) -> Result<()> {
    if config.seeds.is_empty() {
        return Err(TrainError::Config {
            field: "seeds".into(),
            message: "at least one seed".into(),
        });
    }
    config.device.device()?;
    if out.join("run.json").exists() {
        return Err(TrainError::Config {
            field: "out".into(),
            message: format!("{} already holds a run; choose a new folder", out.display()),
        });
    }
    Ok(())
}

/// Trains `config` on the dataset `r` of the store at `root`, writing the run to `out`.
pub fn train(
    root: &Path,
    r: &DatasetRef,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<(RunRecord, RunMetrics)> {
    if config.task == Task::Distance {
        return Err(TrainError::Config {
            field: "task".into(),
            message: "distance is a regression task: train it with `distance::train`".into(),
        });
    }
    check_run(config, out)?;
    let data = Dataset::open(root, r, config.task.table(), Scaling::Standard)?
        .without(config.drop_channel)?;
    let classes: Vec<String> = if config.task.is_direction() {
        (0..4).map(|b| format!("bin {b}")).collect()
    } else {
        data.classes.clone()
    };
    if classes.len() < 2 {
        return Err(TrainError::Missing {
            dataset: data.manifest.id(),
            table: data.table.name().into(),
            split: "train (fewer than two classes)".into(),
        });
    }
    let k = classes.len();
    std::fs::create_dir_all(out).map_err(io(out))?;
    let manifest_blake3 = manifest_hash(&data)?;

    let (tr, va) = (data.train(), data.validation());
    let (tx, dim) = inputs(&tr.features, tr.shape, config.model);
    let (vx, _) = inputs(&va.features, va.shape, config.model);
    let train_s = Samples {
        x: &tx,
        dim,
        labels: labels(tr, config.task),
    };
    let val_s = Samples {
        x: &vx,
        dim,
        labels: labels(va, config.task),
    };

    let mut test: Option<(Windows, Vec<f32>)> = None;
    let mut results = Vec::new();
    for &seed in &config.seeds {
        let dir = out.join(format!("seed-{seed}"));
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        progress.seed_started(seed, config.fit.epochs);
        let fit = Fit {
            config,
            train: &train_s,
            validation: &val_s,
            classes: k,
            seed,
            dir: &dir,
            progress: &mut *progress,
        };
        let (trained, history, best_epoch) = match with_classifier(config, tr.shape, k, fit)? {
            Some(fitted) => fitted?,
            None => {
                let rf = RandomForest::fit(&tx, dim, train_s.labels, &config.rf, seed)?;
                rf.save(&crate::predict::forest_file(out, seed))?;
                (Trained::Forest(rf), Vec::new(), 0)
            }
        };
        if !history.is_empty() {
            write(&dir.join("history.csv"), &history_csv(&history))?;
            crate::plots::curves(&dir.join("curves.png"), seed, &history, best_epoch)?;
        }
        if test.is_none() {
            let w = data.test()?;
            let (x, _) = inputs(&w.features, w.shape, config.model);
            test = Some((w, x));
        }
        let Some((tw, txs)) = &test else {
            return Err(TrainError::Config {
                field: "test".into(),
                message: "the test split was not read".into(),
            });
        };
        let test_s = Samples {
            x: txs,
            dim,
            labels: labels(tw, config.task),
        };
        let predicted = match &trained {
            Trained::Burn(score) => score(&test_s)?,
            Trained::Forest(rf) => rf.predict(txs)?,
        };
        let truth: Vec<usize> = test_s.labels.iter().map(|&l| usize::from(l)).collect();
        let metrics = ClassMetrics::from_confusion(Confusion::from_labels(k, &truth, &predicted));
        let result = SeedResult {
            seed,
            epochs: history.len(),
            best_epoch,
            samples_per_s: mean_rate(history.iter().map(|e| e.samples_per_s)),
            test: metrics,
        };
        progress.seed_finished(&result);
        results.push(result);
    }

    let test_w = test.map(|(w, _)| w).unwrap_or_default();
    let record = RunRecord::new(&data, manifest_blake3, &classes, config, &test_w);
    let metrics = RunMetrics {
        summary: summarise(&results, k),
        seeds: results,
    };
    json(&out.join("run.json"), &record)?;
    json(&out.join("metrics.json"), &metrics)?;
    crate::predict::write_inputs(out, &data)?;
    crate::plots::confusion(&out.join("confusion.png"), &record, &metrics)?;
    let report = report(&record, &metrics) + &crate::plots::markdown(&metrics);
    write(&out.join("report.md"), &report)?;
    Ok((record, metrics))
}

fn summarise(results: &[SeedResult], k: usize) -> Summary {
    let over = |f: &dyn Fn(&ClassMetrics) -> f64| {
        MeanStd::of(&results.iter().map(|r| f(&r.test)).collect::<Vec<_>>())
    };
    let per_class = |f: &dyn Fn(&ClassMetrics) -> &Vec<f64>| {
        (0..k)
            .map(|c| over(&|m| f(m).get(c).copied().unwrap_or(0.0)))
            .collect()
    };
    let mut confusion = Confusion::new(k);
    for r in results {
        for (row, add) in confusion.counts.iter_mut().zip(&r.test.confusion.counts) {
            for (cell, v) in row.iter_mut().zip(add) {
                *cell += v;
            }
        }
    }
    Summary {
        accuracy: over(&|m| m.accuracy),
        macro_precision: over(&|m| m.macro_precision),
        macro_recall: over(&|m| m.macro_recall),
        macro_f1: over(&|m| m.macro_f1),
        precision: per_class(&|m| &m.precision),
        recall: per_class(&|m| &m.recall),
        f1: per_class(&|m| &m.f1),
        confusion,
    }
}

/// The best-epoch (counted from 1), epochs and training-rate cells of a seed's row; dashes for
/// a forest, which has no epochs.
pub(crate) fn epoch_cells(best_epoch: usize, epochs: usize, samples_per_s: f64) -> String {
    if epochs == 0 {
        "– | – | –".into()
    } else {
        format!("{} | {epochs} | {samples_per_s:.0}", best_epoch + 1)
    }
}

/// `report.md`: the paper's Table 1 layout (model | accuracy | macro P/R/F1, mean ± std in %),
/// then per seed, per class and the row-normalised confusion matrix summed over seeds.
pub fn report(record: &RunRecord, metrics: &RunMetrics) -> String {
    let s = &metrics.summary;
    let c = &record.config;
    let task = c.task.label();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# {} — {} on {}\n",
        c.model.label(),
        task,
        record.manifest_id
    );
    let _ = writeln!(out, "{}.\n", record.dataset_line());
    let _ = writeln!(
        out,
        "## Test results (%, mean ± sample std over {} seed(s))\n",
        c.seeds.len()
    );
    let _ = writeln!(out, "| Method | Task | Acc (%) | P (%) | R (%) | F1 (%) |");
    let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- |");
    let _ = writeln!(
        out,
        "| {} | {} | {} | {} | {} | {} |\n",
        c.model.label(),
        task,
        s.accuracy,
        s.macro_precision,
        s.macro_recall,
        s.macro_f1
    );
    if let Some((c, share)) = s.confusion.majority() {
        let name = record.classes.get(c).map_or("?", String::as_str);
        let _ = writeln!(
            out,
            "Always guessing the test split's largest class (`{name}`) scores {:.2} %; \
             guessing uniformly, {:.2} %.\n",
            share * 100.0,
            100.0 / s.confusion.classes() as f64
        );
    }
    let _ = writeln!(out, "## Per seed\n");
    let _ = writeln!(
        out,
        "| Seed | Acc (%) | P (%) | R (%) | F1 (%) | Best epoch | Epochs | Train samples/s |"
    );
    let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- | --- | --- |");
    for r in &metrics.seeds {
        let t = &r.test;
        let _ = writeln!(
            out,
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {} |",
            r.seed,
            t.accuracy * 100.0,
            t.macro_precision * 100.0,
            t.macro_recall * 100.0,
            t.macro_f1 * 100.0,
            epoch_cells(r.best_epoch, r.epochs, r.samples_per_s)
        );
    }
    let _ = writeln!(out, "\n## Per class (%, mean ± std)\n");
    let _ = writeln!(out, "| Class | Precision | Recall | F1 |");
    let _ = writeln!(out, "| --- | --- | --- | --- |");
    for (i, name) in record.classes.iter().enumerate() {
        let get = |v: &Vec<MeanStd>| v.get(i).map(ToString::to_string).unwrap_or_default();
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} |",
            get(&s.precision),
            get(&s.recall),
            get(&s.f1)
        );
    }
    let _ = writeln!(
        out,
        "\n## Confusion matrix (% of each true class, summed over seeds; rows true, columns predicted)\n"
    );
    let _ = writeln!(
        out,
        "| true \\ predicted | {} |",
        record.classes.join(" | ")
    );
    let _ = writeln!(out, "| --- |{}", " --- |".repeat(record.classes.len()));
    for (name, row) in record.classes.iter().zip(s.confusion.row_normalised()) {
        let cells: Vec<String> = row.iter().map(|v| format!("{:.2}", v * 100.0)).collect();
        let _ = writeln!(out, "| {name} | {} |", cells.join(" | "));
    }
    out
}

/// Where a seed's weights are.
pub fn weights_file(run: &Path, seed: u64) -> PathBuf {
    run.join(format!("seed-{seed}")).join("model.bpk")
}
