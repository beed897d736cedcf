//! The live view's seam: a recording hands every message it writes, with its topic's
//! declaration, to a [`Mirror`] (the Foxglove server of `--live`, in `scensory-live`), so a
//! viewer sees the very topics, schemas and CDR bytes the file gets, as they are written.
//!
//! The contract of a [`Sink`]: [`Sink::message`] returns at once and cannot fail. It may drop
//! what it cannot take (and should count it), but it never makes the recording wait or lose
//! what it writes: the file is written first, the mirror only gets a copy.

use scensory_labeling::Timestamp;
use std::collections::BTreeMap;
use std::sync::Arc;

/// A topic as a recording declares it: all a viewer needs to decode its messages. The
/// message encoding is always `cdr` and the schema encoding `ros2msg` (section 6).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// The topic (e.g. `/scensory/array1/sample`).
    pub name: String,
    /// The schema's name (e.g. `scensory_msgs/msg/ArraySample`).
    pub schema_name: String,
    /// The schema's `ros2msg` text.
    pub schema: String,
    /// The channel's metadata (the QoS profile it is offered with).
    pub metadata: BTreeMap<String, String>,
}

impl Topic {
    /// The message encoding of every recorded topic.
    pub const MESSAGE_ENCODING: &'static str = "cdr";
    /// The schema encoding of every recorded topic.
    pub const SCHEMA_ENCODING: &'static str = "ros2msg";
}

/// Where a recording's messages are mirrored.
pub trait Sink: Send + Sync {
    /// One message as written to the file: its topic, log time and encoded bytes. Returns at
    /// once; never blocks the recording.
    fn message(&self, topic: &Arc<Topic>, log_time: Timestamp, data: &[u8]);
}

/// A recording's mirror: none (the default), or a [`Sink`] shared by every recording of a
/// session.
#[derive(Clone, Default)]
pub struct Mirror(Option<Arc<dyn Sink>>);

impl std::fmt::Debug for Mirror {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() {
            "Mirror(sink)"
        } else {
            "Mirror(none)"
        })
    }
}

impl Mirror {
    /// No mirror: recordings are written only to their files.
    pub fn none() -> Self {
        Self(None)
    }

    /// Mirrors to `sink`.
    pub fn to(sink: Arc<dyn Sink>) -> Self {
        Self(Some(sink))
    }

    /// Whether messages go anywhere (callers skip building what nobody reads).
    pub fn is_on(&self) -> bool {
        self.0.is_some()
    }

    pub(crate) fn message(&self, topic: &Arc<Topic>, log_time: Timestamp, data: &[u8]) {
        if let Some(sink) = &self.0 {
            sink.message(topic, log_time, data);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// Keeps what it is given.
    #[derive(Default)]
    struct Keep(Mutex<Vec<(String, u64, usize)>>);

    impl Sink for Keep {
        fn message(&self, topic: &Arc<Topic>, log_time: Timestamp, data: &[u8]) {
            if let Ok(mut v) = self.0.lock() {
                v.push((topic.name.clone(), log_time.as_ns(), data.len()));
            }
        }
    }

    #[test]
    fn a_mirror_passes_messages_to_its_sink_and_none_drops_them() {
        let keep = Arc::new(Keep::default());
        let topic = Arc::new(Topic {
            name: "/t".into(),
            schema_name: "std_msgs/msg/Empty".into(),
            schema: String::new(),
            metadata: BTreeMap::new(),
        });
        let t = Timestamp::from_ns(7);
        Mirror::to(keep.clone()).message(&topic, t, &[1, 2, 3]);
        Mirror::none().message(&topic, t, &[1]);
        assert!(!Mirror::none().is_on());
        let got = keep.0.lock().map(|v| v.clone()).unwrap_or_default();
        assert_eq!(got, vec![("/t".to_string(), 7, 3)]);
    }
}
