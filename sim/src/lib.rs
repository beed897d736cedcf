//! The simulated testbed: a deterministic twin of the rig (`../shared/ref/sim-physics.md`)
//! behind the same rig seams as the hardware (`scensory-rig`), and the same twin served over
//! the hardware's own byte protocols on pseudo-terminals ([`emulate`]), so the real drivers can
//! be rehearsed without hardware.
//!
//! [`SimRig`] owns one [`World`] and hands out an arm, one link per array, a fan
//! and an operator that share it and a [`scensory_rig::SimClock`]. [`ProbeScript`] runs a scripted
//! source presentation without an arm, for comparing the twin with a real rig. [`room`] is the
//! mobile twin: a room from a ROS map, a culture in it and a differential-drive base carrying
//! one array ([`RoomWorld`], behind the `Robot` and `ArrayLink` seams).
//!
//! The model (puffs + well-mixed background + first-order loss, board shadowing, MOx/HCHO/SHT31
//! dynamics, drift, noise) and its defaults are documented in the modules: [`world`] (the box
//! and what is in it), [`transport`] (air), [`sensors`], [`species`], [`env`](mod@env) (climate);
//! [`SimConfig`] holds the knobs, with one `difficulty` on top. [`random`] is the seeded
//! randomness underneath, written out so that a seed gives the same bits on every machine; the
//! campaign planner draws from it too.
//!
//! Not here: the seams themselves and the real drivers (`scensory-rig`), campaigns and the run
//! engine (`scensory-collector`).

mod config;
mod devices;
pub mod emulate;
pub mod env;
pub mod oracle;
mod probe;
pub mod random;
pub mod room;
pub mod sensors;
pub mod species;
pub mod transport;
pub mod world;

pub use config::SimConfig;
pub use devices::{SimArm, SimArrayLink, SimFan, SimOperator, SimRig};
pub use probe::{ProbePoint, ProbeRow, ProbeScript};
pub use room::{Room, RoomWorld};
pub use species::{SPECIES, Species};
pub use world::World;

use std::path::{Path, PathBuf};

/// What can go wrong in the simulator and the emulators.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A setting is out of range or inconsistent; `field` is its path (e.g.
    /// `sim.emission.kappa`).
    #[error("{field}: {reason}")]
    InvalidValue {
        /// Dotted path of the offending field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A TOML file or text did not parse.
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
        error: Box<SimError>,
    },
    /// A file or a pseudo-terminal operation failed.
    #[error("{}: {error}", file.display())]
    Io {
        /// The file or device.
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
    /// An emulator's thread panicked.
    #[error("the {thread} thread panicked")]
    ThreadPanicked {
        /// Which one.
        thread: &'static str,
    },
    /// A simulated device refused a command (or a pseudo-terminal failed).
    #[error(transparent)]
    Rig(#[from] scensory_rig::RigError),
    /// The arm model failed (URDF, kinematics, timing).
    #[error(transparent)]
    Arm(#[from] scensory_arm::ArmError),
}

impl SimError {
    /// Says this error comes from `file` (a parse error gets the file's name; errors that
    /// already name a file are kept).
    pub fn in_file(self, file: &Path) -> SimError {
        match self {
            SimError::Parse { message, .. } => SimError::Parse {
                file: file.to_path_buf(),
                message,
            },
            e @ (SimError::Io { .. } | SimError::InFile { .. }) => e,
            e => SimError::InFile {
                file: file.to_path_buf(),
                error: Box::new(e),
            },
        }
    }
}

/// Result with [`SimError`].
pub type Result<T, E = SimError> = std::result::Result<T, E>;

/// Reads `path` and parses it with `parse`; every error names the file.
pub(crate) fn load_file<T>(path: &Path, parse: impl FnOnce(&str) -> Result<T>) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|error| SimError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    parse(&text).map_err(|e| e.in_file(path))
}
