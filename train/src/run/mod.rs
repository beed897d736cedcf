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
//! A distance run (one regressor per species) has the same `run.json`, its
//! own `metrics.json` (per species and seed, and per species over seeds) and `report.md` (the
//! paper's Table 2 layout), and per species a folder in each seed's:
//! `<out>/seed-<N>/<species>/model.bpk` and `<out>/seed-<N>/<species>/history.csv` (epoch,
//! train_loss, val_loss, val_mae, lr, samples_per_s).
//!
//! The test split is read once, after the first seed has trained, and every seed is scored on
//! it once. A run directory is never overwritten. Not here: the training loop (`fit`) or the
//! command line (`scensory train`).
//!
//! Map, bottom up: [`config`] (what a run is parameterised by), [`record`] (the files' typed
//! contents), [`observe`] (progress hooks), [`models`] (the model a config names), [`files`]
//! (the run folder's paths and IO), [`report`] and [`plots`]; then `classify` and `distance`,
//! the two kinds of run that [`train`] dispatches to by task.

pub mod config;
pub mod files;
pub mod models;
pub mod observe;
pub mod plots;
pub mod record;
pub mod report;

mod classify;
mod distance;

pub use config::{ModelKind, PAPER_SEEDS, RunConfig, Sizes, Task};
pub use observe::{Observer, Silent};
pub use record::{
    DistanceMetrics, FromRecording, Inputs, RunMetrics, RunRecord, SeedResult, SpeciesSeed,
    SpeciesSummary, Summary,
};

use crate::data::Dataset;
use crate::{Result, TrainError};
use scensory_dataset::store::DatasetRef;
use std::path::Path;

/// What a run measured: classification metrics, or distance errors per species.
#[derive(Debug, Clone, PartialEq)]
pub enum Measured {
    /// Species or direction, single- or multi-array.
    Classes(RunMetrics),
    /// Distance, one regressor per species.
    Distance(DistanceMetrics),
}

/// Trains `config` on the dataset `r` of the store at `root`, writing the run to `out`: the
/// classification tasks' models, or distance's regressors per species.
pub fn train(
    root: &Path,
    r: &DatasetRef,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn Observer,
) -> Result<(RunRecord, Measured)> {
    check_run(root, r, config, out)?;
    Ok(match config.task {
        Task::Distance => {
            let (record, m) = distance::train(root, r, config, out, progress)?;
            (record, Measured::Distance(m))
        }
        _ => {
            let (record, m) = classify::train(root, r, config, out, progress)?;
            (record, Measured::Classes(m))
        }
    })
}

/// [`train`] for a caller that needs a classification task's metrics (the ablation); an error
/// for distance, before anything is trained.
pub fn train_classifier(
    root: &Path,
    r: &DatasetRef,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn Observer,
) -> Result<(RunRecord, RunMetrics)> {
    if config.task == Task::Distance {
        return Err(TrainError::Config {
            field: "task".into(),
            message: "distance is a regression task: `run::train` trains its regressors".into(),
        });
    }
    check_run(root, r, config, out)?;
    classify::train(root, r, config, out, progress)
}

/// [`train`] for a caller that needs distance's metrics; an error for the other tasks, before
/// anything is trained.
pub fn train_distance(
    root: &Path,
    r: &DatasetRef,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn Observer,
) -> Result<(RunRecord, DistanceMetrics)> {
    if config.task != Task::Distance {
        return Err(TrainError::Config {
            field: "task".into(),
            message: format!(
                "{} is a classification task: `run::train` trains it",
                config.task.name()
            ),
        });
    }
    check_run(root, r, config, out)?;
    distance::train(root, r, config, out, progress)
}

/// A run needs distinct seeds, a device this build has, a folder that holds no run yet and
/// (unless `config.verify_dataset` is off) a version whose files match its manifest.
fn check_run(root: &Path, r: &DatasetRef, config: &RunConfig, out: &Path) -> Result<()> {
    if config.seeds.is_empty() {
        return Err(TrainError::Config {
            field: "seeds".into(),
            message: "at least one seed".into(),
        });
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(twice) = config.seeds.iter().find(|s| !seen.insert(**s)) {
        return Err(TrainError::Config {
            field: "seeds".into(),
            message: format!(
                "seed {twice} is listed twice (each seed trains once, into seed-{twice}/)"
            ),
        });
    }
    config.device.device()?;
    if out.join(files::RUN_FILE).exists() {
        return Err(TrainError::Config {
            field: "out".into(),
            message: format!("{} already holds a run; choose a new folder", out.display()),
        });
    }
    if config.verify_dataset {
        let verified = scensory_dataset::store::Store::new(root).verify(r)?;
        if !verified.problems.is_empty() {
            return Err(TrainError::Damaged {
                dataset: verified.version,
                problems: verified.problems,
            });
        }
    }
    Ok(())
}

/// BLAKE3 of `data`'s `manifest.json`, read when a run starts.
pub(crate) fn manifest_hash(data: &Dataset) -> Result<String> {
    let file = data.dir.join(scensory_dataset::store::MANIFEST_FILE);
    let bytes = std::fs::read(&file).map_err(files::io(&file))?;
    Ok(blake3::hash(&bytes).to_hex().to_string())
}
