//! Many campaigns, one dataset, as a lab retrains (the binary end to end): two campaigns
//! collected on the twin, v1 from the first, v2 from both, the models retrained and compared;
//! then the first campaign recorded again under the same ids. Trial ids name their campaign,
//! splits follow recordings, `diff` names content changes and `compare` scores the common test
//! set only.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{campaign_variant, collect_sim, scensory, text, train_rf};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// `examples/campaign-sim.toml` as campaign `name` with campaign seed `seed`, collected on the
/// twin into `dir/name-seed`; returns that folder.
fn collect(dir: &Path, name: &str, seed: u64) -> PathBuf {
    let file = campaign_variant(
        "campaign-sim.toml",
        dir,
        &format!("{name}-{seed}"),
        &[
            ("name = \"sim-demo\"", &format!("name = \"{name}\"")),
            ("seed = 7", &format!("seed = {seed}")),
        ],
    );
    let out = dir.join(format!("{name}-{seed}"));
    collect_sim(&file, &out, &[]);
    out
}

/// `dataset build --store STORE --name fungi --json` with `args`; the output and the manifest.
fn build(store: &Path, args: &[&str]) -> (std::process::Output, Option<Value>) {
    let mut all = vec![
        "dataset",
        "build",
        "--store",
        store.to_str().unwrap(),
        "--name",
        "fungi",
        "--json",
    ];
    all.extend(args);
    let o = scensory(&all);
    let m = serde_json::from_slice(&o.stdout).ok();
    (o, m)
}

/// trial id -> (campaign, split, split_from, blake3) of a manifest.
fn sources(m: &Value) -> std::collections::BTreeMap<String, [String; 4]> {
    m["sources"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let f = |k: &str| s[k].as_str().unwrap_or("").to_string();
            (
                f("trial_id"),
                [f("campaign"), f("split"), f("split_from"), f("blake3")],
            )
        })
        .collect()
}

#[test]
fn two_campaigns_build_retrain_and_compare_on_what_they_share() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (a, b) = (collect(dir, "lab-a", 7), collect(dir, "lab-b", 8));
    let store = dir.join("store");
    let (a_s, b_s) = (a.to_str().unwrap(), b.to_str().unwrap());

    // v1 from the first campaign, day 2 held out.
    let (o, v1) = build(
        &store,
        &[
            "--recordings",
            a_s,
            "--test-days",
            "2",
            "--validate-by",
            "windows",
        ],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v1 = v1.unwrap();
    let s1 = sources(&v1);
    assert_eq!(s1.len(), 6);
    assert!(s1.keys().all(|t| t.starts_with("lab-a.d0")), "{s1:?}");
    // The guards: one test trial per species is named (the version still trains).
    assert!(
        text(&o.stderr).contains("warning: the test split holds a single trial of species"),
        "{}",
        text(&o.stderr)
    );

    // The second campaign planned as a follow-up of v1: the plan starts from v1's training and
    // validation windows per cell (in the manifest) and adds its own waypoints' worth.
    let follow = dir.join("lab-b-8.toml");
    let fill_arg = format!("{}/fungi@v1", store.display());
    let args = ["plan", follow.to_str().unwrap(), "--fill", &fill_arg];
    let o = scensory(&[&args[..], &["--json"]].concat());
    assert!(o.status.success(), "{}", text(&o.stderr));
    let p: Value = serde_json::from_slice(&o.stdout).unwrap();
    let fill = &p["coverage"]["fill"];
    assert_eq!(fill["version"], "fungi@v1");
    let sum = |v: &Value| -> f64 {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .sum()
    };
    let held: f64 = ["train", "validation"]
        .iter()
        .flat_map(|s| v1["coverage"][s].as_object().unwrap().values())
        .map(|c| sum(&c["testbed_bins"]))
        .sum();
    assert!(held > 0.0);
    assert_eq!(sum(&fill["campaign"]["before"]["testbed_bins"]), held);
    let added: f64 = fill["species"]
        .as_array()
        .unwrap()
        .iter()
        .zip(p["coverage"]["species"].as_array().unwrap())
        .map(|(f, planned)| {
            f["windows_per_waypoint"].as_f64().unwrap() * sum(&planned["testbed_bins"])
        })
        .sum();
    let after = sum(&fill["campaign"]["after"]["testbed_bins"]);
    assert!(
        (after - held - added).abs() < 1e-6,
        "{after} vs {held} + {added}"
    );
    let o = scensory(&args);
    let shown = text(&o.stdout);
    assert!(
        shown.contains("filling fungi@v1") && shown.contains("majority floor"),
        "{shown}"
    );
    // A fill plan is not the plain plan: it starts from what v1 holds.
    let plain = scensory(&["plan", follow.to_str().unwrap(), "--json"]);
    let plain: Value = serde_json::from_slice(&plain.stdout).unwrap();
    assert!(plain["coverage"].get("fill").is_none());
    assert_ne!(plain["trials"], p["trials"]);

    // v2 from both, given in the other order and with no split flag: every trial of both
    // campaigns, v1's rule inherited, v1's splits kept for the same recordings only.
    let (o, v2) = build(&store, &["--recordings", b_s, a_s]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v2 = v2.unwrap();
    let s2 = sources(&v2);
    assert_eq!(s2.len(), 12, "{s2:?}");
    assert_eq!(v2["config"]["split"], v1["config"]["split"]);
    assert_eq!(v2["split_rule"]["base"], "parent");
    for (trial, [campaign, split, from, blake3]) in &s2 {
        let in_v1 = s1.get(trial);
        match campaign.as_str() {
            "lab-a" => {
                let old = in_v1.unwrap();
                assert_eq!((split, from.as_str(), blake3), (&old[1], "parent", &old[3]));
            }
            "lab-b" => {
                assert!(in_v1.is_none() && trial.starts_with("lab-b.") && from == "rule");
                // The inherited rule: day 2 is test in the new campaign too.
                assert_eq!(split == "test", trial.starts_with("lab-b.d02"), "{trial}");
            }
            other => panic!("{trial}: campaign {other}"),
        }
    }
    let path_of = |m: &Value, t: &str| -> String {
        let s = m["sources"].as_array().unwrap();
        let s = s.iter().find(|s| s["trial_id"] == t).unwrap();
        s["path"].as_str().unwrap().to_string()
    };
    assert!(path_of(&v2, "lab-b.d01-s01").starts_with(b_s));

    let store_s = store.to_str().unwrap();
    let o = scensory(&[
        "dataset", "diff", "fungi@v1", "fungi@v2", "--store", store_s,
    ]);
    let out = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for want in [
        "trials added (6)",
        "recordings changed (0): none",
        "campaigns added (1): lab-b",
        "split rule of fungi@v2: inherited from the parent",
    ] {
        assert!(out.contains(want), "{want} missing from\n{out}");
    }
    let o = scensory(&["dataset", "show", "fungi@v2", "--store", store_s]);
    let shown = text(&o.stdout);
    assert!(shown.contains("lab-b.d02-s03 lab-b"), "{shown}");
    // The training windows per coverage cell, what a follow-up campaign would fill.
    assert!(
        shown.contains("training windows (train + validation) per coverage cell")
            && shown.contains("per testbed bin")
            && shown.contains("    a5 "),
        "{shown}"
    );

    // Retrain and compare: only the test trials both scored, the same recordings.
    let runs = dir.join("runs");
    train_rf(&format!("{store_s}/fungi@v1"), "1,2", &runs.join("v1"));
    train_rf(&format!("{store_s}/fungi@v2"), "1,2", &runs.join("v2"));
    let compare = |x: &str, y: &str| {
        scensory(&[
            "train",
            "compare",
            runs.join(x).to_str().unwrap(),
            runs.join(y).to_str().unwrap(),
            "--json",
        ])
    };
    let o = compare("v1", "v2");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let c: Value = serde_json::from_slice(&o.stdout).unwrap();
    let c = &c["comparison"];
    let common: Vec<&str> = c["common_trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    assert_eq!(common, ["lab-a.d02-s01", "lab-a.d02-s02", "lab-a.d02-s03"]);
    let dropped = c["dropped"].as_array().unwrap();
    assert_eq!(dropped.len(), 3);
    assert!(dropped.iter().all(|d| d["why"] == "only_in_b"));
    assert_eq!(c["pairs"].as_array().unwrap().len(), 2);
    // The same recordings and the same windows on both sides.
    assert_eq!(c["common_windows"][0], c["common_windows"][1]);
    // v1's model on a file of v2, whose training trials (so its shift) differ: a warning.
    let part = store.join("fungi/v0002/windows_single/split=test/part-lab-b.d02-s01.parquet");
    let o = scensory(&[
        "predict",
        "--model",
        runs.join("v1").to_str().unwrap(),
        "--input",
        part.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("is from fungi@v2, but the run trained on fungi@v1"),
        "{}",
        text(&o.stderr)
    );

    // The first campaign recorded again: the same ids, new content.
    let again = collect(dir, "lab-a", 9);
    let again_s = again.to_str().unwrap();
    // Both recordings of a trial in one build: an error naming both files.
    let (o, _) = build(&store, &["--recordings", a_s, again_s]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("trial lab-a.d01-s01 is in two different recordings")
            && err.contains(&format!("{a_s}/recordings/d01-s01.mcap"))
            && err.contains(&format!("{again_s}/recordings/d01-s01.mcap")),
        "{err}"
    );
    // The same recording twice is used once, with a note.
    let copy = dir.join("copy");
    std::fs::create_dir(&copy).unwrap();
    std::fs::copy(b.join("recordings/d01-s01.mcap"), copy.join("again.mcap")).unwrap();
    // Against v2 as the parent, re-recorded trials need a choice.
    let (o, _) = build(
        &store,
        &["--recordings", b_s, again_s, copy.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("6 trial(s) were recorded again since fungi@v2")
            && err.contains("--keep-split")
            && err.contains("--redraw-split"),
        "{err}"
    );
    let (o, v3) = build(
        &store,
        &[
            "--recordings",
            b_s,
            again_s,
            copy.to_str().unwrap(),
            "--keep-split",
        ],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("is the same recording as"), "{err}");
    assert!(err.contains("re-recorded since fungi@v2"), "{err}");
    let s3 = sources(&v3.unwrap());
    assert_eq!(s3.len(), 12);
    for (trial, [_, split, from, blake3]) in s3.iter().filter(|(t, _)| t.starts_with("lab-a.")) {
        let old = &s2[trial];
        assert_eq!((split, from.as_str()), (&old[1], "kept_split"), "{trial}");
        assert_ne!(blake3, &old[3], "{trial}");
    }
    let o = scensory(&[
        "dataset", "diff", "fungi@v2", "fungi@v3", "--store", store_s,
    ]);
    let out = text(&o.stdout);
    assert!(out.contains("recordings changed (6):"), "{out}");
    assert!(
        out.contains(&format!(
            "lab-a.d01-s01: blake3 {}",
            &s2["lab-a.d01-s01"][3][..12]
        )),
        "{out}"
    );
    // Compare on v3: the re-recorded test trials are dropped, the second campaign's remain.
    train_rf(&format!("{store_s}/fungi@v3"), "1,2", &runs.join("v3"));
    let o = compare("v2", "v3");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let c: Value = serde_json::from_slice(&o.stdout).unwrap();
    let c = &c["comparison"];
    assert!(
        c["common_trials"]
            .as_array()
            .unwrap()
            .iter()
            .all(|t| t.as_str().unwrap().starts_with("lab-b.d02"))
    );
    assert!(
        c["dropped"]
            .as_array()
            .unwrap()
            .iter()
            .all(|d| d["why"] == "rerecorded")
    );
    // v1 against v3: no common test trial with the same recording: refused, each named.
    let o = compare("v1", "v3");
    assert_eq!(o.status.code(), Some(3), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("no test trial was scored by both runs from the same recording"),
        "{}",
        text(&o.stderr)
    );
}
