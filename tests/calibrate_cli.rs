//! `scensory sim calibrate` end to end on a campaign small enough for CI (two days of the
//! default campaign, two folds): every figure is computed (the guards among them), the JSON
//! carries what scripts read, the exit code says whether every figure is in its band, the
//! twin's spatial information shows on this fixed seed (six arrays beat one on direction, the
//! nearest array reads strongest far more often than a random one), and a second run on the
//! same folder resumes rather than collecting again, and judges the version it built.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{scensory, text};
use serde_json::Value;

#[test]
fn a_tiny_calibration_computes_every_figure_and_judges_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cal");
    let args = [
        "sim",
        "calibrate",
        "--trials",
        "20",
        "--folds",
        "2",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    let o = scensory(&args);
    let code = o.status.code();
    assert!(
        code == Some(0) || code == Some(5),
        "exit {code:?}: {}",
        text(&o.stderr)
    );
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let report = &v["report"];
    assert_eq!(report["trials"], 20);
    let figures = report["figures"].as_array().unwrap();
    let key = |k: &str| {
        figures
            .iter()
            .find(|f| f["key"] == k)
            .unwrap_or_else(|| panic!("no figure {k}"))
    };
    for k in [
        "single_species",
        "single_direction",
        "multi_species",
        "multi_direction",
        "nearest_array",
        "nearest_array_raw",
        "distance_mae",
        "guard_baseline",
        "guard_climate",
        "guard_array",
        "guard_time",
        "guard_magnitude",
        "confusion_structure",
        "oracle_species",
        "mox_p99",
        "hcho_max",
        "rh_min",
        "t_max",
        "rise_s",
    ] {
        let f = key(k);
        let value = f["value"].as_f64();
        assert!(value.is_some_and(f64::is_finite), "{k}: {f}");
        assert!(f["band"]["kind"].is_string(), "{k}: {f}");
    }
    // Accuracies are percentages, the distance an MAE in metres below the room's size.
    for k in ["single_species", "guard_array", "oracle_species"] {
        let v = key(k)["value"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&v), "{k}: {v}");
    }
    // Seed 3, 20 trials, on the retuned twin with balanced waypoints: direction 39.8 % from
    // one array (the textured forest; 32.0 % on static features), 51.1 % from six; the nearest
    // array reads strongest 62.9 % of the time, each on its own scale (67.5 % raw), against
    // 28.1 % for a random one. A twin whose
    // arrays all read the same air would fail both.
    let at = |k: &str| key(k)["value"].as_f64().unwrap();
    let single = at("single_direction");
    let multi = at("multi_direction");
    assert!(multi >= single + 8.0, "six arrays {multi} vs one {single}");
    let nearest = key("nearest_array");
    let floor = nearest["floor"].as_f64().unwrap();
    assert!(at("nearest_array") >= floor + 25.0, "nearest {nearest}");
    let mae = key("distance_mae")["value"].as_f64().unwrap();
    assert!(mae > 0.0 && mae < 1.0, "{mae}");
    // Each banded model figure is the best of its reference models, every one computed.
    for task in ["single_species", "single_direction", "multi_direction"] {
        let models: Vec<f64> = ["forest", "composition", "textured", "logistic"]
            .iter()
            .map(|m| at(&format!("{task}_{m}")))
            .collect();
        assert_eq!(
            at(task),
            models.iter().copied().fold(f64::MIN, f64::max),
            "{task}"
        );
    }
    // The accuracies the bands judge carry their interval over the trials, around them.
    for task in [
        "single_species",
        "single_direction",
        "multi_species",
        "multi_direction",
    ] {
        let i = &key(task)["interval"];
        let (lo, hi) = (i[0].as_f64().unwrap(), i[1].as_f64().unwrap());
        assert!(
            lo <= at(task) && at(task) <= hi && hi - lo > 1.0,
            "{task}: {i}"
        );
    }
    assert!(key("single_direction_forest").get("interval").is_none());
    let forests = [at("distance_mae_forest"), at("distance_mae_textured")];
    assert_eq!(mae, forests[0].min(forests[1]));
    // The exit code is the verdict over the judged figures.
    let all_pass = figures.iter().all(|f| {
        f["band"]["kind"] == "reported" || {
            let v = f["value"].as_f64().unwrap();
            match f["band"]["kind"].as_str().unwrap() {
                "within" => {
                    v >= f["band"]["lo"].as_f64().unwrap() && v <= f["band"]["hi"].as_f64().unwrap()
                }
                "at_least" => v >= f["band"]["lo"].as_f64().unwrap(),
                _ => v <= f["band"]["hi"].as_f64().unwrap(),
            }
        }
    });
    assert_eq!(v["passed"], all_pass);
    assert_eq!(code, Some(if all_pass { 0 } else { 5 }));
    // The calibration campaign and its dataset are kept.
    assert!(out.join("calibration.toml").is_file());
    assert!(out.join("campaign/journal.jsonl").is_file());

    // Again on the same folder: nothing left to collect, the same figures.
    let again = scensory(&args);
    let w: Value = serde_json::from_slice(&again.stdout).unwrap();
    assert!(
        text(&again.stderr).contains("0 trials to run"),
        "{}",
        text(&again.stderr)
    );
    // ... and no second, identical version of the dataset: the first is judged again.
    assert!(
        text(&again.stderr).contains("calibration@v1 is already built from these"),
        "{}",
        text(&again.stderr)
    );
    let versions: Vec<_> = std::fs::read_dir(out.join("datasets/calibration"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('v'))
        .collect();
    assert_eq!(versions.len(), 1);
    assert_eq!(w["report"]["figures"], report["figures"]);
}

#[test]
fn a_campaign_that_is_not_one_is_refused_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "[schedule]\ntrials_per_day = \"ten\"\n").unwrap();
    let o = scensory(&[
        "sim",
        "calibrate",
        "--campaign",
        bad.to_str().unwrap(),
        "--out",
        tmp.path().join("cal").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("trials_per_day"),
        "{err}"
    );
}
