//! The recording format of DESIGN section 6: one MCAP file per trial, profile `ros2`, schemas as
//! `ros2msg` text (each message definition followed by its dependencies, as `ros2 bag record`
//! writes them), messages in CDR with the 4-byte encapsulation header. Chunks are zstd and are
//! closed at every phase boundary and at least every 10 s of log time, so a crash loses at most
//! the open chunk; the file is written as `<name>.mcap.part` and renamed when finished.
//! [`Recording::read`] reads finished files only; [`Recording::salvage`] also reads what a crash
//! or a truncation left, up to the damage.

use crate::{DatasetError, Result};
use scensory_labeling::Timestamp;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// ROS 2 message types as serde structs (CDR field order = declaration order).
pub mod msg {
    use serde::{Deserialize, Serialize};

    /// `builtin_interfaces/Time`.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
    pub struct Time {
        /// Seconds.
        pub sec: i32,
        /// Nanoseconds within the second.
        pub nanosec: u32,
    }

    /// `std_msgs/Header`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct Header {
        /// Stamp.
        pub stamp: Time,
        /// Frame.
        pub frame_id: String,
    }

    /// `scensory_msgs/msg/ArraySample`.
    #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
    pub struct ArraySample {
        /// Host receipt time.
        pub stamp: Time,
        /// Array id.
        pub array_id: u8,
        /// Firmware sequence number.
        pub seq: u32,
        /// mq3, mq7, mq135, mq136, mq138, tgs2602, hcho.
        pub gas: [f32; 7],
        /// %RH.
        pub humidity: f32,
        /// degC.
        pub temperature: f32,
    }

    /// `sensor_msgs/msg/JointState`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct JointState {
        /// Header.
        pub header: Header,
        /// Joint names.
        pub name: Vec<String>,
        /// Positions (rad).
        pub position: Vec<f64>,
        /// Velocities (rad/s).
        pub velocity: Vec<f64>,
        /// Efforts.
        pub effort: Vec<f64>,
    }

    /// `geometry_msgs/msg/Point` and `Vector3` (same layout).
    #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
    pub struct Xyz {
        /// x.
        pub x: f64,
        /// y.
        pub y: f64,
        /// z.
        pub z: f64,
    }

    /// `geometry_msgs/msg/Quaternion`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Quaternion {
        /// x.
        pub x: f64,
        /// y.
        pub y: f64,
        /// z.
        pub z: f64,
        /// w.
        pub w: f64,
    }

    impl Quaternion {
        /// A rotation by `yaw` (rad) about +z.
        pub fn yaw(yaw: f64) -> Self {
            let h = 0.5 * yaw;
            Self {
                x: 0.0,
                y: 0.0,
                z: h.sin(),
                w: h.cos(),
            }
        }
    }

    /// `geometry_msgs/msg/PoseStamped` (a `Pose` of position + orientation).
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct PoseStamped {
        /// Header (frame `bed`).
        pub header: Header,
        /// Position (m).
        pub position: Xyz,
        /// Orientation.
        pub orientation: Quaternion,
    }

    /// `scensory_msgs/msg/FanState`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct FanState {
        /// Stamp.
        pub stamp: Time,
        /// On.
        pub on: bool,
    }

    /// `scensory_msgs/msg/TrialEvent`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct TrialEvent {
        /// Stamp.
        pub stamp: Time,
        /// Trial id.
        pub trial_id: String,
        /// phase_start, phase_end, waypoint_arrive, waypoint_leave, baseline_reached, gap,
        /// fault, operator, stop.
        pub kind: String,
        /// purge, baseline, load, present, unload.
        pub phase: String,
        /// Waypoint index, -1 if none.
        pub waypoint: i32,
        /// A JSON object with anything else.
        pub detail: String,
    }

    /// `geometry_msgs/msg/TransformStamped` (a `Transform` of translation + rotation).
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct TransformStamped {
        /// Header (parent frame).
        pub header: Header,
        /// Child frame.
        pub child_frame_id: String,
        /// Translation (m).
        pub translation: Xyz,
        /// Rotation.
        pub rotation: Quaternion,
    }

    /// `tf2_msgs/msg/TFMessage`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct TfMessage {
        /// Transforms.
        pub transforms: Vec<TransformStamped>,
    }
}

/// ros2msg schema texts, dependencies concatenated as `ros2 bag record` writes them.
pub mod schema {
    const SEP: &str =
        "================================================================================\n";
    const TIME: &str = "int32 sec\nuint32 nanosec\n";
    const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
    const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
    const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";

    fn dep(name: &str, text: &str) -> String {
        format!("{SEP}MSG: {name}\n{text}")
    }

    /// `scensory_msgs/msg/ArraySample`.
    pub fn array_sample() -> String {
        "builtin_interfaces/Time stamp\nuint8 array_id\nuint32 seq\nfloat32[7] gas\nfloat32 humidity\nfloat32 temperature\n"
            .to_string()
            + &dep("builtin_interfaces/Time", TIME)
    }

    /// `sensor_msgs/msg/JointState`.
    pub fn joint_state() -> String {
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
            .to_string()
            + &dep("std_msgs/Header", HEADER)
            + &dep("builtin_interfaces/Time", TIME)
    }

    /// `geometry_msgs/msg/PoseStamped`.
    pub fn pose_stamped() -> String {
        "std_msgs/Header header\nPose pose\n".to_string()
            + &dep("std_msgs/Header", HEADER)
            + &dep("builtin_interfaces/Time", TIME)
            + &dep(
                "geometry_msgs/Pose",
                "Point position\nQuaternion orientation\n",
            )
            + &dep("geometry_msgs/Point", POINT)
            + &dep("geometry_msgs/Quaternion", QUATERNION)
    }

    /// `scensory_msgs/msg/FanState`.
    pub fn fan_state() -> String {
        "builtin_interfaces/Time stamp\nbool on\n".to_string()
            + &dep("builtin_interfaces/Time", TIME)
    }

    /// `scensory_msgs/msg/TrialEvent`.
    pub fn trial_event() -> String {
        "builtin_interfaces/Time stamp\nstring trial_id\nstring kind\nstring phase\nint32 waypoint\nstring detail\n"
            .to_string()
            + &dep("builtin_interfaces/Time", TIME)
    }

    /// `tf2_msgs/msg/TFMessage`.
    pub fn tf_message() -> String {
        "geometry_msgs/TransformStamped[] transforms\n".to_string()
            + &dep(
                "geometry_msgs/TransformStamped",
                "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
            )
            + &dep("std_msgs/Header", HEADER)
            + &dep("builtin_interfaces/Time", TIME)
            + &dep(
                "geometry_msgs/Transform",
                "Vector3 translation\nQuaternion rotation\n",
            )
            + &dep("geometry_msgs/Vector3", POINT)
            + &dep("geometry_msgs/Quaternion", QUATERNION)
    }
}

/// Topics.
pub mod topic {
    /// Array `i`'s samples.
    pub fn array(id: u8) -> String {
        format!("/scensory/array{id}/sample")
    }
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
}

/// Chunks close at least this often (ns of log time).
const FLUSH_EVERY_NS: u64 = 10 * Timestamp::SECOND_NS;

/// ROS time from a timestamp.
pub fn ros_time(t: Timestamp) -> msg::Time {
    let ns = t.as_ns();
    msg::Time {
        sec: i32::try_from(ns / Timestamp::SECOND_NS).unwrap_or(i32::MAX),
        nanosec: (ns % Timestamp::SECOND_NS) as u32,
    }
}

/// The rig as a recording describes it (metadata `scensory.rig`), enough to recompute labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigInfo {
    /// Interior size (m).
    pub testbed_m: [f64; 3],
    /// Arm base pose in `bed`.
    pub arm_base: PoseInfo,
    /// Dish centre in `ee_gripper_link` (m).
    pub tool_offset_m: [f64; 3],
    /// Arrays.
    pub arrays: Vec<ArrayInfo>,
}

/// A position and yaw in `bed`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseInfo {
    /// Position (m).
    pub position_m: [f64; 3],
    /// Yaw (rad).
    pub yaw_rad: f64,
}

/// One array's pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArrayInfo {
    /// Id.
    pub id: u8,
    /// Centre (m).
    pub position_m: [f64; 3],
    /// Facing yaw (rad).
    pub yaw_rad: f64,
}

/// A file attached to a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct AttachmentFile {
    /// Name (e.g. `campaign.toml`).
    pub name: String,
    /// Media type (e.g. `application/toml`).
    pub media_type: String,
    /// Contents.
    pub data: Vec<u8>,
}

struct Channels {
    arrays: BTreeMap<u8, u16>,
    joints: u16,
    pose: u16,
    fan: u16,
    events: u16,
}

/// Writes one trial's recording.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    part: PathBuf,
    path: PathBuf,
    channels: Channels,
    sequence: BTreeMap<u16, u32>,
    last_flush: Option<Timestamp>,
    messages: u64,
    bytes: u64,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

fn cdr<T: Serialize>(value: &T, path: &Path, topic: &str, index: u64) -> Result<Vec<u8>> {
    cdr::serialize::<_, _, cdr::CdrLe>(value, cdr::Infinite).map_err(|e| DatasetError::Message {
        file: path.to_path_buf(),
        topic: topic.to_string(),
        index: index as usize,
        message: e.to_string(),
    })
}

impl Recorder {
    /// Starts `path` (written as `path` + `.part` until [`Recorder::finish`]): schemas, channels,
    /// `/tf_static`, the `scensory.trial` and `scensory.rig` metadata and the attachments.
    pub fn create(
        path: &Path,
        start: Timestamp,
        trial: &serde_json::Value,
        rig: &RigInfo,
        attachments: &[AttachmentFile],
    ) -> Result<Self> {
        let mut part = path.as_os_str().to_owned();
        part.push(".part");
        let part = PathBuf::from(part);
        let mcap_err = |e: mcap::McapError| DatasetError::Mcap {
            file: part.clone(),
            message: e.to_string(),
        };
        let file = File::create(&part).map_err(|error| DatasetError::Io {
            file: part.clone(),
            error,
        })?;
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("scensory-dataset ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            // Chunks close on our schedule (phase boundaries, 10 s) or at 4 MiB.
            .chunk_size(Some(4 << 20))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let none = BTreeMap::new();
        let channel = |w: &mut mcap::Writer<_>, name: &str, text: String, topic: &str| {
            let s = w.add_schema(name, "ros2msg", text.as_bytes())?;
            w.add_channel(s, topic, "cdr", &none)
        };
        let mut arrays = BTreeMap::new();
        let sample_schema = writer
            .add_schema(
                "scensory_msgs/msg/ArraySample",
                "ros2msg",
                schema::array_sample().as_bytes(),
            )
            .map_err(mcap_err)?;
        for a in &rig.arrays {
            let id = writer
                .add_channel(sample_schema, &topic::array(a.id), "cdr", &none)
                .map_err(mcap_err)?;
            arrays.insert(a.id, id);
        }
        let joints = channel(
            &mut writer,
            "sensor_msgs/msg/JointState",
            schema::joint_state(),
            topic::JOINT_STATES,
        )
        .map_err(mcap_err)?;
        let pose = channel(
            &mut writer,
            "geometry_msgs/msg/PoseStamped",
            schema::pose_stamped(),
            topic::SOURCE_POSE,
        )
        .map_err(mcap_err)?;
        let fan = channel(
            &mut writer,
            "scensory_msgs/msg/FanState",
            schema::fan_state(),
            topic::FAN,
        )
        .map_err(mcap_err)?;
        let events = channel(
            &mut writer,
            "scensory_msgs/msg/TrialEvent",
            schema::trial_event(),
            topic::EVENTS,
        )
        .map_err(mcap_err)?;
        let tf = channel(
            &mut writer,
            "tf2_msgs/msg/TFMessage",
            schema::tf_message(),
            topic::TF_STATIC,
        )
        .map_err(mcap_err)?;
        let json = |name: &str, v: serde_json::Result<String>| {
            v.map_err(|e| DatasetError::Format {
                file: part.clone(),
                message: format!("metadata {name}: {e}"),
            })
        };
        let metadata = [
            (
                "scensory.trial",
                json("scensory.trial", serde_json::to_string(trial))?,
            ),
            (
                "scensory.rig",
                json("scensory.rig", serde_json::to_string(rig))?,
            ),
        ];
        for (name, value) in metadata {
            writer
                .write_metadata(&mcap::records::Metadata {
                    name: name.into(),
                    metadata: BTreeMap::from([("json".to_string(), value)]),
                })
                .map_err(mcap_err)?;
        }
        for a in attachments {
            writer
                .attach(&mcap::Attachment {
                    log_time: start.as_ns(),
                    create_time: start.as_ns(),
                    name: a.name.clone(),
                    media_type: a.media_type.clone(),
                    data: Cow::Borrowed(&a.data),
                })
                .map_err(mcap_err)?;
        }
        let mut me = Self {
            writer,
            part,
            path: path.to_path_buf(),
            channels: Channels {
                arrays,
                joints,
                pose,
                fan,
                events,
            },
            sequence: BTreeMap::new(),
            last_flush: None,
            messages: 0,
            bytes: 0,
        };
        let stamp = ros_time(start);
        let frame = |child: String, p: [f64; 3], yaw: f64| msg::TransformStamped {
            header: msg::Header {
                stamp,
                frame_id: "bed".into(),
            },
            child_frame_id: child,
            translation: msg::Xyz {
                x: p[0],
                y: p[1],
                z: p[2],
            },
            rotation: msg::Quaternion::yaw(yaw),
        };
        let mut transforms: Vec<_> = rig
            .arrays
            .iter()
            .map(|a| frame(format!("array{}", a.id), a.position_m, a.yaw_rad))
            .collect();
        transforms.push(frame(
            "arm_base".into(),
            rig.arm_base.position_m,
            rig.arm_base.yaw_rad,
        ));
        me.write(tf, start, &msg::TfMessage { transforms }, topic::TF_STATIC)?;
        Ok(me)
    }

    /// The final path (`.mcap`).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Encoded message bytes written so far (before compression).
    pub fn message_bytes(&self) -> u64 {
        self.bytes
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        t: Timestamp,
        value: &T,
        topic: &str,
    ) -> Result<()> {
        let data = cdr(value, &self.part, topic, self.messages)?;
        let seq = self.sequence.entry(channel).or_insert(0);
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time: t.as_ns(),
            publish_time: t.as_ns(),
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| DatasetError::Mcap {
                file: self.part.clone(),
                message: e.to_string(),
            })?;
        self.messages += 1;
        self.bytes += data.len() as u64;
        match self.last_flush {
            None => self.last_flush = Some(t),
            Some(last) if t.as_ns() >= last.as_ns() + FLUSH_EVERY_NS => self.flush(t)?,
            Some(_) => {}
        }
        Ok(())
    }

    /// Closes the open chunk and flushes it to the file.
    pub fn flush(&mut self, now: Timestamp) -> Result<()> {
        // mcap's flush closes the chunk, then flushes the BufWriter, so the chunk and its
        // message indexes are with the OS: a kill after this loses nothing before it.
        self.writer.flush().map_err(|e| DatasetError::Mcap {
            file: self.part.clone(),
            message: e.to_string(),
        })?;
        self.last_flush = Some(now);
        Ok(())
    }

    /// One array sample (values in channel order).
    pub fn array_sample(
        &mut self,
        stamp: Timestamp,
        array_id: u8,
        seq: u32,
        values: &[f64; 9],
    ) -> Result<()> {
        let channel = *self
            .channels
            .arrays
            .get(&array_id)
            .ok_or_else(|| DatasetError::Format {
                file: self.part.clone(),
                message: format!("array {array_id} is not in the rig"),
            })?;
        let m = msg::ArraySample {
            stamp: ros_time(stamp),
            array_id,
            seq,
            gas: std::array::from_fn(|i| values[i] as f32),
            humidity: values[7] as f32,
            temperature: values[8] as f32,
        };
        self.write(channel, stamp, &m, "array sample")
    }

    /// The arm's joint state.
    pub fn joint_state(
        &mut self,
        stamp: Timestamp,
        names: &[&str],
        positions: &[f64],
        velocities: &[f64],
    ) -> Result<()> {
        let m = msg::JointState {
            header: msg::Header {
                stamp: ros_time(stamp),
                frame_id: String::new(),
            },
            name: names.iter().map(|s| s.to_string()).collect(),
            position: positions.to_vec(),
            velocity: velocities.to_vec(),
            effort: Vec::new(),
        };
        self.write(self.channels.joints, stamp, &m, topic::JOINT_STATES)
    }

    /// The dish-centre position in `bed` (orientation: level).
    pub fn source_pose(&mut self, stamp: Timestamp, p: [f64; 3]) -> Result<()> {
        let m = msg::PoseStamped {
            header: msg::Header {
                stamp: ros_time(stamp),
                frame_id: "bed".into(),
            },
            position: msg::Xyz {
                x: p[0],
                y: p[1],
                z: p[2],
            },
            orientation: msg::Quaternion::yaw(0.0),
        };
        self.write(self.channels.pose, stamp, &m, topic::SOURCE_POSE)
    }

    /// A fan change.
    pub fn fan(&mut self, stamp: Timestamp, on: bool) -> Result<()> {
        let m = msg::FanState {
            stamp: ros_time(stamp),
            on,
        };
        self.write(self.channels.fan, stamp, &m, topic::FAN)
    }

    /// A trial event; phase boundaries close the open chunk so they are durable.
    pub fn event(&mut self, stamp: Timestamp, event: &msg::TrialEvent) -> Result<()> {
        self.write(self.channels.events, stamp, event, topic::EVENTS)?;
        if event.kind == "phase_start" || event.kind == "phase_end" || event.kind == "stop" {
            self.flush(stamp)?;
        }
        Ok(())
    }

    /// Writes the summary, syncs and renames `.part` to the final path.
    pub fn finish(mut self) -> Result<PathBuf> {
        let part = self.part.clone();
        self.writer.finish().map_err(|e| DatasetError::Mcap {
            file: part.clone(),
            message: e.to_string(),
        })?;
        let io = |error| DatasetError::Io {
            file: part.clone(),
            error,
        };
        let file = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        std::fs::rename(&part, &self.path).map_err(io)?;
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty())
            && let Ok(d) = File::open(dir)
        {
            // Make the rename durable; a failure here leaves a complete file under either name.
            let _ = d.sync_all();
        }
        Ok(self.path)
    }
}

/// A recording read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// `scensory.trial` metadata.
    pub trial: serde_json::Value,
    /// `scensory.rig` metadata.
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

/// Opcode and record length in front of every MCAP record.
const RECORD_HEAD: usize = 1 + 8;

/// The largest chunk (compressed or not) a reader will take. The recorder closes chunks at
/// 4 MiB; a header claiming far more is damage, and the reader would otherwise allocate it.
const MAX_CHUNK_BYTES: usize = 256 << 20;

/// Where a scan stopped before the end of a finished file.
#[derive(Debug)]
enum Damage {
    /// The file ends at byte `at`, inside a record or before the end of the file's structure.
    Truncated { at: u64, what: String },
    /// The record at byte `at` is not valid MCAP.
    Broken { at: u64, what: String },
    /// The file ends properly but its footer (at byte `at`) points at no summary section.
    NoSummary { at: u64 },
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Damage::Truncated { at, what } => write!(f, "truncated at byte {at}: {what}"),
            Damage::Broken { at, what } => write!(f, "damaged at byte {at}: {what}"),
            Damage::NoSummary { at } => write!(f, "no summary section (footer at byte {at})"),
        }
    }
}

/// Why a scan stopped early: damage, which [`Recording::salvage`] stops at, or a hard error
/// (an intact record that does not decode), which no reader gets past.
enum Fault {
    Damage(Damage),
    Error(DatasetError),
}

impl From<Damage> for Fault {
    fn from(d: Damage) -> Self {
        Fault::Damage(d)
    }
}

fn broken(at: usize, what: impl std::fmt::Display) -> Fault {
    Fault::Damage(Damage::Broken {
        at: at as u64,
        what: what.to_string(),
    })
}

fn truncated(at: usize, what: impl std::fmt::Display) -> Fault {
    Fault::Damage(Damage::Truncated {
        at: at as u64,
        what: what.to_string(),
    })
}

/// `mcap::parse_record`, except that an attachment body too short for its own header is
/// rejected first: the parser slices such a body without checking and would panic.
fn parse_record(opcode: u8, body: &[u8]) -> Result<mcap::records::Record<'_>, String> {
    if opcode == mcap::records::op::ATTACHMENT {
        let u32_at = |i: usize| {
            let b = body.get(i..i + 4)?;
            Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
        };
        // log_time, create_time (8 bytes each), name and media type (u32 length + bytes each),
        // the data length (u64); the data and a u32 CRC follow.
        let need = || {
            let media_at = 20 + u32_at(16)?;
            Some(media_at + 4 + u32_at(media_at)? + 8 + 4)
        };
        if need().is_none_or(|need| need > body.len()) {
            return Err("attachment record shorter than its header".into());
        }
    }
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

/// Decodes one CDR message; errors name the file, topic, message index and record offset.
pub(crate) fn decode<'de, T: Deserialize<'de>>(
    data: &'de [u8],
    file: &Path,
    topic: &str,
    index: usize,
    at: usize,
) -> Result<T> {
    cdr::deserialize::<T>(data).map_err(|e| DatasetError::Message {
        file: file.to_path_buf(),
        topic: topic.to_string(),
        index,
        message: format!("{e} (in the record at byte {at})"),
    })
}

/// One message as a scan hands it to its [`Sink`].
pub(crate) struct ScannedMessage<'a> {
    /// The file (for errors).
    pub file: &'a Path,
    /// The channel it came on.
    pub channel: &'a mcap::Channel<'static>,
    /// Its log time (ns).
    pub log_time: u64,
    /// Its bytes (CDR for our channels).
    pub data: &'a [u8],
    /// Index of the message in the file, counting from 0.
    pub index: usize,
    /// Byte offset of the top-level record holding it.
    pub at: usize,
}

/// What a [`Scanner`] does with the channels and messages it reads: our own recordings decode
/// our topics ([`Ours`]); other layouts (the legacy bags of [`crate::legacy`]) bring their own,
/// so that every MCAP file is read by the one scan that is careful with damaged input.
pub(crate) trait Sink {
    /// A channel record from the data section (the summary's repeats are not read; a channel
    /// may be announced more than once).
    fn channel(&mut self, _channel: &mcap::Channel<'static>) -> Result<()> {
        Ok(())
    }

    /// One message, in file order; it is already counted in `rec.counts`.
    fn message(&mut self, rec: &mut Recording, m: &ScannedMessage<'_>) -> Result<()>;
}

/// The sink of our own recordings: decodes our topics into the recording.
struct Ours;

impl Sink for Ours {
    fn message(&mut self, rec: &mut Recording, m: &ScannedMessage<'_>) -> Result<()> {
        store(
            rec,
            m.file,
            &m.channel.topic,
            m.log_time,
            m.data,
            m.index,
            m.at,
        )
    }
}

/// Decodes one message into its place in `rec` (topics we do not know are only counted).
fn store(
    rec: &mut Recording,
    path: &Path,
    topic: &str,
    log_time: u64,
    data: &[u8],
    index: usize,
    at: usize,
) -> Result<()> {
    let t = Timestamp::from_ns(log_time);
    if topic.starts_with("/scensory/array") {
        rec.samples.push((t, decode(data, path, topic, index, at)?));
    } else if topic == topic::EVENTS {
        rec.events.push((t, decode(data, path, topic, index, at)?));
    } else if topic == topic::SOURCE_POSE {
        let p: msg::PoseStamped = decode(data, path, topic, index, at)?;
        rec.poses
            .push((t, [p.position.x, p.position.y, p.position.z]));
    } else if topic == topic::JOINT_STATES {
        let j: msg::JointState = decode(data, path, topic, index, at)?;
        rec.joints.push((t, j.position));
    } else if topic == topic::FAN {
        let f: msg::FanState = decode(data, path, topic, index, at)?;
        rec.fan.push((t, f.on));
    }
    Ok(())
}

/// Reads one recording's records in file order into a [`Recording`]: the one scan behind both
/// [`Recording::read`] (which fails at any damage) and [`Recording::salvage`] (which stops
/// there), so the two cannot disagree on what an intact file holds.
struct Scanner<'p> {
    path: &'p Path,
    rec: Recording,
    channels: mcap::read::ChannelAccumulator<'static>,
    /// Messages seen so far (the index errors report).
    messages: usize,
    /// Where channels and messages go.
    sink: &'p mut dyn Sink,
}

impl<'p> Scanner<'p> {
    /// Scans `bytes` (the whole of `path`, starting with the MCAP magic) up to the end magic,
    /// then checks the summary is there. `Err` is a hard error; damage comes back beside what
    /// was read before it.
    fn scan(
        path: &'p Path,
        bytes: &[u8],
        sink: &'p mut dyn Sink,
    ) -> Result<(Recording, Option<Damage>)> {
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(DatasetError::Format {
                file: path.to_path_buf(),
                message: "not an MCAP file (no MCAP magic at byte 0)".into(),
            });
        }
        let mut s = Scanner {
            path,
            rec: Recording::default(),
            channels: mcap::read::ChannelAccumulator::default(),
            messages: 0,
            sink,
        };
        let damage = match s.file(bytes) {
            Ok(()) => None,
            Err(Fault::Damage(d)) => Some(d),
            Err(Fault::Error(e)) => return Err(e),
        };
        Ok((s.rec, damage))
    }

    /// Walks the top-level records ourselves (rather than through `mcap`'s readers) so that
    /// damage has a byte offset: everything before `at` is intact.
    fn file(&mut self, bytes: &[u8]) -> Result<(), Fault> {
        use mcap::records::op;
        let mut at = mcap::MAGIC.len();
        let mut data_end = false;
        loop {
            let rest = bytes.get(at..).unwrap_or_default();
            if rest.len() < RECORD_HEAD {
                return Err(truncated(
                    at,
                    if data_end {
                        "the file ends before its footer"
                    } else {
                        "the file ends before its data end record (an unfinished recording?)"
                    },
                ));
            }
            let opcode = rest[0];
            let mut len = [0u8; 8];
            len.copy_from_slice(&rest[1..RECORD_HEAD]);
            let len = u64::from_le_bytes(len);
            let left = rest.len() - RECORD_HEAD;
            let Some(len) = usize::try_from(len).ok().filter(|&l| l <= left) else {
                // The writer leaves an all-ones length in a chunk's header until it closes it.
                let what = if opcode == op::CHUNK && len == u64::MAX {
                    "a chunk that was never closed".to_string()
                } else {
                    format!("a record (opcode {opcode:#04x}) of {len} bytes with {left} left")
                };
                return Err(truncated(at, what));
            };
            let body = &rest[RECORD_HEAD..RECORD_HEAD + len];
            let next = at + RECORD_HEAD + len;
            if opcode == op::FOOTER {
                if !data_end {
                    return Err(broken(at, "a footer before the data end record"));
                }
                let tail = &bytes[next..];
                if tail != mcap::MAGIC {
                    return Err(if mcap::MAGIC.starts_with(tail) {
                        truncated(next, "the end magic is cut short")
                    } else {
                        broken(next, "no end magic after the footer")
                    });
                }
                return match mcap::Summary::read(bytes) {
                    Ok(Some(summary)) => self.check_counts(at, summary.stats.as_ref()),
                    Ok(None) => Err(Damage::NoSummary { at: at as u64 }.into()),
                    Err(e) => Err(broken(at, format_args!("summary: {e}"))),
                };
            }
            // The summary repeats schemas and channels and indexes the data: nothing to read.
            if !data_end {
                if opcode == op::DATA_END {
                    data_end = true;
                } else if opcode == op::CHUNK {
                    self.chunk(at, &rest[..RECORD_HEAD + len])?;
                } else {
                    let record = parse_record(opcode, body).map_err(|e| broken(at, e))?;
                    self.record(at, record)?;
                }
            }
            at = next;
        }
    }

    /// A finished file's statistics (in its footer's summary at `at`) must count what the scan
    /// found: unknown opcodes are skipped by the format's rules, so a damaged opcode would
    /// otherwise drop a whole chunk from a file that reads as complete.
    fn check_counts(
        &self,
        at: usize,
        stats: Option<&mcap::records::Statistics>,
    ) -> Result<(), Fault> {
        let Some(stats) = stats else { return Ok(()) };
        let found = (self.messages as u64, self.rec.attachments.len() as u64);
        let counted = (stats.message_count, u64::from(stats.attachment_count));
        if found == counted {
            Ok(())
        } else {
            Err(broken(
                at,
                format_args!(
                    "the summary counts {} messages and {} attachments, the data section holds \
                     {} and {}",
                    counted.0, counted.1, found.0, found.1
                ),
            ))
        }
    }

    fn record(&mut self, at: usize, record: mcap::records::Record<'_>) -> Result<(), Fault> {
        use mcap::records::Record;
        match record {
            Record::Schema { header, data } => self
                .channels
                .add_schema(header, Cow::Owned(data.into_owned()))
                .map_err(|e| broken(at, e)),
            Record::Channel(c) => {
                let id = c.id;
                self.channels.add_channel(c).map_err(|e| broken(at, e))?;
                match self.channels.get(id) {
                    Some(channel) => self.sink.channel(&channel).map_err(Fault::Error),
                    None => Ok(()),
                }
            }
            Record::Message { header, data } => self.message(at, &header, &data),
            Record::Chunk { .. } => Err(broken(at, "a chunk inside a chunk")),
            Record::Metadata(m) => self.metadata(at, &m),
            Record::Attachment { header, .. } => {
                self.rec.attachments.push(header.name);
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// The records of the chunk record at `at` (`record` is the whole of it, opcode and length
    /// included). A chunk with a CRC (ours all have one) is decompressed and checked whole
    /// before any record is taken from it, so a damaged chunk contributes nothing.
    fn chunk(&mut self, at: usize, record: &[u8]) -> Result<(), Fault> {
        use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_skip_end_magic(true)
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(MAX_CHUNK_BYTES),
        );
        let mut rest = record;
        while let Some(event) = reader.next_event() {
            match event.map_err(|e| broken(at, format_args!("chunk: {e}")))? {
                LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(rest.len());
                    reader.insert(n).copy_from_slice(&rest[..n]);
                    reader.notify_read(n);
                    rest = &rest[n..];
                }
                LinearReadEvent::Record { opcode, data } => {
                    let inner = parse_record(opcode, data)
                        .map_err(|e| broken(at, format_args!("chunk: {e}")))?;
                    self.record(at, inner)?;
                }
            }
        }
        Ok(())
    }

    fn message(
        &mut self,
        at: usize,
        header: &mcap::records::MessageHeader,
        data: &[u8],
    ) -> Result<(), Fault> {
        let channel = self.channels.get(header.channel_id).ok_or_else(|| {
            broken(
                at,
                mcap::McapError::UnknownChannel(header.sequence, header.channel_id),
            )
        })?;
        let index = self.messages;
        self.messages += 1;
        *self.rec.counts.entry(channel.topic.clone()).or_default() += 1;
        let m = ScannedMessage {
            file: self.path,
            channel: &channel,
            log_time: header.log_time,
            data,
            index,
            at,
        };
        self.sink.message(&mut self.rec, &m).map_err(Fault::Error)
    }

    fn metadata(&mut self, at: usize, meta: &mcap::records::Metadata) -> Result<(), Fault> {
        let format = |message: String| {
            Fault::Error(DatasetError::Format {
                file: self.path.to_path_buf(),
                message: format!("metadata {} at byte {at}: {message}", meta.name),
            })
        };
        // Other metadata (e.g. the `rosbag2` record of a ROS 2 bag) is not ours to read.
        if meta.name != "scensory.trial" && meta.name != "scensory.rig" {
            return Ok(());
        }
        let json = meta.metadata.get("json").cloned().unwrap_or_default();
        let value: serde_json::Value =
            serde_json::from_str(&json).map_err(|e| format(e.to_string()))?;
        match meta.name.as_str() {
            "scensory.trial" => self.rec.trial = value,
            "scensory.rig" => {
                self.rec.rig =
                    Some(serde_json::from_value(value).map_err(|e| format(e.to_string()))?)
            }
            _ => {}
        }
        Ok(())
    }
}

impl Recording {
    /// Reads a finished recording; any damage, or a missing summary, is an error.
    pub fn read(path: &Path) -> Result<Recording> {
        read_with(path, &mut Ours)
    }

    /// Reads a recording that may be unfinished (a `.part` file left by a crash) or truncated:
    /// every message of every intact chunk in file order, and the metadata and attachment names,
    /// up to the first damage. A finished file reads as [`Recording::read`] reads it, with
    /// `complete` set.
    ///
    /// Damage is reported in [`Salvage::damage`], not as an error; the errors are I/O, a file
    /// that does not start with the MCAP magic, and an intact record that does not decode (a
    /// message's CDR, a metadata record's JSON), which truncation cannot cause.
    pub fn salvage(path: &Path) -> Result<Salvage> {
        let bytes = read_file(path)?;
        let (recording, damage) = Scanner::scan(path, &bytes, &mut Ours)?;
        Ok(Salvage {
            recording,
            complete: damage.is_none(),
            damage: damage.map(|d| d.to_string()),
        })
    }
}

/// Reads a finished MCAP file, of any layout, through `sink`; any damage, or a missing summary,
/// is an error (as for [`Recording::read`]). The recording holds the metadata, attachment names
/// and message counts; what else it holds is up to the sink.
pub(crate) fn read_with(path: &Path, sink: &mut dyn Sink) -> Result<Recording> {
    let bytes = read_file(path)?;
    match Scanner::scan(path, &bytes, sink)? {
        (rec, None) => Ok(rec),
        (_, Some(Damage::NoSummary { .. })) => Err(DatasetError::Format {
            file: path.to_path_buf(),
            message: "no summary section (an unfinished recording?)".into(),
        }),
        (_, Some(d)) => Err(DatasetError::Mcap {
            file: path.to_path_buf(),
            message: d.to_string(),
        }),
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_sample_cdr_bytes_are_hand_checked() -> Result<()> {
        let m = msg::ArraySample {
            stamp: msg::Time { sec: 2, nanosec: 3 },
            array_id: 5,
            seq: 7,
            gas: [1.0; 7],
            humidity: 2.0,
            temperature: 0.5,
        };
        let b = cdr(&m, Path::new("t"), "t", 0)?;
        let mut want = vec![0x00, 0x01, 0x00, 0x00]; // CDR little-endian encapsulation
        want.extend(2i32.to_le_bytes());
        want.extend(3u32.to_le_bytes());
        want.push(5); // uint8 array_id, then 3 bytes of padding to align the uint32
        want.extend([0, 0, 0]);
        want.extend(7u32.to_le_bytes());
        for _ in 0..7 {
            want.extend(1.0f32.to_le_bytes()); // float32[7]: no length prefix
        }
        want.extend(2.0f32.to_le_bytes());
        want.extend(0.5f32.to_le_bytes());
        assert_eq!(b, want);
        Ok(())
    }

    #[test]
    fn strings_and_sequences_follow_cdr() -> Result<()> {
        let m = msg::JointState {
            header: msg::Header {
                stamp: msg::Time { sec: 1, nanosec: 0 },
                frame_id: "ab".into(),
            },
            name: vec!["w".into()],
            position: vec![1.5],
            velocity: vec![],
            effort: vec![],
        };
        let b = cdr(&m, Path::new("t"), "t", 0)?;
        let mut want = vec![0x00, 0x01, 0x00, 0x00];
        want.extend(1i32.to_le_bytes());
        want.extend(0u32.to_le_bytes());
        want.extend(3u32.to_le_bytes()); // "ab" + NUL
        want.extend(b"ab\0");
        want.push(0); // pad to 4
        want.extend(1u32.to_le_bytes()); // one name
        want.extend(2u32.to_le_bytes());
        want.extend(b"w\0");
        want.extend([0, 0]); // pad to 4
        // One position: the f64 lands at payload offset 32, already 8-aligned (alignment counts
        // from after the encapsulation header).
        want.extend(1u32.to_le_bytes());
        want.extend(1.5f64.to_le_bytes());
        want.extend(0u32.to_le_bytes());
        want.extend(0u32.to_le_bytes());
        assert_eq!(b, want);
        Ok(())
    }

    #[test]
    fn schemas_carry_their_dependencies() {
        let s = schema::pose_stamped();
        assert!(s.starts_with("std_msgs/Header header\nPose pose\n"));
        for dep in [
            "MSG: std_msgs/Header",
            "MSG: builtin_interfaces/Time",
            "MSG: geometry_msgs/Pose",
            "MSG: geometry_msgs/Point",
            "MSG: geometry_msgs/Quaternion",
        ] {
            assert!(s.contains(dep), "{dep}");
        }
        assert_eq!(schema::tf_message().matches("\nMSG: ").count(), 6);
    }
}
