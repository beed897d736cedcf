//! The dataset build end to end on small synthetic recordings with known poses: versions keep
//! their trials' splits and never change, `diff` lists exactly the new trials, a missing array
//! still gives single-array windows but no multi-array ones, strict builds publish nothing,
//! `verify` names an altered file, window-level validation is stratified, and a build is
//! byte-for-byte repeatable.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_dataset::recording::Recording;
use scensory_dataset::store::{DatasetRef, Store};
use scensory_dataset::{
    BuildConfig, BuildEvent, BuildRequest as Request, Manifest, Origin, Parent, Split, SplitsFile,
    Table, TestSplit, Validation, build,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

mod common;

use common::write_trial;

fn config(test: TestSplit) -> BuildConfig {
    let mut c = BuildConfig::default();
    c.split.test = test;
    c.split.validation = Validation::Trials { fraction: 0.3 };
    c
}

fn build_in(
    store: &Path,
    files: &[PathBuf],
    config: &BuildConfig,
    parent: Parent,
    splits: Option<&SplitsFile>,
    strict: bool,
) -> scensory_dataset::Result<(PathBuf, Manifest)> {
    let req = Request {
        recordings: files,
        name: "fungi",
        config,
        parent,
        splits,
        policy: Default::default(),
        strict,
        created: "2026-12-13T00:00:00Z",
        reader: &Recording::read,
    };
    build(&req, &Store::new(store), &|_: BuildEvent| {})
}

/// Every record batch of the version's `table` with the split its partition names, read with
/// the parquet crate directly.
fn batches_of(version: &Path, table: &str) -> Vec<(String, arrow::record_batch::RecordBatch)> {
    let mut out = Vec::new();
    for rel in files_of(&version.join(table)).keys() {
        let split = rel.split('/').next().unwrap().trim_start_matches("split=");
        let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(
            std::fs::File::open(version.join(table).join(rel)).unwrap(),
        )
        .unwrap()
        .build()
        .unwrap();
        out.extend(reader.map(|b| (split.to_string(), b.unwrap())));
    }
    out
}

/// Column `name` of `batch` as `T`.
fn column<'a, T: 'static>(batch: &'a arrow::record_batch::RecordBatch, name: &str) -> &'a T {
    batch
        .column_by_name(name)
        .unwrap()
        .as_any()
        .downcast_ref::<T>()
        .unwrap()
}

/// Every file under `dir` with its bytes.
fn files_of(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn trial_validation_is_drawn_per_species_and_counts_inherited_trials() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    let trial = |i: u32, day: u32, species: &str| {
        write_trial(&rec, &format!("d{day}-t{i}"), day, species, None)
    };
    // Black: four trials besides the test one; green: two. A trial-by-trial coin at 0.3 leaves
    // a species of two without validation about half the time.
    let mut files: Vec<PathBuf> = (0..7)
        .map(|i| trial(i, 1, if i < 5 { "black" } else { "green" }))
        .collect();
    let mut c = config(TestSplit::Trials {
        trials: vec!["d1-t0".into()],
    });
    c.split.validation = Validation::Trials { fraction: 0.3 };
    let store = dir.path().join("store");
    let (_, m1) = build_in(&store, &files, &c, Parent::Latest, None, false).unwrap();
    let validation = |m: &Manifest, species: &str| {
        m.sources
            .iter()
            .filter(|s| s.species == species && s.split == Split::Validation)
            .count()
    };
    // round(0.3 x 4) = 1; round(0.3 x 2) = 1.
    assert_eq!((validation(&m1, "black"), validation(&m1, "green")), (1, 1));
    let windows = &m1.classes[&Table::WindowsSingle][&Split::Validation];
    assert!(windows["black"] > 0 && windows["green"] > 0, "{windows:?}");
    // Three more black trials: seven besides the test one, round(2.1) = 2, so one new trial
    // joins the inherited one; no old trial moves.
    files.extend((7..10).map(|i| trial(i, 2, "black")));
    let (_, m2) = build_in(&store, &files, &c, Parent::Latest, None, false).unwrap();
    assert_eq!((validation(&m2, "black"), validation(&m2, "green")), (2, 1));
    for (id, split) in &m1.splits {
        assert_eq!(m2.splits.get(id), Some(split), "{id} kept its split");
    }
}

#[test]
fn versions_keep_splits_never_change_and_diff_lists_the_new_trials() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    let species = ["black", "green", "red"];
    let first: Vec<PathBuf> = (0..5)
        .map(|i| {
            write_trial(
                &rec,
                &format!("d{}-t{i}", 1 + i / 3),
                1 + i / 3,
                species[i as usize % 3],
                None,
            )
        })
        .collect();
    let store = dir.path().join("store");
    let c1 = config(TestSplit::Fraction { fraction: 0.4 });
    let (v1, m1) = build_in(&store, &first, &c1, Parent::Latest, None, false).unwrap();
    assert_eq!(m1.parent, None);
    assert!(m1.sources.iter().all(|s| s.split_from == Origin::Rule));
    assert!(
        m1.rows_of(Table::WindowsSingle, Split::Train) > 0,
        "{:?}",
        m1.rows
    );
    assert!(
        m1.rows_of(Table::WindowsMulti, Split::Train) > 0,
        "{:?}",
        m1.rows
    );
    let before = files_of(&v1);

    // Two new trials on day 3; the rule now holds out day 1, which must not move old trials.
    let mut all = first.clone();
    all.push(write_trial(&rec, "d3-t5", 3, "green", None));
    all.push(write_trial(&rec, "d3-t6", 3, "red", None));
    let c2 = config(TestSplit::Days { days: vec![1, 3] });
    let (v2, m2) = build_in(&store, &all, &c2, Parent::Latest, None, false).unwrap();
    assert_eq!(m2.version, 2);
    assert_eq!(m2.parent.as_deref(), Some("fungi@v1"));
    for (id, split) in &m1.splits {
        assert_eq!(m2.splits.get(id), Some(split), "{id} kept its split");
    }
    for s in &m2.sources {
        let new = s.trial_id.starts_with("d3");
        assert_eq!(
            s.split_from,
            if new { Origin::Rule } else { Origin::Parent }
        );
        if new {
            assert_eq!(s.split, Split::Test, "day 3 is test for new trials");
        }
    }
    assert_eq!(files_of(&v1), before, "v1 unchanged byte for byte");
    let d = m1.diff(&m2);
    assert_eq!(d.added, ["d3-t5", "d3-t6"]);
    assert!(d.removed.is_empty() && d.split_changes.is_empty());
    assert_eq!(
        d.config_changes
            .iter()
            .map(|c| c.key.as_str())
            .collect::<Vec<_>>(),
        ["split.test.by", "split.test.days", "split.test.fraction"]
    );
    // No trial in two splits: each trial's windows lie under one split= folder.
    let mut seen: BTreeMap<String, String> = BTreeMap::new();
    for rel in files_of(&v2).keys().filter(|p| p.starts_with("windows_")) {
        let parts: Vec<&str> = rel.split('/').collect();
        let trial = parts[2]
            .trim_start_matches("part-")
            .trim_end_matches(".parquet");
        let split = parts[1].trim_start_matches("split=").to_string();
        if let Some(other) = seen.insert(trial.to_string(), split.clone()) {
            assert_eq!(other, split, "{trial}");
        }
        assert_eq!(m2.splits[trial].as_str(), split);
    }
    let store = Store::new(&store);
    for v in [1, 2] {
        let r = store.verify(&DatasetRef::new("fungi", Some(v))).unwrap();
        assert!(r.problems.is_empty(), "{r:?}");
    }
    // An edited splits file wins over the parent.
    let mut edited: SplitsFile =
        serde_json::from_slice(&std::fs::read(v2.join("splits.json")).unwrap()).unwrap();
    let moved = "d1-t0".to_string();
    let to = if edited.trials[&moved] == Split::Validation {
        Split::Train
    } else {
        Split::Validation
    };
    edited.trials.insert(moved.clone(), to);
    let (_, m3) = build_in(
        dir.path().join("store").as_path(),
        &all,
        &c2,
        Parent::Latest,
        Some(&edited),
        false,
    )
    .unwrap();
    let s = m3.sources.iter().find(|s| s.trial_id == moved).unwrap();
    assert_eq!((s.split, s.split_from), (to, Origin::SplitsFile));
    assert_eq!(m2.diff(&m3).split_changes.len(), 1);

    // Verify names a file that was altered after publishing.
    let victim = m3
        .files
        .iter()
        .find(|f| f.path.starts_with("windows_multi"))
        .unwrap();
    let path = dir.path().join("store/fungi/v0003").join(&victim.path);
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    std::fs::write(&path, bytes).unwrap();
    let r = store.verify(&DatasetRef::new("fungi", None)).unwrap();
    assert_eq!(r.problems.len(), 1, "{r:?}");
    assert!(r.problems[0].starts_with(&victim.path) && r.problems[0].contains("altered"));
}

#[test]
fn a_missing_array_keeps_single_windows_drops_multi_and_strict_publishes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let files = vec![
        write_trial(dir.path(), "d1-t0", 1, "black", None),
        write_trial(dir.path(), "d1-t1", 1, "green", Some(3)),
    ];
    let c = config(TestSplit::Trials {
        trials: vec!["none".into()],
    });
    let store = dir.path().join("store");
    let err = build_in(&store, &files, &c, Parent::Latest, None, true)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        err.contains("d1-t1.mcap: array 3 unusable: no samples"),
        "{err}"
    );
    assert!(Store::new(&store).versions("fungi").unwrap().is_empty());
    assert!(
        std::fs::read_dir(store.join("fungi")).unwrap().count() == 0,
        "no staging folder or lock left"
    );
    let (_, m) = build_in(&store, &files, &c, Parent::Latest, None, false).unwrap();
    let s = &m.sources[1];
    assert_eq!(s.unusable_arrays.keys().copied().collect::<Vec<_>>(), [3]);
    assert_eq!(
        s.filters.keys().copied().collect::<Vec<_>>(),
        [0, 1, 2, 4, 5]
    );
    assert!(s.windows_single > 0 && s.windows_multi == 0);
    assert_eq!(
        s.multi_missing.as_deref(),
        Some("array 3 unusable: no samples in the recording")
    );
    assert!(m.sources[0].windows_multi > 0);
}

#[test]
fn window_level_validation_is_stratified_and_builds_repeat_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let files: Vec<PathBuf> = (0..4)
        .map(|i| {
            write_trial(
                dir.path(),
                &format!("d1-t{i}"),
                1,
                ["black", "green"][i % 2],
                None,
            )
        })
        .collect();
    let mut c = config(TestSplit::Trials {
        trials: vec!["d1-t3".into()],
    });
    c.split.validation = Validation::Windows { fraction: 0.25 };
    let (va, ma) = build_in(&dir.path().join("a"), &files, &c, Parent::None, None, false).unwrap();
    // Per class (species x bin) of the training trials' windows: round(n / 4) validation.
    for table in ["windows_single", "windows_multi"] {
        let mut per_class: BTreeMap<(String, u8), [u64; 2]> = BTreeMap::new();
        for (split, batch) in batches_of(&va, table) {
            if split == "test" {
                continue;
            }
            let species = column::<arrow::array::StringArray>(&batch, "species");
            let bins = column::<arrow::array::UInt8Array>(&batch, "bin");
            for i in 0..batch.num_rows() {
                let e = per_class
                    .entry((species.value(i).to_string(), bins.value(i)))
                    .or_default();
                e[usize::from(split == "validation")] += 1;
            }
        }
        assert!(per_class.len() >= 4, "{table}: {per_class:?}");
        for (class, [train, val]) in &per_class {
            let want = ((train + val) as f64 * 0.25).round() as u64;
            assert_eq!(
                *val, want,
                "{table} {class:?}: {train} train, {val} validation"
            );
        }
    }
    let train = ma.rows_of(Table::WindowsSingle, Split::Train);
    assert!(ma.sources.iter().all(|s| s.split != Split::Validation));
    // The same inputs and config in another store: the same bytes (manifest apart from
    // `created`, which is the same here too).
    let (vb, _) = build_in(&dir.path().join("b"), &files, &c, Parent::None, None, false).unwrap();
    assert_eq!(files_of(&va), files_of(&vb));
    // Scalers are fitted on exactly the training rows.
    let sc = &ma.scalers[&Table::WindowsSingle];
    assert_eq!(sc.count, train * 30);
    assert!(ma.shift.iter().all(|s| *s >= 0.0));
}

#[test]
fn the_manifest_counts_every_window_in_its_coverage_cells() {
    let dir = tempfile::tempdir().unwrap();
    let files: Vec<PathBuf> = (0..4)
        .map(|i| {
            write_trial(
                dir.path(),
                &format!("d1-t{i}"),
                1,
                ["black", "green"][i % 2],
                None,
            )
        })
        .collect();
    let c = config(TestSplit::Trials {
        trials: vec!["d1-t3".into()],
    });
    let (v, m) = build_in(&dir.path().join("s"), &files, &c, Parent::None, None, false).unwrap();
    // Recounted from the Parquet rows: single-array windows by (split, species, array, bin,
    // slice of five over the band (0.1, 0.65) m, 0.11 m each), multi-array by (split, species,
    // bin).
    type Cell = (String, String, u8);
    let mut single: BTreeMap<Cell, ([u64; 4], [u64; 5])> = BTreeMap::new();
    let mut multi: BTreeMap<(String, String), [u64; 4]> = BTreeMap::new();
    for table in ["windows_single", "windows_multi"] {
        for (split, batch) in batches_of(&v, table) {
            let species = column::<arrow::array::StringArray>(&batch, "species");
            let bins = column::<arrow::array::UInt8Array>(&batch, "bin");
            for i in 0..batch.num_rows() {
                let (s, b) = (species.value(i).to_string(), usize::from(bins.value(i)));
                if table == "windows_multi" {
                    multi.entry((split.clone(), s)).or_default()[b] += 1;
                    continue;
                }
                let array = column::<arrow::array::UInt8Array>(&batch, "array_id").value(i);
                let d = column::<arrow::array::Float64Array>(&batch, "distance_m").value(i);
                let e = single.entry((split.clone(), s, array)).or_default();
                e.0[b] += 1;
                e.1[(((d - 0.1) / 0.11) as usize).min(4)] += 1;
            }
        }
    }
    assert!(
        single.len() >= 4 && !multi.is_empty(),
        "{single:?} {multi:?}"
    );
    let mut seen = 0;
    for (split, by) in &m.coverage {
        for (species, cells) in by {
            for (id, a) in &cells.arrays {
                let (bins, slices) = single[&(split.to_string(), species.clone(), *id)];
                assert_eq!(
                    (a.bins, a.slices.as_slice()),
                    (bins, &slices[..]),
                    "{split} {species} {id}"
                );
                seen += 1;
            }
            let want = multi.get(&(split.to_string(), species.clone())).copied();
            assert_eq!(
                cells.testbed_bins,
                want.unwrap_or_default(),
                "{split} {species}"
            );
        }
    }
    assert_eq!(seen, single.len());
    // And they add up to the manifest's other counts.
    for (split, by) in &m.coverage {
        let total: u64 = by
            .values()
            .flat_map(|c| c.arrays.values())
            .map(|a| a.bins.iter().sum::<u64>())
            .sum();
        assert_eq!(total, m.rows_of(Table::WindowsSingle, *split), "{split}");
    }
}

#[test]
fn the_latest_version_is_found_again_only_for_the_same_recordings_and_config() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    let files: Vec<PathBuf> = (0..3)
        .map(|i| {
            write_trial(
                &rec,
                &format!("d1-t{i}"),
                1,
                ["black", "green"][i % 2],
                None,
            )
        })
        .collect();
    let store_dir = dir.path().join("store");
    let store = Store::new(&store_dir);
    let c = config(TestSplit::Fraction { fraction: 0.4 });
    assert!(store.built_from("fungi", &files, &c).unwrap().is_none());
    let (v1, _) = build_in(&store_dir, &files, &c, Parent::None, None, false).unwrap();
    // The same recordings in another order, one named twice: the same inputs.
    let mut again = files.clone();
    again.reverse();
    again.push(files[0].clone());
    let found = store.built_from("fungi", &again, &c).unwrap();
    assert_eq!(found.map(|(d, m)| (d, m.version)), Some((v1, 1)));
    // One recording fewer, another configuration, another dataset: none.
    assert!(
        store
            .built_from("fungi", &files[..2], &c)
            .unwrap()
            .is_none()
    );
    let other = config(TestSplit::Fraction { fraction: 0.2 });
    assert!(store.built_from("fungi", &files, &other).unwrap().is_none());
    assert!(store.built_from("moulds", &files, &c).unwrap().is_none());
    // A recording that is not there is named.
    let gone = rec.join("gone.mcap");
    let e = store
        .built_from("fungi", &[files[0].clone(), gone.clone()], &c)
        .unwrap_err();
    assert!(e.to_string().contains("gone.mcap"), "{e}");
}
