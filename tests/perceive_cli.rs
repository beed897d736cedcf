//! `scensory perceive` end to end: a run set (trained here on the small synthetic version, so
//! the predictions' quality is not what is tested, their plumbing is) on the twin, on a
//! replayed recording compared with the dataset build's windows, and on an emulated array
//! streaming over a pseudo-terminal; and the run sets and settings it refuses.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{campaign_variant, collect_sim, emulate, rig_file, scensory, text, train};
use scensory_dataset::recording::Recording;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A store with the synthetic version and three runs trained on it: species, direction and
/// distance forests (one seed).
fn runs(dir: &Path) -> [PathBuf; 3] {
    let store = dir.join("store");
    scensory_train::synthetic::Synthetic::default()
        .write(&store)
        .unwrap();
    let dataset = format!("{}/synth@v1", store.display());
    ["species", "direction", "distance"].map(|task| {
        let out = dir.join(task);
        train(&dataset, task, "rf", "1", &out, &[]);
        out
    })
}

fn run_set(runs: &[PathBuf; 3]) -> Vec<String> {
    let mut args = Vec::new();
    for (flag, run) in ["--species", "--direction", "--distance"].iter().zip(runs) {
        args.push(flag.to_string());
        args.push(run.display().to_string());
    }
    args
}

/// The JSON lines of a `--json` run: the updates, then the summary.
fn lines(stdout: &[u8]) -> (Vec<Value>, Value) {
    let mut all: Vec<Value> = text(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary = all.pop().unwrap();
    (all, summary["summary"].clone())
}

fn check_update(u: &Value, array: u64) {
    assert_eq!(u["array_id"], array);
    // The synthetic version's species.
    let species = u["species"]["class"].as_str().unwrap();
    assert!(["alpha", "beta", "gamma"].contains(&species), "{species}");
    assert!(u["direction"]["label"].as_u64().unwrap() <= 3);
    let d = u["distance_m"].as_f64().unwrap();
    assert!(d.is_finite() && (0.0..1.0).contains(&d), "{d}");
}

#[test]
fn perceive_on_the_twin_predicts_every_sample_after_the_start_up_and_logs_them() {
    let dir = tempfile::tempdir().unwrap();
    let runs = runs(dir.path());
    let log = dir.path().join("perceive.mcap");
    let mut args: Vec<String> = run_set(&runs);
    args.extend(
        [
            "--sim",
            "--culture",
            "p513",
            "--at",
            "0.6,0.5,0.25",
            "--duration",
            "5",
            "--startup",
            "6",
            "--array",
            "2",
            "--json",
            "--out",
        ]
        .map(String::from),
    );
    args.push(log.display().to_string());
    let mut all = vec!["perceive".to_string()];
    all.extend(args);
    let all: Vec<&str> = all.iter().map(String::as_str).collect();
    let o = scensory(&all);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let (updates, summary) = lines(&o.stdout);
    // 12 s of array 2 at 10 Hz (7 s of clean air, 5 s with the culture): 120 samples. The
    // start-up is the first 60, the first window ends 29 rows later: updates at rows 89..=119.
    assert_eq!(summary["samples"], 120, "{summary}");
    assert_eq!(updates.len(), 31);
    assert_eq!(summary["updates"], 31);
    for u in &updates {
        check_update(u, 2);
    }
    let stamps: Vec<u64> = updates
        .iter()
        .map(|u| u["stamp_ns"].as_u64().unwrap())
        .collect();
    assert!(
        stamps.windows(2).all(|w| w[1] == w[0] + 100_000_000),
        "one update per 100 ms"
    );
    let lat = &summary["latency_ms"];
    assert!(
        lat["median"].as_f64().unwrap() > 0.0 && lat["budget"] == 10.0,
        "{lat}"
    );
    // The log holds the samples and one prediction per update, readable as a recording.
    let rec = Recording::read(&log).unwrap();
    assert_eq!(rec.samples.len(), 120);
    assert_eq!(rec.counts.get("/scensory/perception/prediction"), Some(&31));
    assert!(rec.trial.is_none(), "a perception log is no trial");
}

#[test]
fn perceive_replays_a_recording_against_the_builds_windows() {
    let dir = tempfile::tempdir().unwrap();
    let runs = runs(dir.path());
    let campaign = campaign_variant(
        "campaign-sim.toml",
        dir.path(),
        "one",
        &[
            ("days = 2", "days = 1"),
            ("trials_per_day = 3", "trials_per_day = 1"),
            (
                "start_times = [\"09:00\", \"13:30\"]",
                "start_times = [\"09:00\"]",
            ),
        ],
    );
    let out = dir.path().join("c");
    collect_sim(&campaign, &out, &[]);
    let recording = std::fs::read_dir(out.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap();
    let mut args = vec!["perceive".to_string()];
    args.extend(run_set(&runs));
    args.extend([
        "--recording".into(),
        recording.display().to_string(),
        "--json".into(),
    ]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = scensory(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let (updates, summary) = lines(&o.stdout);
    assert!(updates.len() > 1000, "{} updates", updates.len());
    for a in 0..6 {
        assert!(updates.iter().any(|u| u["array_id"] == a), "array {a}");
    }
    // The build's presenting windows all have a live twin after the start-up, and on the MOx
    // channels the two differ by the causal filter and the baseline only: close and in step.
    let c = &summary["against_build"];
    assert!(c["windows"].as_u64().unwrap() > 100, "{c}");
    assert_eq!(c["unmatched"], 0, "{c}");
    for ch in 0..6 {
        let nrms = c["gas_nrms"][ch].as_f64().unwrap();
        let r = c["gas_correlation"][ch].as_f64().unwrap();
        assert!(nrms < 0.3 && r > 0.95, "channel {ch}: {c}");
    }
    let agree = c["species_agreement"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&agree), "{c}");
}

#[test]
fn perceive_reads_an_emulated_array_that_smells_a_culture() {
    let dir = tempfile::tempdir().unwrap();
    let runs = runs(dir.path());
    let links = dir.path().join("links");
    std::fs::create_dir_all(&links).unwrap();
    let link = links.join("array3");
    let (_array, line) = emulate(&[
        "array",
        "--id",
        "3",
        "--link",
        link.to_str().unwrap(),
        "--species",
        "t508",
        "--at",
        "0.9,0.5,0.25",
        "--garbage-rate",
        "0.02",
    ]);
    assert!(line.starts_with("array3 "), "{line}");
    let rig = rig_file(dir.path(), &links);
    let mut args = vec!["perceive".to_string()];
    args.extend(run_set(&runs));
    args.extend(
        [
            "--hardware",
            "--rig",
            rig.to_str().unwrap(),
            "--array",
            "3",
            "--startup",
            "6",
            "--duration",
            "5",
            "--json",
        ]
        .map(String::from),
    );
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = scensory(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let (updates, summary) = lines(&o.stdout);
    // 11 s in real time at 10 Hz, less the garbled lines, the start-up and the first window:
    // some 20 updates on a busy machine (no timing is asserted beyond that some came).
    assert!(summary["samples"].as_u64().unwrap() > 60, "{summary}");
    assert!(!updates.is_empty(), "{summary}");
    for u in &updates {
        check_update(u, 3);
    }
    assert!(text(&o.stderr).contains("garbage"), "{}", text(&o.stderr));
}

#[test]
fn perceive_refuses_run_sets_and_settings_that_cannot_work() {
    let dir = tempfile::tempdir().unwrap();
    let [species, direction, distance] = runs(dir.path());
    let perceive = |extra: &[&str]| {
        let mut args = vec![
            "perceive",
            "--sim",
            "--culture",
            "p513",
            "--at",
            "0.6,0.5,0.25",
        ];
        args.extend(extra);
        scensory(&args)
    };
    let refused = |extra: &[&str], want: &[&str]| {
        let o = perceive(extra);
        assert_eq!(o.status.code(), Some(1), "{extra:?}");
        let e = text(&o.stderr);
        for w in want {
            assert!(e.contains(w), "{extra:?}: {e}");
        }
    };
    let (s, d, m) = (
        species.to_str().unwrap(),
        direction.to_str().unwrap(),
        distance.to_str().unwrap(),
    );
    refused(
        &["--species", d],
        &["a direction run where a species run was asked for"],
    );
    refused(&["--distance", m], &["needs a species run"]);
    refused(&["--direction", m], &["not a classifier"]);
    refused(&["--species", s, "--startup", "3"], &["startup_s", "5.5 s"]);
    let models = dir.path().join("models.toml");
    std::fs::write(&models, "species = \"species\"\nspecies_run = 1\n").unwrap();
    refused(
        &["--models", models.to_str().unwrap()],
        &["models.toml", "unknown field"],
    );
    // No source at all is a usage error.
    let o = scensory(&["perceive", "--species", s]);
    assert_eq!(o.status.code(), Some(2));
}
