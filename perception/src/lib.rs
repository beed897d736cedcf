//! Scensory perception (DESIGN section 1, step 5): the trained models applied to a live array,
//! one prediction per sample. [`stream`] is the causal form of the dataset build's
//! preprocessing (its filters, evaluated at the newest sample); [`models`] loads the run set
//! (species, direction and the per-species distance regressors) and checks that one stream
//! serves them all; [`perceiver`] ties them together: samples in, [`Update`]s out; [`compare`]
//! measures how a recording's live windows differ from the ones the dataset build cuts.
//! For acting on them: [`evidence`] is the paper's world-frame evidence map (the annular field
//! of one prediction, the accepted update, the peak and its concentration) and its local
//! confirmation rule; [`nav`] A* on the occupancy grid; [`controller`] the paper's closed loop
//! (patrol, verify, approach, confirm, recover) on the `Robot` seam; [`hill`] the non-learned
//! baseline beside it (gas-concentration hill climbing); [`plot`] an episode's picture.
//! Not here: where the samples come from (a live link, a replayed recording, the twin) and
//! printing or logging the updates (the `scensory perceive` command), running episodes on the
//! mobile twin (`scensory localize`), the twin itself (`scensory-sim`'s room).

pub mod compare;
pub mod controller;
pub mod evidence;
pub mod hill;
pub mod models;
pub mod nav;
pub mod perceiver;
pub mod plot;
mod range;
pub mod stream;

pub use compare::{Comparison, against_offline};
pub use models::{ModelPaths, ModelSet};
pub use perceiver::{Perceiver, Update, mox_excess};
pub use stream::{LiveConfig, LiveRow, LiveStream};

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PerceptionError {
    /// A setting is out of range.
    #[error("{field}: {reason}")]
    Config {
        /// The setting.
        field: String,
        /// Why it cannot be used.
        reason: String,
    },
    /// The run set cannot be used together, or a run is not what its role needs.
    #[error("{}: {reason}", run.display())]
    Models {
        /// The run folder (or the models file).
        run: std::path::PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Loading or applying a run.
    #[error(transparent)]
    Train(#[from] scensory_train::TrainError),
    /// The robot refused or failed a command.
    #[error("robot: {0}")]
    Robot(#[from] scensory_rig::RigError),
    /// A file that does not read (a controller file) or a picture that cannot be drawn.
    #[error("{}: {message}", file.display())]
    File {
        /// The file.
        file: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Results of this crate.
pub type Result<T> = std::result::Result<T, PerceptionError>;
