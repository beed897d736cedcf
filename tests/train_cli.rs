//! End-to-end tests of `scensory train`: a quick random-forest run on a small synthetic dataset
//! version (the JSON shape and the files written), and bad input (a version that does not exist,
//! a malformed --dataset, a folder that already holds a run) with clear errors and exit code 1.

// Test helpers may panic: a failed fixture is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::Value;
use std::process::{Command, Output};

fn scensory(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_scensory"))
        .args(args)
        .output()
        .expect("run scensory")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn train_rf_writes_a_run_and_prints_json() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    scensory_train::synthetic::Synthetic::default()
        .write(&store)
        .unwrap();
    let dataset = format!("{}/synth@v1", store.display());
    let out = tmp.path().join("run");
    let out_s = out.to_str().unwrap();
    let args = [
        "train",
        "--dataset",
        &dataset,
        "--task",
        "species",
        "--model",
        "rf",
        "--seeds",
        "860,6265",
        "--out",
        out_s,
        "--json",
    ];
    let o = scensory(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["run"]["manifest_id"], "synth@v1");
    assert_eq!(v["run"]["config"]["seeds"], serde_json::json!([860, 6265]));
    assert_eq!(v["metrics"]["seeds"].as_array().unwrap().len(), 2);
    assert!(
        v["metrics"]["summary"]["accuracy"]["mean"]
            .as_f64()
            .unwrap()
            > 0.6
    );
    for f in ["run.json", "metrics.json", "report.md"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // The same folder again is refused.
    let o = scensory(&args);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("already holds a run"), "{}", stderr(&o));
}

#[test]
fn train_bad_input_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    scensory_train::synthetic::Synthetic::default()
        .write(&store)
        .unwrap();
    let out = tmp.path().join("run");
    let run = |dataset: &str| {
        scensory(&[
            "train",
            "--dataset",
            dataset,
            "--task",
            "species",
            "--model",
            "rf",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = run(&format!("{}/synth@v4", store.display()));
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("no version synth@v4: `synth` has v1"),
        "{}",
        stderr(&o)
    );
    let o = run("synth@v1");
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("expected STORE/NAME@vN"),
        "{}",
        stderr(&o)
    );
    let o = run(&format!("{}/synth@vx", store.display()));
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("NAME@vN"), "{}", stderr(&o));
}

#[test]
fn train_distance_prints_per_species_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    scensory_train::synthetic::Synthetic::default()
        .write(&store)
        .unwrap();
    let dataset = format!("{}/synth@v1", store.display());
    let out = tmp.path().join("run");
    let out_s = out.to_str().unwrap();
    let base = [
        "train",
        "--dataset",
        &dataset,
        "--task",
        "distance",
        "--model",
        "rf",
        "--seeds",
        "860",
    ];
    let o = scensory(&[&base[..], &["--out", out_s, "--json"]].concat());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["run"]["config"]["task"], "distance");
    let species = v["metrics"]["species"].as_array().unwrap();
    assert_eq!(species.len(), 3);
    assert_eq!(species[0]["species"], "alpha");
    assert!(species[0]["mae"]["mean"].as_f64().unwrap() < 0.05);
    assert!(out.join("seed-860/alpha").is_dir());
    let table = tmp.path().join("table");
    let o = scensory(&[&base[..], &["--out", table.to_str().unwrap()]].concat());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("Random Forest on distance"), "{text}");
    assert!(text.contains("gamma"), "{text}");
}
