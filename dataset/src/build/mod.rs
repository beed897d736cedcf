//! The dataset build (DESIGN section 7): trial recordings -> a new immutable version of a dataset
//! in the store: the aligned `samples`, the labelled `windows_single`, and a manifest that says
//! where every row came from.
//!
//! Each trial is read, preprocessed ([`preprocess`], [`trial`]), cut into windows ([`windows`])
//! and written ([`table`]) before the next is read, so memory is bounded by one trial. A file
//! that cannot be read (truncated, not MCAP, never presented) is reported with its reason and
//! skipped. A trial's split depends only on the split seed and its id, so a new version keeps
//! every old trial's split. Not yet built: multi-array windows, the positive shift and scalers,
//! parent-version bookkeeping, `list/show/diff/verify`, legacy topic maps.

pub mod preprocess;
pub mod table;
pub mod trial;
pub mod windows;

use crate::recording::Recording;
use crate::store::Store;
use crate::{DatasetError, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use windows::{FilterCounts, WindowSettings};

/// Manifest format version.
pub const MANIFEST_FORMAT: u32 = 1;

/// How trials are held out.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "by", rename_all = "snake_case")]
pub enum TestSplit {
    /// Each trial independently, with this probability (seeded by the trial id).
    Fraction {
        /// Probability of `test`.
        fraction: f64,
    },
    /// Every trial of these days.
    Days {
        /// Campaign days (1-based).
        days: Vec<u32>,
    },
    /// These trials.
    Trials {
        /// Trial ids.
        trials: Vec<String>,
    },
}

/// Split rules: test by [`TestSplit`], validation as a seeded fraction of the other trials.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitRule {
    /// Test trials.
    pub test: TestSplit,
    /// Probability that a non-test trial is a validation trial.
    pub validation_fraction: f64,
    /// Seed of the draws.
    pub seed: u64,
}

impl Default for SplitRule {
    fn default() -> Self {
        Self {
            test: TestSplit::Fraction { fraction: 0.2 },
            validation_fraction: 0.2,
            seed: 0,
        }
    }
}

/// A uniform draw in [0, 1) from (seed, salt, trial id): portable and independent of which
/// other trials exist.
fn draw(seed: u64, salt: &str, trial: &str) -> f64 {
    let mut h = blake3::Hasher::new();
    h.update(&seed.to_le_bytes());
    h.update(salt.as_bytes());
    h.update(trial.as_bytes());
    let mut b = [0u8; 8];
    b.copy_from_slice(&h.finalize().as_bytes()[..8]);
    (u64::from_le_bytes(b) >> 11) as f64 / (1u64 << 53) as f64
}

impl SplitRule {
    /// The split of trial `id` on `day`.
    pub fn split_of(&self, id: &str, day: u32) -> &'static str {
        let test = match &self.test {
            TestSplit::Fraction { fraction } => draw(self.seed, "test", id) < *fraction,
            TestSplit::Days { days } => days.contains(&day),
            TestSplit::Trials { trials } => trials.iter().any(|t| t == id),
        };
        if test {
            "test"
        } else if draw(self.seed, "validation", id) < self.validation_fraction {
            "validation"
        } else {
            "train"
        }
    }
}

/// Everything a build is parameterised by (recorded in the manifest).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BuildConfig {
    /// Preprocessing.
    pub preprocess: trial::Settings,
    /// Windows and filters.
    pub windows: WindowSettings,
    /// Splits.
    pub split: SplitRule,
}

/// One source recording in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Source {
    /// The file's name.
    pub file: String,
    /// Its blake3 hash.
    pub blake3: String,
    /// Trial id.
    pub trial_id: String,
    /// Day.
    pub day: u32,
    /// Species.
    pub species: String,
    /// Sample.
    pub sample: String,
    /// Its split.
    pub split: &'static str,
    /// Rows in `samples`.
    pub samples: u64,
    /// Kept single-array windows.
    pub windows: u64,
    /// Filter counts per array.
    pub filters: BTreeMap<u8, FilterCounts>,
    /// Arrays left out, with the reason.
    pub unusable_arrays: BTreeMap<u8, String>,
    /// Segments too short to filter.
    pub short_segments: u64,
}

/// A file of the version, for `verify`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileEntry {
    /// Path inside the version folder.
    pub path: String,
    /// blake3.
    pub blake3: String,
    /// Size.
    pub bytes: u64,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: u32,
    /// Dataset name.
    pub name: String,
    /// Version number.
    pub version: u32,
    /// When it was built (given by the caller; the only field that differs between two builds
    /// of the same inputs).
    pub created: String,
    /// Software.
    pub tool: String,
    /// The resolved configuration.
    pub config: serde_json::Value,
    /// Every source recording that went in.
    pub sources: Vec<Source>,
    /// Files given that could not be used, with the reason.
    pub skipped: Vec<(String, String)>,
    /// Trial id -> split.
    pub splits: BTreeMap<String, &'static str>,
    /// Rows per table and split.
    pub rows: BTreeMap<String, BTreeMap<&'static str, u64>>,
    /// Windows per split and species.
    pub classes: BTreeMap<&'static str, BTreeMap<String, u64>>,
    /// Windows per split and direction bin (0..=3).
    pub bins: BTreeMap<&'static str, [u64; 4]>,
    /// Table schemas (column name: Arrow type).
    pub schema: BTreeMap<String, Vec<(String, String)>>,
    /// Every file with its hash.
    pub files: Vec<FileEntry>,
}

/// What the build reports while it runs.
#[derive(Debug, Clone, PartialEq)]
pub enum BuildEvent {
    /// Starting on file `index` of `of`.
    Trial {
        /// The file.
        file: PathBuf,
        /// 1-based.
        index: usize,
        /// Files in all.
        of: usize,
    },
    /// A file was skipped.
    Skipped {
        /// The file.
        file: PathBuf,
        /// Why.
        reason: String,
    },
}

fn hash_file(path: &Path) -> Result<(String, u64)> {
    let bytes = std::fs::read(path).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    Ok((
        blake3::hash(&bytes).to_hex().to_string(),
        bytes.len() as u64,
    ))
}

fn text(v: &serde_json::Value, key: &str) -> Option<String> {
    v.get(key).and_then(|x| x.as_str()).map(str::to_string)
}

fn config_json(c: &BuildConfig) -> serde_json::Value {
    serde_json::json!({
        "grid_ms": preprocess::GRID_NS / 1_000_000,
        "max_gap_s": c.preprocess.max_gap_s,
        "moving_average": c.preprocess.mean_samples,
        "savgol": { "window": c.preprocess.savgol_window, "order": 2, "mode": "interp" },
        "baseline_samples_before_present": c.preprocess.baseline_samples,
        "window": { "length": c.windows.length, "stride": c.windows.stride },
        "filters": {
            "boundary_deg": c.windows.rules.boundary_rad.to_degrees(),
            "distance_band_m": [c.windows.rules.distance_band.min_m, c.windows.rules.distance_band.max_m],
            "stable_pose": { "window_s": c.windows.rules.stable_pose.window_ns as f64 / 1e9, "tolerance_m": c.windows.rules.stable_pose.tolerance_m },
        },
        "split": c.split,
    })
}

/// Builds the next version of `name` in `store` from `recordings` (trial MCAP files), stamped
/// `created`; returns its folder and manifest.
pub fn build(
    recordings: &[PathBuf],
    store: &Store,
    name: &str,
    config: &BuildConfig,
    created: &str,
    report: &mut dyn FnMut(BuildEvent),
) -> Result<(PathBuf, Manifest)> {
    let lock = store.lock(name)?;
    let (staging, version) = store.stage(name, &lock)?;
    let mut manifest = Manifest {
        format: MANIFEST_FORMAT,
        name: name.to_string(),
        version,
        created: created.to_string(),
        tool: concat!("scensory-dataset ", env!("CARGO_PKG_VERSION")).to_string(),
        config: config_json(config),
        sources: Vec::new(),
        skipped: Vec::new(),
        splits: BTreeMap::new(),
        rows: BTreeMap::new(),
        classes: BTreeMap::new(),
        bins: BTreeMap::new(),
        schema: BTreeMap::new(),
        files: Vec::new(),
    };
    let length = config.windows.length;
    for (table, schema) in [
        ("samples", table::samples_schema()),
        ("windows_single", table::windows_single_schema(length)),
    ] {
        manifest.schema.insert(
            table.to_string(),
            schema
                .fields()
                .iter()
                .map(|f| (f.name().clone(), f.data_type().to_string()))
                .collect(),
        );
    }
    let mut sorted = recordings.to_vec();
    sorted.sort();
    let mut seen = BTreeMap::new();
    for (i, file) in sorted.iter().enumerate() {
        report(BuildEvent::Trial {
            file: file.clone(),
            index: i + 1,
            of: sorted.len(),
        });
        let mut skip = |reason: String, manifest: &mut Manifest| {
            report(BuildEvent::Skipped {
                file: file.clone(),
                reason: reason.clone(),
            });
            manifest.skipped.push((file.display().to_string(), reason));
        };
        let rec = match Recording::read(file) {
            Ok(r) => r,
            Err(e) => {
                skip(e.to_string(), &mut manifest);
                continue;
            }
        };
        let (Some(trial_id), Some(species), Some(rig)) = (
            text(&rec.trial, "trial_id"),
            text(&rec.trial, "species"),
            rec.rig.clone(),
        ) else {
            skip(
                "no scensory.trial / scensory.rig metadata (trial_id, species, rig)".into(),
                &mut manifest,
            );
            continue;
        };
        if let Some(other) = seen.insert(trial_id.clone(), file.clone()) {
            skip(
                format!("trial {trial_id} is already in {}", other.display()),
                &mut manifest,
            );
            continue;
        }
        let day = rec
            .trial
            .get("day")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0) as u32;
        let sample = text(&rec.trial, "sample_id").unwrap_or_default();
        let signal = match trial::preprocess(&rec, file, &config.preprocess) {
            Ok(s) => s,
            Err(e) => {
                skip(e.to_string(), &mut manifest);
                continue;
            }
        };
        let split = config.split.split_of(&trial_id, day);
        let (windows, filters) = windows::single_windows(&signal, &rig, &config.windows);
        let keys = table::TrialKeys {
            trial_id: trial_id.clone(),
            day,
            species: species.clone(),
            sample: sample.clone(),
        };
        let samples = table::samples_batch(&trial_id, &signal, file)?;
        let rel = format!("samples/trial_id={trial_id}/part-0.parquet");
        table::write_parquet(&staging.join(&rel), &samples)?;
        let n_samples = samples.num_rows() as u64;
        if !windows.is_empty() {
            let batch = table::windows_single_batch(&keys, &windows, length, file)?;
            let rel = format!("windows_single/split={split}/part-{trial_id}.parquet");
            table::write_parquet(&staging.join(&rel), &batch)?;
        }
        *manifest
            .rows
            .entry("samples".into())
            .or_default()
            .entry(split)
            .or_default() += n_samples;
        *manifest
            .rows
            .entry("windows_single".into())
            .or_default()
            .entry(split)
            .or_default() += windows.len() as u64;
        *manifest
            .classes
            .entry(split)
            .or_default()
            .entry(species.clone())
            .or_default() += windows.len() as u64;
        let bins = manifest.bins.entry(split).or_default();
        for w in &windows {
            bins[usize::from(w.bin.index())] += 1;
        }
        let (blake3, _) = hash_file(file)?;
        manifest.splits.insert(trial_id.clone(), split);
        manifest.sources.push(Source {
            // The name only: the hash identifies the content, and where it lay is no part of it.
            file: file.file_name().map_or_else(
                || file.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            ),
            blake3,
            trial_id,
            day,
            species,
            sample,
            split,
            samples: n_samples,
            windows: windows.len() as u64,
            filters,
            unusable_arrays: signal.unusable.into_iter().collect(),
            short_segments: signal.arrays.iter().map(|a| a.short_segments as u64).sum(),
        });
    }
    // Every file of the version, hashed, in path order.
    let mut files = Vec::new();
    collect_files(&staging, &staging, &mut files)?;
    files.sort();
    for rel in files {
        let (blake3, bytes) = hash_file(&staging.join(&rel))?;
        manifest.files.push(FileEntry {
            path: rel,
            blake3,
            bytes,
        });
    }
    let path = staging.join("manifest.json");
    let mut json = serde_json::to_vec_pretty(&manifest).map_err(|e| DatasetError::Format {
        file: path.clone(),
        message: e.to_string(),
    })?;
    json.push(b'\n');
    std::fs::write(&path, json).map_err(|error| DatasetError::Io {
        file: path.clone(),
        error,
    })?;
    let published = store.publish(name, &staging, version, &lock)?;
    Ok((published, manifest))
}

fn collect_files(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|error| DatasetError::Io {
        file: dir.to_path_buf(),
        error,
    })?;
    for e in entries {
        let e = e.map_err(|error| DatasetError::Io {
            file: dir.to_path_buf(),
            error,
        })?;
        let p = e.path();
        if p.is_dir() {
            collect_files(root, &p, out)?;
        } else if let Ok(rel) = p.strip_prefix(root) {
            out.push(rel.display().to_string());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_depend_only_on_seed_and_trial() {
        let r = SplitRule::default();
        let ids: Vec<String> = (0..2000)
            .map(|i| format!("d{:02}-s{:02}", i / 20, i % 20))
            .collect();
        let test = ids.iter().filter(|id| r.split_of(id, 1) == "test").count();
        // 20 % of 2000 = 400, binomial sd about 18.
        assert!((340..460).contains(&test), "{test}");
        assert_eq!(r.split_of("d01-s01", 1), r.split_of("d01-s01", 1));
        let by_day = SplitRule {
            test: TestSplit::Days { days: vec![2] },
            validation_fraction: 0.0,
            seed: 0,
        };
        assert_eq!(
            (by_day.split_of("a", 2), by_day.split_of("b", 1)),
            ("test", "train")
        );
        let by_list = SplitRule {
            test: TestSplit::Trials {
                trials: vec!["x".into()],
            },
            validation_fraction: 1.0,
            seed: 0,
        };
        assert_eq!(
            (by_list.split_of("x", 1), by_list.split_of("y", 1)),
            ("test", "validation")
        );
    }
}
