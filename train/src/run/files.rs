//! A run folder's files and where they lie, read and written in one place: the JSON records of
//! [`super::record`], the Markdown and CSV texts, the burn weights and the forests. Every error
//! names the file.
//!
//! ```text
//! <out>/run.json, metrics.json, inputs.json, report.md, confusion.png
//! <out>/seed-<N>/model.bpk | model.rf.json, history.csv, curves.png
//! <out>/seed-<N>/<species>/model.bpk, history.csv        (distance)
//! ```

use super::record::{FromRecording, Inputs, RunRecord};
use crate::data::Dataset;
use crate::{Result, TrainError};
use burn::module::{ModuleMapper, Param, ParamId};
use burn::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// `run.json`.
pub const RUN_FILE: &str = "run.json";
/// `metrics.json`.
pub const METRICS_FILE: &str = "metrics.json";

pub(crate) fn io(file: &Path) -> impl Fn(std::io::Error) -> TrainError + '_ {
    move |error| TrainError::Io {
        file: file.to_path_buf(),
        error,
    }
}

pub(crate) fn write(file: &Path, text: &str) -> Result<()> {
    write_whole(file, text.as_bytes())
}

/// Writes `bytes` to `file` whole or not at all: into a hidden sibling first, renamed over
/// `file` once complete, so a crash or a full disk never leaves a truncated file under the
/// name (a run's `run.json`, its reports, its plots).
pub(crate) fn write_whole(file: &Path, bytes: &[u8]) -> Result<()> {
    let name = file
        .file_name()
        .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let part = file.with_file_name(format!(".{name}.part"));
    if let Err(e) = std::fs::write(&part, bytes).map_err(io(&part)) {
        let _ = std::fs::remove_file(&part);
        return Err(e);
    }
    std::fs::rename(&part, file).map_err(io(file))
}

pub(crate) fn json<T: Serialize>(file: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| TrainError::Format {
        file: file.to_path_buf(),
        message: e.to_string(),
    })?;
    write(file, &(text + "\n"))
}

/// Saves burn weights to `file`, the parameters under ids numbered in the module's order: burn
/// draws every parameter's id at random per process, so two runs of one seed would write the
/// same weights into different files. (A mapper cannot renumber running statistics; the models
/// give theirs fixed ids, `models::batch_norm::init`.)
pub(crate) fn save<M: Module>(model: M, file: &Path) -> Result<()> {
    let model = model.map(&mut NumberedIds(0));
    model.save_file(file).map_err(|e| TrainError::Format {
        file: file.to_path_buf(),
        message: format!("writing weights: {e}"),
    })
}

/// Gives the float parameters the ids 0, 1, 2, ... in the order the module maps them.
struct NumberedIds(u64);

impl ModuleMapper for NumberedIds {
    fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.id = ParamId::from(self.0);
        self.0 += 1;
        param
    }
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

/// The names a run gives its weights files.
const WEIGHTS_NAMES: [&str; 2] = ["model.bpk", "model.rf.json"];

/// BLAKE3 of every weights file under the seed folders of the run at `run` (for
/// [`RunRecord::weights`]), by path relative to `run` with `/` separators.
pub fn hash_weights(
    run: &Path,
    seeds: &[u64],
) -> Result<std::collections::BTreeMap<String, String>> {
    fn walk(
        dir: &Path,
        rel: &str,
        out: &mut std::collections::BTreeMap<String, String>,
    ) -> Result<()> {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .map_err(io(dir))?
            .map(|e| e.map(|e| e.path()).map_err(io(dir)))
            .collect::<Result<_>>()?;
        entries.sort();
        for path in entries {
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or_default();
            let here = format!("{rel}/{name}");
            if path.is_dir() {
                walk(&path, &here, out)?;
            } else if WEIGHTS_NAMES.contains(&name) {
                out.insert(here, hash_file(&path)?);
            }
        }
        Ok(())
    }
    let mut out = std::collections::BTreeMap::new();
    for seed in seeds {
        let rel = format!("seed-{seed}");
        walk(&run.join(&rel), &rel, &mut out)?;
    }
    Ok(out)
}

fn hash_file(file: &Path) -> Result<String> {
    let bytes = std::fs::read(file).map_err(io(file))?;
    Ok(blake3::hash(&bytes).to_hex().to_string())
}

/// Checks the weights file `file` of the run at `run` against the hash `record` gives it: a file
/// the run did not write, or one altered since, is an error naming it (runs from before hashes
/// were recorded are not checked).
pub fn check_weights(run: &Path, record: &RunRecord, file: &Path) -> Result<()> {
    if record.weights.is_empty() {
        return Ok(());
    }
    let rel = file
        .strip_prefix(run)
        .ok()
        .and_then(|p| p.to_str())
        .unwrap_or_default()
        .replace(std::path::MAIN_SEPARATOR, "/");
    let Some(want) = record.weights.get(&rel) else {
        return Err(TrainError::Format {
            file: file.to_path_buf(),
            message: format!("{RUN_FILE} lists no such weights file: not this run's"),
        });
    };
    let found = hash_file(file)?;
    if &found != want {
        return Err(TrainError::Format {
            file: file.to_path_buf(),
            message: format!(
                "altered since the run wrote it (BLAKE3 {}, {RUN_FILE} says {})",
                &found[..16],
                &want[..want.len().min(16)]
            ),
        });
    }
    Ok(())
}

/// Where a seed's weights are (a classifier).
pub fn weights_file(run: &Path, seed: u64) -> PathBuf {
    run.join(format!("seed-{seed}")).join("model.bpk")
}

/// Reads `file` as JSON of type `T`; a missing or malformed file is an error naming it.
pub fn read_json<T: serde::de::DeserializeOwned>(file: &Path) -> Result<T> {
    let text = std::fs::read_to_string(file).map_err(|error| TrainError::Io {
        file: file.to_path_buf(),
        error,
    })?;
    serde_json::from_str(&text).map_err(|e| TrainError::Format {
        file: file.to_path_buf(),
        message: format!("not a run file of this version of scensory-train: {e}"),
    })
}

/// Reads only `run.json` of the run at `dir`.
pub fn read_record(dir: &Path) -> Result<RunRecord> {
    read_json(&dir.join(RUN_FILE))
}

/// The run file with the input transform.
pub const INPUTS_FILE: &str = "inputs.json";

/// Writes `inputs.json` for a run trained on `data` into `out`.
pub fn write_inputs(out: &Path, data: &Dataset) -> Result<()> {
    let shape = data.train().shape;
    let inputs = Inputs {
        table: data.table,
        scaling: data.scaling,
        steps: shape.steps,
        arrays: shape.arrays,
        channels: shape.channels + usize::from(data.dropped.is_some()),
        dropped_channel: data.dropped,
        scaler: data.scaler()?.clone(),
        recording: Some(FromRecording {
            preprocess: data.manifest.config.preprocess.clone(),
            windows: data.manifest.config.windows,
            shift: data.manifest.shift,
        }),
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

/// The folder of one species' model in a seed folder (the name with anything but letters,
/// digits, `.`, `-` and `_` replaced by `_`).
pub fn species_dir(run: &Path, seed: u64, species: &str) -> PathBuf {
    let safe: String = species
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') {
                c
            } else {
                '_'
            }
        })
        .collect();
    run.join(format!("seed-{seed}")).join(safe)
}

/// Where a seed's weights for `species` are.
pub fn species_weights_file(run: &Path, seed: u64, species: &str) -> PathBuf {
    species_dir(run, seed, species).join("model.bpk")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn species_folders_are_safe_names() {
        let d = species_dir(Path::new("r"), 860, "P. toxicarum/x");
        assert_eq!(d, Path::new("r/seed-860/P._toxicarum_x"));
        assert_eq!(
            species_weights_file(Path::new("r"), 1, "X.510"),
            Path::new("r/seed-1/X.510/model.bpk")
        );
    }
}
