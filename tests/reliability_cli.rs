//! The reliability reproductions of issue 22, against the binary: two writers on one campaign
//! folder, a build that runs out of file space, identifiers that would be paths, a store with a
//! dead builder's lock and a damaged version. Each once gave a wrong answer or a wedged folder.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{BIN, example, scensory, scensory_with_file_limit, text};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Collects the small simulated campaign into `out` (unattended, as fast as it goes).
fn collect(out: &Path) {
    let campaign = example("campaign-sim.toml");
    let o = scensory(&[
        "collect",
        campaign.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--sim",
        "--unattended",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
}

#[test]
fn a_second_collect_on_a_running_folder_is_refused_and_a_dead_ones_lock_taken_over() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    let campaign = example("campaign-sim.toml");
    let (campaign, out_s) = (campaign.to_str().unwrap(), out.to_str().unwrap());
    let mut first = Command::new(BIN)
        .args([
            "collect",
            campaign,
            "--out",
            out_s,
            "--sim",
            "--unattended",
            "--speed",
            "100",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let journal = out.join("journal.jsonl");
    let deadline = Instant::now() + Duration::from_secs(60);
    while !std::fs::read_to_string(&journal).is_ok_and(|j| j.contains("\"started\"")) {
        assert!(
            Instant::now() < deadline,
            "the first collect never started a trial"
        );
        assert!(
            first.try_wait().unwrap().is_none(),
            "the first collect ended early"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let before = std::fs::read_to_string(&journal).unwrap();

    // The second is refused before it touches anything, naming the running one.
    let second = scensory(&["collect", campaign, "--out", out_s, "--sim", "--resume"]);
    assert_eq!(second.status.code(), Some(1), "{}", text(&second.stderr));
    let err = text(&second.stderr);
    assert!(
        err.contains("holds the lock") && err.contains(&first.id().to_string()),
        "{err}"
    );
    assert!(
        std::fs::read_to_string(&journal)
            .unwrap()
            .starts_with(&before),
        "the journal is untouched"
    );
    // `campaign status` reads while the run holds the folder.
    let status = scensory(&["campaign", "status", out_s]);
    assert_eq!(status.status.code(), Some(0), "{}", text(&status.stderr));

    // Killed, the first holds nothing: the next session takes its lock over and finishes.
    first.kill().unwrap();
    first.wait().unwrap();
    let resumed = scensory(&["collect", campaign, "--out", out_s, "--sim", "--resume"]);
    assert_eq!(resumed.status.code(), Some(0), "{}", text(&resumed.stderr));
    assert!(
        text(&resumed.stderr).contains("took over the campaign folder's lock"),
        "{}",
        text(&resumed.stderr)
    );
    let status = scensory(&["campaign", "status", out_s, "--json"]);
    let s: Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(s["remaining"], 0, "{s:#}");
    assert!(!out.join(".lock").exists(), "let go at the end");
}

#[test]
fn a_build_that_runs_out_of_file_space_publishes_nothing_and_leaves_no_staging() {
    let dir = tempfile::tempdir().unwrap();
    let recordings = dir.path().join("c");
    collect(&recordings);
    let store = dir.path().join("store");
    // A file-size limit of 64 KiB (SIGXFSZ ignored, so writes fail with EFBIG as on a full
    // disk): the first pass cannot write the trials' samples.
    let limited = scensory_with_file_limit(
        64,
        &[
            "dataset",
            "build",
            "--recordings",
            recordings.to_str().unwrap(),
            "--store",
            store.to_str().unwrap(),
            "--name",
            "x",
            "--test-days",
            "2",
        ],
    );
    assert_eq!(limited.status.code(), Some(1), "{}", text(&limited.stderr));
    let err = text(&limited.stderr);
    assert!(
        err.contains("File too large") && err.contains(".staging-v0001"),
        "the error names the output and its cause: {err}"
    );
    assert!(!err.contains("skipped"), "no input is blamed: {err}");
    let x = store.join("x");
    let left: Vec<String> = std::fs::read_dir(&x)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    assert!(
        left.is_empty(),
        "no version, staging or lock left: {left:?}"
    );
    let list = scensory(&["dataset", "list", "--store", store.to_str().unwrap()]);
    assert!(
        text(&list.stdout).contains("no datasets"),
        "{}",
        text(&list.stdout)
    );
    // With the space back the same build publishes v1.
    let o = scensory(&[
        "dataset",
        "build",
        "--recordings",
        recordings.to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--name",
        "x",
        "--test-days",
        "2",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert!(x.join("v0001").join("manifest.json").exists());
}

#[test]
fn a_build_with_no_usable_input_publishes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file").unwrap();
    let store = dir.path().join("store");
    let o = scensory(&[
        "dataset",
        "build",
        "--recordings",
        junk.to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--name",
        "x",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("nothing published") && err.contains("junk.mcap"),
        "{err}"
    );
    assert!(!store.join("x").join("v0001").exists());
}

#[test]
fn dataset_names_that_would_be_paths_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let recordings = dir.path().join("c");
    collect(&recordings);
    let store = dir.path().join("store");
    for bad in ["../escape", "/abs", "", ".hidden", "a/b", "-x"] {
        let o = scensory(&[
            "dataset",
            "build",
            "--recordings",
            recordings.to_str().unwrap(),
            "--store",
            store.to_str().unwrap(),
            "--name",
            bad,
        ]);
        assert_ne!(o.status.code(), Some(0), "{bad:?} was accepted");
        assert!(
            text(&o.stderr).contains("dataset name") || text(&o.stderr).contains("--name"),
            "{bad:?}: {}",
            text(&o.stderr)
        );
    }
    assert!(!dir.path().join("escape").exists());
    // Nothing but the store's own folder (if any) appeared beside the recordings.
    let beside: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != "c" && n != "store")
        .collect();
    assert!(beside.is_empty(), "{beside:?}");
    // A version reference with such a name is a usage error too.
    let o = scensory(&[
        "dataset",
        "show",
        "../x@v1",
        "--store",
        store.to_str().unwrap(),
    ]);
    assert_ne!(o.status.code(), Some(0));
}

#[test]
fn a_dead_builders_lock_is_taken_over_and_a_damaged_version_is_listed_and_passed_over() {
    let dir = tempfile::tempdir().unwrap();
    let recordings = dir.path().join("c");
    collect(&recordings);
    let store = dir.path().join("store");
    let (rec_s, store_s) = (recordings.to_str().unwrap(), store.to_str().unwrap());
    let build = |extra: &[&str]| {
        let mut args = vec![
            "dataset",
            "build",
            "--recordings",
            rec_s,
            "--store",
            store_s,
            "--name",
            "x",
            "--test-days",
            "2",
        ];
        args.extend_from_slice(extra);
        scensory(&args)
    };
    // A build killed with -9 leaves its pid in the lock file and no OS lock.
    std::fs::create_dir_all(store.join("x")).unwrap();
    std::fs::write(store.join("x").join(".lock"), "999999\n").unwrap();
    let o = build(&[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("took over") && text(&o.stderr).contains("999999"),
        "{}",
        text(&o.stderr)
    );
    // v2, then v2's manifest damaged and an empty v3 folder.
    assert_eq!(build(&[]).status.code(), Some(0));
    std::fs::write(store.join("x/v0002/manifest.json"), "{ not json").unwrap();
    std::fs::create_dir_all(store.join("x/v0003")).unwrap();
    let list = scensory(&["dataset", "list", "--store", store_s]);
    assert_eq!(list.status.code(), Some(0), "{}", text(&list.stderr));
    let out = text(&list.stdout);
    assert!(out.contains("x@v1"), "{out}");
    assert!(
        out.contains("x@v2") && out.contains("x@v3") && out.matches("damaged").count() == 2,
        "{out}"
    );
    // The default parent is the latest version that reads (v1), with a warning for each other.
    let o = build(&[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("x@v3 is damaged") && err.contains("x@v2 is damaged"),
        "{err}"
    );
    let m: Value = serde_json::from_str(
        &std::fs::read_to_string(store.join("x/v0004/manifest.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(m["parent"], "x@v1");
    // Naming a damaged version as the parent is an error that says what to do.
    let o = build(&["--parent", "x@v2"]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains("--parent") && err.contains("--no-parent"),
        "{err}"
    );
}
