//! Scensory's data: the recording format ([`recording`]: one MCAP file per trial, ROS 2
//! profile, readable by Foxglove and the stock `mcap`/`mcap-ros2-support` readers), the dataset
//! build ([`pipeline`]: recordings -> preprocessed, labelled Parquet tables) and the versioned
//! [`store`] it publishes into.
//!
//! The recording format is a data contract, so it lives here with the data: the collector
//! writes through [`recording::Recorder`], and the dataset builder reads recordings without the
//! run engine or any hardware. Older ROS 2 bags with one topic per channel come in through a
//! topic map ([`legacy`]), as recordings the build uses unchanged. The store is the contract
//! with training: its tables, columns and manifest are spelt once, in [`store`], and training
//! reads a version through [`store::read_windows`].
//!
//! Layers, each using only those above it: [`recording`] and [`legacy`]; [`split`] (the
//! held-out split rules) and [`config`] (every build parameter); [`store`]; [`pipeline`].

pub mod config;
pub mod legacy;
pub mod lock;
pub mod pipeline;
pub mod recording;
pub mod split;
pub mod store;

pub use config::{BuildConfig, PreprocessConfig, WindowConfig};
pub use pipeline::{
    BuildEvent, Parent, Reader, Request as BuildRequest, SplitPolicy, UnlabelledWindow, build,
    cut_recording,
};
pub use split::{
    Origin, ReRecorded, RuleBase, RuleFlags, RuleOrigin, Split, SplitRule, SplitsFile, TestSplit,
    Validation,
};
pub use store::{DatasetRef, Manifest, Store, Table};

use std::path::PathBuf;

/// What can go wrong with recordings, datasets and the store. Every variant names its file;
/// wrapped errors are kept typed (in a field, not as a `source()`, since the CLI prints the
/// whole chain and would say them twice).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file operation failed.
    #[error("{}: {error}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The MCAP library failed while writing.
    #[error("{}: MCAP: {error}", file.display())]
    Mcap {
        /// The file.
        file: PathBuf,
        /// The library's error.
        error: mcap::McapError,
    },
    /// A recording is damaged (truncated, or a record that is not MCAP).
    #[error("{}: MCAP: {damage}", file.display())]
    Damaged {
        /// The file.
        file: PathBuf,
        /// Where and how.
        damage: recording::Damage,
    },
    /// A message did not encode or decode.
    #[error("{}: topic {topic}, message {index}: {error}{}", file.display(),
        at.map(|a| format!(" (in the record at byte {a})")).unwrap_or_default())]
    Message {
        /// The file.
        file: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message in the file.
        index: usize,
        /// Byte offset of the top-level record holding it (reading).
        at: Option<usize>,
        /// The CDR codec's error.
        error: cdr::Error,
    },
    /// A TOML file did not parse, or a value has the wrong type.
    #[error("{}: {message}", file.display())]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A configuration file (`dataset.toml`, a topic map) has problems; every one found is
    /// listed, each naming its field path.
    #[error("{}: {} problem{}:{}", file.display(), problems.len(),
        if problems.len() == 1 { "" } else { "s" },
        problems.iter().map(|p| format!("\n  {p}")).collect::<String>())]
    Config {
        /// The file.
        file: PathBuf,
        /// What is wrong, in the order found (e.g. `topics[3].channel: unknown channel "gas9"`).
        problems: Vec<String>,
    },
    /// The version named as the parent cannot be read.
    #[error("parent {version}: {error}; name another with --parent, or build with --no-parent")]
    Parent {
        /// `NAME@vN`.
        version: String,
        /// Why it cannot be read.
        error: Box<DatasetError>,
    },
    /// Another writer holds the folder's lock.
    #[error("{}: another {what} holds the lock (process {holder})", file.display())]
    Locked {
        /// The lock file.
        file: PathBuf,
        /// Who may write there (e.g. `build of `fungi``).
        what: String,
        /// The holder's process id, as it wrote it.
        holder: String,
    },
    /// No input could be used: a version of no trials is never published.
    #[error("none of the {inputs} input file(s) could be used; nothing published{}",
        skipped.iter().map(|s| format!("\n  {s}")).collect::<String>())]
    NothingToPublish {
        /// Files given.
        inputs: usize,
        /// Each skipped file with the reason.
        skipped: Vec<String>,
    },
    /// Two different recordings under one trial id.
    #[error(
        "trial {trial} is in two different recordings: {} and {}; a trial id names one recording, so give the build only the one meant (nothing published)",
        first.display(), second.display()
    )]
    TrialClash {
        /// The trial id.
        trial: String,
        /// The first recording (in name order).
        first: PathBuf,
        /// The other.
        second: PathBuf,
    },
    /// Trials the parent built from other recordings, with no choice made about their split.
    #[error(
        "{} trial(s) were recorded again since {parent} (the same id, new content):\n  {}\nchoose: --keep-split keeps each its split in {parent}, --redraw-split assigns it by the rule (nothing published)",
        trials.len(), trials.join("\n  ")
    )]
    ReRecorded {
        /// The parent version.
        parent: String,
        /// Each trial, with both hashes and where the new recording lies.
        trials: Vec<String>,
    },
    /// The split rule, after the flags, is not valid.
    #[error("split rule: {}", problems.join("; "))]
    Rule {
        /// By field.
        problems: Vec<String>,
    },
    /// A strict build found inputs it could not use, or warnings, and published nothing.
    #[error("strict build stopped, nothing published:\n  {}", problems.join("\n  "))]
    Strict {
        /// Each file or array that could not be used, and each warning.
        problems: Vec<String>,
    },
    /// An identifier that would become a file or folder name breaks the id grammar.
    #[error("{what}: {error}")]
    InvalidId {
        /// What it names (`dataset name`, ...).
        what: String,
        /// How it breaks the grammar.
        error: scensory_labeling::IdError,
    },
    /// The file is valid MCAP but not a Scensory recording.
    #[error("{}: {message}", file.display())]
    Format {
        /// The file.
        file: PathBuf,
        /// What is missing or wrong.
        message: String,
    },
}

impl DatasetError {
    /// The OS error of a failed file operation (a full disk, a missing file), if that is what
    /// this is.
    pub fn io_error(&self) -> Option<&std::io::Error> {
        match self {
            DatasetError::Io { error, .. } => Some(error),
            _ => None,
        }
    }
}

/// Result with [`DatasetError`].
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
