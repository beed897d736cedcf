//! `scensory dataset build`: recordings -> the next version of a dataset in the store, with a
//! progress bar per trial and a summary of rows, splits and skipped files.

use crate::Outcome;
use crate::cli::{DatasetBuildArgs, DatasetCommand};
use crate::output::json;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use scensory_collector::campaign::Date;
use scensory_dataset::build::{self, BuildConfig, BuildEvent, Manifest, SplitRule, TestSplit};
use scensory_dataset::store::Store;
use std::path::{Path, PathBuf};

pub fn run(cmd: DatasetCommand) -> Result<Outcome> {
    match cmd {
        DatasetCommand::Build(args) => build_cmd(args),
    }
}

/// The trial recordings under `path`: a campaign directory's `recordings/` (finished trials
/// only; aborted and skipped ones live in subfolders), a folder of `.mcap` files, or one file.
pub(super) fn recordings_in(path: &Path) -> Result<Vec<PathBuf>> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let dir = if path.join("recordings").is_dir() {
        path.join("recordings")
    } else {
        path.to_path_buf()
    };
    let mut out = Vec::new();
    for e in std::fs::read_dir(&dir).with_context(|| format!("{}", dir.display()))? {
        let p = e?.path();
        if p.is_file() && p.extension().is_some_and(|x| x == "mcap") {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// Now, as `YYYY-MM-DDTHH:MM:SSZ` (the manifest's creation stamp; the only wall-clock read).
pub(super) fn now_utc() -> String {
    let s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let date = Date::from_days_since_epoch((s / 86_400) as i64)
        .map(|d| d.to_string())
        .unwrap_or_default();
    let t = s % 86_400;
    format!("{date}T{:02}:{:02}:{:02}Z", t / 3600, t / 60 % 60, t % 60)
}

/// Builds with a progress bar; returns the version folder and manifest.
pub(super) fn build_with_progress(
    files: &[PathBuf],
    store: &Path,
    name: &str,
    config: &BuildConfig,
) -> Result<(PathBuf, Manifest)> {
    let bar = ProgressBar::new(files.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("dataset {bar:30.cyan/blue} {pos}/{len} trials  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let out = build::build(
        files,
        &Store::new(store),
        name,
        config,
        &now_utc(),
        &mut |e| match e {
            BuildEvent::Trial { file, index, .. } => {
                bar.set_position(index as u64 - 1);
                bar.set_message(file.display().to_string());
            }
            BuildEvent::Skipped { file, reason } => {
                bar.suspend(|| eprintln!("skipped {}: {reason}", file.display()));
            }
        },
    );
    bar.finish_and_clear();
    Ok(out?)
}

/// Prints the version's row counts.
pub(super) fn print_manifest(dir: &Path, m: &Manifest) {
    println!(
        "{} v{}: {} trials -> {}",
        m.name,
        m.version,
        m.sources.len(),
        dir.display()
    );
    for split in ["train", "validation", "test"] {
        let trials = m.splits.values().filter(|s| **s == split).count();
        let windows = m
            .rows
            .get("windows_single")
            .and_then(|r| r.get(split))
            .copied()
            .unwrap_or(0);
        let bins = m.bins.get(split).copied().unwrap_or_default();
        println!(
            "  {split:<10} {trials:>3} trials {windows:>6} single-array windows  bins {bins:?}"
        );
    }
    for (file, reason) in &m.skipped {
        println!("  skipped {file}: {reason}");
    }
}

fn build_cmd(args: DatasetBuildArgs) -> Result<Outcome> {
    let mut files = Vec::new();
    for p in &args.recordings {
        files.extend(recordings_in(p)?);
    }
    if files.is_empty() {
        anyhow::bail!("no .mcap recordings under the given --recordings");
    }
    let test = if !args.test_days.is_empty() {
        TestSplit::Days {
            days: args.test_days,
        }
    } else if !args.test_trials.is_empty() {
        TestSplit::Trials {
            trials: args.test_trials,
        }
    } else {
        TestSplit::Fraction {
            fraction: args.test_fraction,
        }
    };
    let mut config = BuildConfig {
        split: SplitRule {
            test,
            validation_fraction: args.validation_fraction,
            seed: args.seed,
        },
        ..BuildConfig::default()
    };
    config.windows.stride = args.stride as usize;
    let (dir, manifest) = build_with_progress(&files, &args.store, &args.name, &config)?;
    if args.json {
        json(&manifest)?;
    } else {
        print_manifest(&dir, &manifest);
    }
    Ok(if manifest.sources.is_empty() {
        Outcome::Refused
    } else {
        Outcome::Done
    })
}
