//! Issue 22, item 7, against the binary: the dead ends (a run that died before it opened its
//! journal, a species the twin cannot run, a full disk) now say what happened and what to do,
//! and what was silently accepted (a test day 0, a splits file of unknown trials, a version
//! without validation windows, a deleted recording, a rig yawed 1e300 degrees, a device as the
//! rig file) is refused or warned of.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{example, scensory, scensory_with_file_limit, text};
use serde_json::Value;
use std::path::Path;

/// `collect CAMPAIGN --out OUT --sim --unattended` plus `extra`.
fn collect(campaign: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "collect",
        campaign.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--sim",
        "--unattended",
    ];
    args.extend_from_slice(extra);
    scensory(&args)
}

/// The small simulated campaign, rewritten by `edit`, in `dir` (its rig named by full path).
fn campaign_like_sim(dir: &Path, edit: impl Fn(String) -> String) -> std::path::PathBuf {
    let text = std::fs::read_to_string(example("campaign-sim.toml")).unwrap();
    let rig = example("rig.toml");
    let text = text.replace(
        "rig = \"rig.toml\"",
        &format!("rig = \"{}\"", rig.display()),
    );
    let file = dir.join("campaign.toml");
    std::fs::write(&file, edit(text)).unwrap();
    file
}

#[test]
fn a_run_that_died_before_its_journal_had_an_entry_starts_afresh() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = example("campaign-sim.toml");
    for resume in [false, true] {
        let out = dir.path().join(format!("c-{resume}"));
        std::fs::create_dir_all(out.join("recordings")).unwrap();
        std::fs::write(out.join("journal.jsonl"), b"").unwrap();
        std::fs::write(out.join("plan.json"), b"{\"camp").unwrap();
        let extra: &[&str] = if resume { &["--resume"] } else { &[] };
        let o = collect(&campaign, &out, extra);
        assert_eq!(
            o.status.code(),
            Some(0),
            "resume {resume}: {}",
            text(&o.stderr)
        );
        let status = scensory(&["campaign", "status", out.to_str().unwrap(), "--json"]);
        let v: Value = serde_json::from_slice(&status.stdout).unwrap();
        assert_eq!(v["completed"], 6, "{v}");
    }
}

#[test]
fn a_species_the_twin_does_not_model_is_refused_by_plan_and_before_a_simulated_collect() {
    let dir = tempfile::tempdir().unwrap();
    let unknown = |t: String| t.replace("id = \"x510\"", "id = \"x999\"");
    // With a [sim] table the campaign is meant for the twin: `plan` refuses it.
    let with_sim = campaign_like_sim(dir.path(), unknown);
    let o = scensory(&["plan", with_sim.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("species[0].id: the simulator cannot run it: unknown species `x999`"),
        "{err}"
    );
    // Without one it plans (a real rig collects any species); a simulated collect refuses it
    // before it touches the folder, with no --resume to suggest.
    let without_sim = campaign_like_sim(dir.path(), |t| {
        unknown(t).replace("[sim]\ndifficulty = 0.5\n", "")
    });
    let o = scensory(&["plan", without_sim.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let out = dir.path().join("c");
    let o = collect(&without_sim, &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("unknown species `x999`") && !err.contains("--resume"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
}

#[test]
fn a_full_disk_during_collect_says_so_and_a_resume_finishes_the_campaign() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    let campaign = example("campaign-sim.toml");
    let limited = scensory_with_file_limit(
        256,
        &[
            "collect",
            campaign.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--sim",
            "--unattended",
        ],
    );
    assert_eq!(limited.status.code(), Some(1), "{}", text(&limited.stderr));
    let err = text(&limited.stderr);
    assert!(
        err.contains("no space left on device")
            && err.contains("d01-s01.mcap.part")
            && err.contains("--resume"),
        "{err}"
    );
    let o = collect(&campaign, &out, &["--resume"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert!(out.join("recordings/d01-s01.mcap").exists());
}

#[test]
fn campaign_status_verify_finds_deleted_and_altered_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    let o = collect(&example("campaign-sim.toml"), &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let out_s = out.to_str().unwrap();
    let o = scensory(&["campaign", "status", out_s, "--verify"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("all 6 completed recordings match the journal"),
        "{}",
        text(&o.stdout)
    );
    std::fs::remove_file(out.join("recordings/d01-s01.mcap")).unwrap();
    let altered = out.join("recordings/d01-s02.mcap");
    let mut bytes = std::fs::read(&altered).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 1;
    std::fs::write(&altered, bytes).unwrap();
    let o = scensory(&["campaign", "status", out_s, "--verify"]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o.stderr));
    let report = text(&o.stdout);
    assert!(
        report.contains("recordings/d01-s01.mcap: MISSING")
            && report.contains("recordings/d01-s02.mcap: ALTERED")
            && report.contains("2 of 6 completed recordings do NOT match"),
        "{report}"
    );
    let o = scensory(&["campaign", "status", out_s, "--verify", "--json"]);
    assert_eq!(o.status.code(), Some(5));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["trials"][0]["recording"]["check"], "missing");
    assert_eq!(v["trials"][1]["recording"]["check"], "altered");
    assert_eq!(v["trials"][2]["recording"]["check"], "intact");
    // Without --verify, status stays a quick read of the journal.
    let o = scensory(&["campaign", "status", out_s]);
    assert_eq!(o.status.code(), Some(0));
}

#[test]
fn splits_that_name_nothing_or_leave_a_split_empty_are_refused_or_warned_of() {
    let dir = tempfile::tempdir().unwrap();
    let recordings = dir.path().join("c");
    let o = collect(&example("campaign-sim.toml"), &recordings, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let store = dir.path().join("store");
    let build = |extra: &[&str]| {
        let mut args = vec![
            "dataset",
            "build",
            "--recordings",
            recordings.to_str().unwrap(),
            "--store",
            store.to_str().unwrap(),
            "--name",
            "x",
        ];
        args.extend_from_slice(extra);
        scensory(&args)
    };
    let o = build(&["--test-days", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    // Day 9 of a two-day campaign, and no validation: published, with a warning each.
    let o = build(&["--test-days", "2,9", "--validation-fraction", "0"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("warning: split.test.days: no input trial is of day 9"),
        "{err}"
    );
    assert!(
        err.contains(
            "warning: no validation windows in this version, so `scensory train` will refuse it"
        ),
        "{err}"
    );
    // The README's example gives validation windows: its only warning is that the two-day
    // campaign's test day holds one trial of each species.
    let o = build(&[
        "--test-days",
        "2",
        "--validate-by",
        "windows",
        "--no-parent",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning")).collect();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].starts_with(
            "warning: the test split holds a single trial of species p513, t508, x510"
        ),
        "{warnings:?}"
    );
    // With --strict, a warning publishes nothing.
    let o = build(&[
        "--test-days",
        "2",
        "--validate-by",
        "windows",
        "--no-parent",
        "--strict",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("strict build stopped, nothing published"),
        "{}",
        text(&o.stderr)
    );
    // A splits file naming trials the recordings do not have.
    let splits = dir.path().join("splits.json");
    std::fs::write(
        &splits,
        r#"{"format": 1, "trials": {"sim-demo.d01-s01": "test", "d09-s01": "test", "typo": "train"}}"#,
    )
    .unwrap();
    let o = build(&[
        "--splits",
        splits.to_str().unwrap(),
        "--validate-by",
        "windows",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains(
            "the splits file names 2 trial(s) that are not among the inputs: d09-s01, typo"
        ),
        "{err}"
    );
}

#[test]
fn a_rig_file_yawed_past_a_turn_or_that_is_a_device_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let rig = std::fs::read_to_string(example("rig.toml")).unwrap();
    let line = rig
        .lines()
        .find(|l| l.trim_start().starts_with("base_yaw_deg"))
        .unwrap();
    let yawed = dir.path().join("rig.toml");
    std::fs::write(&yawed, rig.replace(line, "base_yaw_deg = 1e300")).unwrap();
    let o = scensory(&["waypoints", "--rig", yawed.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("arm.base_yaw_deg: must be -360 to 360 degrees, got 1e300"),
        "{}",
        text(&o.stderr)
    );
    for (path, says) in [
        ("/dev/zero", "not a regular file"),
        ("/tmp", "not a regular file"),
        ("/nonexistent/rig.toml", "No such file"),
    ] {
        let o = scensory(&["waypoints", "--rig", path]);
        assert_eq!(o.status.code(), Some(1), "{path}: {}", text(&o.stderr));
        assert!(
            text(&o.stderr).contains(says),
            "{path}: {}",
            text(&o.stderr)
        );
    }
}
