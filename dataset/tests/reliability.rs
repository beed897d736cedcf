//! The store's and the build's guards against hostile or damaged inputs (issue 22): a
//! recording whose metadata names a trial id that would be a path is skipped with the reason,
//! and nothing is written outside the store.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{write_recording, write_trial};
use scensory_dataset::recording::{Recording, TrialInfo};
use scensory_dataset::{BuildConfig, BuildEvent, BuildRequest, Parent, Store, TestSplit, build};

#[test]
fn a_trial_id_that_would_be_a_path_is_skipped_and_nothing_lands_outside_the_store() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_trial(dir.path(), "d1-t1", 1, "alpha", None);
    let hostile = write_recording(
        &dir.path().join("d1-t2.mcap"),
        &TrialInfo::new("a/../../../../outside/X", "alpha", "alpha-a", 1),
        None,
    );
    let mut config = BuildConfig::default();
    config.split.test = TestSplit::Trials {
        trials: vec!["none".into()],
    };
    let store = dir.path().join("deep").join("store");
    let files = [good, hostile.clone()];
    let req = BuildRequest {
        recordings: &files,
        name: "x",
        config: &config,
        parent: Parent::None,
        splits: None,
        policy: Default::default(),
        strict: false,
        created: "2026-12-18T00:00:00Z",
        reader: &Recording::read,
    };
    let (_, m) = build(&req, &Store::new(&store), &|_: BuildEvent| {}).unwrap();
    assert_eq!(m.sources.len(), 1);
    let skipped = &m.skipped[0];
    assert_eq!(skipped.file, hostile.display().to_string());
    assert!(
        skipped.reason.contains("scensory.trial trial_id")
            && skipped.reason.contains("may hold only"),
        "{}",
        skipped.reason
    );
    // Nothing beside the store: no `outside` anywhere up the tree.
    for up in [dir.path().to_path_buf(), dir.path().join("deep")] {
        assert!(!up.join("outside").exists(), "{}", up.display());
    }
    // Every file of the version lies inside it, and verify agrees.
    let v = Store::new(&store).verify(&"x@v1".parse().unwrap()).unwrap();
    assert!(v.problems.is_empty(), "{:?}", v.problems);
    assert!(m.files.iter().all(|f| !f.path.contains("..")));
}
