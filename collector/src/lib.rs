//! Collection for the Scensory testbed: campaigns and their plans ([`campaign`]), the run
//! engine that takes one trial through its phases over the rig seams ([`engine`]), the
//! crash-safe journal ([`journal`]) and the collect session that runs a campaign's remaining
//! trials into a campaign folder and resumes it exactly ([`session`]).
//!
//! The run engine knows only the seams of `scensory-rig` (arm, array links, fan, operator) and
//! an injected clock; the twin of `scensory-sim` implements the same seams on a simulated clock,
//! so a campaign runs unchanged on the real rig, on the twin, and in CI. Recordings are written
//! through `scensory_dataset::recording`. This crate does not parse the command line or print:
//! the CLI renders what it returns.

pub mod campaign;
pub mod engine;
pub mod journal;
pub mod session;

pub use scensory_rig::Problem;
pub use session::rig_info;

use std::path::PathBuf;

/// What can go wrong in collection.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CollectorError {
    /// A config value is out of range or inconsistent; `field` is its path (e.g.
    /// `sim.emission.kappa`).
    #[error("{field}: {reason}")]
    InvalidValue {
        /// Dotted path of the offending field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A TOML file did not parse.
    #[error("{}: {message}", file.display())]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// Reading a file failed.
    #[error("{}: {error}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The simulated testbed failed (a bad `[sim]` table, an unknown species).
    #[error(transparent)]
    Sim(#[from] scensory_sim::SimError),
    /// A campaign with problems; every one found is listed, each naming its field.
    #[error("{}: {} problem{}:{}", file.display(), problems.len(),
        if problems.len() == 1 { "" } else { "s" },
        problems.iter().map(|p| format!("\n  {p}")).collect::<String>())]
    Campaign {
        /// The campaign file.
        file: PathBuf,
        /// What is wrong, in the order found.
        problems: Vec<Problem>,
    },
    /// The rig refused or failed a command, or its `[hardware]` section is wrong.
    #[error(transparent)]
    Rig(#[from] scensory_rig::RigError),
    /// Writing or reading a recording failed.
    #[error(transparent)]
    Recording(#[from] scensory_dataset::DatasetError),
    /// The journal is damaged or belongs to another plan.
    #[error("{}: {message}", file.display())]
    Journal {
        /// The journal file.
        file: PathBuf,
        /// What is wrong (with the line number).
        message: String,
    },
    /// The arm model failed (URDF, kinematics, timing).
    #[error(transparent)]
    Arm(#[from] scensory_arm::ArmError),
}

impl CollectorError {
    /// The OS error of a failed file operation (a full disk while recording, a missing
    /// file), if that is what this is.
    pub fn io_error(&self) -> Option<&std::io::Error> {
        match self {
            CollectorError::Io { error, .. } => Some(error),
            CollectorError::Recording(e) => e.io_error(),
            _ => None,
        }
    }
}

/// Result with [`CollectorError`].
pub type Result<T, E = CollectorError> = std::result::Result<T, E>;
