//! What a run writes about itself, as typed files: `run.json` ([`RunRecord`]: the dataset, its
//! manifest hash, the config, the test trials), `metrics.json` ([`RunMetrics`] for the
//! classification tasks, [`DistanceMetrics`] for distance) and `inputs.json` ([`Inputs`]: how
//! `predict` makes the model's inputs). Where they lie and how they are read and written is
//! [`super::files`]'s.

use super::config::RunConfig;
use crate::data::{Dataset, Scaling, Shape, Table, Windows};
use crate::metrics::{ClassMetrics, Confusion, MeanStd, RegressionMetrics};
use scensory_dataset::store::Scaler;
use scensory_dataset::{PreprocessConfig, WindowConfig};
use scensory_labeling::GAS_CHANNELS;
use serde::{Deserialize, Serialize};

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
    /// Windows per split (train, validation, test), as trained: the multi-array tasks redraw
    /// train and validation per seed ([`super::config::Task::validation`]), the same sizes
    /// every seed.
    pub windows: [usize; 3],
    /// The test trials, sorted: two runs compare only on the ones they share.
    pub test_trials: Vec<String>,
    /// The blake3 of each test trial's recording (from the manifest), by trial id: two runs
    /// compare on a trial only when both scored the same recording. Empty for runs from
    /// before it was recorded.
    #[serde(default)]
    pub test_recordings: std::collections::BTreeMap<String, String>,
    /// BLAKE3 of every weights file the run wrote, by its path in the run folder
    /// (`seed-860/model.bpk`): `predict` refuses weights that are not these. Empty for runs
    /// from before it was recorded.
    #[serde(default)]
    pub weights: std::collections::BTreeMap<String, String>,
}

/// Seeds as a report lists them: `860, 6265`.
pub fn seed_list(seeds: &[u64]) -> String {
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
            "Dataset `{}` (manifest BLAKE3 `{}`, {}); windows train/validation/test {}/{}/{}; {} test trial(s); seeds {}",
            self.manifest_id,
            self.manifest_blake3,
            if self.config.verify_dataset {
                "its files checked against it"
            } else {
                "its files NOT checked against it"
            },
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
        let test_recordings = test_trials
            .iter()
            .filter_map(|t| {
                let s = data.manifest.source(t)?;
                Some((t.clone(), s.blake3.clone()))
            })
            .collect();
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
            test_recordings,
            weights: Default::default(),
        }
    }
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
    /// The test confusion of each test trial, by trial id (they sum to `test.confusion`): what
    /// `train compare` scores a subset of trials from. Empty for runs from before it was
    /// recorded.
    #[serde(default)]
    pub test_trials: std::collections::BTreeMap<String, Confusion>,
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

/// One species' regressor of one seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeciesSeed {
    /// The species.
    pub species: String,
    /// The seed.
    pub seed: u64,
    /// Epochs run (0 for the forest).
    pub epochs: usize,
    /// The restored epoch (0-based).
    pub best_epoch: usize,
    /// Mean training samples per second over the epochs.
    pub samples_per_s: f64,
    /// Windows of the species per split (train, validation, test).
    pub windows: [usize; 3],
    /// Test errors (m).
    pub test: RegressionMetrics,
    /// Test MAE of predicting the species' mean training distance (m): the floor to beat.
    pub mean_baseline_mae: f64,
}

/// One species over seeds (a row of Table 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeciesSummary {
    /// The species.
    pub species: String,
    /// MAE (m).
    pub mae: MeanStd,
    /// MSE (m²).
    pub mse: MeanStd,
    /// RMSE (m).
    pub rmse: MeanStd,
    /// 0.045 m / MAE.
    pub resolution_ratio: MeanStd,
    /// Test MAE of the mean-distance predictor (m; the same for every seed).
    pub mean_baseline_mae: f64,
}

/// `metrics.json` of a distance run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistanceMetrics {
    /// Per species and seed, seed-major.
    pub seeds: Vec<SpeciesSeed>,
    /// Per species, in class order.
    pub species: Vec<SpeciesSummary>,
}

/// `inputs.json`: how the run's model inputs were made from stored windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inputs {
    /// The table the windows come from.
    pub table: Table,
    /// The scaling applied with `scaler`.
    pub scaling: Scaling,
    /// Time steps per window.
    pub steps: usize,
    /// Arrays per step (absent in runs from before the multi-array tasks: one).
    #[serde(default = "one")]
    pub arrays: usize,
    /// Channels per array, as stored (before `dropped_channel` is left out).
    pub channels: usize,
    /// The channel the model was trained without (an ablation run), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dropped_channel: Option<usize>,
    /// The dataset version's scaler (fitted on its training rows).
    pub scaler: Scaler,
    /// How the dataset build made windows from a recording (absent in runs from before MCAP
    /// input: such runs take Parquet only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<FromRecording>,
}

/// What cutting a recording's windows as the dataset build did takes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FromRecording {
    /// The build's grid, smoothing and baseline settings.
    pub preprocess: PreprocessConfig,
    /// The build's window length, stride and label rules (which name the windows it keeps).
    pub windows: WindowConfig,
    /// The positive shift the build added to the seven gas channels (fitted on its training
    /// trials).
    pub shift: [f64; GAS_CHANNELS],
}

fn one() -> usize {
    1
}

impl Inputs {
    /// The shape of the windows the model takes (as stored, before `dropped_channel`).
    pub fn shape(&self) -> Shape {
        Shape {
            steps: self.steps,
            arrays: self.arrays,
            channels: self.channels,
        }
    }
}
