//! Writing one trial's recording: [`Recorder`] creates `<name>.mcap.part` with the schemas,
//! channels, `/tf_static`, the two metadata records and the attachments, writes the streams as
//! they come, closes the open chunk at every phase boundary and at least every 10 s of log time
//! (so a crash loses at most that chunk), and on [`Recorder::finish`] writes the summary, syncs
//! and renames the file to `<name>.mcap`.

use super::info::{RIG_METADATA, RigInfo, TRIAL_METADATA, TrialInfo};
use super::mirror::{Mirror, Topic};
use super::msg::{self, encode, ros_time};
use super::{bag, frame, schema, topic};
use crate::{DatasetError, Result};
use scensory_labeling::Timestamp;
use serde::Serialize;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Chunks close at least this often (ns of log time).
const FLUSH_EVERY_NS: u64 = 10 * Timestamp::SECOND_NS;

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

/// The MCAP writer of a recording.
type Writer = mcap::Writer<BufWriter<File>>;

/// An MCAP file being written as `.part`: its schemas and topics, per-channel sequence
/// numbers, chunks closed at least every 10 s of log time, every message copied to the
/// [`Mirror`], and the durable rename on finish. What every recorder shares.
struct Log {
    writer: Writer,
    part: PathBuf,
    path: PathBuf,
    /// Schema id -> (name, `ros2msg` text).
    schemas: BTreeMap<u16, (String, String)>,
    /// Channel id -> its topic, as the mirror is told.
    topics: BTreeMap<u16, Arc<Topic>>,
    mirror: Mirror,
    sequence: BTreeMap<u16, u32>,
    last_flush: Option<Timestamp>,
    messages: u64,
    bytes: u64,
}

impl Log {
    /// Starts `path` as `path` + `.part`, mirroring its messages to `mirror`.
    fn open(path: &Path, mirror: &Mirror) -> Result<Self> {
        let mut part = path.as_os_str().to_owned();
        part.push(".part");
        let part = PathBuf::from(part);
        let writer = open_writer(&part)?;
        Ok(Self {
            writer,
            part,
            path: path.to_path_buf(),
            schemas: BTreeMap::new(),
            topics: BTreeMap::new(),
            mirror: mirror.clone(),
            sequence: BTreeMap::new(),
            last_flush: None,
            messages: 0,
            bytes: 0,
        })
    }

    /// Adds the `ros2msg` schema `name`.
    fn add_schema(&mut self, name: &str, text: &str) -> mcap::McapResult<u16> {
        let id = self
            .writer
            .add_schema(name, Topic::SCHEMA_ENCODING, text.as_bytes())?;
        self.schemas.insert(id, (name.into(), text.into()));
        Ok(id)
    }

    /// A CDR channel on `topic` of schema `schema`, with the QoS profile it is offered with
    /// ([`bag::offered`]).
    fn add_topic(&mut self, schema: u16, topic: &str) -> mcap::McapResult<u16> {
        let metadata = bag::channel_metadata(topic);
        let id = self
            .writer
            .add_channel(schema, topic, Topic::MESSAGE_ENCODING, &metadata)?;
        let (schema_name, text) = self.schemas.get(&schema).cloned().unwrap_or_default();
        let t = Topic {
            name: topic.into(),
            schema_name,
            schema: text,
            metadata,
        };
        self.topics.insert(id, Arc::new(t));
        Ok(id)
    }

    /// Adds the schema `name` and one topic of it.
    fn add_schema_topic(&mut self, name: &str, text: &str, topic: &str) -> mcap::McapResult<u16> {
        let s = self.add_schema(name, text)?;
        self.add_topic(s, topic)
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        t: Timestamp,
        value: &T,
        topic: &str,
    ) -> Result<()> {
        let data = encode(value, &self.part, topic, self.messages)?;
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
            .map_err(|error| mcap_error(&self.part, error))?;
        if let Some(topic) = self.topics.get(&channel) {
            self.mirror.message(topic, t, &data);
        }
        self.messages += 1;
        self.bytes += data.len() as u64;
        match self.last_flush {
            None => self.last_flush = Some(t),
            Some(last) if t.as_ns() >= last.as_ns() + FLUSH_EVERY_NS => self.flush(t)?,
            Some(_) => {}
        }
        Ok(())
    }

    fn flush(&mut self, now: Timestamp) -> Result<()> {
        // mcap's flush closes the chunk, then flushes the BufWriter, so the chunk and its
        // message indexes are with the OS: a kill after this loses nothing before it.
        self.writer
            .flush()
            .map_err(|error| mcap_error(&self.part, error))?;
        self.last_flush = Some(now);
        Ok(())
    }

    fn finish(mut self) -> Result<PathBuf> {
        let part = self.part.clone();
        self.writer
            .finish()
            .map_err(|error| mcap_error(&part, error))?;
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

/// Writes one trial's recording.
pub struct Recorder {
    log: Log,
    channels: Channels,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.log.path)
            .field("messages", &self.log.messages)
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// Starts `path` (written as `path` + `.part` until [`Recorder::finish`]): schemas, channels,
    /// the `scensory.trial` and `scensory.rig` metadata, the attachments and `/tf_static`;
    /// every message is also handed to `mirror`.
    pub fn create(
        path: &Path,
        start: Timestamp,
        trial: &TrialInfo,
        rig: &RigInfo,
        attachments: &[AttachmentFile],
        mirror: &Mirror,
    ) -> Result<Self> {
        let mut log = Log::open(path, mirror)?;
        let part = log.part.clone();
        let mcap_err = |error| mcap_error(&part, error);
        let (channels, tf) = add_channels(&mut log, rig).map_err(mcap_err)?;
        write_metadata(&mut log.writer, &part, trial, rig)?;
        for a in attachments {
            log.writer
                .attach(&mcap::Attachment {
                    log_time: start.as_ns(),
                    create_time: start.as_ns(),
                    name: a.name.clone(),
                    media_type: a.media_type.clone(),
                    data: Cow::Borrowed(&a.data),
                })
                .map_err(mcap_err)?;
        }
        let mut me = Self { log, channels };
        me.write(tf, start, &static_transforms(start, rig), topic::TF_STATIC)?;
        Ok(me)
    }

    /// The final path (`.mcap`).
    pub fn path(&self) -> &Path {
        &self.log.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.log.messages
    }

    /// Encoded message bytes written so far (before compression).
    pub fn message_bytes(&self) -> u64 {
        self.log.bytes
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        t: Timestamp,
        value: &T,
        topic: &str,
    ) -> Result<()> {
        self.log.write(channel, t, value, topic)
    }

    /// Closes the open chunk and flushes it to the file.
    pub fn flush(&mut self, now: Timestamp) -> Result<()> {
        self.log.flush(now)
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
                file: self.log.part.clone(),
                message: format!("array {array_id} is not in the rig"),
            })?;
        let m = msg::ArraySample::new(stamp, array_id, seq, values);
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
                frame_id: frame::BED.into(),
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
        if event.event_kind().is_some_and(|k| k.is_boundary()) {
            self.flush(stamp)?;
        }
        Ok(())
    }

    /// Writes the summary, syncs and renames `.part` to the final path.
    pub fn finish(self) -> Result<PathBuf> {
        self.log.finish()
    }
}

/// Writes a perception log (`scensory perceive`): the array samples the models saw, on the
/// recording's sample topics and schema, and one [`msg::Prediction`] per update on
/// [`topic::PREDICTIONS`]. It has no trial or rig metadata; like a recording it is `.part`
/// until [`PerceptionRecorder::finish`] and closes a chunk at least every 10 s.
pub struct PerceptionRecorder {
    log: Log,
    sample_schema: u16,
    arrays: BTreeMap<u8, u16>,
    predictions: u16,
}

impl std::fmt::Debug for PerceptionRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PerceptionRecorder")
            .field("path", &self.log.path)
            .field("messages", &self.log.messages)
            .finish_non_exhaustive()
    }
}

impl PerceptionRecorder {
    /// Starts `path` (written as `path` + `.part` until finished), mirrored to `mirror`.
    pub fn create(path: &Path, mirror: &Mirror) -> Result<Self> {
        let mut log = Log::open(path, mirror)?;
        let part = log.part.clone();
        let mut add = || -> mcap::McapResult<(u16, u16)> {
            let samples =
                log.add_schema("scensory_msgs/msg/ArraySample", &schema::array_sample())?;
            let predictions = log.add_schema_topic(
                "scensory_msgs/msg/Prediction",
                &schema::prediction(),
                topic::PREDICTIONS,
            )?;
            Ok((samples, predictions))
        };
        let (sample_schema, predictions) = add().map_err(|e| mcap_error(&part, e))?;
        Ok(Self {
            log,
            sample_schema,
            arrays: BTreeMap::new(),
            predictions,
        })
    }

    /// The final path (`.mcap`).
    pub fn path(&self) -> &Path {
        &self.log.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.log.messages
    }

    /// One array sample as received (its channel is added when the array is first seen).
    pub fn array_sample(
        &mut self,
        stamp: Timestamp,
        array_id: u8,
        seq: u32,
        values: &[f64; 9],
    ) -> Result<()> {
        let channel = match self.arrays.get(&array_id) {
            Some(&c) => c,
            None => {
                let c = self
                    .log
                    .add_topic(self.sample_schema, &topic::array(array_id))
                    .map_err(|e| mcap_error(&self.log.part, e))?;
                self.arrays.insert(array_id, c);
                c
            }
        };
        let m = msg::ArraySample::new(stamp, array_id, seq, values);
        self.log.write(channel, stamp, &m, "array sample")
    }

    /// One update's prediction, logged at its window's newest sample.
    pub fn prediction(&mut self, stamp: Timestamp, p: &msg::Prediction) -> Result<()> {
        self.log
            .write(self.predictions, stamp, p, topic::PREDICTIONS)
    }

    /// Writes the summary, syncs and renames `.part` to the final path.
    pub fn finish(self) -> Result<PathBuf> {
        self.log.finish()
    }
}

/// Writes one localization episode (`scensory localize`) for Foxglove or any ROS 2 bag tool:
/// the room map once on [`topic::MAP`], the base's pose on [`topic::ROBOT_POSE`] with the same
/// `map -> base_link` transform on [`topic::TF`], every prediction on [`topic::PREDICTIONS`],
/// and the evidence map on [`topic::EVIDENCE`] (both `nav_msgs/OccupancyGrid`, frame `map`).
/// `.part` until [`EpisodeRecorder::finish`], as a recording.
pub struct EpisodeRecorder {
    log: Log,
    map: u16,
    evidence: u16,
    pose: u16,
    tf: u16,
    predictions: u16,
}

impl std::fmt::Debug for EpisodeRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeRecorder")
            .field("path", &self.log.path)
            .finish_non_exhaustive()
    }
}

impl EpisodeRecorder {
    /// Starts `path` (written as `path` + `.part` until finished), mirrored to `mirror`.
    pub fn create(path: &Path, mirror: &Mirror) -> Result<Self> {
        let mut log = Log::open(path, mirror)?;
        let part = log.part.clone();
        let mut add = || -> mcap::McapResult<[u16; 5]> {
            let w = &mut log;
            let grid = w.add_schema("nav_msgs/msg/OccupancyGrid", &schema::occupancy_grid())?;
            let pose = w.add_schema("geometry_msgs/msg/PoseStamped", &schema::pose_stamped())?;
            let tf = w.add_schema("tf2_msgs/msg/TFMessage", &schema::tf_message())?;
            let p = w.add_schema("scensory_msgs/msg/Prediction", &schema::prediction())?;
            Ok([
                w.add_topic(grid, topic::MAP)?,
                w.add_topic(grid, topic::EVIDENCE)?,
                w.add_topic(pose, topic::ROBOT_POSE)?,
                w.add_topic(tf, topic::TF)?,
                w.add_topic(p, topic::PREDICTIONS)?,
            ])
        };
        let [map, evidence, pose, tf, predictions] = add().map_err(|e| mcap_error(&part, e))?;
        Ok(Self {
            log,
            map,
            evidence,
            pose,
            tf,
            predictions,
        })
    }

    /// The room map.
    pub fn map(&mut self, stamp: Timestamp, grid: &msg::OccupancyGrid) -> Result<()> {
        self.log.write(self.map, stamp, grid, topic::MAP)
    }

    /// The evidence map now.
    pub fn evidence(&mut self, stamp: Timestamp, grid: &msg::OccupancyGrid) -> Result<()> {
        self.log.write(self.evidence, stamp, grid, topic::EVIDENCE)
    }

    /// The base's pose `(x, y, heading)` in `map`, as a pose and as `map -> base_link`.
    pub fn pose(&mut self, stamp: Timestamp, x: f64, y: f64, heading: f64) -> Result<()> {
        let header = msg::Header {
            stamp: ros_time(stamp),
            frame_id: "map".into(),
        };
        let position = msg::Xyz { x, y, z: 0.0 };
        let orientation = msg::Quaternion::yaw(heading);
        let pose = msg::PoseStamped {
            header: header.clone(),
            position,
            orientation,
        };
        self.log.write(self.pose, stamp, &pose, topic::ROBOT_POSE)?;
        let tf = msg::TfMessage {
            transforms: vec![msg::TransformStamped {
                header,
                child_frame_id: "base_link".into(),
                translation: position,
                rotation: orientation,
            }],
        };
        self.log.write(self.tf, stamp, &tf, topic::TF)
    }

    /// One prediction.
    pub fn prediction(&mut self, stamp: Timestamp, p: &msg::Prediction) -> Result<()> {
        self.log
            .write(self.predictions, stamp, p, topic::PREDICTIONS)
    }

    /// Writes the summary, syncs and renames `.part` to the final path.
    pub fn finish(self) -> Result<PathBuf> {
        self.log.finish()
    }
}

/// The error of writing `file`: the OS's own (a full disk says so, naming the file) where
/// the MCAP library only passed it on, else the library's.
fn mcap_error(file: &Path, error: mcap::McapError) -> DatasetError {
    match error {
        mcap::McapError::Io(error) => DatasetError::Io {
            file: file.to_path_buf(),
            error,
        },
        error => DatasetError::Mcap {
            file: file.to_path_buf(),
            error,
        },
    }
}

/// The MCAP writer on a new file at `part`: profile `ros2`, zstd chunks.
fn open_writer(part: &Path) -> Result<Writer> {
    let file = File::create(part).map_err(|error| DatasetError::Io {
        file: part.to_path_buf(),
        error,
    })?;
    mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("scensory-dataset ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        // Chunks close on our schedule (phase boundaries, 10 s) or at 4 MiB.
        .chunk_size(Some(4 << 20))
        .create(BufWriter::new(file))
        .map_err(|error| mcap_error(part, error))
}

/// Every topic's schema and channel (one sample channel per array of `rig`), and the
/// `/tf_static` channel's id.
fn add_channels(w: &mut Log, rig: &RigInfo) -> mcap::McapResult<(Channels, u16)> {
    let sample_schema = w.add_schema("scensory_msgs/msg/ArraySample", &schema::array_sample())?;
    let mut arrays = BTreeMap::new();
    for a in &rig.arrays {
        let id = w.add_topic(sample_schema, &topic::array(a.id))?;
        arrays.insert(a.id, id);
    }
    let joints = w.add_schema_topic(
        "sensor_msgs/msg/JointState",
        &schema::joint_state(),
        topic::JOINT_STATES,
    )?;
    let pose = w.add_schema_topic(
        "geometry_msgs/msg/PoseStamped",
        &schema::pose_stamped(),
        topic::SOURCE_POSE,
    )?;
    let fan = w.add_schema_topic(
        "scensory_msgs/msg/FanState",
        &schema::fan_state(),
        topic::FAN,
    )?;
    let events = w.add_schema_topic(
        "scensory_msgs/msg/TrialEvent",
        &schema::trial_event(),
        topic::EVENTS,
    )?;
    let tf = w.add_schema_topic(
        "tf2_msgs/msg/TFMessage",
        &schema::tf_message(),
        topic::TF_STATIC,
    )?;
    let channels = Channels {
        arrays,
        joints,
        pose,
        fan,
        events,
    };
    Ok((channels, tf))
}

/// The `scensory.trial` and `scensory.rig` metadata records (each one JSON value under `json`).
fn write_metadata(w: &mut Writer, part: &Path, trial: &TrialInfo, rig: &RigInfo) -> Result<()> {
    let json = |name: &str, v: serde_json::Result<String>| {
        v.map_err(|e| DatasetError::Format {
            file: part.to_path_buf(),
            message: format!("metadata {name}: {e}"),
        })
    };
    let metadata = [
        (
            TRIAL_METADATA,
            json(TRIAL_METADATA, serde_json::to_string(trial))?,
        ),
        (
            RIG_METADATA,
            json(RIG_METADATA, serde_json::to_string(rig))?,
        ),
    ];
    for (name, value) in metadata {
        w.write_metadata(&mcap::records::Metadata {
            name: name.into(),
            metadata: BTreeMap::from([("json".to_string(), value)]),
        })
        .map_err(|error| mcap_error(part, error))?;
    }
    Ok(())
}

/// `bed` -> `array{i}` for every array and `bed` -> `arm_base`, stamped `start`.
fn static_transforms(start: Timestamp, rig: &RigInfo) -> msg::TfMessage {
    let stamp = ros_time(start);
    let transform = |child: String, p: [f64; 3], yaw: f64| msg::TransformStamped {
        header: msg::Header {
            stamp,
            frame_id: frame::BED.into(),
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
        .map(|a| transform(format!("array{}", a.id), a.position_m, a.yaw_rad))
        .collect();
    transforms.push(transform(
        frame::ARM_BASE.into(),
        rig.arm_base.position_m,
        rig.arm_base.yaw_rad,
    ));
    msg::TfMessage { transforms }
}
