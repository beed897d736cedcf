//! The dataset build (DESIGN section 7): trial recordings -> a new immutable version of a dataset
//! in the store: the aligned `samples`, the labelled `windows_single` and `windows_multi`, a
//! `splits.json` a user may edit, and a manifest that says where every row came from.
//!
//! Two passes, each parallel over trials (rayon) and bounded in memory by a trial:
//! 1. read, preprocess ([`preprocess`], [`trial`]), cut and label windows ([`windows`],
//!    [`multi`]); write `samples` and spill the windows unshifted; note each trial's gas minima;
//! 2. with the positive shift fitted on the training trials and, for window-level validation,
//!    the stratified draw over all training windows, write each trial's windows to their
//!    split's partition ([`finish`]) and fit the scalers.
//!
//! A file that cannot be used (truncated, not MCAP, never presented, a duplicate trial) is
//! reported with its reason and skipped, unless the build is strict. Trials keep their split
//! from the parent version ([`splits`]). Outputs are identical for identical inputs and config
//! whatever the thread count; only `created` in the manifest differs.

pub mod config;
pub mod finish;
pub mod manifest;
pub mod multi;
pub mod preprocess;
pub mod splits;
pub mod table;
pub mod trial;
pub mod windows;

pub use config::BuildConfig;
pub use manifest::{Manifest, Source};
pub use splits::{Split, SplitRule, SplitsFile, TestSplit, Validation};

use crate::recording::Recording;
use crate::store::{DatasetRef, Store};
use crate::{DatasetError, Result};
use finish::{Routing, Stats, class, window_hash};
use manifest::{FileEntry, MANIFEST_FORMAT, Skipped};
use rayon::prelude::*;
use scensory_labeling::GAS_CHANNELS;
use splits::{Inherited, WindowDraw};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Which version's splits a build inherits.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum Parent {
    /// The latest version of the dataset being built, if there is one.
    #[default]
    Latest,
    /// This version (of any dataset in the store).
    Version(DatasetRef),
    /// None: every trial is assigned by the rule.
    None,
}

/// Reads one input file as a recording (the native reader, or a legacy import).
pub type Reader<'a> = &'a (dyn Fn(&Path) -> Result<Recording> + Sync);

/// What to build.
pub struct Request<'a> {
    /// Trial recordings.
    pub recordings: &'a [PathBuf],
    /// Dataset name.
    pub name: &'a str,
    /// Parameters.
    pub config: &'a BuildConfig,
    /// Whose splits to keep.
    pub parent: Parent,
    /// An edited `splits.json`, whose trials take its splits.
    pub splits: Option<&'a SplitsFile>,
    /// Stop, publishing nothing, if any file is skipped or any array unusable.
    pub strict: bool,
    /// The manifest's creation stamp.
    pub created: &'a str,
    /// How files are read.
    pub reader: Reader<'a>,
}

/// What the build reports while it runs (from worker threads, in no fixed order).
#[derive(Debug, Clone, PartialEq)]
pub enum BuildEvent {
    /// A file was read and preprocessed (first pass).
    Read {
        /// The file.
        file: PathBuf,
    },
    /// A file was skipped.
    Skipped {
        /// The file.
        file: PathBuf,
        /// Why.
        reason: String,
    },
    /// A trial is usable but incomplete (an array left out, no multi-array windows).
    Note {
        /// The trial.
        trial_id: String,
        /// What is missing.
        message: String,
    },
    /// A trial's windows were written (second pass).
    Wrote {
        /// The trial.
        trial_id: String,
    },
}

/// The first pass's result for one trial: everything but its windows, which are spilled.
struct Read {
    source: Source,
    /// Arrays the rig names.
    arrays: usize,
    /// Minimum of each gas channel over the trial's samples.
    gas_min: [f64; GAS_CHANNELS],
    /// (class, hash) of every window, by table, for the stratified draw.
    classes: BTreeMap<&'static str, Vec<(String, u64)>>,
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

fn spill_path(staging: &Path, index: usize, table: &str) -> PathBuf {
    staging.join(".spill").join(format!("{index:05}.{table}"))
}

/// First pass over file `index`: `Err` is the reason to skip it.
fn read_one(
    file: &Path,
    index: usize,
    staging: &Path,
    req: &Request<'_>,
    inherited: &Inherited,
) -> std::result::Result<Read, String> {
    let rec = (req.reader)(file).map_err(|e| e.to_string())?;
    let (Some(info), Some(rig)) = (rec.trial.clone(), rec.rig.clone()) else {
        return Err("no scensory.trial / scensory.rig metadata (trial_id, species, rig)".into());
    };
    let (trial_id, species, day) = (info.trial_id, info.species, info.day);
    let keys = table::TrialKeys {
        trial_id: trial_id.clone(),
        day,
        species: species.clone(),
        sample: info.sample_id,
    };
    let config = req.config;
    let signal = trial::preprocess(&rec, file, &config.preprocess).map_err(|e| e.to_string())?;
    drop(rec);
    let (split, split_from) = config.split.assign(&trial_id, day, inherited);
    let length = config.windows.length;
    let (single, filters) = windows::single_windows(&signal, &rig, &config.windows);
    let multi = multi::multi_windows(&signal, &rig, &config.windows);
    let e = |e: DatasetError| e.to_string();
    let samples = table::samples_batch(&trial_id, &signal, file).map_err(e)?;
    table::write_parquet(&spill_path(staging, index, "samples.parquet"), &samples).map_err(e)?;
    let single_batch = table::windows_single_batch(&keys, &single, length, file).map_err(e)?;
    table::write_spill(&spill_path(staging, index, "windows_single"), &single_batch).map_err(e)?;
    let multi_batch =
        table::windows_multi_batch(&keys, &multi.windows, length, rig.arrays.len(), file)
            .map_err(e)?;
    table::write_spill(&spill_path(staging, index, "windows_multi"), &multi_batch).map_err(e)?;
    let mut gas_min = [f64::INFINITY; GAS_CHANNELS];
    for a in &signal.arrays {
        for seg in &a.segments {
            for row in &seg.gas {
                for (m, v) in gas_min.iter_mut().zip(row) {
                    *m = m.min(*v);
                }
            }
        }
    }
    let mut classes = BTreeMap::new();
    if matches!(config.split.validation, Validation::Windows { .. }) {
        for (table, batch) in [
            ("windows_single", &single_batch),
            ("windows_multi", &multi_batch),
        ] {
            let ids = batch.column_by_name("window_id");
            let ids = ids.and_then(|c| c.as_any().downcast_ref::<arrow::array::StringArray>());
            let bins = batch.column_by_name("bin");
            let bins = bins.and_then(|c| c.as_any().downcast_ref::<arrow::array::UInt8Array>());
            if let (Some(ids), Some(bins)) = (ids, bins) {
                classes.insert(
                    table,
                    (0..batch.num_rows())
                        .map(|i| {
                            (
                                class(&species, bins.value(i)),
                                window_hash(config.split.seed, ids.value(i)),
                            )
                        })
                        .collect(),
                );
            }
        }
    }
    let (blake3, _) = hash_file(file).map_err(e)?;
    let source = Source {
        // The name only: the hash identifies the content, and where it lay is no part of it.
        file: file.file_name().map_or_else(
            || file.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
        blake3,
        trial_id,
        day,
        species,
        sample: keys.sample.clone(),
        split,
        split_from,
        samples: samples.num_rows() as u64,
        windows_single: single.len() as u64,
        windows_multi: multi.windows.len() as u64,
        filters,
        multi_filters: multi.counts,
        multi_missing: multi.missing,
        unusable_arrays: signal.unusable.into_iter().collect(),
        short_segments: signal.arrays.iter().map(|a| a.short_segments as u64).sum(),
    };
    Ok(Read {
        source,
        arrays: rig.arrays.len(),
        gas_min,
        classes,
    })
}

/// Removes the staging folder unless the version was published.
struct Staging(Option<PathBuf>);

impl Drop for Staging {
    fn drop(&mut self) {
        if let Some(dir) = self.0.take() {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

fn schemas(config: &BuildConfig, arrays: usize) -> BTreeMap<String, Vec<(String, String)>> {
    let length = config.windows.length;
    [
        ("samples", table::samples_schema()),
        ("windows_single", table::windows_single_schema(length)),
        ("windows_multi", table::windows_multi_schema(length, arrays)),
    ]
    .into_iter()
    .map(|(t, s)| {
        (
            t.to_string(),
            s.fields()
                .iter()
                .map(|f| (f.name().clone(), f.data_type().to_string()))
                .collect(),
        )
    })
    .collect()
}

/// Builds the next version of `req.name` in `store`; returns its folder and manifest.
pub fn build(
    req: &Request<'_>,
    store: &Store,
    report: &(dyn Fn(BuildEvent) + Sync),
) -> Result<(PathBuf, Manifest)> {
    let lock = store.lock(req.name)?;
    let parent = match &req.parent {
        Parent::Latest => store
            .versions(req.name)?
            .last()
            .map(|&v| DatasetRef::new(req.name, Some(v))),
        Parent::Version(r) => Some(r.clone()),
        Parent::None => None,
    };
    let mut inherited = Inherited::default();
    let parent_id = match parent {
        Some(r) => {
            let m = store.manifest(&r)?;
            inherited.parent = m.splits.clone();
            Some(m.id())
        }
        None => None,
    };
    if let Some(f) = req.splits {
        inherited.file = f.trials.clone();
    }
    let (staging_dir, version) = store.stage(req.name, &lock)?;
    let mut staging = Staging(Some(staging_dir.clone()));
    let mut sorted = req.recordings.to_vec();
    sorted.sort();
    sorted.dedup();

    // Pass 1.
    let reads: Vec<std::result::Result<Read, String>> = sorted
        .par_iter()
        .enumerate()
        .map(|(i, file)| {
            let r = read_one(file, i, &staging_dir, req, &inherited);
            match &r {
                Ok(_) => report(BuildEvent::Read { file: file.clone() }),
                Err(reason) => report(BuildEvent::Skipped {
                    file: file.clone(),
                    reason: reason.clone(),
                }),
            }
            r
        })
        .collect();
    let mut skipped = Vec::new();
    let mut kept: Vec<(usize, Read)> = Vec::new();
    let mut seen: BTreeMap<String, PathBuf> = BTreeMap::new();
    for (i, (file, r)) in sorted.iter().zip(reads).enumerate() {
        let reason = match r {
            Err(reason) => reason,
            Ok(read) => {
                if let Some(other) = seen.get(&read.source.trial_id) {
                    // Found only now that both are read: reported here, not by the first pass.
                    let reason = format!(
                        "trial {} is already in {}",
                        read.source.trial_id,
                        other.display()
                    );
                    report(BuildEvent::Skipped {
                        file: file.clone(),
                        reason: reason.clone(),
                    });
                    reason
                } else {
                    seen.insert(read.source.trial_id.clone(), file.clone());
                    kept.push((i, read));
                    continue;
                }
            }
        };
        skipped.push(Skipped {
            file: file.display().to_string(),
            reason,
        });
    }
    for (_, r) in &kept {
        for (id, why) in &r.source.unusable_arrays {
            report(BuildEvent::Note {
                trial_id: r.source.trial_id.clone(),
                message: format!("array {id} left out: {why}"),
            });
        }
        if let Some(why) = &r.source.multi_missing {
            report(BuildEvent::Note {
                trial_id: r.source.trial_id.clone(),
                message: format!("no multi-array windows ({why})"),
            });
        }
    }
    if req.strict {
        let mut problems: Vec<String> = skipped
            .iter()
            .map(|s| format!("{}: {}", s.file, s.reason))
            .collect();
        for (_, r) in &kept {
            for (id, why) in &r.source.unusable_arrays {
                problems.push(format!("{}: array {id} unusable: {why}", r.source.file));
            }
        }
        if !problems.is_empty() {
            return Err(DatasetError::Strict { problems });
        }
    }

    // The training split's shift, and the window draw.
    let mut gas_min = [f64::INFINITY; GAS_CHANNELS];
    for (_, r) in kept.iter().filter(|(_, r)| r.source.split == Split::Train) {
        for (m, v) in gas_min.iter_mut().zip(r.gas_min) {
            *m = m.min(v);
        }
    }
    let shift: [f64; GAS_CHANNELS] = std::array::from_fn(|c| {
        if gas_min[c].is_finite() {
            (-gas_min[c]).max(0.0)
        } else {
            0.0
        }
    });
    let draws: BTreeMap<&str, WindowDraw> = match config_validation(req.config) {
        Some(fraction) => ["windows_single", "windows_multi"]
            .into_iter()
            .map(|table| {
                let mut by_class: BTreeMap<String, Vec<u64>> = BTreeMap::new();
                for (_, r) in kept.iter().filter(|(_, r)| r.source.split == Split::Train) {
                    for (c, h) in r.classes.get(table).into_iter().flatten() {
                        by_class.entry(c.clone()).or_default().push(*h);
                    }
                }
                (table, WindowDraw::new(fraction, by_class))
            })
            .collect(),
        None => BTreeMap::new(),
    };

    // Pass 2.
    let finished: Vec<Result<Vec<finish::Finished>>> = kept
        .par_iter()
        .map(|(i, r)| {
            let id = &r.source.trial_id;
            let samples = staging_dir
                .join("samples")
                .join(format!("trial_id={id}"))
                .join("part-0.parquet");
            if let Some(dir) = samples.parent() {
                std::fs::create_dir_all(dir).map_err(|error| DatasetError::Io {
                    file: dir.to_path_buf(),
                    error,
                })?;
            }
            let spilled = spill_path(&staging_dir, *i, "samples.parquet");
            std::fs::rename(&spilled, &samples).map_err(|error| DatasetError::Io {
                file: spilled.clone(),
                error,
            })?;
            let out = ["windows_single", "windows_multi"]
                .into_iter()
                .map(|table| {
                    finish::finish(
                        &spill_path(&staging_dir, *i, table),
                        &staging_dir.join(table),
                        id,
                        Routing {
                            trial: r.source.split,
                            draw: draws.get(table),
                            seed: req.config.split.seed,
                        },
                        &shift,
                    )
                })
                .collect::<Result<Vec<_>>>()?;
            report(BuildEvent::Wrote {
                trial_id: id.clone(),
            });
            Ok(out)
        })
        .collect();
    let spill = staging_dir.join(".spill");
    std::fs::remove_dir_all(&spill).map_err(|error| DatasetError::Io { file: spill, error })?;

    let arrays = kept.iter().map(|(_, r)| r.arrays).max().unwrap_or(0);
    let mut manifest = Manifest {
        format: MANIFEST_FORMAT,
        name: req.name.to_string(),
        version,
        parent: parent_id,
        created: req.created.to_string(),
        tool: concat!("scensory-dataset ", env!("CARGO_PKG_VERSION")).to_string(),
        config: req.config.clone(),
        sources: Vec::new(),
        skipped,
        splits: BTreeMap::new(),
        rows: BTreeMap::new(),
        classes: BTreeMap::new(),
        bins: BTreeMap::new(),
        shift,
        scalers: BTreeMap::new(),
        schema: schemas(req.config, arrays),
        files: Vec::new(),
    };
    let mut stats: BTreeMap<&str, Stats> = BTreeMap::new();
    for ((_, r), f) in kept.into_iter().zip(finished) {
        let f = f?;
        let s = r.source;
        *manifest
            .rows
            .entry("samples".into())
            .or_default()
            .entry(s.split)
            .or_default() += s.samples;
        for (table, part) in ["windows_single", "windows_multi"].into_iter().zip(&f) {
            let rows = manifest.rows.entry(table.into()).or_default();
            for (split, n) in &part.rows {
                *rows.entry(*split).or_default() += n;
            }
            let classes = manifest.classes.entry(table.into()).or_default();
            for (split, by) in &part.classes {
                for (species, n) in by {
                    *classes
                        .entry(*split)
                        .or_default()
                        .entry(species.clone())
                        .or_default() += n;
                }
            }
            let bins = manifest.bins.entry(table.into()).or_default();
            for (split, b) in &part.bins {
                let into = bins.entry(*split).or_default();
                for (x, y) in into.iter_mut().zip(b) {
                    *x += y;
                }
            }
            stats.entry(table).or_default().merge(&part.train);
        }
        manifest.splits.insert(s.trial_id.clone(), s.split);
        manifest.sources.push(s);
    }
    for (table, st) in stats {
        if let Some(sc) = st.scaler() {
            manifest.scalers.insert(table.to_string(), sc);
        }
    }
    let splits_file = SplitsFile {
        format: 1,
        dataset: manifest.id(),
        rule: Some(req.config.split.clone()),
        trials: manifest.splits.clone(),
    };
    write_json(&staging_dir.join("splits.json"), &splits_file)?;
    // Every file of the version, hashed, in path order.
    let mut files = Vec::new();
    crate::store::list_files(&staging_dir, &staging_dir, &mut files)?;
    files.sort();
    for rel in files {
        let (blake3, bytes) = hash_file(&staging_dir.join(&rel))?;
        manifest.files.push(FileEntry {
            path: rel,
            blake3,
            bytes,
        });
    }
    write_json(&staging_dir.join("manifest.json"), &manifest)?;
    let published = store.publish(req.name, &staging_dir, version, &lock)?;
    staging.0 = None;
    Ok((published, manifest))
}

fn config_validation(c: &BuildConfig) -> Option<f64> {
    match c.split.validation {
        Validation::Windows { fraction } => Some(fraction),
        Validation::Trials { .. } => None,
    }
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut json = serde_json::to_vec_pretty(value).map_err(|e| DatasetError::Format {
        file: path.to_path_buf(),
        message: e.to_string(),
    })?;
    json.push(b'\n');
    std::fs::write(path, json).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })
}
