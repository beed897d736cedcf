//! The recording format of DESIGN section 6: one MCAP file per trial, profile `ros2`, schemas as
//! `ros2msg` text (each message definition followed by its dependencies, as `ros2 bag record`
//! writes them), messages in CDR with the 4-byte encapsulation header. Chunks are zstd and are
//! closed at every phase boundary and at least every 10 s of log time, so a crash loses at most
//! the open chunk; the file is written as `<name>.mcap.part` and renamed when finished.
//! [`Recording::read`] reads finished files only; [`Recording::salvage`] also reads what a crash
//! or a truncation left, up to the damage.
//!
//! Map: [`info`] is the shared vocabulary (phases, event kinds, the trial and rig metadata);
//! [`msg`] the ROS 2 messages and their CDR; [`schema`] their `ros2msg` texts; [`bag`] the QoS
//! profiles and the rosbag2 `metadata.yaml` that ROS 2's bag tools want; `write` the
//! [`Recorder`] (and the [`PerceptionRecorder`] of a perception log: array samples and
//! predictions, no trial; the [`EpisodeRecorder`] of a localization episode: map, base pose
//! and tf, predictions, evidence map); [`mirror`] the seam through which each of them hands
//! what it writes to a live viewer; `read` the scan behind [`Recording::read`] and [`Recording::salvage`].

pub mod bag;
pub mod info;
pub mod mirror;
pub mod msg;
mod read;
pub mod schema;
mod write;

pub use info::{
    ArrayInfo, EventKind, OperatorKind, Phase, PlannedWaypoint, PoseInfo, RigInfo, TrialInfo,
    TrialSeeds,
};
pub use mirror::Mirror;
pub use msg::ros_time;
pub use read::Damage;
pub(crate) use read::{ScannedMessage, Sink, read_with};
pub use write::{AttachmentFile, EpisodeRecorder, PerceptionRecorder, Recorder};

use scensory_labeling::Timestamp;
use std::collections::BTreeMap;

/// Topics.
pub mod topic {
    /// Array `i`'s samples.
    pub fn array(id: u8) -> String {
        format!("/scensory/array{id}/sample")
    }
    /// The prefix of every array's sample topic.
    pub const ARRAY_PREFIX: &str = "/scensory/array";
    /// Arm joint states.
    pub const JOINT_STATES: &str = "/scensory/arm/joint_states";
    /// Dish-centre pose in `bed`.
    pub const SOURCE_POSE: &str = "/scensory/source/pose";
    /// Fan on/off changes.
    pub const FAN: &str = "/scensory/fan";
    /// Trial events.
    pub const EVENTS: &str = "/scensory/events";
    /// Static transforms.
    pub const TF_STATIC: &str = "/tf_static";
    /// A perception log's predictions.
    pub const PREDICTIONS: &str = "/scensory/perception/prediction";
    /// An episode's room map (`nav_msgs/OccupancyGrid`, once).
    pub const MAP: &str = "/map";
    /// An episode's evidence map (`nav_msgs/OccupancyGrid`, every few seconds).
    pub const EVIDENCE: &str = "/scensory/perception/evidence";
    /// An episode's base pose (`geometry_msgs/PoseStamped`, frame `map`).
    pub const ROBOT_POSE: &str = "/scensory/robot/pose";
    /// Transforms that change (`map -> base_link`).
    pub const TF: &str = "/tf";
    /// Live only (never recorded): the baseline gate's status per array, JSON, at every
    /// evaluation.
    pub const GATE: &str = "/scensory/gate";
    /// Live only: the arm's URDF (`std_msgs/msg/String`), for Foxglove's 3-D panel.
    pub const ROBOT_DESCRIPTION: &str = "/robot_description";
}

/// Frames the recordings' transforms name.
pub mod frame {
    /// The testbed (DESIGN section 2).
    pub const BED: &str = "bed";
    /// The arm's base link (the URDF's root, placed by the rig file's `arm_base`).
    pub const ARM_BASE: &str = "arm_base";
}

/// A recording read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// `scensory.trial` metadata, if the file has it.
    pub trial: Option<TrialInfo>,
    /// `scensory.rig` metadata, if the file has it.
    pub rig: Option<RigInfo>,
    /// Attachment names.
    pub attachments: Vec<String>,
    /// Array samples in file order.
    pub samples: Vec<(Timestamp, msg::ArraySample)>,
    /// Trial events in file order.
    pub events: Vec<(Timestamp, msg::TrialEvent)>,
    /// Source poses in file order.
    pub poses: Vec<(Timestamp, [f64; 3])>,
    /// Joint states in file order.
    pub joints: Vec<(Timestamp, Vec<f64>)>,
    /// Fan changes.
    pub fan: Vec<(Timestamp, bool)>,
    /// Messages per topic.
    pub counts: BTreeMap<String, usize>,
}

/// A recording read as far as it is intact, by [`Recording::salvage`].
#[derive(Debug, Clone, PartialEq)]
pub struct Salvage {
    /// Everything decodable before the damage (the whole recording when `complete`).
    pub recording: Recording,
    /// The file had its summary and end magic, i.e. was finished.
    pub complete: bool,
    /// Where reading stopped and why (e.g. `truncated at byte 123456: ...`); `None` when
    /// `complete`.
    pub damage: Option<String>,
}
