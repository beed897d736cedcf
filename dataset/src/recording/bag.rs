//! What ROS 2's bag tools need beside our MCAP files: the QoS each topic is offered with (the
//! `offered_qos_profiles` channel metadata that `ros2 bag play` replays), and the rosbag2
//! `metadata.yaml` that makes a folder of recordings one multi-file bag.
//!
//! Both follow rosbag2's own encoders (`rosbag2_storage/src/rosbag2_storage/qos.cpp` and
//! `yaml.hpp`, metadata version 9): a QoS profile is a map of history, depth, reliability,
//! durability, deadline, lifespan, liveliness, liveliness lease duration and namespace flag, with
//! the policies as rmw's lower-case names. In an MCAP channel it is one YAML string (a sequence of
//! profiles); in `metadata.yaml` the same sequence inline. Durations are rmw's "infinite"
//! (`RMW_DURATION_INFINITE`), which is what a publisher that sets none offers.
//!
//! Which profile a topic gets is decided once, in [`offered`]: `/tf_static` and `/map` are latched
//! (transient local, depth 1), as tf2's static broadcaster and the map server publish them, so a
//! late subscriber still gets them on replay; every other topic is reliable and volatile, depth 10.

use super::topic;
use crate::{DatasetError, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The channel metadata key rosbag2 keeps a topic's QoS under.
pub const QOS_KEY: &str = "offered_qos_profiles";
/// The name of a bag's metadata file.
pub const METADATA_FILE: &str = "metadata.yaml";
/// The rosbag2 metadata version written (Jazzy's).
pub const METADATA_VERSION: u32 = 9;

/// History policy (rmw's names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum History {
    /// Keep the last `depth` messages.
    KeepLast,
}

/// Reliability policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    /// Every message is delivered.
    Reliable,
}

/// Durability policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Durability {
    /// Late subscribers get the last `depth` messages (latched).
    TransientLocal,
    /// Late subscribers get only what comes after they join.
    Volatile,
}

/// Liveliness policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Liveliness {
    /// Asserted by the middleware.
    Automatic,
}

/// An rmw duration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Duration {
    /// Seconds.
    pub sec: u64,
    /// Nanoseconds.
    pub nsec: u64,
}

impl Duration {
    /// `RMW_DURATION_INFINITE`: no deadline, lifespan or lease.
    pub const INFINITE: Duration = Duration {
        sec: 9_223_372_036,
        nsec: 854_775_807,
    };
}

/// One offered QoS profile, in rosbag2's field order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Qos {
    /// History.
    pub history: History,
    /// Depth (with `KeepLast`).
    pub depth: u32,
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// Deadline.
    pub deadline: Duration,
    /// Lifespan.
    pub lifespan: Duration,
    /// Liveliness.
    pub liveliness: Liveliness,
    /// Liveliness lease duration.
    pub liveliness_lease_duration: Duration,
    /// Whether the topic name skips ROS's namespace conventions.
    pub avoid_ros_namespace_conventions: bool,
}

impl Qos {
    fn keep_last(depth: u32, durability: Durability) -> Qos {
        Qos {
            history: History::KeepLast,
            depth,
            reliability: Reliability::Reliable,
            durability,
            deadline: Duration::INFINITE,
            lifespan: Duration::INFINITE,
            liveliness: Liveliness::Automatic,
            liveliness_lease_duration: Duration::INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }
}

/// The profile `topic` is offered with (see the module docs).
pub fn offered(topic: &str) -> Qos {
    if [topic::TF_STATIC, topic::MAP, topic::ROBOT_DESCRIPTION].contains(&topic) {
        Qos::keep_last(1, Durability::TransientLocal)
    } else {
        Qos::keep_last(10, Durability::Volatile)
    }
}

/// The channel metadata of `topic`: its offered profiles as the YAML string rosbag2 stores.
pub fn channel_metadata(topic: &str) -> BTreeMap<String, String> {
    // A sequence of one plain struct always serializes; an empty string would only mean
    // "unknown QoS" to a reader, never a wrong one.
    let yaml = serde_norway::to_string(&[offered(topic)]).unwrap_or_default();
    BTreeMap::from([(QOS_KEY.to_string(), yaml)])
}

#[derive(Serialize)]
struct Nanoseconds {
    nanoseconds: u64,
}

#[derive(Serialize)]
struct SinceEpoch {
    nanoseconds_since_epoch: u64,
}

#[derive(Serialize)]
struct TopicMetadata {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    serialization_format: String,
    offered_qos_profiles: Vec<Qos>,
    type_description_hash: String,
}

#[derive(Serialize)]
struct TopicInformation {
    topic_metadata: TopicMetadata,
    message_count: u64,
}

#[derive(Serialize)]
struct FileInformation {
    path: String,
    starting_time: SinceEpoch,
    duration: Nanoseconds,
    message_count: u64,
}

#[derive(Serialize)]
struct BagMetadata {
    version: u32,
    storage_identifier: &'static str,
    duration: Nanoseconds,
    starting_time: SinceEpoch,
    message_count: u64,
    topics_with_message_count: Vec<TopicInformation>,
    compression_format: &'static str,
    compression_mode: &'static str,
    relative_file_paths: Vec<String>,
    files: Vec<FileInformation>,
    custom_data: BTreeMap<String, String>,
    ros_distro: &'static str,
}

#[derive(Serialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagMetadata,
}

/// One finished recording's summary, as the bag metadata needs it.
struct FileSummary {
    name: String,
    start_ns: u64,
    end_ns: u64,
    messages: u64,
    /// (topic, type, encoding) -> messages.
    topics: BTreeMap<(String, String, String), u64>,
}

fn summarize(path: &Path, name: String) -> Result<FileSummary> {
    let bytes = std::fs::read(path).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    let format = |message: String| DatasetError::Format {
        file: path.to_path_buf(),
        message,
    };
    let summary = mcap::Summary::read(&bytes)
        .map_err(|e| format(format!("summary: {e}")))?
        .ok_or_else(|| format("no summary section (an unfinished recording?)".into()))?;
    let stats = summary
        .stats
        .ok_or_else(|| format("no statistics record in the summary".into()))?;
    let mut topics = BTreeMap::new();
    for (id, channel) in &summary.channels {
        let type_name = channel
            .schema
            .as_ref()
            .map_or_else(String::new, |s| s.name.clone());
        let key = (
            channel.topic.clone(),
            type_name,
            channel.message_encoding.clone(),
        );
        *topics.entry(key).or_insert(0) += stats.channel_message_counts.get(id).unwrap_or(&0);
    }
    Ok(FileSummary {
        name,
        start_ns: stats.message_start_time,
        end_ns: stats.message_end_time,
        messages: stats.message_count,
        topics,
    })
}

/// Writes `dir/metadata.yaml` describing every finished recording directly in `dir` (`*.mcap`,
/// in time order) as one rosbag2 bag, so `ros2 bag play dir` and directory readers (rosbags)
/// take the folder. Written to a temporary name and renamed: a reader never sees half a file.
/// An unreadable recording is an error naming it (the caller decides whether that is fatal).
pub fn write_metadata(dir: &Path) -> Result<PathBuf> {
    let io = |file: &Path| {
        let file = file.to_path_buf();
        move |error| DatasetError::Io { file, error }
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        if path.is_file() && name.ends_with(".mcap") {
            files.push(summarize(&path, name.to_string())?);
        }
    }
    files.sort_by(|a, b| (a.start_ns, &a.name).cmp(&(b.start_ns, &b.name)));
    let text =
        serde_norway::to_string(&bag_metadata(&files)).map_err(|e| DatasetError::Format {
            file: dir.join(METADATA_FILE),
            message: format!("YAML: {e}"),
        })?;
    let path = dir.join(METADATA_FILE);
    let tmp = dir.join(format!("{METADATA_FILE}.tmp"));
    std::fs::write(&tmp, text).map_err(io(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(io(&path))?;
    Ok(path)
}

fn bag_metadata(files: &[FileSummary]) -> MetadataFile {
    let start = files.iter().map(|f| f.start_ns).min().unwrap_or(0);
    let end = files.iter().map(|f| f.end_ns).max().unwrap_or(0);
    let mut topics: BTreeMap<&(String, String, String), u64> = BTreeMap::new();
    for f in files {
        for (key, n) in &f.topics {
            *topics.entry(key).or_insert(0) += n;
        }
    }
    let topics_with_message_count = topics
        .into_iter()
        .map(
            |((name, type_name, format), message_count)| TopicInformation {
                topic_metadata: TopicMetadata {
                    name: name.clone(),
                    type_name: type_name.clone(),
                    serialization_format: format.clone(),
                    offered_qos_profiles: vec![offered(name)],
                    type_description_hash: String::new(),
                },
                message_count,
            },
        )
        .collect();
    MetadataFile {
        rosbag2_bagfile_information: BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap",
            duration: Nanoseconds {
                nanoseconds: end.saturating_sub(start),
            },
            starting_time: SinceEpoch {
                nanoseconds_since_epoch: start,
            },
            message_count: files.iter().map(|f| f.messages).sum(),
            topics_with_message_count,
            compression_format: "",
            compression_mode: "",
            relative_file_paths: files.iter().map(|f| f.name.clone()).collect(),
            files: files
                .iter()
                .map(|f| FileInformation {
                    path: f.name.clone(),
                    starting_time: SinceEpoch {
                        nanoseconds_since_epoch: f.start_ns,
                    },
                    duration: Nanoseconds {
                        nanoseconds: f.end_ns.saturating_sub(f.start_ns),
                    },
                    message_count: f.messages,
                })
                .collect(),
            custom_data: BTreeMap::new(),
            ros_distro: "",
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tf_static_is_latched_and_samples_are_reliable() {
        let tf = offered(topic::TF_STATIC);
        assert_eq!((tf.durability, tf.depth), (Durability::TransientLocal, 1));
        let s = offered(&topic::array(2));
        assert_eq!(
            (s.reliability, s.durability, s.depth),
            (Reliability::Reliable, Durability::Volatile, 10)
        );
    }

    #[test]
    fn the_channel_string_is_rosbag2s_yaml() {
        // What rosbag2's qos.cpp encoder writes for a static transform broadcaster (v9).
        let want = "\
- history: keep_last
  depth: 1
  reliability: reliable
  durability: transient_local
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false
";
        assert_eq!(channel_metadata(topic::TF_STATIC)[QOS_KEY], want);
    }

    #[test]
    fn an_empty_folder_is_an_empty_bag_and_a_broken_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let text = std::fs::read_to_string(write_metadata(dir.path()).unwrap()).unwrap();
        assert!(text.contains("message_count: 0"), "{text}");
        assert!(text.contains("relative_file_paths: []"), "{text}");
        std::fs::write(dir.path().join("x.mcap"), b"not mcap").unwrap();
        let e = write_metadata(dir.path()).unwrap_err().to_string();
        assert!(e.contains("x.mcap"), "{e}");
    }
}
