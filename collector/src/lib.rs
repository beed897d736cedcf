//! Collection for the Scensory testbed: the hardware seams the run engine talks to
//! ([`rig`]: arm, array links, fan, operator; [`clock`]: real and simulated time) and the
//! simulated testbed behind them ([`sim`]).
//!
//! The run engine knows only the traits in [`rig`] and a [`clock::Clock`]; the simulated backends
//! implement the same traits on a [`clock::SimClock`], so a campaign runs unchanged on the real
//! rig, on the twin, and in CI. This crate does not parse the command line or print: the CLI
//! renders what it returns.

pub mod campaign;
pub mod clock;
pub mod engine;
pub mod journal;
pub mod rig;
pub mod session;
pub mod sim;

use std::path::{Path, PathBuf};

/// What can go wrong in collection.
#[derive(Debug, thiserror::Error)]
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
    /// An error inside a named file. (The inner error is part of the message, not a `source`:
    /// `{:#}` chains would say it twice.)
    #[error("{}: {error}", file.display())]
    InFile {
        /// The file.
        file: PathBuf,
        /// The error.
        error: Box<CollectorError>,
    },
    /// Reading a file failed.
    #[error("{}: {error}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// A species id the simulator has no emission profile for.
    #[error("unknown species `{id}` (known: {known})")]
    UnknownSpecies {
        /// The id given.
        id: String,
        /// The ids the simulator knows, comma-separated.
        known: String,
    },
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
    /// The rig refused or failed a command.
    #[error(transparent)]
    Rig(#[from] rig::RigError),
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

/// One thing wrong with a campaign: the field path (e.g. `trial.dwell_s`, `species[1].samples[0].id`)
/// and what is wrong with it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Problem {
    /// Dotted field path, or a short name of the check (e.g. `rig`, `day 2 slot 3 waypoint 4`).
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl Problem {
    /// A problem at `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

impl CollectorError {
    /// Says this error comes from `file` (a parse error gets the file's name; errors that
    /// already name a file are kept).
    pub fn in_file(self, file: &Path) -> CollectorError {
        match self {
            CollectorError::Parse { message, .. } => CollectorError::Parse {
                file: file.to_path_buf(),
                message,
            },
            e @ (CollectorError::Io { .. } | CollectorError::InFile { .. }) => e,
            e => CollectorError::InFile {
                file: file.to_path_buf(),
                error: Box::new(e),
            },
        }
    }
}

/// Result with [`CollectorError`].
pub type Result<T, E = CollectorError> = std::result::Result<T, E>;

/// Reads `path` and parses it with `parse`; every error names the file.
pub(crate) fn load_file<T>(path: &Path, parse: impl FnOnce(&str) -> Result<T>) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|error| CollectorError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    parse(&text).map_err(|e| e.in_file(path))
}
