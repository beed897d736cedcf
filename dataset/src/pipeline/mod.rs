//! The dataset build (DESIGN section 7): trial recordings -> a new immutable version of a dataset
//! in the store: the aligned `samples`, the labelled `windows_single` and `windows_multi`, a
//! `splits.json` a user may edit, and a manifest that says where every row came from.
//!
//! Two passes, each parallel over trials (rayon) and bounded in memory by a trial:
//! 1. read, preprocess ([`preprocess`], [`trial_signal`]), cut and label windows ([`single_windows`],
//!    `multi`); write `samples` and spill the windows unshifted (`spill`); note each trial's
//!    gas minima;
//! 2. with the positive shift fitted on the training trials and, for window-level validation,
//!    the stratified draw over all training windows, write each trial's windows to their
//!    split's partition (`route`) and fit the scalers.
//!
//! A file that cannot be used (truncated, not MCAP, never presented, a duplicate trial) is
//! reported with its reason and skipped, unless the build is strict. Trials keep their split
//! from the parent version ([`crate::split`]). Outputs are identical for identical inputs and
//! config whatever the thread count; only `created` in the manifest differs.
//!
//! [`cut_recording`] is the same cut without labels, for a model applied to a recording.

mod multi;
pub mod preprocess;
mod route;
mod signal;
mod single;
mod spill;

use crate::config::{BuildConfig, PreprocessConfig, WindowConfig};
use crate::recording::Recording;
use crate::split::{Inherited, Split, SplitsFile, Validation, WindowDraw, split_warnings};
use crate::store::manifest::{MANIFEST_FORMAT, Skipped, Source};
use crate::store::table::{self, Table, column, samples_file};
use crate::store::{DatasetRef, Manifest, SPLITS_FILE, StagedVersion, Stats, Store};
use crate::{DatasetError, Result};
use rayon::prelude::*;
use route::{Routed, Routing, class, window_hash};
use scensory_labeling::GAS_CHANNELS;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use signal::{ArraySignal, Series, TrialSignal, trial_signal};
pub use single::{UnlabelledWindow, single_windows};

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
    /// The build lock was left by a build that died; this build took it over.
    TookOverLock {
        /// The lock file.
        lock: PathBuf,
        /// The dead holder's process id.
        holder: String,
    },
    /// A version of the dataset whose manifest does not read; passed over as the parent.
    DamagedVersion {
        /// `NAME@vN`.
        version: String,
        /// Why.
        reason: String,
    },
    /// A file was read and preprocessed (first pass).
    Read {
        /// The file.
        file: PathBuf,
    },
    /// The version is published, but something in it is likely not what was meant (a split
    /// left empty, a test day or splits-file trial that matched no input).
    Warning {
        /// What, and what to do about it.
        message: String,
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

/// A trial the first pass prepared: everything but its windows, which are spilled.
struct Prepared {
    /// Its position among the sorted inputs (names its spill files).
    index: usize,
    source: Source,
    /// Arrays the rig names.
    arrays: usize,
    /// Minimum of each gas channel over the trial's samples.
    gas_min: [f64; GAS_CHANNELS],
    /// (class, hash) of every window, by table, for the stratified draw.
    classes: BTreeMap<Table, Vec<(String, u64)>>,
}

/// Builds the next version of `req.name` in `store`; returns its folder and manifest.
pub fn build(
    req: &Request<'_>,
    store: &Store,
    report: &(dyn Fn(BuildEvent) + Sync),
) -> Result<(PathBuf, Manifest)> {
    let staged = store.begin(req.name)?;
    if let Some(holder) = staged.lock().took_over() {
        report(BuildEvent::TookOverLock {
            lock: staged.lock().path().to_path_buf(),
            holder: holder.to_string(),
        });
    }
    let (parent, inherited) = inherit(req, store, report)?;
    let mut inputs = req.recordings.to_vec();
    inputs.sort();
    inputs.dedup();
    let prepared = first_pass(req, &inputs, staged.dir(), &inherited, report)?;
    let (kept, skipped) = keep_one_per_trial(&inputs, prepared, report);
    if kept.is_empty() {
        return Err(DatasetError::NothingToPublish {
            inputs: inputs.len(),
            skipped: skipped
                .iter()
                .map(|s| format!("{}: {}", s.file, s.reason))
                .collect(),
        });
    }
    report_notes(&kept, report);
    if req.strict {
        refuse_unusable(&kept, &skipped)?;
    }
    let shift = training_shift(&kept);
    let draws = window_draws(req.config, &kept);
    let routed = second_pass(req, &kept, staged.dir(), &draws, &shift, report)?;
    let mut manifest = manifest(req, &staged, parent, skipped, shift, kept, routed);
    report_split_warnings(req, &manifest, report);
    let splits_file = SplitsFile {
        format: 1,
        dataset: manifest.id(),
        rule: Some(req.config.split.clone()),
        trials: manifest.splits.clone(),
    };
    crate::store::write_json(&staged.dir().join(SPLITS_FILE), &splits_file)?;
    let published = staged.publish(&mut manifest)?;
    Ok((published, manifest))
}

/// Warns of splits the version leaves empty or that name trials and days it does not have.
fn report_split_warnings(
    req: &Request<'_>,
    manifest: &Manifest,
    report: &(dyn Fn(BuildEvent) + Sync),
) {
    let trials: Vec<(&str, u32)> = manifest
        .sources
        .iter()
        .map(|s| (s.trial_id.as_str(), s.day))
        .collect();
    let rows = manifest
        .rows
        .get(&Table::WindowsSingle)
        .cloned()
        .unwrap_or_default();
    for message in split_warnings(&req.config.split, req.splits, &trials, &rows) {
        report(BuildEvent::Warning { message });
    }
}

/// The parent version (`NAME@vN`) and the splits the build must keep: the parent's, with an
/// edited splits file's over them. The latest version is the latest whose manifest reads: a
/// damaged one is reported and passed over; a damaged version named as the parent is an error.
fn inherit(
    req: &Request<'_>,
    store: &Store,
    report: &(dyn Fn(BuildEvent) + Sync),
) -> Result<(Option<String>, Inherited)> {
    let parent = match &req.parent {
        Parent::Latest => {
            let mut found = None;
            for &v in store.versions(req.name)?.iter().rev() {
                let r = DatasetRef::new(req.name, Some(v));
                match store.manifest(&r) {
                    Ok(m) => {
                        found = Some(m);
                        break;
                    }
                    Err(e) => report(BuildEvent::DamagedVersion {
                        version: r.to_string(),
                        reason: e.to_string(),
                    }),
                }
            }
            found
        }
        Parent::Version(r) => Some(store.manifest(r).map_err(|e| DatasetError::Parent {
            version: r.to_string(),
            error: Box::new(e),
        })?),
        Parent::None => None,
    };
    let mut inherited = Inherited::default();
    let parent_id = parent.map(|m| {
        inherited.parent = m.splits.clone();
        m.id()
    });
    if let Some(f) = req.splits {
        inherited.file = f.trials.clone();
    }
    Ok((parent_id, inherited))
}

/// Pass 1 over every input, in parallel: each prepared, or the reason to skip it. An error
/// writing the staging folder (a full disk) is no input's fault: it ends the build.
fn first_pass(
    req: &Request<'_>,
    inputs: &[PathBuf],
    staging: &Path,
    inherited: &Inherited,
    report: &(dyn Fn(BuildEvent) + Sync),
) -> Result<Vec<std::result::Result<Prepared, String>>> {
    inputs
        .par_iter()
        .enumerate()
        .map(|(i, file)| {
            let r = match cut_trial(file, req, inherited) {
                Ok(cut) => Ok(spill_trial(cut, file, i, staging, req)?),
                Err(reason) => Err(reason),
            };
            match &r {
                Ok(_) => report(BuildEvent::Read { file: file.clone() }),
                Err(reason) => report(BuildEvent::Skipped {
                    file: file.clone(),
                    reason: reason.clone(),
                }),
            }
            Ok(r)
        })
        .collect()
}

/// A trial read, checked, preprocessed and cut into windows, before anything is written.
struct Cut {
    keys: crate::store::TrialKeys,
    rig_arrays: usize,
    signal: TrialSignal,
    single: Vec<crate::store::SingleWindow>,
    filters: BTreeMap<u8, crate::store::manifest::FilterCounts>,
    multi: multi::MultiWindows,
    split: Split,
    split_from: crate::split::Origin,
    blake3: String,
}

/// Reads and cuts input `file`; `Err` is the reason to skip it (the input's problem: it does
/// not read, lacks metadata, holds an id that breaks the grammar, never presented).
fn cut_trial(
    file: &Path,
    req: &Request<'_>,
    inherited: &Inherited,
) -> std::result::Result<Cut, String> {
    let e = |e: DatasetError| e.to_string();
    let rec = (req.reader)(file).map_err(e)?;
    let (Some(info), Some(rig)) = (rec.trial.clone(), rec.rig.clone()) else {
        return Err("no scensory.trial / scensory.rig metadata (trial_id, species, rig)".into());
    };
    for (field, id) in [
        ("trial_id", &info.trial_id),
        ("species", &info.species),
        ("sample_id", &info.sample_id),
    ] {
        // The trial id names the version's files; species and plate are labels and folders.
        if !(field == "sample_id" && id.is_empty())
            && let Err(e) = scensory_labeling::check_id(id)
        {
            return Err(format!("scensory.trial {field}: {e}"));
        }
    }
    let config = req.config;
    let signal = trial_signal(&rec, file, &config.preprocess).map_err(e)?;
    drop(rec);
    let (split, split_from) = config.split.assign(&info.trial_id, info.day, inherited);
    let (single, filters) = single_windows(&signal, &rig, &config.windows);
    let multi = multi::multi_windows(&signal, &rig, &config.windows);
    let (blake3, _) = crate::store::hash_file(file).map_err(e)?;
    Ok(Cut {
        keys: crate::store::TrialKeys {
            trial_id: info.trial_id,
            day: info.day,
            species: info.species,
            sample: info.sample_id,
        },
        rig_arrays: rig.arrays.len(),
        signal,
        single,
        filters,
        multi,
        split,
        split_from,
        blake3,
    })
}

/// Writes input `index`'s `samples` and spills its windows into the staging folder; an error
/// here is the output's (the build stops).
fn spill_trial(
    cut: Cut,
    file: &Path,
    index: usize,
    staging: &Path,
    req: &Request<'_>,
) -> Result<Prepared> {
    let config = req.config;
    let length = config.windows.length;
    let keys = &cut.keys;
    let samples = signal::samples_batch(&keys.trial_id, &cut.signal, file)?;
    table::write_parquet(&spill::path(staging, index, "samples.parquet"), &samples)?;
    let single_batch = crate::store::rows::windows_single_batch(keys, &cut.single, length, file)?;
    let multi_batch = crate::store::rows::windows_multi_batch(
        keys,
        &cut.multi.windows,
        length,
        cut.rig_arrays,
        file,
    )?;
    let mut classes = BTreeMap::new();
    for (table, batch) in [
        (Table::WindowsSingle, &single_batch),
        (Table::WindowsMulti, &multi_batch),
    ] {
        spill::write(&spill::path(staging, index, table.name()), batch)?;
        if matches!(config.split.validation, Validation::Windows { .. }) {
            classes.insert(
                table,
                window_classes(batch, &keys.species, config.split.seed),
            );
        }
    }
    let source = Source {
        // The name only: the hash identifies the content, and where it lay is no part of it.
        file: file.file_name().map_or_else(
            || file.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
        blake3: cut.blake3,
        trial_id: keys.trial_id.clone(),
        day: keys.day,
        species: keys.species.clone(),
        sample: keys.sample.clone(),
        split: cut.split,
        split_from: cut.split_from,
        samples: samples.num_rows() as u64,
        windows_single: cut.single.len() as u64,
        windows_multi: cut.multi.windows.len() as u64,
        filters: cut.filters,
        multi_filters: cut.multi.counts,
        multi_missing: cut.multi.missing,
        unusable_arrays: cut.signal.unusable.iter().cloned().collect(),
        short_segments: cut
            .signal
            .arrays
            .iter()
            .map(|a| a.short_segments as u64)
            .sum(),
    };
    Ok(Prepared {
        index,
        source,
        arrays: cut.rig_arrays,
        gas_min: gas_minima(&cut.signal),
        classes,
    })
}

/// The least value of each gas channel over a trial's preprocessed samples.
fn gas_minima(signal: &TrialSignal) -> [f64; GAS_CHANNELS] {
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
    gas_min
}

/// (class, draw hash) of every window of a batch, for the stratified window draw.
fn window_classes(
    batch: &arrow::record_batch::RecordBatch,
    species: &str,
    seed: u64,
) -> Vec<(String, u64)> {
    let ids = batch.column_by_name(column::WINDOW_ID);
    let ids = ids.and_then(|c| c.as_any().downcast_ref::<arrow::array::StringArray>());
    let bins = batch.column_by_name(column::BIN);
    let bins = bins.and_then(|c| c.as_any().downcast_ref::<arrow::array::UInt8Array>());
    let (Some(ids), Some(bins)) = (ids, bins) else {
        return Vec::new();
    };
    (0..batch.num_rows())
        .map(|i| {
            (
                class(species, bins.value(i)),
                window_hash(seed, ids.value(i)),
            )
        })
        .collect()
}

/// The prepared trials, one per trial id (the first file in name order wins; the others are
/// skipped, naming it), and every skipped file with its reason.
fn keep_one_per_trial(
    inputs: &[PathBuf],
    prepared: Vec<std::result::Result<Prepared, String>>,
    report: &(dyn Fn(BuildEvent) + Sync),
) -> (Vec<Prepared>, Vec<Skipped>) {
    let mut skipped = Vec::new();
    let mut kept: Vec<Prepared> = Vec::new();
    let mut seen: BTreeMap<String, PathBuf> = BTreeMap::new();
    for (file, r) in inputs.iter().zip(prepared) {
        let reason = match r {
            Err(reason) => reason,
            Ok(p) => {
                if let Some(other) = seen.get(&p.source.trial_id) {
                    // Found only now that both are read: reported here, not by the first pass.
                    let reason = format!(
                        "trial {} is already in {}",
                        p.source.trial_id,
                        other.display()
                    );
                    report(BuildEvent::Skipped {
                        file: file.clone(),
                        reason: reason.clone(),
                    });
                    reason
                } else {
                    seen.insert(p.source.trial_id.clone(), file.clone());
                    kept.push(p);
                    continue;
                }
            }
        };
        skipped.push(Skipped {
            file: file.display().to_string(),
            reason,
        });
    }
    (kept, skipped)
}

/// Reports the arrays left out of kept trials and trials without multi-array windows.
fn report_notes(kept: &[Prepared], report: &(dyn Fn(BuildEvent) + Sync)) {
    for p in kept {
        for (id, why) in &p.source.unusable_arrays {
            report(BuildEvent::Note {
                trial_id: p.source.trial_id.clone(),
                message: format!("array {id} left out: {why}"),
            });
        }
        if let Some(why) = &p.source.multi_missing {
            report(BuildEvent::Note {
                trial_id: p.source.trial_id.clone(),
                message: format!("no multi-array windows ({why})"),
            });
        }
    }
}

/// A strict build's refusal: every skipped file and unusable array, or nothing.
fn refuse_unusable(kept: &[Prepared], skipped: &[Skipped]) -> Result<()> {
    let mut problems: Vec<String> = skipped
        .iter()
        .map(|s| format!("{}: {}", s.file, s.reason))
        .collect();
    for p in kept {
        for (id, why) in &p.source.unusable_arrays {
            problems.push(format!("{}: array {id} unusable: {why}", p.source.file));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(DatasetError::Strict { problems })
    }
}

/// The positive shift of each gas channel: `max(0, -min)` over the training trials' samples.
fn training_shift(kept: &[Prepared]) -> [f64; GAS_CHANNELS] {
    let mut gas_min = [f64::INFINITY; GAS_CHANNELS];
    for p in kept.iter().filter(|p| p.source.split == Split::Train) {
        for (m, v) in gas_min.iter_mut().zip(p.gas_min) {
            *m = m.min(v);
        }
    }
    std::array::from_fn(|c| {
        if gas_min[c].is_finite() {
            (-gas_min[c]).max(0.0)
        } else {
            0.0
        }
    })
}

/// For window-level validation, each window table's stratified draw over the training trials'
/// windows; none for trial-level validation.
fn window_draws(config: &BuildConfig, kept: &[Prepared]) -> BTreeMap<Table, WindowDraw> {
    let Validation::Windows { fraction } = config.split.validation else {
        return BTreeMap::new();
    };
    Table::WINDOWS
        .into_iter()
        .map(|table| {
            let mut by_class: BTreeMap<String, Vec<u64>> = BTreeMap::new();
            for p in kept.iter().filter(|p| p.source.split == Split::Train) {
                for (c, h) in p.classes.get(&table).into_iter().flatten() {
                    by_class.entry(c.clone()).or_default().push(*h);
                }
            }
            (table, WindowDraw::new(fraction, by_class))
        })
        .collect()
}

/// Pass 2 over the kept trials, in parallel: `samples` moved into place and every window
/// table routed into its split partitions. Removes the spill folder.
fn second_pass(
    req: &Request<'_>,
    kept: &[Prepared],
    staging: &Path,
    draws: &BTreeMap<Table, WindowDraw>,
    shift: &[f64; GAS_CHANNELS],
    report: &(dyn Fn(BuildEvent) + Sync),
) -> Result<Vec<Vec<Routed>>> {
    let routed = kept
        .par_iter()
        .map(|p| {
            let id = &p.source.trial_id;
            let samples = samples_file(staging, id);
            if let Some(dir) = samples.parent() {
                std::fs::create_dir_all(dir).map_err(|error| DatasetError::Io {
                    file: dir.to_path_buf(),
                    error,
                })?;
            }
            let spilled = spill::path(staging, p.index, "samples.parquet");
            std::fs::rename(&spilled, &samples).map_err(|error| DatasetError::Io {
                file: spilled.clone(),
                error,
            })?;
            let out = Table::WINDOWS
                .into_iter()
                .map(|table| {
                    route::route(
                        &spill::path(staging, p.index, table.name()),
                        staging,
                        table,
                        id,
                        Routing {
                            trial: p.source.split,
                            draw: draws.get(&table),
                            seed: req.config.split.seed,
                        },
                        shift,
                    )
                })
                .collect::<Result<Vec<_>>>()?;
            report(BuildEvent::Wrote {
                trial_id: id.clone(),
            });
            Ok(out)
        })
        .collect::<Result<Vec<_>>>()?;
    let dir = spill::dir(staging);
    std::fs::remove_dir_all(&dir).map_err(|error| DatasetError::Io { file: dir, error })?;
    Ok(routed)
}

/// The version's manifest (its `files` are filled in when it is published): every kept trial's
/// source and split, and the rows, classes, bins and training statistics each contributed.
fn manifest(
    req: &Request<'_>,
    staged: &StagedVersion<'_>,
    parent: Option<String>,
    skipped: Vec<Skipped>,
    shift: [f64; GAS_CHANNELS],
    kept: Vec<Prepared>,
    routed: Vec<Vec<Routed>>,
) -> Manifest {
    let arrays = kept.iter().map(|p| p.arrays).max().unwrap_or(0);
    let mut manifest = Manifest {
        format: MANIFEST_FORMAT,
        name: req.name.to_string(),
        version: staged.version(),
        parent,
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
        schema: table::schemas(req.config.windows.length, arrays),
        files: Vec::new(),
    };
    let mut stats: BTreeMap<Table, Stats> = BTreeMap::new();
    for (p, parts) in kept.into_iter().zip(routed) {
        let s = p.source;
        *manifest
            .rows
            .entry(Table::Samples)
            .or_default()
            .entry(s.split)
            .or_default() += s.samples;
        for (table, part) in Table::WINDOWS.into_iter().zip(&parts) {
            add_routed(&mut manifest, table, part);
            stats.entry(table).or_default().merge(&part.train);
        }
        manifest.splits.insert(s.trial_id.clone(), s.split);
        manifest.sources.push(s);
    }
    for (table, st) in stats {
        if let Some(sc) = st.scaler() {
            manifest.scalers.insert(table, sc);
        }
    }
    manifest
}

/// Adds what one trial's `table` contributed to the manifest's counts.
fn add_routed(manifest: &mut Manifest, table: Table, part: &Routed) {
    let rows = manifest.rows.entry(table).or_default();
    for (split, n) in &part.rows {
        *rows.entry(*split).or_default() += n;
    }
    let classes = manifest.classes.entry(table).or_default();
    for (split, by) in &part.classes {
        for (species, n) in by {
            *classes
                .entry(*split)
                .or_default()
                .entry(species.clone())
                .or_default() += n;
        }
    }
    let bins = manifest.bins.entry(table).or_default();
    for (split, b) in &part.bins {
        let into = bins.entry(*split).or_default();
        for (x, y) in into.iter_mut().zip(b) {
            *x += y;
        }
    }
}

/// The windows of a recording cut as a build with `preprocess` and `windows` cuts them
/// (length, stride, every row presenting), without labels or label filters, with `shift` added
/// to the gas channels (the shift of the dataset version a model was trained on): what a model
/// is applied to. Also returns the trial's preprocessed signal. `file` names the recording in
/// errors.
pub fn cut_recording(
    rec: &Recording,
    file: &Path,
    preprocess: &PreprocessConfig,
    windows: &WindowConfig,
    shift: &[f64],
) -> Result<(TrialSignal, Vec<UnlabelledWindow>)> {
    let signal = trial_signal(rec, file, preprocess)?;
    let mut windows = single::unlabelled_windows(&signal, windows);
    for w in &mut windows {
        for (i, v) in w.features.iter_mut().enumerate() {
            if let Some(&s) = shift.get(i % crate::store::FEATURES) {
                *v += s as f32;
            }
        }
    }
    Ok((signal, windows))
}
