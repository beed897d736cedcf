//! Applying a finished run's model to new windows: `run.json` says which model and classes,
//! `inputs.json` (written by the run) holds the exact scaler and window shape training used, and
//! one seed's weights (`seed-N/model.bpk`, or `seed-N/model.rf.json` for the forest) make the
//! model. So a run folder alone is enough: the dataset it trained on need not be at hand.
//!
//! Input: one Parquet file in the dataset's `windows_single` layout (`trial_id`, `features`, and
//! `window_id` / `array_id` where present); labels are not read. MCAP recordings are not
//! supported yet (they would need the dataset build's preprocessing and windowing first). Each
//! window gets its predicted class, the softmax probability of it and the two most probable
//! classes; the forest gives only the class (smartcore exposes no per-tree votes). Not here:
//! printing (the `scensory predict` command renders [`Predictions`]).

use crate::data::{self, Dataset, Scaling, WINDOWS_SINGLE};
use crate::features::{PER_CHANNEL, static_features_all};
use crate::fit;
use crate::models::Classifier;
use crate::models::direction::DirectionConfig;
use crate::models::mlp::MlpConfig;
use crate::run::{self, ModelKind, RunRecord, Task};
use crate::{Result, TrainError};
use burn::prelude::*;
use scensory_dataset::build::finish::Scaler;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The run file with the input transform.
pub const INPUTS_FILE: &str = "inputs.json";

/// `inputs.json`: how the run's model inputs were made from stored windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inputs {
    /// The table the windows come from.
    pub table: String,
    /// The scaling applied with `scaler`.
    pub scaling: Scaling,
    /// Time steps per window.
    pub steps: usize,
    /// Channels per step.
    pub channels: usize,
    /// The dataset version's scaler (fitted on its training rows).
    pub scaler: Scaler,
}

/// Writes `inputs.json` for a run trained on `data` into `out`.
pub fn write_inputs(out: &Path, data: &Dataset) -> Result<()> {
    let inputs = Inputs {
        table: WINDOWS_SINGLE.into(),
        scaling: data.scaling,
        steps: data.train().steps,
        channels: data.train().channels,
        scaler: data.scaler()?.clone(),
    };
    let file = out.join(INPUTS_FILE);
    let text = serde_json::to_string_pretty(&inputs).map_err(|e| TrainError::Format {
        file: file.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&file, text + "\n").map_err(|error| TrainError::Io { file, error })
}

/// Where a seed's forest is.
pub fn forest_file(run: &Path, seed: u64) -> PathBuf {
    run.join(format!("seed-{seed}")).join("model.rf.json")
}

/// One window's prediction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    /// `window_id` (or `row N`).
    pub window_id: String,
    /// `trial_id`.
    pub trial_id: String,
    /// `array_id`, where the file has it.
    pub array_id: Option<u8>,
    /// The predicted class.
    pub class: String,
    /// Its softmax probability (none for the forest).
    pub probability: Option<f64>,
    /// The two most probable classes with their probabilities (empty for the forest).
    pub top: Vec<(String, f64)>,
}

/// What [`predict`] returns.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Predictions {
    /// `NAME@vN` the model trained on.
    pub dataset: String,
    /// The model's report name.
    pub model: String,
    /// The task.
    pub task: Task,
    /// The seed whose weights were used.
    pub seed: u64,
    /// The input file.
    pub input: PathBuf,
    /// One per window, in file order.
    pub windows: Vec<Prediction>,
}

fn softmax(logits: &[f32]) -> Vec<f64> {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let exp: Vec<f64> = logits.iter().map(|&v| f64::from(v - max).exp()).collect();
    let sum: f64 = exp.iter().sum();
    exp.into_iter()
        .map(|e| e / sum.max(f64::MIN_POSITIVE))
        .collect()
}

/// A window's predicted label, its probability and the top two (class, probability).
type Called = (usize, Option<f64>, Vec<(String, f64)>);

/// Softmax probabilities per row of `x` (`dim` values per row).
fn probabilities<M: Classifier>(
    model: &M,
    x: &[f32],
    dim: usize,
    classes: usize,
    device: &Device,
) -> Result<Vec<Vec<f64>>> {
    let mut out = Vec::new();
    for chunk in x.chunks(256 * dim.max(1)) {
        let rows = chunk.len() / dim.max(1);
        let t = Tensor::<2>::from_data(TensorData::new(chunk.to_vec(), [rows, dim]), device);
        let logits = model
            .logits(t)
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| TrainError::Model {
                model: "predict".into(),
                message: format!("reading logits: {e:?}"),
            })?;
        out.extend(logits.chunks_exact(classes.max(1)).map(softmax));
    }
    Ok(out)
}

fn load_burn<M: Classifier>(
    model: M,
    file: &Path,
    x: &[f32],
    dim: usize,
    classes: usize,
    device: &Device,
) -> Result<Vec<Vec<f64>>> {
    let model = run::load_weights(model, file)?;
    probabilities(&model, x, dim, classes, device)
}

/// Checks `input` is a Parquet file, naming it and saying what is supported when it is not.
fn check_parquet(input: &Path) -> Result<()> {
    let mut head = [0u8; 8];
    let n = {
        use std::io::Read;
        let mut f = std::fs::File::open(input).map_err(|error| TrainError::Io {
            file: input.to_path_buf(),
            error,
        })?;
        f.read(&mut head).map_err(|error| TrainError::Io {
            file: input.to_path_buf(),
            error,
        })?
    };
    let head = head.get(..n).unwrap_or(&[]);
    let mcap = head.starts_with(b"\x89MCAP") || input.extension().is_some_and(|e| e == "mcap");
    if mcap {
        return Err(TrainError::Format {
            file: input.to_path_buf(),
            message: "MCAP input is not supported yet: give a Parquet file of windows_single \
                      rows (a dataset version's windows_single/split=*/*.parquet)"
                .into(),
        });
    }
    if !head.starts_with(b"PAR1") {
        return Err(TrainError::Format {
            file: input.to_path_buf(),
            message: "not a Parquet file: give a Parquet file of windows_single rows".into(),
        });
    }
    Ok(())
}

/// Applies seed `seed` (default: the run's first) of the run at `run_dir` to the windows in
/// `input`.
pub fn predict(run_dir: &Path, input: &Path, seed: Option<u64>) -> Result<Predictions> {
    let record: RunRecord = crate::compare::read_record(run_dir)?;
    let seeds = &record.config.seeds;
    let seed = match seed {
        None => seeds.first().copied().ok_or_else(|| TrainError::Format {
            file: run_dir.join("run.json"),
            message: "the run lists no seeds".into(),
        })?,
        Some(s) if seeds.contains(&s) => s,
        Some(s) => {
            let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
            return Err(TrainError::Config {
                field: "seed".into(),
                message: format!(
                    "seed {s} is not in the run at {} (its seeds: {})",
                    run_dir.display(),
                    list.join(", ")
                ),
            });
        }
    };
    let inputs: Inputs = crate::compare::read_json(&run_dir.join(INPUTS_FILE))?;
    check_parquet(input)?;
    let mut w = data::read_unlabelled(input)?;
    if w.is_empty() {
        return Err(TrainError::Format {
            file: input.to_path_buf(),
            message: "no windows".into(),
        });
    }
    if (w.steps, w.channels) != (inputs.steps, inputs.channels) {
        return Err(TrainError::Format {
            file: input.to_path_buf(),
            message: format!(
                "windows of {} steps x {} channels, but the model takes {} x {}",
                w.steps, w.channels, inputs.steps, inputs.channels
            ),
        });
    }
    data::scale(
        &mut w.features,
        w.channels,
        &inputs.scaler,
        inputs.scaling,
        &run_dir.join(INPUTS_FILE),
    )?;
    let classes = &record.classes;
    let k = classes.len();
    let c = &record.config;
    let sz = &c.sizes;
    let window_len = w.steps * w.channels;
    let device = Device::flex();
    let weights = run::weights_file(run_dir, seed);
    let probs: Option<Vec<Vec<f64>>> = match (c.model, c.task) {
        (_, Task::Distance) => {
            return Err(TrainError::Config {
                field: "model".into(),
                message: format!(
                    "{} is a distance run (one regressor per species); predict applies species and direction runs only, for now",
                    run_dir.display()
                ),
            });
        }
        (ModelKind::Rf, _) => None,
        (ModelKind::Mlp, _) => {
            let x = static_features_all(&w.features, window_len, w.channels);
            let dim = PER_CHANNEL * w.channels;
            let m = fit::blank(
                |d| MlpConfig::new(dim, k).with_hidden(sz.hidden).init(d),
                &device,
            );
            Some(load_burn(m, &weights, &x, dim, k, &device)?)
        }
        (ModelKind::Scensory, Task::Species) => {
            let m = fit::blank(
                |d| run::species_config(sz, k, w.steps, w.channels).init(d),
                &device,
            );
            Some(load_burn(m, &weights, &w.features, window_len, k, &device)?)
        }
        (ModelKind::Scensory, Task::Direction) => {
            let c = DirectionConfig::new()
                .with_classes(k)
                .with_hidden(sz.hidden)
                .with_heads(sz.heads)
                .with_layers(sz.lstm_layers)
                .with_steps(w.steps)
                .with_channels(w.channels);
            let m = fit::blank(|d| c.init(d), &device);
            Some(load_burn(m, &weights, &w.features, window_len, k, &device)?)
        }
    };
    let name = |i: usize| {
        classes
            .get(i)
            .cloned()
            .unwrap_or_else(|| format!("class {i}"))
    };
    let mut windows = Vec::with_capacity(w.len());
    let labels: Vec<Called> = match probs {
        Some(probs) => probs
            .iter()
            .map(|p| {
                let mut order: Vec<usize> = (0..p.len()).collect();
                let at = |i: usize| p.get(i).copied().unwrap_or(0.0);
                order.sort_by(|&a, &b| at(b).total_cmp(&at(a)).then(a.cmp(&b)));
                let best = order.first().copied().unwrap_or(0);
                let top = order.iter().take(2).map(|&i| (name(i), at(i))).collect();
                (best, p.get(best).copied(), top)
            })
            .collect(),
        None => {
            return Err(TrainError::Config {
                field: "model".into(),
                message: format!(
                    "{} is a random forest run: its forests are not saved yet, so it cannot predict",
                    run_dir.display()
                ),
            });
        }
    };
    for (i, (label, probability, top)) in labels.into_iter().enumerate() {
        windows.push(Prediction {
            window_id: w.window_id.get(i).cloned().unwrap_or_default(),
            trial_id: w.trial_id.get(i).cloned().unwrap_or_default(),
            array_id: w.array_id.get(i).copied().flatten(),
            class: name(label),
            probability,
            top,
        });
    }
    Ok(Predictions {
        dataset: record.manifest_id.clone(),
        model: c.model.label().into(),
        task: c.task,
        seed,
        input: input.to_path_buf(),
        windows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_sums_to_one_and_keeps_the_order() {
        let p = softmax(&[1.0, 3.0, 2.0]);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(p[1] > p[2] && p[2] > p[0]);
        // By hand: e^0 / (e^-2 + e^0 + e^-1) for the largest.
        let want = 1.0 / ((-2.0f64).exp() + 1.0 + (-1.0f64).exp());
        assert!((p[1] - want).abs() < 1e-12);
    }
}
