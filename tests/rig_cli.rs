//! The real-rig path end to end through the binary, against the shipped emulators on
//! pseudo-terminals: `emulate rig` brings up a servo bus, six arrays, a fan relay and a load
//! station; `rig check` passes on it and names an absent array; `collect` without `--sim` runs a
//! short campaign on it and the recording has all six arrays, an array link that drops and
//! returns included; and a rehearsal's arrays smell the dish where the emulated arm holds it.
//!
//! These run in real time (a few tens of seconds); no timing is asserted beyond generous limits.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_dataset::recording::Recording;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod common;

use common::{emulate, example, rig_file, scensory, text};

#[test]
fn the_emulated_rig_has_the_example_rigs_geometry() {
    let a = scensory_arm::Rig::load(&example("rig.toml")).unwrap();
    let b = scensory_arm::Rig::load(&example("rig-emulated.toml")).unwrap();
    assert_eq!(
        a, b,
        "examples/rig-emulated.toml drifted from examples/rig.toml"
    );
}

#[test]
fn rig_check_passes_on_the_emulators_and_names_an_absent_array() {
    let dir = tempfile::tempdir().unwrap();
    let links = dir.path().join("links");
    let (_emulator, line) = emulate(&["rig", "--links", links.to_str().unwrap(), "--json"]);
    let paths: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(
        paths["array3"].as_str().unwrap(),
        links.join("array3").to_str().unwrap()
    );
    let rig = rig_file(dir.path(), &links);
    let o = scensory(&[
        "rig",
        "check",
        rig.to_str().unwrap(),
        "--read-s",
        "2",
        "--json",
    ]);
    let report: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|_| {
        panic!("{}\n{}", text(&o.stdout), text(&o.stderr));
    });
    assert_eq!(o.status.code(), Some(0), "{report:#}");
    let items = report["items"].as_array().unwrap();
    // 7 servos, the joints, 6 arrays, the fan.
    assert_eq!(items.len(), 15, "{report:#}");
    assert!(items.iter().all(|i| i["pass"] == true), "{report:#}");

    // Without array 3's emulator, exactly that item fails, and the table says so.
    let other = dir.path().join("other");
    let (_emulator, _) = emulate(&["rig", "--links", other.to_str().unwrap(), "--without", "3"]);
    let rig = rig_file(&std::fs::canonicalize(dir.path()).unwrap(), &other);
    let o = scensory(&["rig", "check", rig.to_str().unwrap(), "--read-s", "1"]);
    let table = text(&o.stdout);
    assert_eq!(o.status.code(), Some(5), "{table}\n{}", text(&o.stderr));
    let failed: Vec<&str> = table.lines().filter(|l| l.contains(" FAIL ")).collect();
    assert_eq!(failed.len(), 1, "{table}");
    assert!(failed[0].starts_with("array 3 ("), "{table}");
    assert!(failed[0].contains("array3"), "{table}");
    assert!(table.contains("1 of 15 items FAILED"), "{table}");
}

/// One p513 trial named `name` through `points` (`(p_in_bed_m, dwell_s)`), short purge and a
/// gate loose enough for a few seconds of clean air (the example campaign uses the paper's 30 s
/// window).
fn campaign(dir: &Path, rig: &Path, name: &str, points: &[([f64; 3], f64)]) -> PathBuf {
    let points: String = points
        .iter()
        .map(|([x, y, z], dwell)| {
            format!("    {{ p_in_bed_m = [{x}, {y}, {z}], dwell_s = {dwell} }},\n")
        })
        .collect();
    let text = format!(
        r#"
[campaign]
name = "{name}"
rig = "{}"
seed = 5
start_date = "2026-12-14"

[[species]]
id = "p513"
name = "Penicillium sp. 513"
samples = [{{ id = "p513-a" }}]

[schedule]
days = 1
trials_per_day = 1
start_times = ["09:00"]

[trial]
generator = "list"
dwell_s = [1.0, 30.0]
points = [
{points}]

[purge]
min_s = 1.0
max_s = 60.0
extend_s = 5.0

[baseline]
window_s = 5.0
hold_s = 1.0
timeout_s = 60.0
on_timeout = "extend_purge"
mox = {{ slope_per_min = 2.0, std = 0.05, offset = 0.5 }}
hcho = {{ slope_per_min = 200.0, std = 15.0, offset = 30.0 }}

[operator]
load_s = 1.0
unload_s = 1.0
"#,
        rig.display()
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// One trial, two waypoints, 2 s dwell.
fn short_campaign(dir: &Path, rig: &Path) -> PathBuf {
    let points = [([0.95, 0.5, 0.25], 2.0), ([0.6, 0.55, 0.25], 2.0)];
    campaign(dir, rig, "real-mode", &points)
}

/// `collect CAMPAIGN --out OUT --unattended --json --live` on the real rig (no `--sim`): its summary,
/// after checking the exit code.
fn collect(campaign: &Path, out: &Path, code: i32) -> Value {
    let o = scensory(&[
        "collect",
        campaign.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--unattended",
        "--json",
        // Its day 1 is in the past on the wall calendar: run late, as asked.
        "--day",
        "1",
        // The real rig's path with the live view up (nobody watching).
        "--live=127.0.0.1:0",
    ]);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    assert_eq!(o.status.code(), Some(code), "{stdout}\n{stderr}");
    assert!(stderr.contains("messages streamed"), "{stderr}");
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

#[test]
fn a_real_mode_campaign_on_the_emulators_records_six_arrays_and_a_dropped_link() {
    let dir = tempfile::tempdir().unwrap();
    let links = dir.path().join("links");
    let (_rig, _) = emulate(&["rig", "--links", links.to_str().unwrap(), "--without", "5"]);
    // Array 5 drops off every 6 s connected and comes back 1.5 s later, as Bluetooth does.
    let (_array, line) = emulate(&[
        "array",
        "--id",
        "5",
        "--link",
        links.join("array5").to_str().unwrap(),
        "--drop-after",
        "6",
        "--away-for",
        "1.5",
        "--garbage-rate",
        "0.05",
    ]);
    assert!(line.starts_with("array5 "), "{line}");
    let rig = rig_file(dir.path(), &links);
    let campaign = short_campaign(dir.path(), &rig);
    let out = dir.path().join("run");

    let started = Instant::now();
    let summary = collect(&campaign, &out, 0);
    assert!(started.elapsed() < Duration::from_secs(300));
    assert_eq!(summary["ended"], "finished", "{summary:#}");

    // The recording opens in the dataset reader with every array, the arm's joint states and
    // the fan's changes.
    let file = out.join("recordings/d01-s01.mcap");
    let rec = Recording::read(&file).unwrap();
    let mut ids: Vec<u8> = rec.samples.iter().map(|(_, s)| s.array_id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids, [0, 1, 2, 3, 4, 5]);
    assert!(rec.joints.len() > 50, "{} joint states", rec.joints.len());
    assert!(rec.fan.iter().any(|(_, on)| *on) && rec.fan.iter().any(|(_, on)| !*on));
    let waypoints = rec
        .events
        .iter()
        .filter(|(_, e)| e.kind == "waypoint_arrive")
        .count();
    assert_eq!(waypoints, 2);

    // The drops are in the events, for array 5 only, each down matched by an up.
    let link = |kind: &str| {
        rec.events
            .iter()
            .filter(|(_, e)| e.kind == kind)
            .map(|(_, e)| serde_json::from_str::<Value>(&e.detail).unwrap())
            .collect::<Vec<_>>()
    };
    let (down, up) = (link("link_down"), link("link_up"));
    assert!(!down.is_empty(), "no link_down event");
    assert!(
        down.iter().chain(&up).all(|d| d["array"] == 5),
        "{down:?} {up:?}"
    );
    assert!(
        up.len() + 1 >= down.len() && up.len() <= down.len(),
        "{down:?} {up:?}"
    );

    // And `campaign status` shows array 5's gaps in the trial's QC, no one else's.
    let o = scensory(&["campaign", "status", out.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let status: Value = serde_json::from_slice(&o.stdout).unwrap();
    let arrays = status["trials"][0]["qc"]["arrays"].as_array().unwrap();
    for a in arrays {
        if a["id"] == 5 {
            assert!(a["gaps"].as_u64().unwrap() >= 1, "{a}");
            assert!(a["missing"].as_u64().unwrap() >= 5, "{a}");
            // 5 % of its lines were corrupted: counted, and the trial went on.
            assert!(a["bad_lines"].as_u64().unwrap() >= 1, "{a}");
        } else {
            assert_eq!((&a["gaps"], &a["bad_lines"]), (&0.into(), &0.into()), "{a}");
        }
    }
    let o = scensory(&["campaign", "status", out.to_str().unwrap()]);
    let table = text(&o.stdout);
    assert!(
        table.contains("bad = lines the array links threw away"),
        "{table}"
    );

    // The dataset build reads it with every array usable.
    let store = dir.path().join("store");
    let o = scensory(&[
        "dataset",
        "build",
        "--recordings",
        out.join("recordings").to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--name",
        "real",
        "--test-fraction",
        "0",
        "--json",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}\n{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    let manifest: Value = serde_json::from_str(
        &std::fs::read_to_string(store.join("real/v0001/manifest.json")).unwrap(),
    )
    .unwrap();
    let source = &manifest["sources"][0];
    assert_eq!(
        source["unusable_arrays"],
        serde_json::json!({}),
        "{source:#}"
    );
}

#[test]
fn a_servo_overload_mid_campaign_stops_the_run_naming_the_joint() {
    let dir = tempfile::tempdir().unwrap();
    let links = dir.path().join("links");
    // The elbow overloads at its first goal: the first move of the trial.
    let (_rig, _) = emulate(&["rig", "--links", links.to_str().unwrap(), "--overload", "4"]);
    let rig = rig_file(dir.path(), &links);
    let campaign = short_campaign(dir.path(), &rig);
    let out = dir.path().join("run");
    let summary = collect(&campaign, &out, 4);
    assert_eq!(summary["ended"], "stopped", "{summary:#}");
    let reason = summary["reason"].as_str().unwrap();
    assert!(
        reason.contains("motor 4 (elbow) has a hardware error") && reason.contains("overload"),
        "{reason}"
    );
    // Nothing is reported complete; the trial is rerun on --resume.
    assert!(summary["completed"].as_array().unwrap().is_empty());
    assert!(!out.join("recordings/d01-s01.mcap").exists());
}

/// A rehearsal with the culture on the arm: three waypoints, each near another array, long
/// enough at each for the plume to reach the arrays.
fn rehearsal_campaign(dir: &Path, rig: &Path) -> PathBuf {
    let points = [
        ([0.95, 0.5, 0.25], 20.0),
        ([0.6, 0.55, 0.25], 20.0),
        ([0.85, 0.68, 0.25], 20.0),
    ];
    campaign(dir, rig, "smell", &points)
}

/// The rehearsal smells the dish (issue: a plume that follows the emulated arm): the load
/// station puts the culture on the twin's arm, the emulated servos' positions carry it, and in
/// the dataset built from the rehearsal the strongest-reading array is the one nearest the dish
/// more often than picking an array at random.
#[test]
fn a_rehearsal_on_the_emulators_smells_the_dish_where_the_arm_holds_it() {
    let dir = tempfile::tempdir().unwrap();
    let links = dir.path().join("links");
    let (_rig, _) = emulate(&["rig", "--links", links.to_str().unwrap()]);
    let rig = rig_file(dir.path(), &links);
    let campaign = rehearsal_campaign(dir.path(), &rig);
    let out = dir.path().join("run");
    let summary = collect(&campaign, &out, 0);
    assert_eq!(summary["ended"], "finished", "{summary:#}");

    let store = dir.path().join("store");
    let o = scensory(&[
        "dataset",
        "build",
        "--recordings",
        out.join("recordings").to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--name",
        "smell",
        "--test-fraction",
        "0",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/strongest_nearest.py");
    let o = Command::new("python3")
        .arg(&script)
        .arg(store.join("smell/v0001"))
        .output()
        .expect("python3 runs");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let (share, chance) = (v["share"].as_f64().unwrap(), v["chance"].as_f64().unwrap());
    assert!(v["moments"].as_u64().unwrap() >= 10, "{v}");
    assert!(share > chance + 0.1, "{v}");
}
