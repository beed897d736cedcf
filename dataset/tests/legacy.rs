//! Legacy bags through a topic map: small ROS 2 bags written here with the `mcap` crate (one
//! `std_msgs/msg/Float32` topic per channel, as the paper's lab code recorded them), read with
//! `legacy::read`, and checked as the dataset build would use them.

use scensory_dataset::legacy::{self, TopicMap};
use scensory_dataset::recording::{ArrayInfo, Phase, PoseInfo, RigInfo, TrialInfo, msg, ros_time};
use scensory_dataset::{DatasetError, Result};
use scensory_labeling::Timestamp;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The paper's nine topics, in channel order.
const TOPICS: [&str; 9] = [
    "/A0_sensor_data",
    "/A1_sensor_data",
    "/A2_sensor_data",
    "/A3_sensor_data",
    "/A4_sensor_data",
    "/A5_sensor_data",
    "/A6_sensor_data",
    "/Hum_sensor_data",
    "/Temp_sensor_data",
];

/// Each topic's phase offset (ms) within the 100 ms period: the clock (`/A0`) publishes at
/// 50 ms, so the channels at 60-90 ms lag it by one tick and have no value at its first tick.
const OFFSET_MS: [u64; 9] = [50, 10, 20, 30, 40, 60, 70, 80, 90];

/// Messages per topic: 60 s at 10 Hz.
const TICKS: u64 = 600;

/// The bags start here.
const T0_NS: u64 = 1_700_000_000 * 1_000_000_000;

/// The value of channel `k` at its tick `i`: a known constant per channel plus the tick, so
/// every held value says which message it came from (exact in f32).
fn value(k: usize, i: u64) -> f32 {
    ((k as u64 + 1) * 1000 + i) as f32
}

fn log_time(k: usize, i: u64) -> u64 {
    T0_NS + i * 100_000_000 + OFFSET_MS.get(k).copied().unwrap_or(0) * 1_000_000
}

fn float32(v: f32) -> Vec<u8> {
    let mut b = vec![0x00, 0x01, 0x00, 0x00]; // CDR little-endian encapsulation
    b.extend(v.to_le_bytes());
    b
}

/// How a test bag differs from the paper's layout.
#[derive(Default)]
struct Bag {
    /// Topics to leave out.
    without: Vec<&'static str>,
    /// A topic written with another schema.
    schema: Option<(&'static str, &'static str)>,
    /// A topic whose message at this tick is two bytes long.
    garbled: Option<(&'static str, u64)>,
    /// Write a PoseStamped topic `/source_pose` at 2 Hz.
    pose: bool,
}

fn mcap_err(path: &Path) -> impl Fn(mcap::McapError) -> DatasetError + '_ {
    move |error| DatasetError::Mcap {
        file: path.to_path_buf(),
        error,
    }
}

/// Writes a legacy bag as `ros2 bag record` would: ROS 2 profile, schemas as ros2msg text,
/// messages in CDR, in log-time order, and the `rosbag2` metadata record.
fn write_bag(path: &Path, bag: &Bag) -> Result<()> {
    let err = mcap_err(path);
    let file = File::create(path).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(file))
        .map_err(&err)?;
    let float = w
        .add_schema("std_msgs/msg/Float32", "ros2msg", b"float32 data")
        .map_err(&err)?;
    let none = BTreeMap::new();
    let mut messages: Vec<(u64, u16, Vec<u8>)> = Vec::new();
    for (k, topic) in TOPICS.iter().enumerate() {
        if bag.without.contains(topic) {
            continue;
        }
        let schema = match bag.schema {
            Some((t, name)) if t == *topic => {
                w.add_schema(name, "ros2msg", b"int32 data").map_err(&err)?
            }
            _ => float,
        };
        let channel = w.add_channel(schema, topic, "cdr", &none).map_err(&err)?;
        for i in 0..TICKS {
            let data = match bag.garbled {
                Some((t, at)) if t == *topic && at == i => vec![0x00, 0x01],
                _ => float32(value(k, i)),
            };
            messages.push((log_time(k, i), channel, data));
        }
    }
    if bag.pose {
        let schema = w
            .add_schema(
                "geometry_msgs/msg/PoseStamped",
                "ros2msg",
                scensory_dataset::recording::schema::pose_stamped().as_bytes(),
            )
            .map_err(&err)?;
        let channel = w
            .add_channel(schema, "/source_pose", "cdr", &none)
            .map_err(&err)?;
        for i in 0..120u64 {
            let t = T0_NS + i * 500_000_000;
            let p = msg::PoseStamped {
                header: msg::Header {
                    stamp: ros_time(Timestamp::from_ns(t)),
                    frame_id: "bed".into(),
                },
                position: msg::Xyz {
                    x: 0.5 + i as f64 * 0.001,
                    y: 0.5,
                    z: 0.15,
                },
                orientation: msg::Quaternion::yaw(0.0),
            };
            let data = cdr::serialize::<_, _, cdr::CdrLe>(&p, cdr::Infinite).map_err(|e| {
                DatasetError::Format {
                    file: path.to_path_buf(),
                    message: e.to_string(),
                }
            })?;
            messages.push((t, channel, data));
        }
    }
    messages.sort_by_key(|m| m.0);
    let mut sequence = BTreeMap::new();
    for (t, channel, data) in &messages {
        let seq = sequence.entry(*channel).or_insert(0u32);
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: *channel,
            sequence: *seq,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&header, data).map_err(&err)?;
    }
    w.write_metadata(&mcap::records::Metadata {
        name: "rosbag2".into(),
        metadata: BTreeMap::from([(
            "serialized_metadata".to_string(),
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n".to_string(),
        )]),
    })
    .map_err(&err)?;
    w.finish().map_err(&err)?;
    Ok(())
}

fn rig() -> RigInfo {
    RigInfo {
        testbed_m: [1.5, 1.0, 0.6],
        arm_base: PoseInfo {
            position_m: [0.75, 0.5, 0.0],
            yaw_rad: 0.0,
        },
        tool_offset_m: [0.06, 0.0, 0.0],
        arrays: vec![ArrayInfo {
            id: 0,
            position_m: [0.2, 0.5, 0.15],
            yaw_rad: 0.0,
        }],
    }
}

/// The paper's example map with `bag`'s entry (and optionally a pose topic), written to `dir`.
fn write_map(dir: &Path, bag: &str, pose: bool) -> Result<PathBuf> {
    let example = include_str!("../../examples/topic-map-paper.toml");
    let Some((topics, _)) = example.split_once("# One [[files]] entry per bag") else {
        panic!("the example map has changed its layout");
    };
    let (pose_topic, source) = if pose {
        ("pose_topic = \"/source_pose\"\n", "")
    } else {
        ("", "source_m = [0.55, 0.50, 0.15]\n")
    };
    let text = format!(
        "{pose_topic}{topics}[[files]]\nfile = \"{bag}\"\ntrial_id = \"legacy-black-03\"\n\
         species = \"black\"\nsample = \"black-a\"\nday = 1\n{source}"
    );
    let path = dir.join("topic-map.toml");
    std::fs::write(&path, text).map_err(|error| DatasetError::Io {
        file: path.clone(),
        error,
    })?;
    Ok(path)
}

fn tempdir() -> Result<tempfile::TempDir> {
    tempfile::tempdir().map_err(|error| DatasetError::Io {
        file: std::env::temp_dir(),
        error,
    })
}

fn error_of(r: Result<scensory_dataset::recording::Recording>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_paper_bag_reads_as_a_recording_the_build_uses() -> Result<()> {
    let dir = tempdir()?;
    let bag = dir.path().join("black_trial03.mcap");
    write_bag(&bag, &Bag::default())?;
    let map = TopicMap::load(&write_map(dir.path(), "black_trial03.mcap", false)?)?;
    let rec = legacy::read(&bag, &map, &rig())?;

    assert_eq!(
        rec.trial,
        Some(TrialInfo::new("legacy-black-03", "black", "black-a", 1))
    );
    assert_eq!(rec.rig, Some(rig()));
    for topic in TOPICS {
        assert_eq!(rec.counts.get(topic), Some(&(TICKS as usize)), "{topic}");
    }

    // The clock's first tick comes before the channels at 60-90 ms have a value: skipped.
    assert_eq!(rec.samples.len(), TICKS as usize - 1);
    for (j, (t, s)) in rec.samples.iter().enumerate() {
        let i = j as u64 + 1;
        assert_eq!(t.as_ns(), log_time(0, i));
        assert_eq!(s.stamp, ros_time(*t));
        assert_eq!((s.array_id, s.seq), (0, j as u32));
        let mut got = s.gas.to_vec();
        got.extend([s.humidity, s.temperature]);
        // Sample-and-hold: channels that publish before the clock within a period hold this
        // tick's value, those after it the previous tick's.
        let want: Vec<f32> = (0..9)
            .map(|k| {
                value(
                    k,
                    if OFFSET_MS[k] <= OFFSET_MS[0] {
                        i
                    } else {
                        i - 1
                    },
                )
            })
            .collect();
        assert_eq!(got, want, "sample {j}");
    }

    let (Some(&(first, _)), Some(&(last, _))) = (rec.samples.first(), rec.samples.last()) else {
        panic!("no samples");
    };
    assert_eq!(rec.poses, [(first, [0.55, 0.50, 0.15])]);
    let present = first.plus_ns(500_000_000);
    let events: Vec<(Timestamp, &str, &str)> = rec
        .events
        .iter()
        .map(|(t, e)| (*t, e.kind.as_str(), e.phase.as_str()))
        .collect();
    assert_eq!(
        events,
        [
            (first, "phase_start", "baseline"),
            (present, "phase_end", "baseline"),
            (present, "phase_start", "present"),
            (last, "phase_end", "present"),
        ]
    );
    for (t, e) in &rec.events {
        assert_eq!(e.stamp, ros_time(*t));
        assert_eq!((e.trial_id.as_str(), e.waypoint), ("legacy-black-03", -1));
        assert!(serde_json::from_str::<serde_json::Value>(&e.detail).is_ok());
    }

    // The build's preprocessing takes it as it is.
    let signal = scensory_dataset::pipeline::trial_signal(&rec, &bag, &Default::default())?;
    assert_eq!(signal.present, present);
    assert!(signal.unusable.is_empty(), "{:?}", signal.unusable);
    let Some(a0) = signal.arrays.iter().find(|a| a.array_id == 0) else {
        panic!("array 0 is not usable");
    };
    assert_eq!(a0.segments.len(), 1);
    // Grid cells are floored to 100 ms: the first (50 ms before the first sample) precedes
    // the baseline, the next five are baseline (the build's baseline samples), the rest of the
    // bag is present.
    let phases: Vec<Option<Phase>> = a0.segments.iter().flat_map(|s| s.phase.clone()).collect();
    assert_eq!(phases.len(), TICKS as usize - 1);
    assert_eq!(phases.first(), Some(&None));
    assert_eq!(phases.get(1..6), Some(&[Some(Phase::Baseline); 5][..]));
    assert!(phases.iter().skip(6).all(|p| *p == Some(Phase::Present)));
    Ok(())
}

#[test]
fn a_pose_topic_gives_the_poses() -> Result<()> {
    let dir = tempdir()?;
    let bag = dir.path().join("posed.mcap");
    write_bag(
        &bag,
        &Bag {
            pose: true,
            ..Bag::default()
        },
    )?;
    let map = TopicMap::load(&write_map(dir.path(), "posed.mcap", true)?)?;
    let rec = legacy::read(&bag, &map, &rig())?;
    assert_eq!(rec.poses.len(), 120);
    assert_eq!(rec.counts.get("/source_pose"), Some(&120));
    let Some(&(t, p)) = rec.poses.get(2) else {
        panic!("no third pose");
    };
    assert_eq!(t, Timestamp::from_ns(T0_NS + 1_000_000_000));
    assert!(
        (p[0] - 0.502).abs() < 1e-12 && p[1] == 0.5 && p[2] == 0.15,
        "{p:?}"
    );
    Ok(())
}

#[test]
fn a_missing_topic_is_named_by_its_map_entry() -> Result<()> {
    let dir = tempdir()?;
    let bag = dir.path().join("black_trial03.mcap");
    write_bag(
        &bag,
        &Bag {
            without: vec!["/A2_sensor_data"],
            ..Bag::default()
        },
    )?;
    let map = TopicMap::load(&write_map(dir.path(), "black_trial03.mcap", false)?)?;
    let e = error_of(legacy::read(&bag, &map, &rig()));
    assert!(e.contains("black_trial03.mcap"), "{e}");
    assert!(
        e.contains("topic map entry topics[2] \"/A2_sensor_data\": not in this file"),
        "{e}"
    );
    Ok(())
}

#[test]
fn a_bag_without_a_files_entry_is_refused() -> Result<()> {
    let dir = tempdir()?;
    let bag = dir.path().join("other.mcap");
    write_bag(&bag, &Bag::default())?;
    let map_file = write_map(dir.path(), "black_trial03.mcap", false)?;
    let map = TopicMap::load(&map_file)?;
    let e = error_of(legacy::read(&bag, &map, &rig()));
    let want = format!(
        "no [[files]] entry for other.mcap in {}",
        map_file.display()
    );
    assert!(e.contains(&want), "{e}");
    Ok(())
}

#[test]
fn a_file_that_is_not_mcap_is_refused() -> Result<()> {
    let dir = tempdir()?;
    let bag = dir.path().join("black_trial03.mcap");
    std::fs::write(&bag, b"#ROSBAG V2.0\nnot an MCAP file at all").map_err(|error| {
        DatasetError::Io {
            file: bag.clone(),
            error,
        }
    })?;
    let map = TopicMap::load(&write_map(dir.path(), "black_trial03.mcap", false)?)?;
    let r = legacy::read(&bag, &map, &rig());
    let Err(DatasetError::Format { file, message }) = r else {
        panic!("expected a format error, got {r:?}");
    };
    assert_eq!(file, bag);
    assert!(message.contains("not an MCAP file"), "{message}");
    Ok(())
}

#[test]
fn a_topic_with_another_schema_is_named_with_its_schema() -> Result<()> {
    let dir = tempdir()?;
    let bag = dir.path().join("black_trial03.mcap");
    write_bag(
        &bag,
        &Bag {
            schema: Some(("/Hum_sensor_data", "std_msgs/msg/Int32")),
            ..Bag::default()
        },
    )?;
    let map = TopicMap::load(&write_map(dir.path(), "black_trial03.mcap", false)?)?;
    let e = error_of(legacy::read(&bag, &map, &rig()));
    assert!(
        e.contains("\"/Hum_sensor_data\"") && e.contains("\"std_msgs/msg/Int32\""),
        "{e}"
    );
    Ok(())
}

#[test]
fn a_message_that_does_not_decode_names_its_topic_and_index() -> Result<()> {
    let dir = tempdir()?;
    let bag = dir.path().join("black_trial03.mcap");
    write_bag(
        &bag,
        &Bag {
            garbled: Some(("/A3_sensor_data", 7)),
            ..Bag::default()
        },
    )?;
    let map = TopicMap::load(&write_map(dir.path(), "black_trial03.mcap", false)?)?;
    let r = legacy::read(&bag, &map, &rig());
    let Err(DatasetError::Message { topic, index, .. }) = r else {
        panic!("expected a message error, got {r:?}");
    };
    assert_eq!(topic, "/A3_sensor_data");
    // Messages are written in log-time order: 7 whole periods of 9 topics, then the topics
    // that publish before /A3 (at 30 ms) in the eighth: /A1 and /A2.
    assert_eq!(index, 7 * 9 + 2);
    Ok(())
}

#[test]
fn a_map_array_the_rig_lacks_is_refused() -> Result<()> {
    let dir = tempdir()?;
    let bag = dir.path().join("black_trial03.mcap");
    write_bag(&bag, &Bag::default())?;
    let map = TopicMap::load(&write_map(dir.path(), "black_trial03.mcap", false)?)?;
    let mut other = rig();
    other.arrays = vec![ArrayInfo {
        id: 3,
        position_m: [0.2, 0.5, 0.15],
        yaw_rad: 0.0,
    }];
    let e = error_of(legacy::read(&bag, &map, &other));
    assert!(
        e.contains("array 0 is in the topic map but not in the rig"),
        "{e}"
    );
    Ok(())
}

#[test]
fn bags_build_into_a_dataset_and_a_bad_one_is_skipped_with_its_reason() -> Result<()> {
    use scensory_dataset::{BuildConfig, BuildRequest as Request, Parent, Split, Table, build};
    let dir = tempdir()?;
    let (good, bad) = (dir.path().join("good.mcap"), dir.path().join("bad.mcap"));
    write_bag(&good, &Bag::default())?;
    write_bag(
        &bad,
        &Bag {
            without: vec!["/A2_sensor_data"],
            ..Bag::default()
        },
    )?;
    // The dish off the array's axis, 0.34 m away: windows pass every filter.
    let text = std::fs::read_to_string(write_map(dir.path(), "good.mcap", false)?)
        .map_err(|error| DatasetError::Io {
            file: dir.path().into(),
            error,
        })?
        .replace(
            "source_m = [0.55, 0.50, 0.15]",
            "source_m = [0.50, 0.65, 0.15]",
        );
    let text = format!(
        "{text}\n[[files]]\nfile = \"bad.mcap\"\ntrial_id = \"legacy-bad\"\nspecies = \"black\"\nday = 1\nsource_m = [0.5, 0.65, 0.15]\n"
    );
    let map = TopicMap::from_toml(&text, &dir.path().join("map.toml"))?;
    let rig = rig();
    let reader = |p: &Path| legacy::read(p, &map, &rig);
    let mut config = BuildConfig::default();
    config.split.test = scensory_dataset::TestSplit::Trials {
        trials: vec!["none".into()],
    };
    config.split.validation = scensory_dataset::Validation::Trials { fraction: 0.0 };
    let req = Request {
        recordings: &[good, bad],
        name: "legacy",
        config: &config,
        parent: Parent::None,
        splits: None,
        policy: Default::default(),
        strict: false,
        created: "test",
        reader: &reader,
    };
    let (_, m) = build(
        &req,
        &scensory_dataset::store::Store::new(&dir.path().join("store")),
        &|_| {},
    )?;
    assert_eq!(m.sources.len(), 1);
    assert_eq!(m.sources[0].trial_id, "legacy-black-03");
    assert!(
        m.rows_of(Table::WindowsSingle, Split::Train) > 0,
        "{:?}",
        m.sources[0].filters
    );
    assert_eq!(m.rows_of(Table::WindowsMulti, Split::Train), 0);
    assert!(
        m.sources[0]
            .multi_missing
            .as_deref()
            .is_some_and(|w| w.contains("names 1 array"))
    );
    assert_eq!(m.skipped.len(), 1);
    let reason = &m.skipped[0].reason;
    assert!(m.skipped[0].file.ends_with("bad.mcap"), "{:?}", m.skipped);
    assert!(
        reason.contains("topic map entry topics[2] \"/A2_sensor_data\": not in this file"),
        "{reason}"
    );
    Ok(())
}
