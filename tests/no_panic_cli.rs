//! Issue 22, item 6, against the binary: a closed stdout is a quiet exit (not "failed printing
//! to stdout: Broken pipe", exit 101), and every count or size a flag or file sets is bounded
//! with a clear error before anything large is allocated.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{BIN, example, scensory, text};
use std::process::{Command, Stdio};

/// Runs `scensory ARGS` with its stdout closed from the start (as `| head -0` would leave it):
/// every line it prints meets a broken pipe. Returns the exit code and stderr.
fn with_stdout_closed(args: &[&str]) -> (Option<i32>, String) {
    let mut child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    (o.status.code(), text(&o.stderr))
}

#[test]
fn a_reader_that_goes_away_ends_the_command_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    scensory_train::synthetic::Synthetic::default()
        .write(&store)
        .unwrap();
    let run = dir.path().join("run");
    let o = scensory(&[
        "train",
        "--dataset",
        &format!("{}/synth@v1", store.display()),
        "--task",
        "species",
        "--model",
        "rf",
        "--seeds",
        "860",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let input = store.join("synth/v0001/windows_single/split=test/part-test.parquet");
    let campaign = example("campaign.toml");
    let store_s = store.to_str().unwrap();
    let commands: Vec<Vec<&str>> = vec![
        vec!["plan", campaign.to_str().unwrap()],
        vec!["plan", campaign.to_str().unwrap(), "--json"],
        vec!["waypoints", "--count", "5"],
        vec!["dataset", "list", "--store", store_s],
        vec!["dataset", "show", "synth@v1", "--store", store_s],
        vec![
            "predict",
            "--model",
            run.to_str().unwrap(),
            "--input",
            input.to_str().unwrap(),
        ],
    ];
    for args in commands {
        let (code, err) = with_stdout_closed(&args);
        assert_eq!(code, Some(0), "{args:?}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn counts_a_flag_sets_are_bounded() {
    // (arguments, exit code, what stderr says)
    let cases: [(&[&str], i32, &str); 7] = [
        (
            &["waypoints", "--count", "18446744073709551615"],
            2,
            "not in 1..=1000",
        ),
        (&["waypoints", "--count", "100000000"], 2, "not in 1..=1000"),
        (&["waypoints", "--count", "0"], 2, "not in 1..=1000"),
        (
            &["waypoints", "--generator", "grid", "--spacing", "1e-9"],
            2,
            "at least 0.01 m",
        ),
        (
            &["waypoints", "--generator", "grid", "--spacing", "0.01"],
            1,
            "lattice points, more than 20000",
        ),
        (
            &[
                "train",
                "--dataset",
                "s/x@v1",
                "--task",
                "species",
                "--out",
                "r",
                "--epochs",
                "1000000",
            ],
            2,
            "not in 1..=100000",
        ),
        (
            &["demo", "--out", "d", "--epochs", "0"],
            2,
            "not in 1..=100000",
        ),
    ];
    for (args, code, says) in cases {
        let o = scensory(args);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {}", text(&o.stderr));
        assert!(
            text(&o.stderr).contains(says),
            "{args:?}: {}",
            text(&o.stderr)
        );
    }
    let heights: Vec<String> = (0..51)
        .map(|i| format!("{:.3}", 0.1 + 0.001 * f64::from(i)))
        .collect();
    let o = scensory(&[
        "waypoints",
        "--generator",
        "grid",
        "--heights",
        &heights.join(","),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("1 to 50 heights"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn counts_a_dataset_config_sets_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("dataset.toml");
    // The configuration is checked before any recording is read.
    let recordings = dir.path().join("recordings");
    std::fs::create_dir_all(&recordings).unwrap();
    std::fs::write(recordings.join("never-read.mcap"), b"").unwrap();
    let cases = [
        (
            "[preprocess]\nbaseline_samples = 18446744073709551615\n",
            "preprocess.baseline_samples: must be 1 to 600",
        ),
        (
            "[preprocess]\nmean_samples = 100000\n",
            "preprocess.mean_samples: must be 1 to 600",
        ),
        (
            "[preprocess]\nsavgol_window = 100001\n",
            "preprocess.savgol_window: must be 3 to 600",
        ),
        (
            "[preprocess]\nmax_gap_s = 1e300\n",
            "preprocess.max_gap_s: must be 0 to 60 s",
        ),
        (
            "[windows]\nlength = 1000000\n",
            "windows.length: must be 1 to 6000",
        ),
        (
            "[windows]\nstable_window_s = 1e30\n",
            "stable_window_s must be 0 to 3600",
        ),
        (
            "[split.test]\nby = \"days\"\ndays = [0]\n",
            "day 0 (campaign days count from 1)",
        ),
    ];
    for (toml, says) in cases {
        std::fs::write(&config, toml).unwrap();
        let o = scensory(&[
            "dataset",
            "build",
            "--recordings",
            recordings.to_str().unwrap(),
            "--store",
            dir.path().join("store").to_str().unwrap(),
            "--name",
            "x",
            "--config",
            config.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(1), "{toml}: {}", text(&o.stderr));
        let err = text(&o.stderr);
        assert!(
            err.contains("dataset.toml") && err.contains(says),
            "{toml}: {err}"
        );
    }
}
