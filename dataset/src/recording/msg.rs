//! The ROS 2 message types of a recording as serde structs (CDR field order = declaration
//! order), and their CDR encoding with the 4-byte encapsulation header. Event kinds and phases
//! travel as text on the wire ([`TrialEvent`]); [`TrialEvent::new`] and its accessors keep that
//! text to the typed vocabulary of [`super::info`].

use super::info::{EventKind, Phase};
use crate::{DatasetError, Result};
use scensory_labeling::Timestamp;
use serde::{Deserialize, Serialize};
use std::path::Path;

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

/// `scensory_msgs/msg/Prediction`: what the trained models made of one array's newest
/// window (a perception log's, not a trial recording's).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Prediction {
    /// Grid time of the window's newest sample.
    pub stamp: Time,
    /// Array id.
    pub array_id: u8,
    /// The predicted species; empty without a species model.
    pub species: String,
    /// Its probability; NaN where the model gives none (a forest) or there is no model.
    pub species_probability: f32,
    /// The direction bin in the array's frame (0..=3, DESIGN section 3); 255 without a
    /// direction model.
    pub direction_bin: u8,
    /// Its probability; NaN where none.
    pub direction_probability: f32,
    /// Distance to the source (m) by the predicted species' regressor; NaN where none.
    pub distance_m: f32,
}

impl ArraySample {
    /// The message of the nine channels `values` (DESIGN section 3's order) received at `stamp`.
    pub fn new(stamp: Timestamp, array_id: u8, seq: u32, values: &[f64; 9]) -> Self {
        Self {
            stamp: ros_time(stamp),
            array_id,
            seq,
            gas: std::array::from_fn(|i| values[i] as f32),
            humidity: values[7] as f32,
            temperature: values[8] as f32,
        }
    }

    /// The nine channels in DESIGN section 3's order.
    pub fn values(&self) -> [f64; 9] {
        let mut v = [0.0; 9];
        for (slot, g) in v.iter_mut().zip(self.gas) {
            *slot = f64::from(g);
        }
        v[7] = f64::from(self.humidity);
        v[8] = f64::from(self.temperature);
        v
    }
}

/// `nav_msgs/msg/OccupancyGrid` (its `MapMetaData` and origin `Pose` flattened: CDR has no
/// struct boundaries, so the bytes are the nested message's).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Header (the grid's frame).
    pub header: Header,
    /// `info.map_load_time`.
    pub map_load_time: Time,
    /// `info.resolution` (m per cell).
    pub resolution: f32,
    /// `info.width` (cells).
    pub width: u32,
    /// `info.height` (cells).
    pub height: u32,
    /// `info.origin.position`: the lower-left cell's corner (m).
    pub position: Xyz,
    /// `info.origin.orientation`.
    pub orientation: Quaternion,
    /// Row after row from the lower left: 0 to 100, -1 unknown.
    pub data: Vec<i8>,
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

/// `geometry_msgs/msg/Quaternion` (default: the identity).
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

impl Default for Quaternion {
    fn default() -> Self {
        Self::yaw(0.0)
    }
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
    /// An [`EventKind`] as text (`phase_start`, `waypoint_arrive`, ...); other labs' files may
    /// hold other words, which readers skip.
    pub kind: String,
    /// A [`Phase`] as text (`purge`, ..., `unload`).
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

/// `std_msgs/msg/String` (the live view's `/robot_description`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// ROS time from a timestamp.
pub fn ros_time(t: Timestamp) -> Time {
    let ns = t.as_ns();
    Time {
        sec: i32::try_from(ns / Timestamp::SECOND_NS).unwrap_or(i32::MAX),
        nanosec: (ns % Timestamp::SECOND_NS) as u32,
    }
}

impl TrialEvent {
    /// The event `kind` of trial `trial_id` in `phase` at `stamp`; `waypoint` is the index in
    /// the trial's plan (written `-1` when there is none) and `detail` a JSON object.
    pub fn new(
        stamp: Timestamp,
        trial_id: &str,
        kind: EventKind,
        phase: Phase,
        waypoint: Option<usize>,
        detail: &serde_json::Value,
    ) -> Self {
        Self {
            stamp: ros_time(stamp),
            trial_id: trial_id.to_string(),
            kind: kind.as_str().to_string(),
            phase: phase.as_str().to_string(),
            waypoint: waypoint.map_or(-1, |w| i32::try_from(w).unwrap_or(i32::MAX)),
            detail: detail.to_string(),
        }
    }

    /// The kind, if it is one of ours.
    pub fn event_kind(&self) -> Option<EventKind> {
        self.kind.parse().ok()
    }

    /// The phase, if it is one of ours.
    pub fn trial_phase(&self) -> Option<Phase> {
        self.phase.parse().ok()
    }
}

/// CDR bytes of `value` (little-endian, with the encapsulation header); errors name the file,
/// the topic and the message's index.
pub(crate) fn encode<T: Serialize>(
    value: &T,
    file: &Path,
    topic: &str,
    index: u64,
) -> Result<Vec<u8>> {
    cdr::serialize::<_, _, cdr::CdrLe>(value, cdr::Infinite).map_err(|error| {
        DatasetError::Message {
            file: file.to_path_buf(),
            topic: topic.to_string(),
            index: index as usize,
            at: None,
            error,
        }
    })
}

/// Decodes one CDR message; errors name the file, topic, message index and record offset.
pub(crate) fn decode<'de, T: Deserialize<'de>>(
    data: &'de [u8],
    file: &Path,
    topic: &str,
    index: usize,
    at: usize,
) -> Result<T> {
    cdr::deserialize::<T>(data).map_err(|error| DatasetError::Message {
        file: file.to_path_buf(),
        topic: topic.to_string(),
        index,
        at: Some(at),
        error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_sample_cdr_bytes_are_hand_checked() -> Result<()> {
        let m = ArraySample {
            stamp: Time { sec: 2, nanosec: 3 },
            array_id: 5,
            seq: 7,
            gas: [1.0; 7],
            humidity: 2.0,
            temperature: 0.5,
        };
        let b = encode(&m, Path::new("t"), "t", 0)?;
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
        let m = JointState {
            header: Header {
                stamp: Time { sec: 1, nanosec: 0 },
                frame_id: "ab".into(),
            },
            name: vec!["w".into()],
            position: vec![1.5],
            velocity: vec![],
            effort: vec![],
        };
        let b = encode(&m, Path::new("t"), "t", 0)?;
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
}
