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

use crate::data::{self, Shape, Table};
use crate::loaded::LoadedRun;
use crate::run::files::INPUTS_FILE;
use crate::run::{Inputs, RunRecord, Task};
use crate::{Result, TrainError};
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
    let run = LoadedRun::load(run_dir, seed)?;
    let mut warnings = Vec::new();
    let w = match kind(input)? {
        Kind::Mcap => read_recording(input, &run.inputs, run_dir, read)?,
        Kind::Parquet => {
            warnings = parquet_warnings(input, &run.record, &run.inputs);
            let steps = (run.inputs.table == Table::WindowsMulti).then_some(run.inputs.steps);
            data::read_unlabelled(input, steps)?
        }
    };
    if w.is_empty() {
        return Err(TrainError::Format {
            file: input.to_path_buf(),
            message: "no windows".into(),
        });
    }
    let calls = run.classify(w.features, w.shape, input)?;
    let windows = calls
        .into_iter()
        .enumerate()
        .map(|(i, call)| Prediction {
            window_id: w.window_id.get(i).cloned().unwrap_or_default(),
            trial_id: w.trial_id.get(i).cloned().unwrap_or_default(),
            array_id: w.array_id.get(i).copied().flatten(),
            start_ns: w.times_ns.get(i).copied().flatten().map(|t| t.0),
            end_ns: w.times_ns.get(i).copied().flatten().map(|t| t.1),
            class: call.class,
            probability: call.probability,
            top: call.top,
        })
        .collect();
    Ok(Predictions {
        dataset: run.record.manifest_id.clone(),
        model: run.record.config.model.label().into(),
        task: run.task(),
        seed: run.seed,
        input: input.to_path_buf(),
        warnings,
        windows,
    })
}
