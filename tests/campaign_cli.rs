//! End to end through the binary: `plan` lists every problem of a bad campaign; `collect` on
//! the simulated rig survives a SIGKILL in the middle of a trial and `--resume` completes the
//! campaign with every trial exactly once, and its `recordings/` folder reads as one ROS 2 bag
//! with the `rosbags` reader; `demo` twice gives byte-identical recordings.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_collector::journal::{self, Record};
use scensory_dataset::recording::{Phase, Recording};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{BIN, collect_sim, example, scensory, text};

fn mcaps(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            name.ends_with(".mcap").then_some(name)
        })
        .collect();
    names.sort();
    names
}

#[test]
fn plan_lists_every_problem() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(
        &path,
        r#"
[campaign]
name = "bad"
rig = "no-such-rig.toml"
seed = 1
start_date = "2026-12-14"

[[species]]
id = "p513"
name = "Penicillium sp. 513"
samples = [{ id = "p513-a" }]

[schedule]
days = 1
trials_per_day = 2
start_times = ["09:00"]
species = ["p513", "nope"]

[[trials]]
day = 1
slot = 2
species = "p513"
sample = "p513-z"

[trial]
generator = "list"
points = [{ p_in_bed_m = [0.75, 0.5, 2.0] }, { p_in_bed_m = [0.95, 0.55, 0.25], dwell_s = 99.0 }]
dwell_s = [10.0, 20.0]
"#,
    )
    .unwrap();
    let out = scensory(&["plan", path.to_str().unwrap()]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    for needle in [
        "campaign.rig",
        "no-such-rig.toml",
        "schedule.species[1]",
        "nope",
        "trials[0].sample",
        "p513-z",
        "trial.points[1].dwell_s",
    ] {
        assert!(err.contains(needle), "`{needle}` missing from:\n{err}");
    }

    // With the rig found, the unreachable point is reported too.
    let fixed = std::fs::read_to_string(&path)
        .unwrap()
        .replace("no-such-rig.toml", example("rig.toml").to_str().unwrap());
    std::fs::write(&path, fixed).unwrap();
    let out = scensory(&["plan", path.to_str().unwrap()]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    for needle in [
        "trial.points[0]",
        "schedule.species[1]",
        "trials[0].sample",
        "trial.points[1].dwell_s",
    ] {
        assert!(err.contains(needle), "`{needle}` missing from:\n{err}");
    }
}

#[test]
fn plan_prints_the_schedule_and_its_balance() {
    let sim = example("campaign-sim.toml");
    let out = scensory(&["plan", sim.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let trials = v["trials"].as_array().unwrap();
    assert!(!trials.is_empty());
    assert!(
        trials
            .iter()
            .all(|t| t["estimate"]["total_s"].as_f64().unwrap() > 0.0)
    );
    let out = scensory(&["plan", sim.to_str().unwrap()]);
    let s = text(&out.stdout);
    assert!(
        s.contains("species x day") && s.contains("species x slot"),
        "{s}"
    );
}

#[test]
fn collect_survives_a_sigkill_mid_trial_and_resume_completes_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let campaign = example("campaign-sim.toml");
    let (campaign, out_s) = (campaign.to_str().unwrap(), out.to_str().unwrap());
    let plan: Value =
        serde_json::from_slice(&scensory(&["plan", campaign, "--json"]).stdout).unwrap();
    let ids: Vec<String> = plan["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_str().unwrap().to_string())
        .collect();
    let victim = ids[1].clone();

    // Paced, so the kill lands inside the second trial.
    let mut child = Command::new(BIN)
        .args([
            "collect",
            campaign,
            "--out",
            out_s,
            "--sim",
            "--unattended",
            "--speed",
            "400",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let part = out.join("recordings").join(format!("{victim}.mcap.part"));
    let deadline = Instant::now() + Duration::from_secs(120);
    while !part.exists() {
        assert!(Instant::now() < deadline, "the second trial never started");
        assert!(child.try_wait().unwrap().is_none(), "collect ended early");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Into the trial: a few simulated minutes, several flushed chunks.
    std::thread::sleep(Duration::from_millis(400));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(part.exists(), "killed mid-trial");
    assert!(
        !out.join("recordings")
            .join(format!("{victim}.mcap"))
            .exists()
    );

    let status = scensory(&["campaign", "status", out_s, "--json"]);
    let s: Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(s["resume_at"], victim.as_str());

    let resumed = scensory(&[
        "collect",
        campaign,
        "--out",
        out_s,
        "--sim",
        "--unattended",
        "--resume",
    ]);
    assert!(resumed.status.success(), "{}", text(&resumed.stderr));

    // Every planned trial exactly once, in the journal and in recordings/.
    let (entries, _) = journal::read(&out.join("journal.jsonl")).unwrap();
    let mut completed: Vec<String> = entries
        .iter()
        .filter_map(|e| match &e.record {
            Record::Completed { trial, .. } => Some(trial.clone()),
            _ => None,
        })
        .collect();
    completed.sort();
    let mut want = ids.clone();
    want.sort();
    assert_eq!(completed, want);
    let files: Vec<String> = want.iter().map(|id| format!("{id}.mcap")).collect();
    assert_eq!(mcaps(&out.join("recordings")), files);
    assert!(
        entries
            .iter()
            .any(|e| matches!(&e.record, Record::Interrupted { trial, .. } if *trial == victim))
    );

    // The killed attempt is aside, readable up to its last chunk.
    let aside = out
        .join("recordings/aborted")
        .join(format!("{victim}.a1.mcap.part"));
    let salvage = Recording::salvage(&aside).unwrap();
    assert!(!salvage.complete);
    let r = &salvage.recording;
    assert!(r.samples.len() > 6 * 10 * 30, "{} samples", r.samples.len());
    // A recording's trial id names its campaign.
    assert_eq!(
        r.trial.as_ref().map(|t| t.trial_id.clone()),
        Some(format!("sim-demo.{victim}"))
    );
    assert_eq!(r.events[0].1.kind, "phase_start");

    let status = scensory(&["campaign", "status", out_s, "--json"]);
    let s: Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(
        (s["remaining"].as_u64(), s["resume_at"].is_null()),
        (Some(0), true)
    );
    let states = journal::trial_states(&entries);
    assert_eq!(states[&victim].attempts, 2);
    rig_time_adds_up(&s, ids.len());

    // The folder is one ROS 2 bag of the completed trials, read with the stock `rosbags` reader.
    ros_bag_reads_the_folder(&out.join("recordings"), &files);
}

/// `campaign status`'s rig time per phase: every completed trial timed, the five phases adding
/// up to the trials' recorded durations, the days adding up to the whole, presenting a share.
fn rig_time_adds_up(s: &Value, trials: usize) {
    let all = &s["time_overall"];
    assert_eq!(all["trials"].as_u64(), Some(trials as u64), "{all}");
    let recorded: f64 = s["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["qc"]["duration_s"].as_f64().unwrap())
        .sum();
    let total = all["total_s"].as_f64().unwrap();
    assert!(
        (total - recorded).abs() < 0.01 * recorded,
        "{total} vs {recorded}"
    );
    let phases = ["purge_s", "baseline_s", "load_s", "present_s", "unload_s"];
    let sum: f64 = phases.iter().map(|p| all[p].as_f64().unwrap()).sum();
    assert!((sum - total).abs() < 1e-6, "{all}");
    let days = s["time_per_day"].as_array().unwrap();
    let by_day: f64 = days.iter().map(|d| d["total_s"].as_f64().unwrap()).sum();
    assert!((by_day - total).abs() < 1e-6, "{days:?}");
    let share = all["presenting_share"].as_f64().unwrap();
    assert!(share > 0.0 && share < 1.0, "{all}");
    assert!(days.iter().all(|d| d["present_s"].as_f64().unwrap() > 0.0));
}

/// `recordings/` read as a rosbag2 folder by `rosbags` (tests/interop/check_bag.py): its
/// `metadata.yaml` lists exactly the completed recordings and the per-topic counts our reader
/// finds in them, every message decodes, and the QoS is rosbag2's: `/tf_static` latched (transient
/// local, depth 1), samples reliable.
fn ros_bag_reads_the_folder(dir: &Path, files: &[String]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/check_bag.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(dir)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "rosbags did not read the folder (`python3 -m pip install rosbags mcap`):\n{}",
        text(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut listed: Vec<String> = serde_json::from_value(v["files"].clone()).unwrap();
    listed.sort();
    assert_eq!(listed, files);
    let mut counts = std::collections::BTreeMap::<String, u64>::new();
    for f in files {
        for (topic, n) in Recording::read(&dir.join(f)).unwrap().counts {
            *counts.entry(topic).or_default() += n as u64;
        }
    }
    let metadata: std::collections::BTreeMap<String, u64> =
        serde_json::from_value(v["metadata_counts"].clone()).unwrap();
    let read: std::collections::BTreeMap<String, u64> =
        serde_json::from_value(v["read_counts"].clone()).unwrap();
    assert_eq!((&metadata, &read), (&counts, &counts));
    assert_eq!(v["decoded"].as_u64(), Some(counts.values().sum()));
    assert_eq!(v["first_gas_len"], 7);
    assert_eq!(v["qos_problems"], serde_json::json!({}));
    let tf = serde_json::json!(["keep_last", 1, "reliable", "transient_local"]);
    assert_eq!(v["qos"]["/tf_static"], tf);
    let samples = serde_json::json!(["keep_last", 10, "reliable", "volatile"]);
    assert_eq!(v["qos"]["/scensory/array0/sample"], samples);
}

#[test]
fn ctrl_c_stops_safely_and_resume_finishes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let campaign = example("campaign-sim.toml");
    let (campaign, out_s) = (campaign.to_str().unwrap(), out.to_str().unwrap());
    let mut child = Command::new(BIN)
        .args([
            "collect",
            campaign,
            "--out",
            out_s,
            "--sim",
            "--unattended",
            "--speed",
            "400",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let part = out.join("recordings/d01-s01.mcap.part");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !part.exists() {
        assert!(Instant::now() < deadline, "the first trial never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let status = child.wait().unwrap();
    assert_eq!(
        status.code(),
        Some(4),
        "stopped before the campaign was done"
    );

    // Finalized (a whole MCAP with its summary), aside, ending with the stop.
    let stopped = Recording::read(&out.join("recordings/aborted/d01-s01.a1.mcap")).unwrap();
    let (_, last) = stopped.events.last().unwrap();
    assert_eq!(last.kind, "stop");
    assert_eq!(
        stopped.fan.last().map(|f| f.1),
        Some(true),
        "fan left purging"
    );
    assert!(mcaps(&out.join("recordings")).is_empty());
    let (entries, _) = journal::read(&out.join("journal.jsonl")).unwrap();
    assert!(
        entries
            .iter()
            .any(|e| matches!(&e.record, Record::Stopped { trial, .. } if trial == "d01-s01"))
    );

    let resumed = scensory(&[
        "collect",
        campaign,
        "--out",
        out_s,
        "--sim",
        "--unattended",
        "--resume",
        "--json",
    ]);
    assert!(resumed.status.success(), "{}", text(&resumed.stderr));
    let v: Value = serde_json::from_slice(&resumed.stdout).unwrap();
    assert_eq!(v["ended"], "finished");
    assert_eq!(v["remaining"], 0);
}

#[test]
fn demo_twice_gives_byte_identical_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = example("campaign-sim.toml");
    let mut runs = Vec::new();
    for name in ["a", "b"] {
        let out = dir.path().join(name);
        let o = scensory(&[
            "demo",
            "--out",
            out.to_str().unwrap(),
            "--campaign",
            campaign.to_str().unwrap(),
            "--epochs",
            "1",
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let s = text(&o.stdout);
        assert!(
            s.contains("campaign finished") && s.contains("recordings"),
            "{s}"
        );
        // The closing quick training: four runs and their table.
        assert!(
            s.contains("test acc")
                && s.contains("majority")
                && s.contains("Random Forest")
                && s.contains("Scensory"),
            "{s}"
        );
        // It ends by naming the campaign's report, which is there.
        let last = s.lines().last().unwrap_or_default();
        let html = out.join("report").join("report.html");
        assert!(
            last.starts_with(&format!("report: {}", html.display())) && last.contains("10 figures"),
            "{last}"
        );
        assert!(html.exists());
        runs.push(out);
    }
    // Same recordings, same pictures.
    let page = |d: &Path| std::fs::read(d.join("report").join("report.html")).unwrap();
    assert!(page(&runs[0]) == page(&runs[1]), "the reports differ");
    // The same seed on the same data gives the same scores (the speeds differ, so only the test
    // scores are compared).
    for run in [
        "species-scensory",
        "direction-scensory",
        "species-rf",
        "direction-rf",
    ] {
        let scores = |d: &Path| {
            let text =
                std::fs::read_to_string(d.join("runs").join(run).join("metrics.json")).unwrap();
            let v: Value = serde_json::from_str(&text).unwrap();
            v["seeds"][0]["test"].clone()
        };
        assert_eq!(scores(&runs[0]), scores(&runs[1]), "{run}");
    }
    let names = mcaps(&runs[0].join("recordings"));
    assert!(!names.is_empty());
    assert_eq!(names, mcaps(&runs[1].join("recordings")));
    for n in &names {
        let read = |d: &Path| std::fs::read(d.join("recordings").join(n)).unwrap();
        assert!(read(&runs[0]) == read(&runs[1]), "{n} differs");
    }
    // The engine's recordings decode with the stock Python readers.
    let first = runs[0].join("recordings").join(&names[0]);
    let py = Command::new("python3")
        .arg("tests/interop/check_mcap.py")
        .arg(&first)
        .output()
        .expect("python3 runs");
    assert!(py.status.success(), "{}", text(&py.stderr));
    let v: Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(
        (v["profile"].as_str(), v["monotonic"].as_bool()),
        (Some("ros2"), Some(true))
    );
    assert_eq!(
        v["metadata"]["scensory.trial"]["trial_id"],
        "sim-demo.d01-s01"
    );
    // predict applies the demo's species model to the recording itself: cut as the build cut
    // it, every window the dataset kept scores as its Parquet row does.
    let run = runs[0].join("runs/species-scensory");
    let predict = |input: &Path| -> Value {
        let o = scensory(&[
            "predict",
            "--model",
            run.to_str().unwrap(),
            "--input",
            input.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    // (window id, array, start time, probability) of the first trial's windows.
    let of_trial = |v: &Value| -> Vec<(String, u64, u64, f64)> {
        v["windows"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|w| w["trial_id"] == "sim-demo.d01-s01")
            .map(|w| {
                (
                    w["window_id"].as_str().unwrap().to_string(),
                    w["array_id"].as_u64().unwrap(),
                    w["start_ns"].as_u64().unwrap(),
                    w["probability"].as_f64().unwrap(),
                )
            })
            .collect()
    };
    let from_mcap = predict(&first);
    let cut = of_trial(&from_mcap);
    assert!(!cut.is_empty());
    assert!(
        from_mcap["windows"][0]["window_id"]
            .as_str()
            .unwrap()
            .starts_with("sim-demo.d01-s01/a")
    );
    let mut kept = Vec::new();
    for store in std::fs::read_dir(runs[0].join("datasets")).unwrap() {
        let table = store.unwrap().path().join("v0001/windows_single");
        for split in std::fs::read_dir(table).unwrap() {
            for part in std::fs::read_dir(split.unwrap().path()).unwrap() {
                kept.extend(of_trial(&predict(&part.unwrap().path())));
            }
        }
    }
    assert!(!kept.is_empty() && kept.len() < cut.len());
    // Every row the dataset kept is the recording's window of the same id, start and array,
    // and scores the same.
    for (id, array, start, p) in &kept {
        let Some((_, a, s, q)) = cut.iter().find(|w| &w.0 == id) else {
            panic!("{id} is not among the recording's windows");
        };
        assert_eq!((a, s), (array, start), "{id}");
        assert!((p - q).abs() < 1e-5, "{id}: {p} against {q}");
    }
    // And they preprocess: all six arrays, each in one segment with its clean-air baseline.
    let rec = Recording::read(&first).unwrap();
    let signal =
        scensory_dataset::pipeline::trial_signal(&rec, &first, &Default::default()).unwrap();
    assert!(signal.unusable.is_empty(), "{:?}", signal.unusable);
    assert_eq!(signal.arrays.len(), 6);
    for a in &signal.arrays {
        assert_eq!(
            (a.segments.len(), a.short_segments),
            (1, 0),
            "array {}",
            a.array_id
        );
        assert!(a.baseline.iter().all(|b| b.is_finite()));
        let s = &a.segments[0];
        assert!(s.phase.contains(&Some(Phase::Present)) && s.source_m.iter().all(Option::is_some));
    }
    // Its single-array windows keep only what the paper keeps, checked against the recorded
    // poses themselves: still for 7 s, in the band, clear of the axes.
    let rig = rec.rig.clone().unwrap();
    let settings = scensory_dataset::WindowConfig::default();
    let cut = scensory_dataset::pipeline::single_windows(&signal, &rig, &settings);
    assert!(!cut.windows.is_empty(), "{:?}", cut.counts);
    for w in &cut.windows {
        let span: Vec<[f64; 3]> = rec
            .poses
            .iter()
            .filter(|(t, _)| t.as_ns() <= w.end_ns && t.as_ns() + 7_000_000_000 >= w.end_ns)
            .map(|p| p.1)
            .collect();
        for a in &span {
            for b in &span {
                let d =
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
                assert!(d < 0.05, "window ending {} moved {d} m", w.end_ns);
            }
        }
        let info = rig.arrays.iter().find(|a| a.id == w.array_id).unwrap();
        let (dx, dy) = (
            w.source_bed_m[0] - info.position_m[0],
            w.source_bed_m[1] - info.position_m[1],
        );
        let (c, s) = (info.yaw_rad.cos(), info.yaw_rad.sin());
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        // The label's bearing is of the mean position; the source is still, so the last is it.
        let bearing = ly.atan2(lx).to_degrees();
        let off_axis = [0.0f64, 90.0, 180.0, -90.0, -180.0]
            .iter()
            .map(|a| (bearing - a).abs())
            .fold(f64::INFINITY, f64::min);
        assert!(off_axis > 10.0 - 0.5, "bearing {bearing}");
        assert!(w.label.mean_distance_m > 0.1 && w.label.mean_distance_m < 0.65);
    }
    // The dataset: the same bytes from both runs (the manifest apart from its creation stamp
    // and where the recordings lay), and the stock readers agree with the manifest.
    let version = |d: &Path| d.join("datasets/demo/v0001");
    let manifest = |d: &Path| -> Value {
        let mut m: Value =
            serde_json::from_slice(&std::fs::read(version(d).join("manifest.json")).unwrap())
                .unwrap();
        m["created"] = Value::Null;
        for s in m["sources"].as_array_mut().unwrap() {
            let path = s["path"].as_str().unwrap();
            assert!(path.starts_with(d.to_str().unwrap()), "{path}");
            s["path"] = Value::Null;
        }
        m
    };
    let (ma, mb) = (manifest(&runs[0]), manifest(&runs[1]));
    assert_eq!(ma, mb);
    for f in ma["files"].as_array().unwrap() {
        let rel = f["path"].as_str().unwrap();
        let read = |d: &Path| std::fs::read(version(d).join(rel)).unwrap();
        assert!(read(&runs[0]) == read(&runs[1]), "{rel} differs");
    }
    let py = Command::new("python3")
        .arg("tests/interop/check_dataset.py")
        .arg(version(&runs[0]))
        .output()
        .expect("python3 runs");
    assert!(
        py.status.success(),
        "pyarrow/DuckDB failed (install them with `python3 -m pip install pyarrow duckdb`):\n{}",
        text(&py.stderr)
    );
    let v: Value = serde_json::from_slice(&py.stdout).unwrap();
    for (table, shape) in [
        ("windows_single", serde_json::json!([30, 9])),
        ("windows_multi", serde_json::json!([30, 6, 9])),
    ] {
        let rows = &ma["rows"][table];
        let got = &v[table];
        let total: u64 = ["train", "validation", "test"]
            .iter()
            .map(|s| rows[s].as_u64().unwrap_or(0))
            .sum();
        assert!(total > 0, "{table}");
        for split in ["train", "validation", "test"] {
            let want = rows[split].as_u64().unwrap_or(0);
            assert_eq!(
                got["pyarrow"][split].as_u64().unwrap_or(0),
                want,
                "{table} {split}"
            );
            assert_eq!(
                got["duckdb"][split].as_u64().unwrap_or(0),
                want,
                "{table} {split}"
            );
        }
        let mut want_shape = vec![serde_json::json!(total)];
        want_shape.extend(shape.as_array().unwrap().iter().cloned());
        assert_eq!(got["shape"], Value::Array(want_shape), "{table}");
        assert_eq!(got["finite"], true);
        // The positive shift fitted on train: presenting windows are non-negative.
        assert!(got["gas_min"].as_f64().unwrap() >= 0.0, "{table}: {got}");
    }
    let samples: u64 = ma["rows"]["samples"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(v["samples"].as_u64(), Some(samples));
    // Day 2 is the test split.
    for src in ma["sources"].as_array().unwrap() {
        assert_eq!(src["split"] == "test", src["day"] == 2, "{src}");
    }
    // A second demo on the same folder finds it done.
    let o = scensory(&[
        "demo",
        "--out",
        runs[0].to_str().unwrap(),
        "--campaign",
        campaign.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert!(text(&o.stdout).contains("0 completed"));
    assert!(
        text(&o.stdout).contains("test acc"),
        "the runs are read back"
    );
    assert!(
        runs[0].join("datasets/demo/v0002/manifest.json").exists(),
        "a new version"
    );

    // The store commands: list, diff (same recordings: nothing added, splits kept), verify.
    let store0 = runs[0].join("datasets");
    let store0 = store0.to_str().unwrap();
    let o = scensory(&["dataset", "list", "--store", store0]);
    assert!(o.status.success());
    let listing = text(&o.stdout);
    assert!(
        listing.contains("demo@v1") && listing.contains("demo@v2"),
        "{listing}"
    );
    let o = scensory(&[
        "dataset",
        "diff",
        "demo@v1",
        "demo@latest",
        "--store",
        store0,
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let d: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(d["to"], "demo@v2");
    assert_eq!(d["added"], serde_json::json!([]));
    assert_eq!(d["split_changes"], serde_json::json!([]));
    // The version's balance as pictures.
    let plots = runs[0].join("balance");
    let o = scensory(&[
        "dataset",
        "show",
        "demo@v1",
        "--store",
        store0,
        "--plots",
        plots.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for name in ["classes.png", "bins.png"] {
        assert!(text(&o.stdout).contains(name), "{}", text(&o.stdout));
        let png = image::open(plots.join(name)).unwrap();
        assert!(png.width() >= 560 && png.height() >= 150, "{name}");
    }
    let o = scensory(&["dataset", "verify", "demo@v2", "--store", store0]);
    assert!(o.status.success(), "{}", text(&o.stdout));
    let victim = runs[0].join("datasets/demo/v0002/splits.json");
    std::fs::write(&victim, "{}").unwrap();
    let o = scensory(&["dataset", "verify", "demo@v2", "--store", store0]);
    assert_eq!(o.status.code(), Some(5));
    assert!(
        text(&o.stdout).contains("splits.json: altered"),
        "{}",
        text(&o.stdout)
    );
    let o = scensory(&["dataset", "show", "demo@v9", "--store", store0]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("`demo` has v1, v2"),
        "{}",
        text(&o.stderr)
    );

    // Bad files are reported with their reason and skipped; the good trials still build.
    let junk = dir.path().join("junk");
    std::fs::create_dir_all(&junk).unwrap();
    std::fs::write(junk.join("notes.mcap"), "not an mcap file").unwrap();
    let whole = std::fs::read(runs[0].join("recordings/d01-s01.mcap")).unwrap();
    std::fs::write(junk.join("cut.mcap"), &whole[..whole.len() / 2]).unwrap();
    let store = dir.path().join("store");
    let o = scensory(&[
        "dataset",
        "build",
        "--recordings",
        runs[1].to_str().unwrap(),
        junk.to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--name",
        "mixed",
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let m: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(m["sources"].as_array().unwrap().len(), 6);
    let skipped = m["skipped"].as_array().unwrap();
    assert_eq!(skipped.len(), 2, "{skipped:?}");
    let reasons: Vec<String> = skipped.iter().map(|s| s.to_string()).collect();
    assert!(
        reasons
            .iter()
            .any(|r| r.contains("cut.mcap") && r.contains("truncated")),
        "{reasons:?}"
    );
    assert!(
        reasons
            .iter()
            .any(|r| r.contains("notes.mcap") && r.contains("not an MCAP")),
        "{reasons:?}"
    );
    assert!(text(&o.stderr).contains("skipped"));
    // Strict: the same inputs publish nothing.
    let o = scensory(&[
        "dataset",
        "build",
        "--recordings",
        runs[1].to_str().unwrap(),
        junk.to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--name",
        "strict",
        "--strict",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("nothing published"),
        "{}",
        text(&o.stderr)
    );
    assert!(!store.join("strict/v0001").exists());
}

#[test]
fn collect_without_sim_needs_the_rig_files_hardware_section() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = example("campaign-sim.toml");
    let o = scensory(&[
        "collect",
        campaign.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(err.contains("rig.toml: 1 problem"), "{err}");
    assert!(
        err.contains("hardware: the rig file has no [hardware] section"),
        "{err}"
    );
    assert!(err.contains("--sim"), "{err}");
    assert!(
        !dir.path().join("x").exists(),
        "nothing is created before the rig opens"
    );
}

#[test]
fn status_names_the_days_a_partial_campaign_missed() {
    // Day 1 of the small campaign run alone: day 2 (2026-12-15) lies in the past on any wall
    // calendar from now on, so status calls it overdue and says how to run it late.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    collect_sim(&example("campaign-sim.toml"), &out, &["--day", "1"]);
    let o = scensory(&["campaign", "status", out.to_str().unwrap()]);
    let s = text(&o.stdout);
    assert!(
        s.contains(
            "overdue: day 2 (2026-12-15) was missed, 3 trials left: run it late with --day 2"
        ),
        "{s}"
    );
    let o = scensory(&["campaign", "status", out.to_str().unwrap(), "--json"]);
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["time_zone"], "UTC");
    assert_eq!(v["calendar"]["overdue"][0]["day"], 2);
    assert_eq!(v["calendar"]["overdue"][0]["remaining"], 3);
    assert_eq!(v["days"][0]["remaining"], 0);
}
