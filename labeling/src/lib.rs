//! What a label means in Scensory: frames, array poses, direction bins, distances and the window
//! filters of the paper, as pure functions (no IO, no clock, no randomness).
//!
//! Every other crate trusts this one to say what "bin 2" or "0.42 m" means, so the conventions of
//! DESIGN section 3 live here and nowhere else:
//!
//! - Poses are in the testbed frame `bed` (origin at a floor corner, x along the length, z up).
//! - An array's local frame has +x along the board's normal (the way it faces), +y to its left,
//!   +z up. A source at `p` has local coordinates `p' = R(yaw)^T (p - c)` ([`ArrayPose`]).
//! - The bearing is `atan2(y', x')` in (-pi, pi]; the four bins are quadrants numbered as the
//!   paper's mobile deployment uses them ([`DirectionBin`]).
//! - A window is labelled from its samples ([`WindowLabel::from_samples`]):
//!   * its **bearing and bin** come from its **mean local source position**;
//!   * its **distance target** is the 3-D distance at its **last sample**;
//!   * its **mean distance** (used by the distance-band filter) is the mean of its samples'
//!     distances.
//! - Filters ([`LabelRules`]): the boundary filter keeps a window only if its bearing is more than
//!   10 deg from both local axes; the stable-pose filter keeps it only if every two source
//!   positions in the 7 s ending at its last sample lie less than 5 cm apart ([`StablePose`]); the
//!   distance band keeps mean distances in the open interval (0.1, 0.65) m ([`DistanceBand`]).
//! - Multi-array labels use the same bin rule in the `bed` frame about a configurable origin,
//!   x forward ([`BedBins`]).
//!
//! - Identifiers that become file and folder names (campaign, trial, species and plate ids,
//!   dataset names) follow one grammar, checked where they enter ([`check_id`]).
//!
//! This crate does not read recordings, resample or window time series; the dataset builder does
//! that and calls these functions per window.
//!
//! ```
//! use scensory_labeling::{ArrayPose, DirectionBin, Vec3};
//! // An array at (1, 1, 0.2) facing -x (yaw 180 deg): a source at (0.8, 0.9, 0.2) is in front of
//! // it and to its left.
//! let array = ArrayPose::new(0, Vec3::new(1.0, 1.0, 0.2), std::f64::consts::PI);
//! let local = array.local_from_bed(Vec3::new(0.8, 0.9, 0.2));
//! assert!((local.x - 0.2).abs() < 1e-12 && (local.y - 0.1).abs() < 1e-12);
//! assert_eq!(DirectionBin::from_local(local), Some(DirectionBin::FrontLeft));
//! ```

mod bins;
mod coverage;
mod filters;
mod frames;
mod id;
mod time;
mod window;

pub use bins::{BedBins, DirectionBin, axis_clearance_rad, bearing_rad, wrap_angle};
pub use coverage::{Coverage, PLANNING_BOUNDARY_DEG, PLANNING_DISTANCE_SLICES, PointLabel};
pub use filters::{DistanceBand, LabelRules, StablePose};
pub use frames::{ArrayPose, Vec3};
pub use id::{IdError, MAX_CAMPAIGN_LEN, MAX_ID_LEN, check_campaign_id, check_id, trial_id};
pub use time::{CHANNELS, GAS_CHANNELS, HCHO, HUMIDITY, MOX_CHANNELS, TEMPERATURE, Timestamp};
pub use window::WindowLabel;

/// Errors from labeling; every variant says which input was wrong.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum LabelError {
    /// A window had no samples to label.
    #[error("cannot label an empty window")]
    EmptyWindow,
    /// Timestamps and positions of a pose series differ in length.
    #[error("pose series has {times} timestamps but {positions} positions")]
    LengthMismatch {
        /// Number of timestamps given.
        times: usize,
        /// Number of positions given.
        positions: usize,
    },
    /// An index past the end of a series.
    #[error("sample index {index} is past the end of a series of {len}")]
    IndexOutOfRange {
        /// The index asked for.
        index: usize,
        /// The series length.
        len: usize,
    },
    /// A rule parameter is out of its domain.
    #[error("invalid labeling rule `{field}`: {reason}")]
    InvalidRule {
        /// The rule's field name.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, LabelError>;
