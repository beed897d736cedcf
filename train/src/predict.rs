//! Applying a finished run's model to new windows: `run.json` says which model and classes,
//! `inputs.json` (written by the run) holds the exact scaler and window shape training used, and
//! one seed's weights (`seed-N/model.bpk`, or `seed-N/model.rf.json` for the forest) make the
//! model. So a run folder alone is enough: the dataset it trained on need not be at hand.
//!
//! Input: one Parquet file in the layout of the table the run trained on (`windows_single` or
//! `windows_multi`: `trial_id`, `features`, and `window_id` / `array_id` where present; labels
//! are not read), or a trial recording (MCAP) for a single-array run: it is preprocessed and cut
//! as the run's dataset build did (`inputs.json` keeps the build's preprocessing, window length
//! and stride, and the shift it added to the gas channels), every presenting window of every
//! usable array, without the label filters (no source pose is needed); a legacy bag comes in
//! through the caller's reader (a topic map). Each window keeps its dataset row's id (for a
//! recording: the id the build gives the windows it keeps) and its start and end time, and
//! gets its predicted class, the softmax probability of it and the two most probable classes;
//! the forest gives only the class (smartcore exposes no per-tree votes). A Parquet file from
//! another dataset version than the run's, whose shift differs, is scored with a warning. Not
//! here: printing (the `scensory predict` command renders [`Predictions`]).

use crate::baselines::rf::RandomForest;
use crate::data::{self, Shape, Table};
use crate::fit;
use crate::models::Classifier;
use crate::run::files::{
    INPUTS_FILE, check_weights, forest_file, load_weights, read_json, read_record, weights_file,
};
use crate::run::models::{self, WithClassifier, with_classifier};
use crate::run::{Inputs, RunRecord, Task};
use crate::{Result, TrainError};
use burn::prelude::*;
use rayon::prelude::*;
use scensory_dataset::cut_recording;
use scensory_dataset::recording::Recording;
use scensory_dataset::store::FEATURES;
use scensory_dataset::store::rows::single_window_id;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One window's prediction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    /// The window's id: its dataset row's `window_id` (`TRIAL/aA/IIIII`) for a Parquet file
    /// and for a recording's windows a build keeps; `TRIAL/aA/present+S.Ss` for a recording's
    /// windows a label filter drops; `row N` for a file without the column.
    pub window_id: String,
    /// `trial_id`.
    pub trial_id: String,
    /// `array_id`, where the file has it.
    pub array_id: Option<u8>,
    /// The window's first sample time (ns since the Unix epoch), where known.
    pub start_ns: Option<u64>,
    /// Its last sample time.
    pub end_ns: Option<u64>,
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
    /// What may make the predictions mean less than they seem (a file from another dataset
    /// version, whose features carry another shift).
    pub warnings: Vec<String>,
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

/// Softmax probabilities per row of `x` (`dim` values per row), [`fit::EVAL_BATCH`] rows at a
/// time on parallel threads, in row order.
fn probabilities<M: Classifier>(
    model: &M,
    x: &[f32],
    dim: usize,
    classes: usize,
    device: &Device,
) -> Result<Vec<Vec<f64>>> {
    let parts = x
        .par_chunks(fit::EVAL_BATCH * dim.max(1))
        .map(|chunk| {
            let rows = chunk.len() / dim.max(1);
            let t = Tensor::<2>::from_data(TensorData::new(chunk.to_vec(), [rows, dim]), device);
            let logits = fit::to_f32(model.logits(t), "predict")?;
            Ok(logits.chunks_exact(classes.max(1)).map(softmax).collect())
        })
        .collect::<Result<Vec<Vec<_>>>>()?;
    Ok(parts.concat())
}

/// Loads a seed's weights into the visited classifier and gives the probabilities of `x`.
struct Apply<'a> {
    weights: &'a Path,
    x: &'a [f32],
    classes: usize,
    device: &'a Device,
}

impl WithClassifier for Apply<'_> {
    type Out = Result<Vec<Vec<f64>>>;

    fn with<M: Classifier + 'static>(
        self,
        init: impl FnOnce(&Device) -> M,
        dim: usize,
    ) -> Self::Out {
        let model = load_weights(fit::blank(init, self.device), self.weights)?;
        probabilities(&model, self.x, dim, self.classes, self.device)
    }
}

/// What an input file is, from its first bytes (and a `.mcap` name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Parquet,
    Mcap,
}

fn kind(input: &Path) -> Result<Kind> {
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
    if head.starts_with(b"\x89MCAP") || input.extension().is_some_and(|e| e == "mcap") {
        Ok(Kind::Mcap)
    } else if head.starts_with(b"PAR1") {
        Ok(Kind::Parquet)
    } else {
        Err(TrainError::Format {
            file: input.to_path_buf(),
            message: "neither Parquet nor MCAP: give a Parquet file of window rows or a trial \
                      recording"
                .into(),
        })
    }
}

/// The windows of the recording `input`, cut as the run's dataset build cut them (unscaled,
/// shifted as the build shifted them).
fn read_recording(
    input: &Path,
    inputs: &Inputs,
    run_dir: &Path,
    read: RecordingReader<'_>,
) -> Result<data::Unlabelled> {
    let refuse = |message: String| TrainError::Format {
        file: input.to_path_buf(),
        message,
    };
    if inputs.table == Table::WindowsMulti {
        return Err(refuse(
            "a recording is applied to single-array runs only: build a dataset version from it \
             for a multi-array run"
                .into(),
        ));
    }
    let Some(how) = &inputs.recording else {
        return Err(refuse(format!(
            "{} does not say how its dataset cut recordings (a run from before MCAP input): \
             retrain it, or give a Parquet file of windows",
            run_dir.join(INPUTS_FILE).display()
        )));
    };
    let rec = read(input)?;
    let (signal, windows) = cut_recording(&rec, input, &how.preprocess, &how.windows, &how.shift)?;
    let trial = rec
        .trial
        .as_ref()
        .map_or_else(|| "recording".to_string(), |t| t.qualified_id());
    let mut out = data::Unlabelled {
        shape: Shape {
            steps: how.windows.length,
            arrays: 1,
            channels: FEATURES,
        },
        ..data::Unlabelled::default()
    };
    for w in windows {
        out.window_id.push(match w.kept_index {
            Some(i) => single_window_id(&trial, w.array_id, i),
            None => {
                let after_s = w.start_ns.saturating_sub(signal.present.as_ns()) as f64 / 1e9;
                format!("{trial}/a{}/present+{after_s:.1}s", w.array_id)
            }
        });
        out.trial_id.push(trial.clone());
        out.array_id.push(Some(w.array_id));
        out.times_ns.push(Some((w.start_ns, w.end_ns)));
        out.features.extend(w.features);
    }
    Ok(out)
}

/// The farthest a Parquet file lies below its version folder (`windows_single/split=x/f`).
const VERSION_DEPTH: usize = 4;

/// Warnings for a Parquet file scored by a run: when it lies in another dataset version than
/// the run's (found by the `manifest.json` of the version folder above it) whose shift
/// differs, or in no version folder at all, since its gas channels then need not carry the
/// shift the model was trained with.
fn parquet_warnings(input: &Path, record: &RunRecord, inputs: &Inputs) -> Vec<String> {
    let Some(want) = inputs.recording.as_ref().map(|r| r.shift) else {
        return Vec::new();
    };
    let manifest = input
        .ancestors()
        .skip(1)
        .take(VERSION_DEPTH)
        .map(|dir| dir.join(scensory_dataset::store::MANIFEST_FILE))
        .find(|m| m.is_file());
    let Some(file) = manifest else {
        return vec![format!(
            "{} lies in no dataset version folder, so whether its gas channels carry the shift {} was trained with cannot be checked",
            input.display(),
            record.manifest_id
        )];
    };
    match scensory_dataset::Manifest::load(&file) {
        Err(e) => vec![format!("its version's manifest does not read: {e}")],
        Ok(m) if m.id() == record.manifest_id => Vec::new(),
        Ok(m) if m.shift == want => Vec::new(),
        Ok(m) => {
            let shown = |s: &[f64]| {
                let v: Vec<String> = s.iter().map(|x| format!("{x:.4}")).collect();
                format!("[{}]", v.join(", "))
            };
            vec![format!(
                "{} is from {}, but the run trained on {}: that version shifted its gas channels by {}, the run's by {}, so the model sees offset inputs; score a file of {}, or a model trained on {}",
                input.display(),
                m.id(),
                record.manifest_id,
                shown(&m.shift),
                shown(&want),
                record.manifest_id,
                m.id()
            )]
        }
    }
}

/// Reads a recording (the native reader, or a legacy import through a topic map).
pub type RecordingReader<'a> = &'a dyn Fn(&Path) -> scensory_dataset::Result<Recording>;

/// Applies seed `seed` (default: the run's first) of the run at `run_dir` to the windows in
/// `input`; a recording is read with `read`.
pub fn predict(
    run_dir: &Path,
    input: &Path,
    seed: Option<u64>,
    read: RecordingReader<'_>,
) -> Result<Predictions> {
    let record: RunRecord = read_record(run_dir)?;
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
    let inputs: Inputs = read_json(&run_dir.join(INPUTS_FILE))?;
    let expected = inputs.shape();
    let mut warnings = Vec::new();
    let mut w = match kind(input)? {
        Kind::Mcap => read_recording(input, &inputs, run_dir, read)?,
        Kind::Parquet => {
            warnings = parquet_warnings(input, &record, &inputs);
            let steps = (inputs.table == Table::WindowsMulti).then_some(expected.steps);
            data::read_unlabelled(input, steps)?
        }
    };
    if w.is_empty() {
        return Err(TrainError::Format {
            file: input.to_path_buf(),
            message: "no windows".into(),
        });
    }
    if w.shape != expected {
        let s = |s: Shape| {
            format!(
                "{} steps x {} arrays x {} channels",
                s.steps, s.arrays, s.channels
            )
        };
        return Err(TrainError::Format {
            file: input.to_path_buf(),
            message: format!(
                "windows of {}, but the model takes {} ({} rows)",
                s(w.shape),
                s(expected),
                inputs.table.name()
            ),
        });
    }
    data::scale(
        &mut w.features,
        w.shape.channels,
        &inputs.scaler,
        inputs.scaling,
        &run_dir.join(INPUTS_FILE),
    )?;
    if let Some(c) = inputs.dropped_channel {
        (w.features, w.shape) = data::without_channel(&w.features, w.shape, c);
    }
    let classes = &record.classes;
    let c = &record.config;
    if c.task == Task::Distance {
        return Err(TrainError::Config {
            field: "model".into(),
            message: format!(
                "{} is a distance run (one regressor per species); predict applies the classification runs only, for now",
                run_dir.display()
            ),
        });
    }
    let device = Device::flex();
    let (x, _) = models::inputs(&w.features, w.shape, c.model);
    let weights = weights_file(run_dir, seed);
    let forest = forest_file(run_dir, seed);
    check_weights(
        run_dir,
        &record,
        if weights.exists() { &weights } else { &forest },
    )?;
    let apply = Apply {
        weights: &weights,
        x: &x,
        classes: classes.len(),
        device: &device,
    };
    let probs = with_classifier(c, w.shape, classes.len(), apply)?.transpose()?;
    if let Some(probs) = &probs
        && let Some(row) = probs.iter().position(|p| p.iter().any(|v| !v.is_finite()))
    {
        return Err(TrainError::Model {
            model: weights.display().to_string(),
            message: format!(
                "window {}: the model gives no finite probabilities (damaged weights?)",
                w.window_id.get(row).map_or("?", String::as_str)
            ),
        });
    }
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
            let labels = RandomForest::load(&forest)?.predict(&x)?;
            if let Some(label) = labels.iter().find(|&&l| l >= classes.len()) {
                return Err(TrainError::Format {
                    file: forest,
                    message: format!(
                        "the forest predicts class {label}, but the run has {} classes: not this run's forest",
                        classes.len()
                    ),
                });
            }
            labels
                .into_iter()
                .map(|label| (label, None, Vec::new()))
                .collect()
        }
    };
    for (i, (label, probability, top)) in labels.into_iter().enumerate() {
        windows.push(Prediction {
            window_id: w.window_id.get(i).cloned().unwrap_or_default(),
            trial_id: w.trial_id.get(i).cloned().unwrap_or_default(),
            array_id: w.array_id.get(i).copied().flatten(),
            start_ns: w.times_ns.get(i).copied().flatten().map(|t| t.0),
            end_ns: w.times_ns.get(i).copied().flatten().map(|t| t.1),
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
        warnings,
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

    #[test]
    fn probabilities_come_back_in_row_order_across_parallel_batches() {
        // 600 rows make three batches (256, 256, 88), scored on whichever threads; each row's
        // probabilities equal those of the row scored alone.
        let device = Device::flex();
        let model = crate::models::mlp::MlpConfig::new(3, 4).init(&device);
        let x: Vec<f32> = (0..600 * 3)
            .map(|i| ((i * 37) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let all = probabilities(&model, &x, 3, 4, &device).unwrap();
        assert_eq!(all.len(), 600);
        for row in [0, 255, 256, 511, 512, 599] {
            let alone = probabilities(&model, &x[row * 3..row * 3 + 3], 3, 4, &device).unwrap();
            for (a, b) in all[row].iter().zip(&alone[0]) {
                assert!((a - b).abs() < 1e-6, "row {row}: {a} vs {b}");
            }
        }
    }
}
