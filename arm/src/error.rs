//! The crate's one error type, [`ArmError`], and its [`Result`] alias: the URDF, configs and
//! rig files, joint values, plans, and the servo bus all fail with it.
//!
//! Every variant carries what is needed to debug it: the field path, the file, the motor ID and
//! joint, expected and actual values. Causes are typed ([`PlanFailure`], [`ReplyProblem`],
//! `urdf_rs::UrdfError`, the transport's error) but are written into the message rather than
//! returned as `source()`: the CLI prints `{:#}` chains, which would say them twice.
//!
//! Not here: the reasons a single dish position is refused ([`crate::Unreachable`],
//! [`crate::Collision`]), which callers get as values, not as errors of this crate.

use crate::ik::Unreachable;
use crate::servo::control::{HardwareErrors, Model};
use crate::servo::protocol::PacketError;
use std::fmt;
use std::path::Path;

/// A transport's error, boxed so that [`ArmError`] does not depend on which transport the servo
/// bus runs over (the serial port's is a `std::io::Error`).
pub type TransportError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ArmError {
    /// The URDF could not be read or lacks what the arm needs.
    #[error("URDF: {reason}")]
    Urdf {
        /// What is wrong (for a URDF that does not parse, the parser's message).
        reason: String,
        /// The parser's error, for a URDF that does not parse (its message is `reason`).
        parse_error: Option<urdf_rs::UrdfError>,
    },
    /// A joint angle outside its limits.
    #[error(
        "joint `{joint}` = {value_rad:.4} rad is outside its limits [{lower_rad:.4}, {upper_rad:.4}]"
    )]
    JointLimit {
        /// The joint.
        joint: &'static str,
        /// The angle given (rad).
        value_rad: f64,
        /// Lower limit (rad).
        lower_rad: f64,
        /// Upper limit (rad).
        upper_rad: f64,
    },
    /// A value that is out of its domain; `field` is its path in the config or API (a config
    /// field, or a command argument such as `duration_s` or `joints.shoulder`).
    #[error("{field}: {reason}")]
    InvalidValue {
        /// The field path, e.g. `arrays[2].position_m`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A config file that does not parse (the message carries line and column).
    #[error("{}{message}", file.as_deref().map(|f| format!("{f}: ")).unwrap_or_default())]
    Parse {
        /// The file, when known.
        file: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// A config value that is invalid, in a named file.
    // The inner error is part of the message, not a `source`: `{:#}` chains would say it twice.
    #[error("{file}: {error}")]
    InFile {
        /// The file.
        file: String,
        /// The error.
        error: Box<ArmError>,
    },
    /// A file could not be read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        error: std::io::Error,
    },
    /// A plan could not be made. (Match on the [`PlanFailure`] for its message without the
    /// `plan:` prefix.)
    #[error("plan: {0}")]
    Plan(PlanFailure),

    // ------------------------------------------------------------------------------------
    // The servo bus (`crate::servo`)
    // ------------------------------------------------------------------------------------
    /// The serial port could not be opened or configured.
    #[error("serial port {port}: {error}")]
    Port {
        /// The port path (or `serial port` for a port opened by the caller).
        port: String,
        /// The OS error.
        error: std::io::Error,
    },
    /// Writing an instruction to the bus failed.
    #[error("bus write ({during}): {error}")]
    Write {
        /// What the driver was doing.
        during: String,
        /// The transport's error.
        error: TransportError,
    },
    /// Reading replies off the bus failed (other than by silence, which is
    /// [`ArmError::NoResponse`]).
    #[error("bus read ({during}): {error}")]
    Read {
        /// What the driver was doing.
        during: String,
        /// The transport's error.
        error: TransportError,
    },
    /// A motor did not answer (missing, unpowered, or wrong baud rate).
    #[error("motor {id} ({joint}) did not answer ({during})")]
    NoResponse {
        /// Motor ID.
        id: u8,
        /// Joint name.
        joint: &'static str,
        /// What the driver was doing.
        during: String,
    },
    /// A motor's reply could not be used (bad CRC, wrong length, wrong ID...).
    #[error("motor {id} ({joint}): bad reply ({during}): {reason}")]
    BadReply {
        /// Motor ID.
        id: u8,
        /// Joint name.
        joint: &'static str,
        /// What the driver was doing.
        during: String,
        /// What is wrong with the reply.
        reason: ReplyProblem,
    },
    /// A motor refused an instruction (status ERR byte error number).
    #[error("motor {id} ({joint}) refused ({during}): {name} (error {number})")]
    Refused {
        /// Motor ID.
        id: u8,
        /// Joint name.
        joint: &'static str,
        /// What the driver was doing.
        during: String,
        /// Error number (ERR bits 0-6).
        number: u8,
        /// Its e-manual name.
        name: &'static str,
    },
    /// A motor has a different model than the WidowX 200 puts at its ID.
    #[error("motor {id} ({joint}) is model {found}, expected {expected} ({expected_number})")]
    WrongModel {
        /// Motor ID.
        id: u8,
        /// Joint name.
        joint: &'static str,
        /// Model expected.
        expected: Model,
        /// Its model number.
        expected_number: u16,
        /// Model number found.
        found: u16,
    },
    /// A motor reports a hardware error (status alert bit, then Hardware Error Status).
    #[error(
        "motor {id} ({joint}) has a hardware error: {errors} (status 0x{:02X}); reboot it",
        errors.0
    )]
    Hardware {
        /// Motor ID.
        id: u8,
        /// Joint name.
        joint: &'static str,
        /// The decoded Hardware Error Status.
        errors: HardwareErrors,
    },
    /// Torque off was asked away from the sleep pose (the arm would collapse).
    #[error(
        "torque off refused: joint {joint} is {deviation_rad:.3} rad from the sleep pose \
         (tolerance {tolerance_rad} rad); move to sleep first"
    )]
    NotAtSleep {
        /// The joint furthest from sleep.
        joint: &'static str,
        /// Its distance from sleep (rad).
        deviation_rad: f64,
        /// The tolerance (rad).
        tolerance_rad: f64,
    },
    /// A move was asked while torque is off.
    #[error("torque is off: switch it on before moving")]
    TorqueOff,
}

impl ArmError {
    /// This error, said to come from `path`.
    pub fn in_file(self, path: &Path) -> ArmError {
        let file = path.display().to_string();
        match self {
            ArmError::Parse { message, .. } => ArmError::Parse {
                file: Some(file),
                message,
            },
            e @ (ArmError::Io { .. } | ArmError::InFile { .. }) => e,
            e => ArmError::InFile {
                file,
                error: Box::new(e),
            },
        }
    }

    /// A URDF that lacks what the arm needs (no parser error behind it).
    pub(crate) fn urdf(reason: impl Into<String>) -> ArmError {
        ArmError::Urdf {
            reason: reason.into(),
            parse_error: None,
        }
    }
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, ArmError>;

/// Why a plan could not be made ([`ArmError::Plan`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanFailure {
    /// A leg of a sequenced plan has no clear route, neither straight nor over the transit
    /// height; `cause` is the straight path's problem (the one a user would picture).
    #[error("no clear route to {target}: {cause}")]
    NoRoute {
        /// Where the leg goes.
        target: RouteTarget,
        /// Why the straight path is refused.
        cause: Unreachable,
    },
    /// The stratified generator could not place as many waypoints as asked, kept
    /// `min_separation_m` apart.
    #[error(
        "only {placed} of {requested} waypoints could be placed {min_separation_m} m apart \
         (pool of {pool_size} candidates)"
    )]
    TooFewWaypoints {
        /// Waypoints placed.
        placed: usize,
        /// Waypoints asked for.
        requested: usize,
        /// The separation kept between them (m).
        min_separation_m: f64,
        /// Candidates drawn into the pool.
        pool_size: usize,
    },
}

/// The end of a leg of a plan ([`PlanFailure::NoRoute`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum RouteTarget {
    /// Waypoint `index` of the ordered plan, at `p_in_bed_m` (m).
    Waypoint {
        /// Its index in visiting order.
        index: usize,
        /// Dish centre in `bed` (m).
        p_in_bed_m: [f64; 3],
    },
    /// The park pose, which the last leg returns to.
    Park,
}

impl fmt::Display for RouteTarget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RouteTarget::Waypoint { index, p_in_bed_m } => {
                write!(f, "waypoint {index} at {p_in_bed_m:?}")
            }
            RouteTarget::Park => f.write_str("the park pose"),
        }
    }
}

/// What is wrong with a servo's status reply ([`ArmError::BadReply`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ReplyProblem {
    /// The bytes do not decode as a status packet (CRC, length, header...).
    #[error(transparent)]
    Packet(PacketError),
    /// A reply from another motor came where this one's was due.
    #[error("a reply from ID {got} came in its place")]
    OtherId {
        /// The ID that replied.
        got: u8,
    },
    /// The reply carries a different number of data bytes than were asked for.
    #[error("{got} data bytes, expected {expected}")]
    DataLength {
        /// Data bytes received.
        got: usize,
        /// Data bytes asked for.
        expected: u16,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clearance::{Collision, Obstacle, Part};

    #[test]
    fn arm_error_crosses_threads() {
        // The CLI turns it into an `anyhow::Error`, which needs all three.
        fn check<T: Send + Sync + 'static>() {}
        check::<ArmError>();
    }

    #[test]
    fn plan_failures_read_as_the_messages_they_replace() {
        let collision = Collision {
            part: Part::Dish,
            obstacle: Obstacle::Array(2),
            gap_m: -0.01,
            needed_m: 0.03,
            at_bed_m: [0.5, 0.25, 0.1],
        };
        let cause = Unreachable::Collision(collision);
        let p_in_bed_m = [0.5, 0.25, 0.125];
        let e = ArmError::Plan(PlanFailure::NoRoute {
            target: RouteTarget::Waypoint {
                index: 3,
                p_in_bed_m,
            },
            cause: cause.clone(),
        });
        assert_eq!(
            e.to_string(),
            format!("plan: no clear route to waypoint 3 at {p_in_bed_m:?}: {cause}")
        );
        let e = PlanFailure::NoRoute {
            target: RouteTarget::Park,
            cause: Unreachable::NonFinite,
        };
        assert_eq!(
            e.to_string(),
            "no clear route to the park pose: target has a non-finite coordinate"
        );
        let e = ArmError::Plan(PlanFailure::TooFewWaypoints {
            placed: 7,
            requested: 40,
            min_separation_m: 0.04,
            pool_size: 3000,
        });
        assert_eq!(
            e.to_string(),
            "plan: only 7 of 40 waypoints could be placed 0.04 m apart (pool of 3000 candidates)"
        );
    }

    #[test]
    fn a_urdf_that_does_not_parse_keeps_the_parser_error() {
        let e = crate::ArmModel::from_urdf("not xml", [0.0; 3]).map(|_| ());
        match e {
            Err(ArmError::Urdf {
                reason,
                parse_error: Some(p),
            }) => assert_eq!(reason, p.to_string()),
            other => panic!("{other:?}"),
        }
    }
}
