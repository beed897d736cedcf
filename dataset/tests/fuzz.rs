//! A seeded fuzz of the dataset crate's readers (issue 22, item 8): the build configuration
//! (`dataset.toml`), an edited `splits.json`, and a trial recording read whole
//! ([`Recording::read`]) and salvaged ([`Recording::salvage`]) after byte-level damage. No case
//! may panic, and every error must name its file.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
#[path = "../../tests/fuzz/mutate.rs"]
mod mutate;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_dataset::recording::Recording;
use scensory_dataset::{BuildConfig, SplitsFile};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

const CONFIG_CASES: u64 = 1500;
const SPLITS_CASES: u64 = 500;
const RECORDING_CASES: u64 = 600;

/// Runs `load` on `file` holding `data` in every case: a panic fails the test with the case, an
/// error must name the file. Returns how many were refused.
fn fuzz<T>(
    file: &Path,
    cases: u64,
    mut make: impl FnMut(&mut ChaCha8Rng) -> Vec<u8>,
    mut load: impl FnMut(&Path) -> Result<T, String>,
) -> u64 {
    let name = file.file_name().unwrap().to_string_lossy().into_owned();
    let mut refused = 0;
    for case in 0..cases {
        let mut rng = ChaCha8Rng::seed_from_u64(case);
        std::fs::write(file, make(&mut rng)).unwrap();
        match catch_unwind(AssertUnwindSafe(|| load(file))) {
            Err(_) => panic!("{name}: case {case} panicked"),
            Ok(Err(message)) => {
                refused += 1;
                assert!(message.contains(&name), "{name} case {case}: {message}");
            }
            Ok(Ok(_)) => {}
        }
    }
    refused
}

#[test]
fn the_build_configuration_and_splits_readers_never_panic_and_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let good = toml::to_string(&BuildConfig::default()).unwrap();
    let refused = fuzz(
        &dir.path().join("fuzz-dataset.toml"),
        CONFIG_CASES,
        |rng| {
            let mut text = good.clone();
            for _ in 0..rng.random_range(1..=3) {
                text = mutate::toml(&text, rng);
            }
            text.into_bytes()
        },
        |f| BuildConfig::load(f).map_err(|e| e.to_string()),
    );
    eprintln!(
        "dataset.toml fuzz: {CONFIG_CASES} cases, {refused} refused naming the file, 0 panics"
    );
    assert!(refused > CONFIG_CASES / 2);

    let good = br#"{"format": 1, "dataset": "x@v1", "trials": {"d01-s01": "train", "d01-s02": "validation", "d02-s01": "test"}}"#;
    let refused = fuzz(
        &dir.path().join("fuzz-splits.json"),
        SPLITS_CASES,
        |rng| {
            let mut bytes = good.to_vec();
            for _ in 0..rng.random_range(1..=3) {
                mutate::bytes(&mut bytes, rng);
            }
            bytes
        },
        |f| SplitsFile::load(f).map_err(|e| e.to_string()),
    );
    eprintln!(
        "splits.json fuzz: {SPLITS_CASES} cases, {refused} refused naming the file, 0 panics"
    );
    assert!(refused > 0);
}

#[test]
fn a_damaged_recording_is_read_or_salvaged_or_refused_naming_it_never_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(common::write_trial(dir.path(), "t1", 1, "p513", None)).unwrap();
    let file = dir.path().join("fuzz-trial.mcap");
    let damaged = |rng: &mut ChaCha8Rng| {
        let mut bytes = good.clone();
        for _ in 0..rng.random_range(1..=4) {
            mutate::bytes(&mut bytes, rng);
        }
        bytes
    };
    let read_refused = fuzz(&file, RECORDING_CASES, damaged, |f| {
        Recording::read(f).map_err(|e| e.to_string())
    });
    let mut damage_found = 0;
    let salvage_refused = fuzz(&file, RECORDING_CASES, damaged, |f| {
        let s = Recording::salvage(f).map_err(|e| e.to_string())?;
        damage_found += u64::from(s.damage.is_some());
        Ok(())
    });
    eprintln!(
        "recording fuzz: {RECORDING_CASES} damaged copies; read: {read_refused} refused naming the file; salvage: {} answered ({damage_found} with the damage located), {salvage_refused} refused naming the file; 0 panics",
        RECORDING_CASES - salvage_refused
    );
    assert!(read_refused > RECORDING_CASES / 2);
}
