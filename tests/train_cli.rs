//! End-to-end tests of `scensory train`: a quick random-forest run on a small synthetic dataset
//! version (the JSON shape and the files written), and bad input (a version that does not exist,
//! a malformed --dataset, a folder that already holds a run) with clear errors and exit code 1.

// Test helpers may panic: a failed fixture is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::train_rf;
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

/// A temporary folder holding a store with the small synthetic dataset `synth@v1`.
fn synthetic_store() -> (tempfile::TempDir, std::path::PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    scensory_train::synthetic::Synthetic::default()
        .write(&store)
        .unwrap();
    (tmp, store)
}

#[test]
fn train_rf_writes_a_run_and_prints_json() {
    let (tmp, store) = synthetic_store();
    let dataset = format!("{}/synth@v1", store.display());
    // The static-feature forest and the textured one: predict computes the features each was
    // trained on.
    for model in ["rf", "rf-textured"] {
        forest_run(&tmp, &store, &dataset, model);
    }
}

fn forest_run(tmp: &tempfile::TempDir, store: &std::path::Path, dataset: &str, model: &str) {
    let out = tmp.path().join(format!("run-{model}"));
    let out_s = out.to_str().unwrap();
    let args = [
        "train",
        "--dataset",
        dataset,
        "--task",
        "species",
        "--model",
        model,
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
    assert_eq!(v["run"]["config"]["model"], model.replace('-', "_"));
    assert_eq!(v["run"]["config"]["seeds"], serde_json::json!([860, 6265]));
    assert_eq!(v["metrics"]["seeds"].as_array().unwrap().len(), 2);
    assert!(
        v["wall_s"].as_f64().unwrap() > 0.0,
        "the protocol's wall time"
    );
    assert!(
        v["metrics"]["summary"]["accuracy"]["mean"]
            .as_f64()
            .unwrap()
            > 0.6
    );
    for f in ["run.json", "metrics.json", "report.md", "confusion.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // The forests are saved: predict applies one and scores what training reported.
    let input = store.join("synth/v0001/windows_single/split=test/part-test.parquet");
    let o = scensory(&[
        "predict",
        "--model",
        out_s,
        "--input",
        input.to_str().unwrap(),
        "--seed",
        "6265",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let p: Value = serde_json::from_slice(&o.stdout).unwrap();
    let windows = p["windows"].as_array().unwrap();
    assert!(windows.iter().all(|w| w["probability"].is_null()));
    let correct = windows
        .iter()
        .filter(|w| {
            w["trial_id"].as_str().unwrap() == format!("test-{}", w["class"].as_str().unwrap())
        })
        .count();
    let reported = v["metrics"]["seeds"][1]["test"]["accuracy"]
        .as_f64()
        .unwrap();
    assert!((correct as f64 / windows.len() as f64 - reported).abs() < 1e-9);
    // The same folder again is refused.
    let o = scensory(&args);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("already holds a run"), "{}", stderr(&o));
}

#[test]
fn train_bad_input_is_a_clear_error() {
    let (tmp, store) = synthetic_store();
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
fn train_refuses_a_device_this_build_lacks_before_writing_anything() {
    let (tmp, store) = synthetic_store();
    let dataset = format!("{}/synth@v1", store.display());
    let out = tmp.path().join("run");
    let run = |device: &str| {
        scensory(&[
            "train",
            "--dataset",
            &dataset,
            "--task",
            "species",
            "--model",
            "mlp",
            "--device",
            device,
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = run("tpu");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("`tpu`: expected cpu, cuda or cuda:N"),
        "{}",
        stderr(&o)
    );
    if cfg!(not(feature = "cuda")) {
        let o = run("cuda:1");
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("device: cuda:1: this build has no GPU backend; build with `cargo build --release --features cuda`"),
            "{}",
            stderr(&o)
        );
    }
    assert!(!out.exists(), "nothing is written");
}

#[test]
fn train_distance_prints_per_species_metrics() {
    let (tmp, store) = synthetic_store();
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
    assert!(text.contains("1 seed(s) trained in "), "{text}");
}

/// Writes the synthetic `synth@v1` into `store` and a copy of it as `synth@v2` (the retraining
/// case: a new version, the same sticky test trials).
fn store_with_two_versions(store: &std::path::Path) {
    let v1 = scensory_train::synthetic::Synthetic::default()
        .write(store)
        .unwrap();
    let v2 = store.join("synth/v0002");
    let copy = Command::new("cp")
        .arg("-r")
        .arg(&v1)
        .arg(&v2)
        .status()
        .unwrap();
    assert!(copy.success());
    let manifest = std::fs::read_to_string(v1.join("manifest.json")).unwrap();
    assert!(manifest.contains("\"version\": 1,"));
    std::fs::write(
        v2.join("manifest.json"),
        manifest.replacen("\"version\": 1,", "\"version\": 2,", 1),
    )
    .unwrap();
}

#[test]
fn train_compare_puts_two_versions_side_by_side_and_refuses_other_test_trials() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    store_with_two_versions(&store);
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    train_rf(&format!("{}/synth@v1", store.display()), "860,6265", &a);
    train_rf(&format!("{}/synth@v2", store.display()), "860,6265", &b);
    let (a_s, b_s) = (a.to_str().unwrap(), b.to_str().unwrap());

    let o = scensory(&["train", "compare", a_s, b_s]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    for want in [
        "different dataset versions: A synth@v1, B synth@v2",
        "accuracy",
        "macro_f1",
        "B - A",
        // The same data and seeds: the same forests, a difference of zero.
        "verdict (accuracy, paired by seed): no clear difference",
    ] {
        assert!(out.contains(want), "{want} missing from\n{out}");
    }
    let o = scensory(&["train", "compare", a_s, b_s, "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["comparison"]["a"]["version"], 1);
    assert_eq!(v["comparison"]["b"]["version"], 2);
    assert_eq!(v["comparison"]["rows"][0]["difference"], 0.0);
    assert_eq!(v["comparison"]["verdict"], "no_clear_difference");

    // Another dataset: two species, so other classes and a test trial only A has.
    let other = tmp.path().join("other");
    scensory_train::synthetic::Synthetic {
        species: vec!["alpha".into(), "beta".into()],
        ..Default::default()
    }
    .write(&other)
    .unwrap();
    let c = tmp.path().join("c");
    train_rf(&format!("{}/synth@v1", other.display()), "860", &c);
    let o = scensory(&["train", "compare", a_s, c.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("the classes differ"), "{err}");
    // Nothing in common: the synthetic trials of another dataset are other recordings.
    for want in [
        "no test trial was scored by both runs from the same recording",
        "test trial test-alpha left out: a different recording in each",
        "test trial test-gamma left out: only in A",
    ] {
        assert!(err.contains(want), "{want} missing from {err}");
    }
    // A folder that holds no run is an error naming run.json.
    let o = scensory(&["train", "compare", a_s, tmp.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("run.json"), "{}", stderr(&o));
    // Training still needs its flags; clap says which (usage error).
    let o = scensory(&["train", "--task", "species"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--dataset"), "{}", stderr(&o));
}

#[test]
fn predict_applies_a_run_to_a_parquet_file_and_names_what_is_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    let version = scensory_train::synthetic::Synthetic::default()
        .write(&store)
        .unwrap();
    let run = tmp.path().join("mlp");
    let o = scensory(&[
        "train",
        "--dataset",
        &format!("{}/synth@v1", store.display()),
        "--task",
        "species",
        "--model",
        "mlp",
        "--seeds",
        "860,6265",
        "--epochs",
        "3",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let input = version.join("windows_single/split=test/part-test.parquet");
    let (run_s, input_s) = (run.to_str().unwrap(), input.to_str().unwrap());

    let o = scensory(&["predict", "--model", run_s, "--input", input_s, "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["seed"], 860);
    let windows = v["windows"].as_array().unwrap();
    assert_eq!(windows.len(), 48);
    let first = &windows[0];
    assert_eq!(first["trial_id"], "test-alpha");
    // The synthetic version is written through the store's writer, so its rows carry the
    // build's window ids (`<trial>/a<array>/<n>`).
    assert_eq!(first["window_id"], "test-alpha/a0/00000");
    assert_eq!(first["top"].as_array().unwrap().len(), 2);
    let p = first["probability"].as_f64().unwrap();
    assert!(p > 1.0 / 3.0 && p <= 1.0, "{p}");
    assert_eq!(first["top"][0][0], first["class"]);
    // On the run's own test split the predictions score exactly what training reported for
    // the seed: the same weights on identically scaled inputs.
    let correct = windows
        .iter()
        .filter(|w| {
            w["trial_id"].as_str().unwrap() == format!("test-{}", w["class"].as_str().unwrap())
        })
        .count();
    let metrics: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).unwrap()).unwrap();
    let reported = metrics["seeds"][0]["test"]["accuracy"].as_f64().unwrap();
    assert!(
        (correct as f64 / 48.0 - reported).abs() < 1e-9,
        "{correct} of 48 against {reported}"
    );

    let o = scensory(&[
        "predict", "--model", run_s, "--input", input_s, "--seed", "6265",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(out.contains("seed 6265): 48 window(s)"), "{out}");
    assert!(out.contains("test-gamma"), "{out}");

    // A seed the run does not have.
    let o = scensory(&[
        "predict", "--model", run_s, "--input", input_s, "--seed", "5",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("seed 5 is not in the run") && stderr(&o).contains("860, 6265"),
        "{}",
        stderr(&o)
    );
    // A truncated recording is named; a file that is neither Parquet nor MCAP says so.
    let mcap = tmp.path().join("trial.mcap");
    std::fs::write(&mcap, b"\x89MCAP0\r\n").unwrap();
    let o = scensory(&[
        "predict",
        "--model",
        run_s,
        "--input",
        mcap.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("trial.mcap"), "{}", stderr(&o));
    let csv = tmp.path().join("windows.csv");
    std::fs::write(&csv, b"trial_id,features\n").unwrap();
    let o = scensory(&[
        "predict",
        "--model",
        run_s,
        "--input",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("windows.csv: neither Parquet nor MCAP"),
        "{}",
        stderr(&o)
    );
    // Corrupt weights: refused by their hash in run.json, and (a run from before the hashes)
    // by the weights' own format.
    let weights = run.join("seed-860/model.bpk");
    std::fs::write(&weights, b"garbage").unwrap();
    let o = scensory(&["predict", "--model", run_s, "--input", input_s]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("seed-860/model.bpk: altered since the run wrote it"),
        "{}",
        stderr(&o)
    );
    forget_weight_hashes(&run);
    let o = scensory(&["predict", "--model", run_s, "--input", input_s]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("seed-860/model.bpk: not a weights file"),
        "{}",
        stderr(&o)
    );
    // No run here.
    let o = scensory(&[
        "predict",
        "--model",
        tmp.path().to_str().unwrap(),
        "--input",
        input_s,
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("run.json"), "{}", stderr(&o));
}

#[test]
fn multi_array_runs_train_predict_and_refuse_a_dataset_without_them() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("store");
    let version = scensory_train::synthetic::Synthetic::default()
        .write(&store)
        .unwrap();
    let run = tmp.path().join("multi");
    let train = |dataset: &str, out: &std::path::Path| {
        scensory(&[
            "train",
            "--dataset",
            dataset,
            "--task",
            "multi-species",
            "--seeds",
            "860",
            "--epochs",
            "2",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = train(&format!("{}/synth@v1", store.display()), &run);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("Scensory on multi-species"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );

    // predict reads the multi-array layout and scores what training reported.
    let input = version.join("windows_multi/split=test/part-test.parquet");
    let run_s = run.to_str().unwrap();
    let o = scensory(&[
        "predict",
        "--model",
        run_s,
        "--input",
        input.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let windows = v["windows"].as_array().unwrap();
    assert_eq!(windows.len(), 48);
    let correct = windows
        .iter()
        .filter(|w| {
            w["trial_id"].as_str().unwrap() == format!("test-{}", w["class"].as_str().unwrap())
        })
        .count();
    let metrics: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).unwrap()).unwrap();
    let reported = metrics["seeds"][0]["test"]["accuracy"].as_f64().unwrap();
    assert!((correct as f64 / 48.0 - reported).abs() < 1e-9);

    // Single-array windows do not fit a multi-array model.
    let single = version.join("windows_single/split=test/part-test.parquet");
    let o = scensory(&[
        "predict",
        "--model",
        run_s,
        "--input",
        single.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o)
            .contains("30 steps x 1 arrays x 9 channels, but the model takes 30 steps x 6 arrays"),
        "{}",
        stderr(&o)
    );

    // A dataset version without multi-array windows: the task it lacks is named.
    let bare = tmp.path().join("bare");
    scensory_train::synthetic::Synthetic {
        multi: false,
        ..Default::default()
    }
    .write(&bare)
    .unwrap();
    let o = train(
        &format!("{}/synth@v1", bare.display()),
        &tmp.path().join("r2"),
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("has no windows_multi rows in split train"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn train_ablate_tabulates_the_drop_per_channel() {
    let (tmp, store) = synthetic_store();
    let out = tmp.path().join("ablate");
    let o = scensory(&[
        "train",
        "ablate",
        "--dataset",
        &format!("{}/synth@v1", store.display()),
        "--task",
        "direction",
        "--model",
        "rf",
        "--seeds",
        "860",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let rows: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.trim_start().starts_with("without"))
        .skip(1)
        .take(9)
        .collect();
    assert!(rows[0].trim_start().starts_with("humidity"), "{text}");
    assert!(
        stderr(&o).contains("== run 10 of 10: without temperature"),
        "{}",
        stderr(&o)
    );
    assert!(out.join("ablation.json").exists() && out.join("without-mq3/run.json").exists());
    // The arguments a run needs are required here too.
    let o = scensory(&["train", "ablate", "--task", "species"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--dataset"), "{}", stderr(&o));
}

/// Makes the run at `run` look like one from before run.json recorded its weights' hashes.
fn forget_weight_hashes(run: &std::path::Path) {
    let record = run.join("run.json");
    let mut json: Value = serde_json::from_str(&std::fs::read_to_string(&record).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("weights");
    std::fs::write(&record, serde_json::to_string_pretty(&json).unwrap()).unwrap();
}

/// `train --task TASK --model rf` on `dataset` into `out`, with `extra` flags.
fn train_rf_task(dataset: &str, task: &str, out: &std::path::Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--dataset",
        dataset,
        "--task",
        task,
        "--model",
        "rf",
        "--seeds",
        "860",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    scensory(&args)
}

#[test]
fn train_checks_the_version_against_its_manifest_before_training() {
    let (tmp, store) = synthetic_store();
    let dataset = format!("{}/synth@v1", store.display());
    let part = store.join("synth/v0001/windows_single/split=train");
    let file = part.join("part-train.parquet");
    let pristine = std::fs::read(&file).unwrap();
    let refused = |o: &Output, what: &str| {
        assert_eq!(o.status.code(), Some(1), "{}", stderr(o));
        let e = stderr(o);
        assert!(
            e.contains("does not match its manifest")
                && e.contains(what)
                && e.contains("--no-verify"),
            "{e}"
        );
    };
    // An extra file dropped into split=train.
    let extra = part.join("extra.parquet");
    std::fs::write(&extra, &pristine).unwrap();
    let o = train_rf_task(&dataset, "species", &tmp.path().join("a"), &[]);
    refused(&o, "split=train/extra.parquet: not in the manifest");
    std::fs::remove_file(&extra).unwrap();
    // One flipped byte.
    let mut flipped = pristine.clone();
    let middle = flipped.len() / 2;
    flipped[middle] ^= 0x40;
    std::fs::write(&file, &flipped).unwrap();
    let o = train_rf_task(&dataset, "species", &tmp.path().join("b"), &[]);
    refused(&o, "split=train/part-train.parquet: altered");
    // Past the check on purpose: an error or a run, never a panic.
    let o = train_rf_task(&dataset, "species", &tmp.path().join("c"), &["--no-verify"]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    // A deleted file.
    std::fs::remove_file(&file).unwrap();
    let o = train_rf_task(&dataset, "species", &tmp.path().join("d"), &[]);
    refused(&o, "split=train/part-train.parquet: missing");
    assert!(!tmp.path().join("d").exists(), "nothing written");
    // Restored, it trains, and the run says its files were checked; --no-verify says not.
    std::fs::write(&file, &pristine).unwrap();
    for (out, flags, checked) in [("e", &[][..], true), ("f", &["--no-verify"][..], false)] {
        let run = tmp.path().join(out);
        let o = train_rf_task(&dataset, "species", &run, flags);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let record: Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("run.json")).unwrap()).unwrap();
        assert_eq!(record["config"]["verify_dataset"], checked);
        let report = std::fs::read_to_string(run.join("report.md")).unwrap();
        let said = if checked {
            "its files checked against it"
        } else {
            "its files NOT checked against it"
        };
        assert!(report.contains(said), "{report}");
        assert!(
            record["weights"]["seed-860/model.rf.json"]
                .as_str()
                .is_some_and(|h| h.len() == 64),
            "{record}"
        );
    }
}

#[test]
fn a_seed_listed_twice_is_refused_before_anything_trains() {
    let (tmp, store) = synthetic_store();
    let run = tmp.path().join("run");
    let o = scensory(&[
        "train",
        "--dataset",
        &format!("{}/synth@v1", store.display()),
        "--task",
        "species",
        "--model",
        "rf",
        "--seeds",
        "1,1",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("seed 1 is listed twice"),
        "{}",
        stderr(&o)
    );
    assert!(!run.exists());
}

#[test]
fn predict_refuses_a_forest_that_is_not_the_runs() {
    let (tmp, store) = synthetic_store();
    let dataset = format!("{}/synth@v1", store.display());
    let (species, direction) = (tmp.path().join("species"), tmp.path().join("direction"));
    for (task, out) in [("species", &species), ("direction", &direction)] {
        let o = train_rf_task(&dataset, task, out, &[]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    let input = store.join("synth/v0001/windows_single/split=test/part-test.parquet");
    let forest = "seed-860/model.rf.json";
    std::fs::copy(direction.join(forest), species.join(forest)).unwrap();
    let predict = || {
        scensory(&[
            "predict",
            "--model",
            species.to_str().unwrap(),
            "--input",
            input.to_str().unwrap(),
        ])
    };
    let o = predict();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("model.rf.json: altered since the run wrote it"),
        "{}",
        stderr(&o)
    );
    // A run from before weights were hashed: the forest's classes give it away.
    forget_weight_hashes(&species);
    let o = predict();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("not this run's forest"),
        "{}",
        stderr(&o)
    );
}
