//! Pictures for people: a campaign's report (one self-contained HTML page with a figure per
//! completed trial and four of the whole campaign, and the PNGs beside it) and a dataset
//! version's balance plots.
//!
//! Layers, bottom up: [`draw`] (the bundled font, colours, the table of shaded cells),
//! [`trace`] (what one recording's figure shows, as data: pure), [`trial`] (that figure),
//! [`campaign`] (a campaign folder read for its report, and the campaign figures), [`html`]
//! (the page), [`publish`] (the report folder written), [`balance`] (a dataset version's
//! class and bin balance per split and array).
//!
//! Everything here reads what the collector and the dataset build wrote (the plan, the
//! journal, the recordings, a version's windows) and never changes it.

pub mod balance;
pub mod campaign;
pub mod draw;
pub mod html;
pub mod publish;
pub mod trace;
pub mod trial;

pub use publish::{Stage, Written, campaign_report};

use std::path::PathBuf;

/// What can go wrong writing a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Reading an input or writing an output failed.
    #[error("{}: {error}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The error.
        error: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("{}: {message}", file.display())]
    Draw {
        /// The figure's file.
        file: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The campaign folder could not be read (its plan or journal).
    #[error(transparent)]
    Campaign(#[from] scensory_collector::CollectorError),
    /// The dataset version could not be read.
    #[error(transparent)]
    Dataset(#[from] scensory_dataset::DatasetError),
    /// A figure's font did not load or its file could not be written.
    #[error(transparent)]
    Train(#[from] scensory_train::TrainError),
}

/// Result with [`ReportError`].
pub type Result<T> = std::result::Result<T, ReportError>;
