//! Scensory training (DESIGN section 8): reads a dataset version from the store and trains the
//! paper's models and baselines on it, with seeded runs that are deterministic on the CPU
//! backend, early stopping on validation, the test split read once at the end, and run
//! directories that trace every model to its data.
//!
//! Map, bottom up: [`data`] opens a version and scales its windows; [`device`] says where burn
//! models train (CPU, or CUDA with the `cuda` feature); [`features`] makes the baselines'
//! static features; [`models`] holds the burn modules; [`baselines`] the random forests;
//! [`schedule`] the plateau scheduler and early stopping burn lacks (modes max and min);
//! [`recipe`] the direction recipe's sampler, loss and gradient multiplier; [`fit`] the training
//! loop (classification and regression); [`metrics`] the scores; [`run`] a whole run of any
//! task (its config, its files, its reports and plots; [`run::train`] dispatches on the task);
//! then what works on finished runs: [`compare`] two side by side, [`ablate`] the
//! leave-one-channel-out ablation, [`loaded`] a finished run loaded to score windows,
//! [`predict`] a run's model applied to a file of windows;
//! [`synthetic`] a small dataset version for tests.
//! Not here: the CLI (the `scensory train` and `scensory predict` commands).

pub mod ablate;
pub mod baselines;
pub mod calibration;
pub mod compare;
pub mod data;
pub mod device;
pub mod features;
pub mod fit;
pub mod loaded;
pub mod metrics;
pub mod models;
pub mod predict;
pub mod recipe;
pub mod run;
pub mod schedule;
pub mod synthetic;

pub use run::{Measured, ModelKind, Observer, RunConfig, Silent, Task, train};

use std::path::PathBuf;

/// What can go wrong while training.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// The store or the dataset version (a version that does not exist names the ones that do).
    #[error(transparent)]
    Dataset(#[from] scensory_dataset::DatasetError),
    /// A file operation failed.
    #[error("{}: {error}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// A file's content is not what it should be (Parquet, a manifest field, weights).
    #[error("{}: {message}", file.display())]
    Format {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The dataset has no rows for what the task needs.
    #[error("dataset {dataset} has no {table} rows in split {split}")]
    Missing {
        /// `NAME@vN`.
        dataset: String,
        /// The table.
        table: String,
        /// The split.
        split: String,
    },
    /// The version's files do not match its manifest (checked before training): missing,
    /// altered or extra files.
    #[error(
        "dataset {dataset} does not match its manifest: {}; rebuild it (or train on it as it is with --no-verify)",
        list(problems)
    )]
    Damaged {
        /// `NAME@vN`.
        dataset: String,
        /// One line per file, as `dataset verify` prints them.
        problems: Vec<String>,
    },
    /// A setting is out of range or does not fit the task.
    #[error("{field}: {message}")]
    Config {
        /// The setting.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A model library failed (fitting the random forest, a non-finite loss).
    #[error("{model}: {message}")]
    Model {
        /// The model.
        model: String,
        /// What went wrong.
        message: String,
    },
}

/// The first problems of a list, and how many more there are.
fn list(problems: &[String]) -> String {
    const SHOWN: usize = 3;
    let mut text = problems
        .iter()
        .take(SHOWN)
        .cloned()
        .collect::<Vec<_>>()
        .join("; ");
    if problems.len() > SHOWN {
        text.push_str(&format!(" (and {} more)", problems.len() - SHOWN));
    }
    text
}

/// Result with [`TrainError`].
pub type Result<T, E = TrainError> = std::result::Result<T, E>;
