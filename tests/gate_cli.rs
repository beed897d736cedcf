//! The baseline gate over a long day (the binary end to end, day 1 of `examples/campaign.toml`
//! on the twin, ten trials): against the morning's clean-air reference the late trials fail on
//! offset alone, as the boards' MOx baselines creep with their warm-up; against the last
//! passing baseline, with the day's drift budgeted, every trial runs. The adaptive purge
//! journals each choice, and `campaign status` shows purge and drift.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{campaign_variant, collect_sim, scensory, text};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// `examples/campaign.toml` with its `reference` and purge `mode` lines replaced by
/// `reference` and `mode`, collected for day 1 into `dir/name`; the collect summary.
fn day_one(dir: &Path, name: &str, reference: &str, mode: &str) -> (PathBuf, Value) {
    let file = campaign_variant(
        "campaign.toml",
        dir,
        name,
        &[
            (
                "reference = \"last_pass\"",
                &format!("reference = \"{reference}\""),
            ),
            ("mode = \"fixed\"", &format!("mode = \"{mode}\"")),
        ],
    );
    let out = dir.join(name);
    let o = collect_sim(&file, &out, &["--day", "1", "--json"]);
    (out, serde_json::from_slice(&o.stdout).unwrap())
}

#[test]
fn the_last_pass_reference_runs_the_late_trials_the_mornings_skips() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();

    // The morning's reference for the whole day: the late slots fail on offset (on the retuned
    // twin, s07-s10), and only late ones.
    let (_, before) = day_one(dir, "day", "day", "fixed");
    let skipped: Vec<&str> = before["skipped"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert!(skipped.contains(&"d01-s10"), "{before}");
    assert!(
        skipped.iter().all(|s| s >= &"d01-s06"),
        "an early trial was skipped: {before}"
    );

    // The default, the last pass, with the adaptive purge: all ten run.
    let (out, after) = day_one(dir, "last", "last_pass", "adaptive");
    assert_eq!(after["completed"].as_array().unwrap().len(), 10, "{after}");
    assert!(after["skipped"].as_array().unwrap().is_empty(), "{after}");

    // Each attempt's purge choice is journaled; the day's first is the shortest purge.
    let journal = std::fs::read_to_string(out.join("journal.jsonl")).unwrap();
    let chosen: Vec<f64> = journal
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|e| e["state"] == "started")
        .map(|e| e["purge_s"].as_f64().unwrap())
        .collect();
    assert_eq!(chosen.len(), 10);
    assert_eq!(chosen[0], 300.0);
    assert!(chosen.iter().all(|&s| (300.0..=1800.0).contains(&s)));

    // Status: each trial's purge and the day's drift, within the budget of 4 offset bounds,
    // and 0 for the day's first pass, which sets the reference.
    let o = scensory(&["campaign", "status", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let s: Value = serde_json::from_slice(&o.stdout).unwrap();
    let trials: Vec<&Value> = s["trials"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["day"] == 1)
        .collect();
    let drift: Vec<f64> = trials
        .iter()
        .map(|t| t["qc"]["day_drift"].as_f64().unwrap())
        .collect();
    assert_eq!(drift[0], 0.0);
    assert!(drift.iter().all(|&d| (0.0..=4.0).contains(&d)), "{drift:?}");
    assert!(
        drift.iter().any(|&d| d > 0.5),
        "the day's baseline crept: {drift:?}"
    );
    assert!(
        trials
            .iter()
            .all(|t| t["qc"]["purge_s"].as_f64() >= Some(300.0))
    );
    let o = scensory(&["campaign", "status", out.to_str().unwrap()]);
    let table = text(&o.stdout);
    assert!(
        table.contains("purge") && table.contains("drift"),
        "{table}"
    );
}
