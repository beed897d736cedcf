//! The dataset build (DESIGN section 7): trial recordings -> a new immutable version of a dataset
//! in the store: the aligned `samples`, the labelled `windows_single` and `windows_multi`, a
//! `splits.json` a user may edit, and a manifest that says where every row came from.
//!
//! Two passes, each parallel over trials (rayon) and bounded in memory by a trial:
//! 1. read, preprocess ([`preprocess`], [`trial_signal`]), cut and label windows ([`single_windows`],
//!    `multi`); write `samples` and spill the trial's steps and its windows' labels (`spill`,
//!    `steps`); note each trial's gas minima;
//! 2. with the positive shift fitted on the training trials and, for window-level validation,
//!    the stratified draw over all training windows, gather each window's features from the
//!    steps, shift them and write them to their split's partition (`route`) and fit the
//!    scalers.
//!
//! A file that cannot be used (truncated, not MCAP, never presented) is reported with its
//! reason and skipped, unless the build is strict. A trial is its id and its recording's
//! blake3: a second copy of the same recording is passed over with a note, while two
//! recordings under one id end the build, naming both. Trials keep their split from the parent
//! version when it has the same recording ([`crate::split`]); the split rule is the parent's
//! unless the configuration sets one. Before publishing, the [`guards`] warn of splits that
//! `train` would refuse or that measure less than they seem (a strict build refuses them).
//! Outputs are identical for identical inputs and config whatever the thread count; only
//! `created` in the manifest differs (and the sources' `path`, where the inputs lay elsewhere).
//!
//! [`cut_recording`] is the same cut without labels, for a model applied to a recording.

mod guards;
mod multi;
pub mod preprocess;
mod route;
mod signal;
mod single;
mod spill;
mod steps;

use crate::config::{BuildConfig, PreprocessConfig, WindowConfig};
use crate::recording::Recording;
use crate::split::{
    Carried, DrawTrial, Inherited, Origin, ReRecorded, RuleBase, RuleFlags, RuleOrigin, Split,
    SplitRule, SplitsFile, Validation, WindowDraw, split_warnings,
};
use crate::store::manifest::{Skipped, Source};
use crate::store::table::{self, Table, column, samples_file};
use crate::store::{DatasetRef, Manifest, SPLITS_FILE, StagedVersion, Stats, Store, short_blake3};
use crate::{DatasetError, Result};
use rayon::prelude::*;
use route::{Routed, Routing, class, window_hash};
use scensory_labeling::GAS_CHANNELS;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use signal::{ArraySignal, Series, TrialSignal, trial_signal};
pub use single::{SingleWindows, UnlabelledWindow, single_windows};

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

/// How a build's split rule and re-recorded trials are settled.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SplitPolicy {
    /// Start from the parent's rule, when there is a parent, rather than `config.split` (the
    /// command line does when its configuration file sets no `[split]`).
    pub inherit_rule: bool,
    /// Parts of the rule set over the base.
    pub flags: RuleFlags,
    /// What to do with trials the parent has from another recording.
    pub rerecorded: ReRecorded,
}

/// What to build.
#[derive(Clone)]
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
    /// The split rule's base and flags, and the re-recorded trials' choice.
    pub policy: SplitPolicy,
    /// Stop, publishing nothing, if any file is skipped, any array unusable or any warning
    /// raised.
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

/// The spill file of a trial's steps.
const STEPS: &str = "steps";

/// A trial the first pass prepared: everything but its windows, which are spilled.
struct Prepared {
    /// Its position among the sorted inputs (names its spill files).
    index: usize,
    source: Source,
    /// The blake3 of the parent's other recording of this trial, if it was re-recorded.
    rerecorded_from: Option<String>,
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
    let parent = parent_manifest(req, store, report)?;
    let (config, split_rule) = effective_config(req, parent.as_ref())?;
    let req = &Request {
        config: &config,
        ..req.clone()
    };
    let inherited = inherited(req, parent.as_ref());
    let parent = parent.map(|m| m.id());
    let mut inputs = req.recordings.to_vec();
    inputs.sort();
    inputs.dedup();
    let prepared = first_pass(req, &inputs, staged.dir(), &inherited, report)?;
    let (mut kept, skipped) = keep_one_per_trial(&inputs, prepared, report)?;
    settle_rerecorded(&kept, req.policy.rerecorded, parent.as_deref(), report)?;
    draw_validation_trials(&req.config.split, &mut kept);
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
    manifest.split_rule = split_rule;
    let warnings = warnings(req, &manifest);
    if req.strict && !warnings.is_empty() {
        return Err(DatasetError::Strict { problems: warnings });
    }
    for message in warnings {
        report(BuildEvent::Warning { message });
    }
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

/// What the version's splits name in vain (test days, trials, splits-file entries no input
/// has) and what its [`guards`] find.
fn warnings(req: &Request<'_>, manifest: &Manifest) -> Vec<String> {
    let trials: Vec<(&str, u32)> = manifest
        .sources
        .iter()
        .map(|s| (s.trial_id.as_str(), s.day))
        .collect();
    let mut out = split_warnings(&req.config.split, req.splits, &trials);
    out.extend(guards::guards(manifest));
    out
}

/// The configuration the build runs with: the request's, with the split rule started from the
/// parent's when the policy says so, and the flags over it; and where the rule came from.
fn effective_config(
    req: &Request<'_>,
    parent: Option<&Manifest>,
) -> Result<(BuildConfig, RuleOrigin)> {
    let mut config = req.config.clone();
    let (base, rule) = match parent {
        Some(m) if req.policy.inherit_rule => (RuleBase::Parent, &m.config.split),
        _ => (RuleBase::Config, &req.config.split),
    };
    config.split = req.policy.flags.apply(rule);
    let problems = config.split.check();
    if !problems.is_empty() {
        return Err(DatasetError::Rule { problems });
    }
    let origin = RuleOrigin {
        base,
        flags: req.policy.flags.keys(),
    };
    Ok((config, origin))
}

/// The splits the build must keep: the parent's (each with its recording's hash), with an
/// edited splits file's over them.
fn inherited(req: &Request<'_>, parent: Option<&Manifest>) -> Inherited {
    Inherited {
        parent: parent
            .map(|m| {
                m.sources
                    .iter()
                    .map(|s| {
                        let carried = Carried {
                            split: s.split,
                            blake3: s.blake3.clone(),
                        };
                        (s.trial_id.clone(), carried)
                    })
                    .collect()
            })
            .unwrap_or_default(),
        file: req.splits.map(|f| f.trials.clone()).unwrap_or_default(),
        rerecorded: req.policy.rerecorded,
    }
}

/// The parent version's manifest. The latest version is the latest whose manifest reads: a
/// damaged one is reported and passed over; a damaged version named as the parent is an error.
fn parent_manifest(
    req: &Request<'_>,
    store: &Store,
    report: &(dyn Fn(BuildEvent) + Sync),
) -> Result<Option<Manifest>> {
    Ok(match &req.parent {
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
    })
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
    single: SingleWindows,
    multi: multi::MultiWindows,
    campaign: Option<String>,
    waypoints: usize,
    assigned: crate::split::Assigned,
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
    let trial_id = info.qualified_id();
    for (field, id) in [
        ("trial_id", &trial_id),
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
    let (blake3, _) = crate::store::hash_file(file).map_err(e)?;
    let assigned = config.split.assign(&trial_id, info.day, &blake3, inherited);
    let single = single_windows(&signal, &rig, &config.windows);
    let multi = multi::multi_windows(&signal, &rig, &config.windows);
    Ok(Cut {
        keys: crate::store::TrialKeys {
            trial_id,
            day: info.day,
            species: info.species,
            sample: info.sample_id,
        },
        rig_arrays: rig.arrays.len(),
        signal,
        single,
        multi,
        campaign: info.campaign,
        waypoints: info.waypoints.len(),
        assigned,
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
    spill::write_steps(
        &spill::path(staging, index, STEPS),
        steps::steps(&cut.signal),
    )?;
    let single_batch = spill::windows_batch(
        &table::windows_single_schema(length),
        crate::store::rows::single_labels(keys, &cut.single.windows),
        cut.single.first_steps,
        1,
        file,
    )?;
    let multi_batch = spill::windows_batch(
        &table::windows_multi_schema(length, cut.rig_arrays),
        crate::store::rows::multi_labels(keys, &cut.multi.windows),
        cut.multi.first_steps,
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
        file: file.file_name().map_or_else(
            || file.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
        path: file.display().to_string(),
        campaign: cut.campaign,
        blake3: cut.blake3,
        trial_id: keys.trial_id.clone(),
        day: keys.day,
        species: keys.species.clone(),
        sample: keys.sample.clone(),
        split: cut.assigned.split,
        split_from: cut.assigned.from,
        samples: samples.num_rows() as u64,
        waypoints: cut.waypoints as u64,
        windows_single: cut.single.windows.len() as u64,
        windows_multi: cut.multi.windows.len() as u64,
        filters: cut.single.counts,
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
        rerecorded_from: cut.assigned.rerecorded_from,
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

/// The prepared trials, one per trial id, and every skipped file with its reason. A trial is
/// its id and its recording's content: a second copy of a recording (the same id and blake3)
/// is passed over with a note; two different recordings under one id are an error naming both,
/// since which one is meant is not the build's to guess.
fn keep_one_per_trial(
    inputs: &[PathBuf],
    prepared: Vec<std::result::Result<Prepared, String>>,
    report: &(dyn Fn(BuildEvent) + Sync),
) -> Result<(Vec<Prepared>, Vec<Skipped>)> {
    let mut skipped = Vec::new();
    let mut kept: Vec<Prepared> = Vec::new();
    let mut seen: BTreeMap<String, (PathBuf, String)> = BTreeMap::new();
    for (file, r) in inputs.iter().zip(prepared) {
        let p = match r {
            Err(reason) => {
                skipped.push(Skipped {
                    file: file.display().to_string(),
                    reason,
                });
                continue;
            }
            Ok(p) => p,
        };
        let id = &p.source.trial_id;
        match seen.get(id) {
            None => {
                seen.insert(id.clone(), (file.clone(), p.source.blake3.clone()));
                kept.push(p);
            }
            Some((first, blake3)) if *blake3 == p.source.blake3 => report(BuildEvent::Note {
                trial_id: id.clone(),
                message: format!(
                    "{} is the same recording as {} (blake3 {}): used once",
                    file.display(),
                    first.display(),
                    short_blake3(blake3)
                ),
            }),
            Some((first, _)) => {
                return Err(DatasetError::TrialClash {
                    trial: id.clone(),
                    first: first.clone(),
                    second: file.clone(),
                });
            }
        }
    }
    Ok((kept, skipped))
}

/// Moves the trials that trial-level validation draws, per species over every kept trial,
/// from `train` to `validation`. Nothing before this reads a trial's split but the spill's
/// window classes, which only window-level validation needs.
fn draw_validation_trials(rule: &SplitRule, kept: &mut [Prepared]) {
    let trials: Vec<DrawTrial<'_>> = kept
        .iter()
        .map(|p| DrawTrial {
            id: &p.source.trial_id,
            species: &p.source.species,
            split: p.source.split,
            from_rule: p.source.split_from == Origin::Rule,
        })
        .collect();
    let drawn = rule.validation_trials(&trials);
    for p in kept
        .iter_mut()
        .filter(|p| drawn.contains(&p.source.trial_id))
    {
        p.source.split = Split::Validation;
    }
}

/// Re-recorded trials (the parent has another recording under the same id): with no choice
/// made, the build stops naming them; otherwise each is noted with what was done.
fn settle_rerecorded(
    kept: &[Prepared],
    choice: ReRecorded,
    parent: Option<&str>,
    report: &(dyn Fn(BuildEvent) + Sync),
) -> Result<()> {
    let rerecorded: Vec<(&Prepared, &String)> = kept
        .iter()
        .filter_map(|p| p.rerecorded_from.as_ref().map(|old| (p, old)))
        .collect();
    if rerecorded.is_empty() {
        return Ok(());
    }
    let parent = parent.unwrap_or("the parent").to_string();
    if choice == ReRecorded::Refuse {
        return Err(DatasetError::ReRecorded {
            parent,
            trials: rerecorded
                .iter()
                .map(|(p, old)| {
                    format!(
                        "{} (blake3 {} in the parent, {} in {})",
                        p.source.trial_id,
                        short_blake3(old),
                        short_blake3(&p.source.blake3),
                        p.source.path
                    )
                })
                .collect(),
        });
    }
    for (p, old) in rerecorded {
        report(BuildEvent::Note {
            trial_id: p.source.trial_id.clone(),
            message: format!(
                "re-recorded since {parent} (blake3 {} -> {}): {} {}",
                short_blake3(old),
                short_blake3(&p.source.blake3),
                if choice == ReRecorded::KeepSplit {
                    "keeps its split,"
                } else {
                    "split drawn again by the rule:"
                },
                p.source.split
            ),
        });
    }
    Ok(())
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
            let steps = spill::read_steps(&spill::path(staging, p.index, STEPS))?;
            let out = Table::WINDOWS
                .into_iter()
                .map(|table| {
                    let spilled = spill::path(staging, p.index, table.name());
                    let length = req.config.windows.length;
                    let rows = route::restore(&spilled, &steps, table, length, p.arrays, shift)?;
                    route::route(
                        &rows,
                        &spilled,
                        staging,
                        table,
                        id,
                        Routing {
                            trial: p.source.split,
                            draw: draws.get(&table),
                            seed: req.config.split.seed,
                            band: req.config.windows.rules.distance_band,
                        },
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
        parent,
        created: req.created.to_string(),
        tool: concat!("scensory-dataset ", env!("CARGO_PKG_VERSION")).to_string(),
        skipped,
        shift,
        schema: table::schemas(req.config.windows.length, arrays),
        // The split rule's origin is set by the caller, which settled the rule.
        ..Manifest::empty(req.name, staged.version(), req.config.clone())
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
    for (split, by) in &part.cells {
        for (species, cells) in by {
            manifest
                .coverage
                .entry(*split)
                .or_default()
                .entry(species.clone())
                .or_default()
                .add(cells);
        }
    }
}

/// The windows of a recording cut as a build with `preprocess` and `windows` cuts them
/// (length, stride, every row presenting), without labels or label filters, with `shift` added
/// to the gas channels (the shift of the dataset version a model was trained on): what a model
/// is applied to. Each window the build would keep (the recording has the rig and the source
/// poses, and the label filters pass it) carries its index among the trial's kept windows,
/// which names its row in a version. Also returns the trial's preprocessed signal. `file`
/// names the recording in errors.
pub fn cut_recording(
    rec: &Recording,
    file: &Path,
    preprocess: &PreprocessConfig,
    windows: &WindowConfig,
    shift: &[f64; GAS_CHANNELS],
) -> Result<(TrialSignal, Vec<UnlabelledWindow>)> {
    let signal = trial_signal(rec, file, preprocess)?;
    let kept: BTreeMap<(u8, u64), usize> = match &rec.rig {
        Some(rig) => single_windows(&signal, rig, windows)
            .windows
            .iter()
            .enumerate()
            .map(|(i, w)| ((w.array_id, w.start_ns), i))
            .collect(),
        None => BTreeMap::new(),
    };
    let mut windows = single::unlabelled_windows(&signal, windows);
    for w in &mut windows {
        w.kept_index = kept.get(&(w.array_id, w.start_ns)).copied();
        crate::store::add_shift(&mut w.features, shift);
    }
    Ok((signal, windows))
}
