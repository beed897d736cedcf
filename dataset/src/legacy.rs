//! Legacy ROS 2 bags (MCAP storage, CDR) in which every array channel is its own
//! `std_msgs/msg/Float32` topic, as the paper's lab code recorded them (`/A0_sensor_data` ...
//! `/A6_sensor_data`, `/Hum_sensor_data`, `/Temp_sensor_data`), read into a [`Recording`] as if
//! our recorder had written it, so the dataset build takes them unchanged.
//!
//! Such a bag says nothing about its trial, has no events and usually no pose. A [`TopicMap`]
//! (a TOML file) says which topic feeds which array channel, where the source was, and how much
//! clean air precedes the presentation; [`read`] turns one bag into a recording with that
//! trial metadata, the caller's rig, one sample per array per tick of its `gas0` topic
//! (the other channels sample-and-hold), and synthesized `baseline` and `present` phases.
//!
//! This module does not guess: a topic the map names must be in the bag with the expected
//! schema, and a bag must have its own `[[files]]` entry. It reads bags through the same
//! careful MCAP scan as [`Recording::read`], so a damaged file is an error, never a panic.

use crate::recording::msg::{self, ros_time};
use crate::recording::{
    EventKind, Phase, Recording, RigInfo, ScannedMessage, Sink, TrialInfo, read_with,
};
use crate::{DatasetError, Result};
use scensory_labeling::Timestamp;
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// The channel names a topic map uses, in the channel order of DESIGN section 3 (the seven gas
/// channels, then humidity and temperature).
pub const CHANNEL_NAMES: [&str; 9] = [
    "gas0",
    "gas1",
    "gas2",
    "gas3",
    "gas4",
    "gas5",
    "gas6",
    "humidity",
    "temperature",
];

/// The schema of every channel topic (`std_msgs/Float32` in ROS 1 spelling is accepted too).
pub const FLOAT32_SCHEMA: &str = "std_msgs/msg/Float32";

/// The pose topic schemas that are understood (positions in `bed`, m).
pub const POSE_SCHEMAS: [&str; 2] = [
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PointStamped",
];

/// One of an array's nine channels: an index into [`CHANNEL_NAMES`], which cannot be out of
/// range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ArrayChannel(u8);

impl ArrayChannel {
    /// The channel named `name` (`gas0`..`gas6`, `humidity`, `temperature`).
    pub fn parse(name: &str) -> Option<Self> {
        CHANNEL_NAMES
            .iter()
            .position(|&n| n == name)
            .map(|i| ArrayChannel(i as u8))
    }

    /// Index in the channel order (0..9).
    pub fn index(self) -> usize {
        usize::from(self.0)
    }

    /// The name a topic map uses.
    pub fn name(self) -> &'static str {
        CHANNEL_NAMES.get(self.index()).copied().unwrap_or("?")
    }
}

/// Which legacy topic feeds which array channel (one `[[topics]]` entry).
#[derive(Debug, Clone, PartialEq)]
pub struct TopicEntry {
    /// The bag's topic (e.g. `/A0_sensor_data`).
    pub topic: String,
    /// The array it belongs to.
    pub array: u8,
    /// The channel it feeds.
    pub channel: ArrayChannel,
}

/// What a bag does not say about its trial (one `[[files]]` entry).
#[derive(Debug, Clone, PartialEq)]
pub struct FileEntry {
    /// The bag's file name (no folder).
    pub file: String,
    /// Trial id.
    pub trial_id: String,
    /// Species id.
    pub species: String,
    /// Sample (culture) id; empty if unknown.
    pub sample: String,
    /// Day of the campaign.
    pub day: u32,
    /// The dish centre in `bed` (m), when the map has no pose topic.
    pub source_m: Option<[f64; 3]>,
}

/// A checked topic map: every array it names has all nine channels, each fed by one topic,
/// and every `[[files]]` entry has a unique file name and trial id and a source position.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicMap {
    path: PathBuf,
    topics: Vec<TopicEntry>,
    pose_topic: Option<String>,
    baseline_s: f64,
    files: Vec<FileEntry>,
}

/// The topic map file as written (DESIGN section 11: raw, then checked).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMap {
    #[serde(default)]
    topics: Vec<RawTopic>,
    pose_topic: Option<String>,
    baseline_s: f64,
    #[serde(default)]
    files: Vec<RawFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTopic {
    topic: String,
    array: u8,
    channel: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    file: String,
    trial_id: String,
    species: String,
    #[serde(default)]
    sample: String,
    day: u32,
    source_m: Option<[f64; 3]>,
}

impl TopicMap {
    /// Loads and checks a topic map file.
    ///
    /// Syntax and type errors are a [`DatasetError::Parse`] naming the file, line and column;
    /// every semantic problem found is listed in one [`DatasetError::Config`], each named by
    /// its field path (e.g. `topics[3].channel`).
    pub fn load(path: &Path) -> Result<TopicMap> {
        let text = std::fs::read_to_string(path).map_err(|error| DatasetError::Io {
            file: path.to_path_buf(),
            error,
        })?;
        Self::from_toml(&text, path)
    }

    /// Checks topic map TOML `text` as if read from `file` (errors name it).
    pub fn from_toml(text: &str, file: &Path) -> Result<TopicMap> {
        let raw: RawMap = toml::from_str(text).map_err(|e| DatasetError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut problems = Vec::new();
        let topics = check_topics(&mut problems, &raw.topics);
        let pose_topic = raw.pose_topic.clone();
        if let Some(pose) = &pose_topic {
            if pose.trim().is_empty() {
                problems.push("pose_topic: empty".to_string());
            } else if let Some(i) = raw.topics.iter().position(|t| &t.topic == pose) {
                problems.push(format!("pose_topic: {pose:?} is also topics[{i}]"));
            }
        }
        if !(raw.baseline_s.is_finite() && raw.baseline_s >= 0.0) {
            problems.push(format!(
                "baseline_s: must be zero or more (s), got {}",
                raw.baseline_s
            ));
        }
        let files = check_files(&mut problems, &raw.files, pose_topic.as_deref());
        if !problems.is_empty() {
            return Err(DatasetError::Config {
                file: file.to_path_buf(),
                problems,
            });
        }
        Ok(TopicMap {
            path: file.to_path_buf(),
            topics,
            pose_topic,
            baseline_s: raw.baseline_s,
            files,
        })
    }

    /// The file the map was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The `[[topics]]` entries, in file order.
    pub fn topics(&self) -> &[TopicEntry] {
        &self.topics
    }

    /// The pose topic, if any.
    pub fn pose_topic(&self) -> Option<&str> {
        self.pose_topic.as_deref()
    }

    /// Clean air from the start of the bag's samples to the presentation (s).
    pub fn baseline_s(&self) -> f64 {
        self.baseline_s
    }

    /// The `[[files]]` entries, in file order.
    pub fn files(&self) -> &[FileEntry] {
        &self.files
    }

    /// The `[[files]]` entry of the bag named `name` (a file name, no folder).
    pub fn file_entry(&self, name: &str) -> Option<&FileEntry> {
        self.files.iter().find(|f| f.file == name)
    }

    /// The arrays the map feeds, in id order.
    pub fn arrays(&self) -> Vec<u8> {
        let ids: BTreeSet<u8> = self.topics.iter().map(|t| t.array).collect();
        ids.into_iter().collect()
    }
}

fn check_topics(problems: &mut Vec<String>, raw: &[RawTopic]) -> Vec<TopicEntry> {
    if raw.is_empty() {
        problems.push("topics: no entries (one [[topics]] per array channel)".to_string());
    }
    let mut topics = Vec::new();
    let mut by_topic: HashMap<&str, usize> = HashMap::new();
    let mut fed: BTreeMap<u8, [Option<usize>; 9]> = BTreeMap::new();
    for (i, t) in raw.iter().enumerate() {
        if t.topic.trim().is_empty() {
            problems.push(format!("topics[{i}].topic: empty"));
        } else if let Some(j) = by_topic.insert(&t.topic, i) {
            problems.push(format!(
                "topics[{i}].topic: {:?} is already mapped by topics[{j}]",
                t.topic
            ));
        }
        let slots = fed.entry(t.array).or_default();
        let Some(channel) = ArrayChannel::parse(&t.channel) else {
            problems.push(format!(
                "topics[{i}].channel: unknown channel {:?} (expected gas0..gas6, humidity, temperature)",
                t.channel
            ));
            continue;
        };
        match slots.get_mut(channel.index()) {
            Some(Some(j)) => problems.push(format!(
                "topics[{i}]: array {} channel {} is already fed by topics[{j}]",
                t.array,
                channel.name()
            )),
            Some(slot) => *slot = Some(i),
            None => {}
        }
        topics.push(TopicEntry {
            topic: t.topic.clone(),
            array: t.array,
            channel,
        });
    }
    for (array, slots) in &fed {
        let missing: Vec<&str> = slots
            .iter()
            .zip(CHANNEL_NAMES)
            .filter(|(s, _)| s.is_none())
            .map(|(_, n)| n)
            .collect();
        if !missing.is_empty() {
            problems.push(format!(
                "array {array}: no topic for {}",
                missing.join(", ")
            ));
        }
    }
    topics
}

fn check_files(
    problems: &mut Vec<String>,
    raw: &[RawFile],
    pose_topic: Option<&str>,
) -> Vec<FileEntry> {
    if raw.is_empty() {
        problems.push("files: no entries (one [[files]] per bag)".to_string());
    }
    let mut names: HashMap<&str, usize> = HashMap::new();
    let mut trials: HashMap<&str, usize> = HashMap::new();
    let mut files = Vec::new();
    for (i, f) in raw.iter().enumerate() {
        if f.file.trim().is_empty() {
            problems.push(format!("files[{i}].file: empty"));
        } else if f.file.contains(['/', '\\']) {
            problems.push(format!(
                "files[{i}].file: {:?} is a path; give the bag's file name only",
                f.file
            ));
        } else if let Some(j) = names.insert(&f.file, i) {
            problems.push(format!(
                "files[{i}].file: {:?} is already in files[{j}]",
                f.file
            ));
        }
        if f.trial_id.trim().is_empty() {
            problems.push(format!("files[{i}].trial_id: empty"));
        } else if let Err(e) = scensory_labeling::check_id(&f.trial_id) {
            problems.push(format!("files[{i}].trial_id: {e}"));
        } else if let Some(j) = trials.insert(&f.trial_id, i) {
            problems.push(format!(
                "files[{i}].trial_id: {:?} is already used by files[{j}]",
                f.trial_id
            ));
        }
        if f.species.trim().is_empty() {
            problems.push(format!("files[{i}].species: empty"));
        } else if let Err(e) = scensory_labeling::check_id(&f.species) {
            problems.push(format!("files[{i}].species: {e}"));
        }
        if let Err(e) = Some(&f.sample)
            .filter(|s| !s.is_empty())
            .map_or(Ok(()), |s| scensory_labeling::check_id(s))
        {
            problems.push(format!("files[{i}].sample: {e}"));
        }
        match (f.source_m, pose_topic) {
            (None, None) => problems.push(format!("files[{i}]: neither source_m nor pose_topic")),
            (Some(p), None) if !p.iter().all(|v| v.is_finite()) => {
                problems.push(format!("files[{i}].source_m: must be finite, got {p:?}"))
            }
            (Some(_), Some(pose)) => problems.push(format!(
                "files[{i}].source_m: given, but the poses come from pose_topic {pose:?}"
            )),
            _ => {}
        }
        files.push(FileEntry {
            file: f.file.clone(),
            trial_id: f.trial_id.clone(),
            species: f.species.clone(),
            sample: f.sample.clone(),
            day: f.day,
            source_m: f.source_m,
        });
    }
    files
}

/// `std_msgs/msg/Float32`.
#[derive(Debug, Deserialize)]
struct Float32 {
    data: f32,
}

/// `geometry_msgs/msg/PointStamped`.
#[derive(Debug, Deserialize)]
struct PointStamped {
    #[allow(dead_code)]
    header: msg::Header,
    point: msg::Xyz,
}

/// What a mapped topic feeds.
#[derive(Debug, Clone, Copy)]
enum Feed {
    /// `topics[i]`.
    Entry(usize),
    /// `pose_topic`.
    Pose,
}

/// How a channel's messages are decoded.
#[derive(Debug, Clone, Copy)]
enum Decode {
    /// A Float32 value into `topics[i]`'s series.
    Value(usize),
    /// A PoseStamped.
    Pose,
    /// A PointStamped.
    Point,
}

/// Collects the mapped topics' messages during the scan.
struct Collect<'m> {
    path: &'m Path,
    feeds: HashMap<&'m str, Feed>,
    /// How each mapped channel (by id) decodes.
    channels: HashMap<u16, Decode>,
    /// Per `topics[i]`: whether the file has the topic, and its (log time, value) messages.
    seen: Vec<bool>,
    values: Vec<Vec<(u64, f32)>>,
    pose_seen: bool,
    poses: Vec<(u64, [f64; 3])>,
}

impl<'m> Collect<'m> {
    fn new(path: &'m Path, map: &'m TopicMap) -> Self {
        let mut feeds: HashMap<&str, Feed> = map
            .topics
            .iter()
            .enumerate()
            .map(|(i, t)| (t.topic.as_str(), Feed::Entry(i)))
            .collect();
        if let Some(pose) = map.pose_topic() {
            feeds.insert(pose, Feed::Pose);
        }
        Self {
            path,
            feeds,
            channels: HashMap::new(),
            seen: vec![false; map.topics.len()],
            values: vec![Vec::new(); map.topics.len()],
            pose_seen: false,
            poses: Vec::new(),
        }
    }

    fn format(&self, message: String) -> DatasetError {
        DatasetError::Format {
            file: self.path.to_path_buf(),
            message,
        }
    }
}

impl Sink for Collect<'_> {
    fn channel(&mut self, channel: &mcap::Channel<'static>) -> Result<()> {
        let Some(&feed) = self.feeds.get(channel.topic.as_str()) else {
            return Ok(());
        };
        let topic = &channel.topic;
        let what = match feed {
            Feed::Entry(i) => format!("topic {topic:?} (topics[{i}])"),
            Feed::Pose => format!("pose_topic {topic:?}"),
        };
        if channel.message_encoding != "cdr" {
            return Err(self.format(format!(
                "{what}: message encoding {:?}, expected cdr",
                channel.message_encoding
            )));
        }
        let schema = channel.schema.as_ref().map(|s| s.name.as_str());
        let decode = match (feed, schema) {
            (Feed::Entry(i), Some(FLOAT32_SCHEMA | "std_msgs/Float32")) => Decode::Value(i),
            (Feed::Pose, Some("geometry_msgs/msg/PoseStamped" | "geometry_msgs/PoseStamped")) => {
                Decode::Pose
            }
            (Feed::Pose, Some("geometry_msgs/msg/PointStamped" | "geometry_msgs/PointStamped")) => {
                Decode::Point
            }
            (feed, schema) => {
                let expected = match feed {
                    Feed::Entry(_) => FLOAT32_SCHEMA.to_string(),
                    Feed::Pose => POSE_SCHEMAS.join(" or "),
                };
                let has = match schema {
                    Some(name) => format!("has schema {name:?}"),
                    None => "has no schema".to_string(),
                };
                return Err(self.format(format!("{what} {has}, expected {expected}")));
            }
        };
        match decode {
            Decode::Value(i) => {
                if let Some(seen) = self.seen.get_mut(i) {
                    *seen = true;
                }
            }
            Decode::Pose | Decode::Point => self.pose_seen = true,
        }
        self.channels.insert(channel.id, decode);
        Ok(())
    }

    fn message(&mut self, _rec: &mut Recording, m: &ScannedMessage<'_>) -> Result<()> {
        let Some(&decode) = self.channels.get(&m.channel.id) else {
            return Ok(());
        };
        let topic = m.channel.topic.as_str();
        match decode {
            Decode::Value(i) => {
                let v: Float32 = msg::decode(m.data, m.file, topic, m.index, m.at)?;
                if let Some(series) = self.values.get_mut(i) {
                    series.push((m.log_time, v.data));
                }
            }
            Decode::Pose => {
                let p: msg::PoseStamped = msg::decode(m.data, m.file, topic, m.index, m.at)?;
                self.poses
                    .push((m.log_time, [p.position.x, p.position.y, p.position.z]));
            }
            Decode::Point => {
                let p: PointStamped = msg::decode(m.data, m.file, topic, m.index, m.at)?;
                self.poses
                    .push((m.log_time, [p.point.x, p.point.y, p.point.z]));
            }
        }
        Ok(())
    }
}

/// Reads the legacy bag at `path` through `map` into a [`Recording`] as our recorder would have
/// written it:
///
/// - `trial`: `trial_id`, `species`, `sample_id` and `day` from the map's `[[files]]` entry for
///   the bag's file name;
/// - `rig`: `rig`, with the arrays the map feeds only (the array poses come from the lab's rig
///   file, not from the bag; an array the map never mentions was not recorded);
/// - `samples`: one per array per message of its `gas0` topic (at that message's log time),
///   holding the latest value (by log time) of each of the other eight channels; ticks before
///   every channel has had a value are skipped; `seq` counts from 0 per array;
/// - `poses`: from the map's pose topic, or else the entry's `source_m` at the first sample;
/// - `events`: `baseline` from the first sample, `present` from `baseline_s` later to the last
///   sample;
/// - `counts`: messages per topic (every topic in the bag).
///
/// Errors: no `[[files]]` entry for the file name; a map array the rig lacks; a mapped topic
/// the bag lacks, or with another schema or encoding; a message that does not decode
/// ([`DatasetError::Message`]); an array with no complete sample; damage or a missing summary,
/// as for [`Recording::read`].
pub fn read(path: &Path, map: &TopicMap, rig: &RigInfo) -> Result<Recording> {
    let format = |message: String| DatasetError::Format {
        file: path.to_path_buf(),
        message,
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let bag = bag_folder(path);
    let Some(entry) = map
        .file_entry(&name)
        .or_else(|| bag.as_deref().and_then(|b| map.file_entry(b)))
    else {
        return Err(format(format!(
            "no [[files]] entry for {name}{} in {}",
            bag.map(|b| format!(" or its bag folder {b}"))
                .unwrap_or_default(),
            map.path.display()
        )));
    };
    let known: Vec<u8> = rig.arrays.iter().map(|a| a.id).collect();
    if let Some(a) = map.arrays().into_iter().find(|a| !known.contains(a)) {
        return Err(DatasetError::Format {
            file: map.path.clone(),
            message: format!("array {a} is in the topic map but not in the rig (arrays {known:?})"),
        });
    }

    let mut collect = Collect::new(path, map);
    let scanned = read_with(path, &mut collect)?;

    let missing: Vec<String> = map
        .topics
        .iter()
        .zip(&collect.seen)
        .enumerate()
        .filter(|(_, (_, seen))| !**seen)
        .map(|(i, (t, _))| {
            format!(
                "topic map entry topics[{i}] {:?}: not in this file",
                t.topic
            )
        })
        .collect();
    if !missing.is_empty() {
        return Err(format(missing.join("; ")));
    }
    if let Some(pose) = map.pose_topic()
        && !collect.pose_seen
    {
        return Err(format(format!(
            "topic map pose_topic {pose:?}: not in this file"
        )));
    }

    // Stable: messages with the same log time keep their file order.
    for series in &mut collect.values {
        series.sort_by_key(|(t, _)| *t);
    }
    let mut samples = Vec::new();
    for array in map.arrays() {
        samples.extend(array_samples(map, &collect.values, array).map_err(&format)?);
    }
    samples.sort_by_key(|(t, m): &(Timestamp, msg::ArraySample)| (*t, m.array_id));
    let (Some(&(first, _)), Some(&(last, _))) = (samples.first(), samples.last()) else {
        return Err(format("the topic map feeds no array".into()));
    };
    let present = first.plus_s(map.baseline_s);
    if present >= last {
        return Err(format(format!(
            "the samples span {:.3} s, no more than baseline_s = {} s: nothing is left to present",
            last.seconds_since(first),
            map.baseline_s
        )));
    }

    let poses = match (map.pose_topic(), entry.source_m) {
        (Some(pose), _) => {
            let mut poses: Vec<(Timestamp, [f64; 3])> = collect
                .poses
                .iter()
                .map(|&(t, p)| (Timestamp::from_ns(t), p))
                .collect();
            poses.sort_by_key(|(t, _)| *t);
            if poses.is_empty() {
                return Err(format(format!(
                    "topic map pose_topic {pose:?}: no messages"
                )));
            }
            poses
        }
        (None, Some(p)) => vec![(first, p)],
        // The map's checks rule this out.
        (None, None) => Vec::new(),
    };

    let event = |t: Timestamp, kind: EventKind, phase: Phase, detail: serde_json::Value| {
        (
            t,
            msg::TrialEvent::new(t, &entry.trial_id, kind, phase, None, &detail),
        )
    };
    let synthesized = serde_json::json!({ "legacy": true });
    let ended = |seconds: f64| serde_json::json!({ "seconds": seconds, "legacy": true });
    let events = vec![
        event(
            first,
            EventKind::PhaseStart,
            Phase::Baseline,
            synthesized.clone(),
        ),
        event(
            present,
            EventKind::PhaseEnd,
            Phase::Baseline,
            ended(present.seconds_since(first)),
        ),
        event(present, EventKind::PhaseStart, Phase::Present, synthesized),
        event(
            last,
            EventKind::PhaseEnd,
            Phase::Present,
            ended(last.seconds_since(present)),
        ),
    ];

    Ok(Recording {
        trial: Some(TrialInfo::new(
            &entry.trial_id,
            &entry.species,
            &entry.sample,
            entry.day,
        )),
        // The arrays the bag recorded, as the rig places them: the ones the map never mentions
        // were not there to record, so they are not unusable arrays of this trial.
        rig: Some(RigInfo {
            arrays: rig
                .arrays
                .iter()
                .filter(|a| map.arrays().contains(&a.id))
                .cloned()
                .collect(),
            ..rig.clone()
        }),
        attachments: scanned.attachments,
        samples,
        events,
        poses,
        joints: Vec::new(),
        fan: Vec::new(),
        counts: scanned.counts,
    })
}

/// The name of the ROS 2 bag folder `path` lies in (a `metadata.yaml` beside it, as `ros2 bag
/// record` and the `rosbags` writer lay a bag out: `name/name_0.mcap`), if it does.
fn bag_folder(path: &Path) -> Option<String> {
    let dir = path.parent()?;
    dir.join("metadata.yaml")
        .is_file()
        .then(|| dir.file_name().map(|n| n.to_string_lossy().into_owned()))
        .flatten()
}

/// One array's samples: at every message of its `gas0` topic, the latest value of each channel
/// (by log time, that message's included). `values` is per `topics[i]`, in log-time order.
fn array_samples(
    map: &TopicMap,
    values: &[Vec<(u64, f32)>],
    array: u8,
) -> std::result::Result<Vec<(Timestamp, msg::ArraySample)>, String> {
    // The topics[] index of each channel; the map's checks make all nine present.
    let mut slots = [None; 9];
    for (i, t) in map.topics.iter().enumerate() {
        if t.array == array
            && let Some(slot) = slots.get_mut(t.channel.index())
        {
            *slot = Some(i);
        }
    }
    let mut series: Vec<&[(u64, f32)]> = Vec::with_capacity(9);
    for (slot, name) in slots.iter().zip(CHANNEL_NAMES) {
        let Some(v) = slot.and_then(|i| values.get(i)) else {
            return Err(format!("array {array}: no topic for {name}"));
        };
        series.push(v);
    }
    let empty: Vec<String> = slots
        .iter()
        .zip(&series)
        .filter(|(_, s)| s.is_empty())
        .filter_map(|(slot, _)| {
            let i = (*slot)?;
            let t = map.topics.get(i)?;
            Some(format!("topics[{i}] {:?}", t.topic))
        })
        .collect();
    if !empty.is_empty() {
        return Err(format!(
            "array {array}: no sample has all nine channels (no messages on {})",
            empty.join(", ")
        ));
    }
    let Some((clock, others)) = series.split_first() else {
        return Err(format!("array {array}: no channels"));
    };
    let mut out = Vec::with_capacity(clock.len());
    let mut seq = 0u32;
    'tick: for &(t, gas0) in clock.iter() {
        let mut v = [gas0; 9];
        for (slot, s) in v.iter_mut().skip(1).zip(others) {
            let held = s.partition_point(|(tk, _)| *tk <= t);
            let Some(&(_, x)) = held.checked_sub(1).and_then(|k| s.get(k)) else {
                continue 'tick;
            };
            *slot = x;
        }
        let t = Timestamp::from_ns(t);
        let mut gas = [0.0f32; 7];
        for (g, x) in gas.iter_mut().zip(v) {
            *g = x;
        }
        out.push((
            t,
            msg::ArraySample {
                stamp: ros_time(t),
                array_id: array,
                seq,
                gas,
                humidity: v[7],
                temperature: v[8],
            },
        ));
        seq = seq.saturating_add(1);
    }
    if out.is_empty() {
        let clock_topic = slots
            .first()
            .copied()
            .flatten()
            .and_then(|i| map.topics.get(i))
            .map(|t| t.topic.as_str())
            .unwrap_or("?");
        return Err(format!(
            "array {array}: no sample has all nine channels (no message on its gas0 topic \
             {clock_topic:?} comes after every other channel has had a value)"
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: &str = include_str!("../../examples/topic-map-paper.toml");

    /// `[[topics]]` for every channel of `array`, topics `/<array>_<channel>`.
    fn array_topics(array: u8) -> String {
        CHANNEL_NAMES
            .iter()
            .map(|c| {
                format!(
                    "[[topics]]\ntopic = \"/{array}_{c}\"\narray = {array}\nchannel = \"{c}\"\n"
                )
            })
            .collect()
    }

    fn file_entry(file: &str, trial: &str, source: bool) -> String {
        let source = if source {
            "source_m = [0.5, 0.5, 0.1]\n"
        } else {
            ""
        };
        format!(
            "[[files]]\nfile = \"{file}\"\ntrial_id = \"{trial}\"\nspecies = \"black\"\nday = 1\n{source}"
        )
    }

    fn good() -> String {
        format!(
            "baseline_s = 0.5\n{}{}",
            array_topics(0),
            file_entry("a.mcap", "t-a", true)
        )
    }

    fn problems(text: &str) -> Vec<String> {
        match TopicMap::from_toml(text, Path::new("map.toml")) {
            Err(DatasetError::Config { problems, .. }) => problems,
            other => panic!("expected problems, got {other:?}"),
        }
    }

    fn has(problems: &[String], want: &str) {
        assert!(
            problems.iter().any(|p| p == want),
            "no {want:?} in {problems:#?}"
        );
    }

    #[test]
    fn the_paper_example_is_a_valid_map() -> Result<()> {
        let map = TopicMap::from_toml(PAPER, Path::new("examples/topic-map-paper.toml"))?;
        assert_eq!(map.topics().len(), 9);
        assert_eq!(map.arrays(), [0]);
        assert_eq!(map.baseline_s(), 0.5);
        assert_eq!(map.pose_topic(), None);
        let first = map.topics().first().map(|t| (t.topic.as_str(), t.channel));
        assert_eq!(first, Some(("/A0_sensor_data", ArrayChannel(0))));
        let temp = map.topics().iter().find(|t| t.topic == "/Temp_sensor_data");
        assert_eq!(temp.map(|t| t.channel.name()), Some("temperature"));
        assert!(map.file_entry("black_trial03.mcap").is_some());
        Ok(())
    }

    #[test]
    fn a_good_map_checks() -> Result<()> {
        let map = TopicMap::from_toml(&good(), Path::new("map.toml"))?;
        let Some(f) = map.file_entry("a.mcap") else {
            panic!("no entry for a.mcap");
        };
        assert_eq!(f.sample, "", "sample defaults to empty");
        assert_eq!(f.source_m, Some([0.5, 0.5, 0.1]));
        assert_eq!(map.path(), Path::new("map.toml"));
        Ok(())
    }

    #[test]
    fn an_unknown_channel_is_named_by_its_path() {
        let text = good().replacen("channel = \"gas3\"", "channel = \"gas9\"", 1);
        let p = problems(&text);
        has(
            &p,
            "topics[3].channel: unknown channel \"gas9\" (expected gas0..gas6, humidity, temperature)",
        );
        has(&p, "array 0: no topic for gas3");
    }

    #[test]
    fn a_channel_fed_twice_names_both_entries() {
        let text = good().replacen("channel = \"gas1\"", "channel = \"gas0\"", 1);
        let p = problems(&text);
        has(
            &p,
            "topics[1]: array 0 channel gas0 is already fed by topics[0]",
        );
        has(&p, "array 0: no topic for gas1");
    }

    #[test]
    fn an_array_lacking_channels_lists_them() {
        let partial: String = array_topics(2)
            .split("[[topics]]")
            .filter(|t| !t.contains("humidity") && !t.contains("temperature"))
            .collect::<Vec<_>>()
            .join("[[topics]]");
        let p = problems(&format!("{}{partial}", good()));
        assert_eq!(p, ["array 2: no topic for humidity, temperature"]);
    }

    #[test]
    fn a_topic_mapped_twice_is_named() {
        let text = good().replacen("topic = \"/0_gas1\"", "topic = \"/0_gas0\"", 1);
        has(
            &problems(&text),
            "topics[1].topic: \"/0_gas0\" is already mapped by topics[0]",
        );
    }

    #[test]
    fn duplicate_files_and_trial_ids_are_named() {
        let text = format!(
            "{}{}{}",
            good(),
            file_entry("a.mcap", "t-b", true),
            file_entry("c.mcap", "t-a", true)
        );
        let p = problems(&text);
        has(&p, "files[1].file: \"a.mcap\" is already in files[0]");
        has(&p, "files[2].trial_id: \"t-a\" is already used by files[0]");
        assert_eq!(p.len(), 2, "{p:#?}");
    }

    #[test]
    fn a_file_needs_a_source_position_or_a_pose_topic() -> Result<()> {
        let text = format!(
            "{}{}{}",
            good(),
            file_entry("b.mcap", "t-b", true),
            file_entry("c.mcap", "t-c", false)
        );
        assert_eq!(
            problems(&text),
            ["files[2]: neither source_m nor pose_topic"]
        );
        // With a pose topic, no entry needs (or may give) source_m.
        let with_pose = format!(
            "pose_topic = \"/source_pose\"\n{}{}",
            good().replace("source_m = [0.5, 0.5, 0.1]\n", ""),
            file_entry("c.mcap", "t-c", false)
        );
        let map = TopicMap::from_toml(&with_pose, Path::new("map.toml"))?;
        assert_eq!(map.pose_topic(), Some("/source_pose"));
        let both = format!("pose_topic = \"/source_pose\"\n{}", good());
        assert_eq!(
            problems(&both),
            ["files[0].source_m: given, but the poses come from pose_topic \"/source_pose\""]
        );
        Ok(())
    }

    #[test]
    fn every_problem_is_collected_into_one_error() {
        let text = good()
            .replace("baseline_s = 0.5", "baseline_s = -1.0")
            .replace("file = \"a.mcap\"", "file = \"bags/a.mcap\"")
            .replace("species = \"black\"", "species = \"\"")
            .replacen("channel = \"humidity\"", "channel = \"hum\"", 1);
        let p = problems(&text);
        has(&p, "baseline_s: must be zero or more (s), got -1");
        has(
            &p,
            "files[0].file: \"bags/a.mcap\" is a path; give the bag's file name only",
        );
        has(&p, "files[0].species: empty");
        has(
            &p,
            "topics[7].channel: unknown channel \"hum\" (expected gas0..gas6, humidity, temperature)",
        );
        let e = TopicMap::from_toml(&text, Path::new("map.toml"))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.starts_with("map.toml: 5 problems:\n  "), "{e}");
        assert_eq!(e.lines().count(), 6, "one problem per line: {e}");
    }

    #[test]
    fn empty_lists_and_pose_topic_clashes_are_named() {
        let p = problems("baseline_s = 0.5\npose_topic = \"\"\n");
        assert_eq!(
            p,
            [
                "topics: no entries (one [[topics]] per array channel)",
                "pose_topic: empty",
                "files: no entries (one [[files]] per bag)",
            ]
        );
        let clash = format!("pose_topic = \"/0_gas2\"\n{}", good());
        has(
            &problems(&clash),
            "pose_topic: \"/0_gas2\" is also topics[2]",
        );
    }

    #[test]
    fn syntax_and_type_errors_name_the_file_line_and_column() {
        for (text, want) in [
            ("baseline_s = = 0.5\n", "line 1, column"),
            (
                "baseline_s = 0.5\n[[topics]]\ntopic = \"/a\"\narray = 300\nchannel = \"gas0\"\n",
                "line 4, column",
            ),
            ("baseline_s = 0.5\nbaseline = 1\n", "line 2, column"),
            ("[[files]]\nfile = \"a.mcap\"\n", "missing field"),
        ] {
            let e = TopicMap::from_toml(text, Path::new("maps/m.toml"));
            let Err(e @ DatasetError::Parse { .. }) = e else {
                panic!("{text:?}: expected a parse error, got {e:?}");
            };
            let e = e.to_string();
            assert!(e.starts_with("maps/m.toml: "), "{e}");
            assert!(e.contains(want), "{text:?}: no {want:?} in {e}");
        }
    }

    #[test]
    fn channel_names_round_trip() {
        for (i, name) in CHANNEL_NAMES.iter().enumerate() {
            let c = ArrayChannel::parse(name);
            assert_eq!(c.map(ArrayChannel::index), Some(i));
            assert_eq!(c.map(ArrayChannel::name), Some(*name));
        }
        assert_eq!(ArrayChannel::parse("gas7"), None);
        assert_eq!(ArrayChannel::parse("mq3"), None);
    }
}
