//! `Recording::salvage` against the files a crash leaves: a `.part` whose recorder was killed
//! after a phase event, and finished files truncated at many offsets. Salvage must return every
//! message of every chunk closed before the damage, in order, and never fail or panic on a cut.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_dataset::recording::{
    ArrayInfo, AttachmentFile, Mirror, PoseInfo, Recorder, Recording, RigInfo, TrialInfo, msg,
    ros_time,
};
use scensory_labeling::Timestamp;
use std::path::{Path, PathBuf};

const ARRAYS: u8 = 6;
/// 60 s at 10 Hz.
const TICKS: u64 = 600;
/// A phase starts every 10 s (100 ticks), which closes the chunk.
const PHASE_EVERY: u64 = 100;
const PHASES: [&str; 6] = ["purge", "baseline", "load", "present", "unload", "purge"];

fn rig() -> RigInfo {
    RigInfo {
        testbed_m: [1.2, 0.8, 0.6],
        arm_base: PoseInfo {
            position_m: [0.1, 0.4, 0.0],
            yaw_rad: 0.0,
        },
        tool_offset_m: [0.0, 0.0, 0.05],
        arrays: (0..ARRAYS)
            .map(|id| ArrayInfo {
                id,
                position_m: [0.2 * f64::from(id), 0.8, 0.3],
                yaw_rad: -std::f64::consts::FRAC_PI_2,
            })
            .collect(),
    }
}

fn attachments() -> Vec<AttachmentFile> {
    vec![
        AttachmentFile {
            name: "campaign.toml".into(),
            media_type: "application/toml".into(),
            data: b"[campaign]\nname = \"salvage\"\n".to_vec(),
        },
        AttachmentFile {
            name: "rig.toml".into(),
            media_type: "application/toml".into(),
            data: b"[testbed]\nsize_m = [1.2, 0.8, 0.6]\n".to_vec(),
        },
    ]
}

fn trial() -> TrialInfo {
    TrialInfo {
        campaign: Some("salvage".into()),
        simulated: Some(true),
        ..TrialInfo::new("d0-t007", "p513", "", 0)
    }
}

/// What the test wrote, to compare salvaged recordings against.
#[derive(Debug, Clone, Default, PartialEq)]
struct Written {
    /// (log time, array id, seq) per array sample.
    samples: Vec<(Timestamp, u8, u32)>,
    events: usize,
    joints: usize,
    poses: usize,
    fan: usize,
}

impl Written {
    fn of(rec: &Recording) -> Self {
        Self {
            samples: rec
                .samples
                .iter()
                .map(|(t, s)| (*t, s.array_id, s.seq))
                .collect(),
            events: rec.events.len(),
            joints: rec.joints.len(),
            poses: rec.poses.len(),
            fan: rec.fan.len(),
        }
    }
}

fn start() -> Timestamp {
    Timestamp::from_ns(1_765_000_000_000_000_000)
}

fn event(kind: &str, phase: &str, t: Timestamp) -> msg::TrialEvent {
    msg::TrialEvent {
        stamp: ros_time(t),
        trial_id: "d0-t007".into(),
        kind: kind.into(),
        phase: phase.into(),
        waypoint: -1,
        detail: "{}".into(),
    }
}

/// A cheap deterministic stream of poorly compressible numbers.
fn noise(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// Records `ticks` ticks of 6 arrays, joints and poses, with a phase start every 10 s. Returns
/// the recorder (not finished), everything written, and what had been written when the last
/// phase event closed its chunk.
fn record(path: &Path, ticks: u64) -> (Recorder, Written, Written) {
    let mut rec = Recorder::create(
        path,
        start(),
        &trial(),
        &rig(),
        &attachments(),
        &Mirror::none(),
    )
    .unwrap();
    let mut written = Written::default();
    let mut at_last_phase = Written::default();
    for k in 0..ticks {
        let t = start().plus_ns(k * 100_000_000);
        if k.is_multiple_of(PHASE_EVERY) {
            let phase = (k / PHASE_EVERY) as usize;
            rec.fan(t, phase.is_multiple_of(2)).unwrap();
            written.fan += 1;
            rec.event(t, &event("phase_start", PHASES[phase % PHASES.len()], t))
                .unwrap();
            written.events += 1;
            at_last_phase = written.clone();
        }
        for id in 0..ARRAYS {
            let v = (k as f64) * 0.01 + f64::from(id);
            rec.array_sample(t, id, k as u32, &[v, v, v, v, v, v, v, 45.0, 22.5])
                .unwrap();
            written.samples.push((t, id, k as u32));
        }
        let q = (k as f64) * 0.001;
        rec.joint_state(t, &["waist", "shoulder"], &[q, -q], &[0.0, 0.0])
            .unwrap();
        written.joints += 1;
        if k.is_multiple_of(10) {
            rec.source_pose(t, [0.5, 0.4, 0.2 + q]).unwrap();
            written.poses += 1;
        }
    }
    (rec, written, at_last_phase)
}

/// A finished recording of the full 60 s, and what was written into it.
fn finished(dir: &Path) -> (PathBuf, Written) {
    let (mut rec, mut written, _) = record(&dir.join("trial.mcap"), TICKS);
    let t = start().plus_ns(TICKS * 100_000_000);
    rec.event(t, &event("stop", "unload", t)).unwrap();
    written.events += 1;
    (rec.finish().unwrap(), written)
}

/// `part`'s messages are a prefix of `full`'s, topic by topic, and so are its attachments.
fn assert_prefix(part: &Recording, full: &Recording, what: &str) {
    fn prefix<T: PartialEq + std::fmt::Debug>(a: &[T], b: &[T], what: &str, field: &str) {
        assert!(
            a.len() <= b.len(),
            "{what}: {field} longer than the full file"
        );
        assert_eq!(a, &b[..a.len()], "{what}: {field} not a prefix");
    }
    prefix(&part.samples, &full.samples, what, "samples");
    prefix(&part.events, &full.events, what, "events");
    prefix(&part.poses, &full.poses, what, "poses");
    prefix(&part.joints, &full.joints, what, "joints");
    prefix(&part.fan, &full.fan, what, "fan");
    prefix(&part.attachments, &full.attachments, what, "attachments");
    for (topic, n) in &part.counts {
        assert!(n <= &full.counts[topic], "{what}: {topic}");
    }
}

fn total(rec: &Recording) -> usize {
    rec.counts.values().sum()
}

#[test]
fn a_killed_recorder_loses_only_the_open_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    // The last phase starts at 50 s; record on for 9 s more (under the 10 s flush interval) with
    // big, incompressible joint states, so part of the open chunk reaches the file.
    let (mut rec, mut written, at_last_phase) = record(&path, 500 + 1);
    let mut state = 7;
    for k in 501..590 {
        let t = start().plus_ns(k * 100_000_000);
        let q: Vec<f64> = (0..2000).map(|_| noise(&mut state)).collect();
        rec.joint_state(t, &["waist"], &q, &[]).unwrap();
        written.joints += 1;
    }
    assert!(written.joints > at_last_phase.joints + 80);
    // A kill: no finish, no drop, so nothing still buffered in the process reaches the file.
    std::mem::forget(rec);

    let part = dir.path().join("trial.mcap.part");
    assert!(!path.exists());
    let s = Recording::salvage(&part).unwrap();
    assert!(!s.complete);
    let damage = s.damage.clone().unwrap();
    assert!(damage.starts_with("truncated at byte "), "{damage}");
    assert!(damage.contains("a chunk that was never closed"), "{damage}");
    // Exactly what was written up to the last phase event, which closed its chunk.
    assert_eq!(Written::of(&s.recording), at_last_phase);
    assert_eq!(s.recording.events.len(), 6);
    assert_eq!(s.recording.events[5].1.phase, "purge");
    assert_eq!(s.recording.samples.len(), 6 * 500);
    assert_eq!(s.recording.trial, Some(trial()));
    assert_eq!(s.recording.rig, Some(rig()));
    assert_eq!(s.recording.attachments, ["campaign.toml", "rig.toml"]);
    // /tf_static is counted too, written once at create.
    assert_eq!(s.recording.counts["/tf_static"], 1);

    // The strict reader refuses the same file, naming it and the place.
    let err = Recording::read(&part).unwrap_err().to_string();
    assert!(err.contains("trial.mcap.part"), "{err}");
    assert!(err.contains(&damage), "{err}");
}

#[test]
fn a_recorder_killed_right_after_a_phase_event_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    // Ticks 0..300, then the phase event at 30 s: the last thing written, and its flush the last
    // thing done, so nothing is open and nothing may be lost.
    let (mut rec, mut written, _) = record(&path, 300);
    let t = start().plus_ns(300 * 100_000_000);
    rec.event(t, &event("phase_start", "present", t)).unwrap();
    written.events += 1;
    std::mem::forget(rec);

    let part = dir.path().join("trial.mcap.part");
    let len = std::fs::metadata(&part).unwrap().len();
    let s = Recording::salvage(&part).unwrap();
    assert!(!s.complete);
    assert_eq!(Written::of(&s.recording), written);
    assert_eq!(s.recording.events.len(), 4);
    // The file ends at a record boundary: the chunk and the message indexes after it were all
    // handed to the OS by the flush, none left in the process's buffers.
    assert_eq!(
        s.damage.as_deref(),
        Some(
            format!(
                "truncated at byte {len}: the file ends before its data end record \
                 (an unfinished recording?)"
            )
            .as_str()
        )
    );
}

#[test]
fn salvage_of_truncated_copies_is_a_growing_prefix() {
    let dir = tempfile::tempdir().unwrap();
    let (path, written) = finished(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    let full = Recording::read(&path).unwrap();
    assert_eq!(Written::of(&full), written);
    let len = bytes.len();

    // Every offset in and around the header, 40 spread over the file, and the last bytes.
    let mut cuts: Vec<usize> = (0..=96).collect();
    cuts.extend((1..40).map(|i| len * i / 40));
    cuts.extend([len - 40, len - 20, len - 9, len - 8, len - 1]);
    cuts.sort_unstable();
    cuts.dedup();

    let cut_path = dir.path().join("cut.mcap.part");
    let mut last = 0;
    let mut had_rig = false;
    for &cut in &cuts {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let what = format!("cut at {cut} of {len}");
        if cut < 8 {
            // Not even the magic: that is not a recording at all.
            let err = Recording::salvage(&cut_path).unwrap_err().to_string();
            assert!(err.contains("cut.mcap.part"), "{what}: {err}");
            continue;
        }
        let s =
            Recording::salvage(&cut_path).unwrap_or_else(|e| panic!("{what}: salvage failed: {e}"));
        assert!(!s.complete, "{what}");
        let damage = s.damage.as_deref().unwrap_or_default();
        assert!(damage.starts_with("truncated at byte "), "{what}: {damage}");
        assert_prefix(&s.recording, &full, &what);
        let n = total(&s.recording);
        assert!(
            n >= last,
            "{what}: {n} messages after {last} at an earlier cut"
        );
        last = n;
        // Metadata, once found, stays found.
        assert!(!had_rig || s.recording.rig.is_some(), "{what}");
        had_rig = s.recording.rig.is_some();
        if s.recording.rig.is_some() {
            assert_eq!(s.recording.rig, full.rig, "{what}");
            assert_eq!(s.recording.trial, full.trial, "{what}");
        }
    }
    // A cut in the summary keeps every message.
    assert_eq!(last, total(&full));
    // And the cuts saw the recording grow through its chunks, not all at once.
    let mut seen: Vec<usize> = Vec::new();
    for &cut in cuts.iter().filter(|&&c| c >= 8) {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let n = total(&Recording::salvage(&cut_path).unwrap().recording);
        if seen.last() != Some(&n) {
            seen.push(n);
        }
    }
    assert!(seen.len() >= 6, "{seen:?}");
}

#[test]
fn a_finished_file_salvages_whole_and_equals_read() {
    let dir = tempfile::tempdir().unwrap();
    let (path, written) = finished(dir.path());
    let s = Recording::salvage(&path).unwrap();
    assert!(s.complete);
    assert_eq!(s.damage, None);
    assert_eq!(s.recording, Recording::read(&path).unwrap());
    assert_eq!(Written::of(&s.recording), written);
    assert_eq!(s.recording.samples.len(), 6 * 600);
    assert_eq!(s.recording.attachments, ["campaign.toml", "rig.toml"]);
    assert_eq!(s.recording.rig, Some(rig()));
}

#[test]
fn a_file_that_is_not_mcap_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    for (name, contents) in [
        ("notes.mcap", &b"these are notes, not a recording\n"[..]),
        ("empty.mcap", &b""[..]),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, contents).unwrap();
        let err = Recording::salvage(&path).unwrap_err().to_string();
        assert!(err.contains(name), "{err}");
        assert!(err.contains("not an MCAP file"), "{err}");
        let err = Recording::read(&path).unwrap_err().to_string();
        assert!(err.contains(name), "{err}");
    }
    let missing = dir.path().join("missing.mcap");
    let err = Recording::salvage(&missing).unwrap_err().to_string();
    assert!(err.contains("missing.mcap"), "{err}");
}

/// Offsets of the top-level records of type `opcode` in an MCAP file.
fn records(bytes: &[u8], opcode: u8) -> Vec<usize> {
    let mut at = 8;
    let mut found = Vec::new();
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == opcode {
            found.push(at);
        }
        at += 9 + len;
    }
    found
}

#[test]
fn corrupt_bytes_are_reported_not_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = finished(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    let full = Recording::read(&path).unwrap();
    let chunks = records(&bytes, 0x06);
    assert!(chunks.len() >= 7, "{chunks:?}");
    let bad = dir.path().join("bad.mcap");
    let salvage = |b: &[u8]| {
        std::fs::write(&bad, b).unwrap();
        Recording::salvage(&bad)
    };

    // A chunk header claiming a terabyte uncompressed: damage, not an allocation.
    let mut b = bytes.clone();
    b[chunks[3] + 9 + 16 + 5] = 0x01;
    let s = salvage(&b).unwrap();
    let damage = s.damage.unwrap();
    assert!(
        damage.starts_with(&format!("damaged at byte {}: chunk: ", chunks[3])),
        "{damage}"
    );
    assert_prefix(&s.recording, &full, "huge chunk");

    // A chunk whose opcode is hit reads as an unknown record, which the format says to skip; the
    // summary's counts give it away, so the file is not taken as complete.
    let mut b = bytes.clone();
    b[chunks[3]] ^= 0x81;
    let s = salvage(&b).unwrap();
    assert!(!s.complete);
    assert!(s.damage.unwrap().contains("the summary counts"));
    assert!(total(&s.recording) < total(&full));

    // A flipped byte anywhere: salvage answers (damage, or an error naming the file for an
    // intact record that does not decode), and never panics.
    for i in (0..bytes.len()).step_by(bytes.len() / 300) {
        let mut b = bytes.clone();
        b[i] ^= 0x5a;
        if let Err(e) = salvage(&b) {
            assert!(e.to_string().contains("bad.mcap"), "flip at {i}: {e}");
        }
    }
}
