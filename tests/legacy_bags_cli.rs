//! The paper's kind of bags, written by the PyPI `rosbags` writer (`.ci/run` installs it) as a
//! lab keeps them (one ROS 2 bag folder per trial, `NAME/NAME.mcap` beside `metadata.yaml`,
//! folders by day): `dataset build --recordings ARCHIVE` finds them at any depth, imports them
//! through `examples/topic-map-paper.toml`'s topics and geometry (which yields windows on the
//! default rig, and passes `--strict` though the map names one array of six), a model trains on
//! the version, and `predict --topic-map` applies it to a bag with the dataset's window ids. A
//! bag in SQLite storage is named as such.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{example, scensory, text, train_rf};
use serde_json::Value;
use std::path::Path;
use std::process::Command;

/// The example map's topics and its source position, with one `[[files]]` entry per bag
/// folder (`paper-K`), species and day as the writer printed them.
fn topic_map(bags: &[Value]) -> String {
    let example = std::fs::read_to_string(example("topic-map-paper.toml")).unwrap();
    let source = example
        .lines()
        .find(|l| l.starts_with("source_m"))
        .unwrap()
        .to_string();
    let head = &example[..example.find("\n[[files]]").unwrap()];
    let mut map = head.to_string();
    for b in bags {
        let bag = b["bag"].as_str().unwrap();
        map.push_str(&format!(
            "\n[[files]]\nfile = \"{bag}\"\ntrial_id = \"{bag}\"\nspecies = \"{}\"\nday = {}\n{source}\n",
            b["species"].as_str().unwrap(),
            b["day"]
        ));
    }
    map
}

#[test]
fn rosbags_archives_are_found_imported_trained_on_and_predicted() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let py = Command::new("python3")
        .arg("tests/interop/write_rosbags.py")
        .arg(dir)
        .args(["6", "40"])
        .output()
        .expect("python3 runs");
    assert!(py.status.success(), "{}", text(&py.stderr));
    let bags: Vec<Value> = text(&py.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(bags.len(), 6);
    let map = dir.join("map.toml");
    std::fs::write(&map, topic_map(&bags)).unwrap();
    let (map_s, store) = (map.to_str().unwrap(), dir.join("store"));
    let store_s = store.to_str().unwrap();
    let build = |recordings: &Path, extra: &[&str]| {
        let mut args = vec![
            "dataset",
            "build",
            "--recordings",
            recordings.to_str().unwrap(),
            "--topic-map",
            map_s,
            "--store",
            store_s,
            "--name",
            "paper",
            "--json",
        ];
        args.extend(extra);
        scensory(&args)
    };

    // Found two folders down, imported, and strict: every split has windows of both species.
    let o = build(
        &dir.join("bags"),
        &["--test-days", "2,3", "--validate-by", "windows", "--strict"],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let m: Value = serde_json::from_slice(&o.stdout).unwrap();
    let sources = m["sources"].as_array().unwrap();
    assert_eq!(sources.len(), 6);
    for s in sources {
        let (id, path) = (s["trial_id"].as_str().unwrap(), s["path"].as_str().unwrap());
        assert!(path.ends_with(&format!("/{id}/{id}.mcap")), "{path}");
        assert!(s["windows_single"].as_u64().unwrap() > 0, "{id}: {s}");
        // One array recorded, so none left out and no multi-array windows.
        assert_eq!(s["unusable_arrays"], serde_json::json!({}), "{id}");
    }
    for split in ["train", "validation", "test"] {
        for species in ["black", "white"] {
            let n = m["classes"]["windows_single"][split][species].as_u64();
            assert!(n.unwrap_or(0) > 0, "{split} {species}: {}", m["classes"]);
        }
    }

    // A model on the version, applied to a bag through the map: the windows the build kept
    // carry their dataset rows' ids and times.
    let run = dir.join("run");
    train_rf(&format!("{store_s}/paper@v1"), "1", &run);
    let bag = dir.join("bags/day-3/paper-4/paper-4.mcap");
    let o = scensory(&[
        "predict",
        "--model",
        run.to_str().unwrap(),
        "--input",
        bag.to_str().unwrap(),
        "--topic-map",
        map_s,
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let p: Value = serde_json::from_slice(&o.stdout).unwrap();
    let windows = p["windows"].as_array().unwrap();
    let kept = sources.iter().find(|s| s["trial_id"] == "paper-4").unwrap();
    let ids: Vec<&str> = windows
        .iter()
        .map(|w| w["window_id"].as_str().unwrap())
        .filter(|id| !id.contains("present+"))
        .collect();
    assert_eq!(ids.len() as u64, kept["windows_single"].as_u64().unwrap());
    assert_eq!(ids.first(), Some(&"paper-4/a0/00000"));
    assert!(
        windows.iter().all(|w| w["start_ns"].as_u64().unwrap() > 0
            && w["end_ns"].as_u64() > w["start_ns"].as_u64())
    );
    // Without the map the bag says nothing of its trial.
    let o = scensory(&[
        "predict",
        "--model",
        run.to_str().unwrap(),
        "--input",
        bag.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));

    // A bag in SQLite storage: named, with what to do.
    let o = build(&dir.join("db3"), &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("paper-db3.db3") && err.contains("SQLite storage") && err.contains("convert"),
        "{err}"
    );
}
