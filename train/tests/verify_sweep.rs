//! A byte-flip sweep of a dataset version through training's check (issue 22, item 8): one
//! byte flipped at a time, at spread positions of every file the manifest lists, and
//! [`run::train`] must refuse the version naming exactly that file, before it writes anything.
//! Restored, the same version trains.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_dataset::store::{DatasetRef, MANIFEST_FILE, Manifest};
use scensory_train::TrainError;
use scensory_train::run::{self, ModelKind, RunConfig, Silent, Task};
use scensory_train::synthetic::Synthetic;

/// Flips per file (at evenly spread positions, first and last byte included).
const FLIPS_PER_FILE: usize = 25;

#[test]
fn every_flipped_byte_of_a_version_is_refused_before_training() {
    let tmp = tempfile::tempdir().unwrap();
    let version = Synthetic::default().write(tmp.path()).unwrap();
    let manifest = Manifest::load(&version.join(MANIFEST_FILE)).unwrap();
    let r: DatasetRef = "synth@v1".parse().unwrap();
    let mut config = RunConfig::paper(Task::Species, ModelKind::Rf);
    config.seeds = vec![860];
    config.rf.trees = 10;
    let out = tmp.path().join("run");
    let mut flips = 0;
    for entry in &manifest.files {
        let file = version.join(&entry.path);
        let pristine = std::fs::read(&file).unwrap();
        let last = pristine.len() - 1;
        for k in 0..FLIPS_PER_FILE {
            let at = k * last / (FLIPS_PER_FILE - 1);
            let mut bytes = pristine.clone();
            bytes[at] ^= 0x01;
            std::fs::write(&file, &bytes).unwrap();
            match run::train(tmp.path(), &r, &config, &out, &mut Silent) {
                Err(TrainError::Damaged { problems, .. }) => {
                    let want = format!("{}: altered", entry.path);
                    assert!(
                        problems.len() == 1 && problems[0].starts_with(&want),
                        "flip at {at} of {}: {problems:?}",
                        entry.path
                    );
                }
                other => panic!("flip at {at} of {}: {other:?}", entry.path),
            }
            assert!(!out.exists(), "nothing is written for a damaged version");
            flips += 1;
        }
        std::fs::write(&file, &pristine).unwrap();
    }
    eprintln!(
        "verify sweep: {flips} single-byte flips over {} files, every one refused naming its file",
        manifest.files.len()
    );
    assert!(flips >= 100, "{flips}");
    run::train(tmp.path(), &r, &config, &out, &mut Silent).unwrap();
}
