//! `manifest.json`, the record of a dataset version (format [`MANIFEST_FORMAT`]), and the
//! comparison of two versions.
//!
//! Schema (every field is documented on [`Manifest`] and the types it holds):
//! `format`, `name`, `version`, `parent` (`NAME@vN` or null), `created` (with the sources'
//! `path`, the only fields that differ between two builds of the same inputs lying in other
//! folders), `tool`, `config` (the resolved
//! [`BuildConfig`], loadable as `--config`), `split_rule` (where the rule came from),
//! `sources` (one per trial: file name, path as given, campaign, blake3, ids, split and where
//! it came from, row counts, every filter's counts per array, arrays left out),
//! `skipped` (files not used, with the reason), `splits` (trial -> split), `rows`
//! (table -> split -> rows), `classes` (table -> split -> species -> windows), `bins`
//! (table -> split -> windows per bin 0..=3), `shift` (the positive shift per gas channel),
//! `scalers` (table -> [`Scaler`]), `schema` (table -> columns with Arrow types), `files`
//! (every file with its blake3 and size).

use super::scaler::Scaler;
use super::table::Table;
use crate::config::BuildConfig;
use crate::split::{Origin, RuleOrigin, Split};
use crate::{DatasetError, Result};
use scensory_labeling::GAS_CHANNELS;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Manifest format version.
pub const MANIFEST_FORMAT: u32 = 1;

/// What the filters did to one array's candidate windows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FilterCounts {
    /// Windows cut while presenting.
    pub candidates: u64,
    /// Dropped: the source moved 5 cm or more in the 7 s before the window's end.
    pub unstable: u64,
    /// Dropped: mean distance outside the band.
    pub out_of_band: u64,
    /// Dropped: bearing within the boundary margin of an axis.
    pub boundary: u64,
    /// Kept.
    pub kept: u64,
}

/// What the filters did to a trial's candidate multi-array windows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MultiCounts {
    /// Windows cut while presenting.
    pub candidates: u64,
    /// Dropped: a sample without a source pose.
    pub no_pose: u64,
    /// Dropped: bearing within the boundary margin of a `bed` axis.
    pub boundary: u64,
    /// Kept.
    pub kept: u64,
}

/// One species' windows per coverage cell, the cells a stratified plan balances (see
/// `scensory_labeling::Coverage`): what a follow-up campaign can fill.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SpeciesCells {
    /// Single-array windows per array id.
    pub arrays: BTreeMap<u8, ArrayWindows>,
    /// Multi-array windows per bin 0..=3 about the testbed centre.
    pub testbed_bins: [u64; 4],
}

/// One array's single-array windows per cell.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArrayWindows {
    /// Per direction bin 0..=3.
    pub bins: [u64; 4],
    /// Per equal slice of the distance band
    /// (`scensory_labeling::PLANNING_DISTANCE_SLICES` of them), by the window's mean distance.
    pub slices: Vec<u64>,
}

impl SpeciesCells {
    /// Adds `other`'s windows to these.
    pub fn add(&mut self, other: &SpeciesCells) {
        for (id, a) in &other.arrays {
            let into = self.arrays.entry(*id).or_default();
            add_counts(&mut into.bins, &a.bins);
            if into.slices.len() < a.slices.len() {
                into.slices.resize(a.slices.len(), 0);
            }
            add_counts(&mut into.slices, &a.slices);
        }
        add_counts(&mut self.testbed_bins, &other.testbed_bins);
    }
}

fn add_counts(into: &mut [u64], from: &[u64]) {
    for (x, y) in into.iter_mut().zip(from) {
        *x += y;
    }
}

/// One trial recording that went into the version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Source {
    /// The file's name.
    pub file: String,
    /// The file's path as the build was given it (lineage: where it lay then; the hash is its
    /// identity). Empty in versions from before it was recorded.
    #[serde(default)]
    pub path: String,
    /// The campaign that recorded it, if the recording says.
    #[serde(default)]
    pub campaign: Option<String>,
    /// blake3 of the file.
    pub blake3: String,
    /// Trial id, unique across campaigns ([`crate::recording::TrialInfo::qualified_id`]).
    pub trial_id: String,
    /// Campaign day.
    pub day: u32,
    /// Species id.
    pub species: String,
    /// Sample (plate) id.
    pub sample: String,
    /// The trial's split.
    pub split: Split,
    /// Where the split came from.
    pub split_from: Origin,
    /// Rows in `samples`.
    pub samples: u64,
    /// Waypoints the trial's plan visits (0 in versions from before it was recorded): what a
    /// follow-up plan measures its windows per waypoint by.
    #[serde(default)]
    pub waypoints: u64,
    /// Kept single-array windows.
    pub windows_single: u64,
    /// Kept multi-array windows.
    pub windows_multi: u64,
    /// Single-array filter counts per array.
    pub filters: BTreeMap<u8, FilterCounts>,
    /// Multi-array filter counts.
    pub multi_filters: MultiCounts,
    /// Why the trial has no multi-array windows at all, if so.
    pub multi_missing: Option<String>,
    /// Arrays left out, with the reason.
    pub unusable_arrays: BTreeMap<u8, String>,
    /// Segments too short to filter, over all arrays.
    pub short_segments: u64,
}

impl Source {
    /// A trial of day 1 with no recording behind it (synthetic versions, tests): no file, every
    /// count zero, its split from the rule.
    pub fn unrecorded(trial_id: &str, species: &str, split: Split) -> Self {
        Self {
            file: String::new(),
            path: String::new(),
            campaign: None,
            blake3: String::new(),
            trial_id: trial_id.to_string(),
            day: 1,
            species: species.to_string(),
            sample: String::new(),
            split,
            split_from: Origin::Rule,
            samples: 0,
            waypoints: 0,
            windows_single: 0,
            windows_multi: 0,
            filters: BTreeMap::new(),
            multi_filters: MultiCounts::default(),
            multi_missing: None,
            unusable_arrays: BTreeMap::new(),
            short_segments: 0,
        }
    }
}

/// A file given to the build that could not be used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skipped {
    /// The path as given.
    pub file: String,
    /// Why.
    pub reason: String,
}

/// A file of the version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileEntry {
    /// Path inside the version folder.
    pub path: String,
    /// blake3.
    pub blake3: String,
    /// Size (bytes).
    pub bytes: u64,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: u32,
    /// Dataset name.
    pub name: String,
    /// Version number.
    pub version: u32,
    /// The version whose splits this one inherited (`NAME@vN`).
    pub parent: Option<String>,
    /// When it was built (given by the caller).
    pub created: String,
    /// Software and version.
    pub tool: String,
    /// The resolved configuration.
    pub config: BuildConfig,
    /// Where `config.split` came from (the parent's rule, or the configuration's, and what
    /// flags set over it).
    #[serde(default)]
    pub split_rule: RuleOrigin,
    /// Every trial that went in, in file-name order.
    pub sources: Vec<Source>,
    /// Files that could not be used.
    pub skipped: Vec<Skipped>,
    /// Trial id -> split.
    pub splits: BTreeMap<String, Split>,
    /// Rows per table and split.
    pub rows: BTreeMap<Table, BTreeMap<Split, u64>>,
    /// Windows per table, split and species.
    pub classes: BTreeMap<Table, BTreeMap<Split, BTreeMap<String, u64>>>,
    /// Windows per table, split and direction bin (0..=3).
    pub bins: BTreeMap<Table, BTreeMap<Split, [u64; 4]>>,
    /// Windows per split, species and coverage cell (empty in versions built before it was
    /// counted).
    #[serde(default)]
    pub coverage: BTreeMap<Split, BTreeMap<String, SpeciesCells>>,
    /// Added to each gas channel of the window features: `max(0, -min)` over the training
    /// trials' samples.
    pub shift: [f64; GAS_CHANNELS],
    /// Scalers per window table, fitted on its training rows.
    pub scalers: BTreeMap<Table, Scaler>,
    /// Table schemas (column, Arrow type).
    pub schema: BTreeMap<Table, Vec<(String, String)>>,
    /// Every file of the version (the manifest aside) with its hash.
    pub files: Vec<FileEntry>,
}

impl Manifest {
    /// Version `version` of dataset `name`, built with `config`, holding nothing yet: every
    /// list and count empty, no parent, `created` and `tool` empty (the builder fills it in).
    pub fn empty(name: &str, version: u32, config: BuildConfig) -> Self {
        Self {
            format: MANIFEST_FORMAT,
            name: name.to_string(),
            version,
            parent: None,
            created: String::new(),
            tool: String::new(),
            config,
            split_rule: RuleOrigin::default(),
            sources: Vec::new(),
            skipped: Vec::new(),
            splits: BTreeMap::new(),
            rows: BTreeMap::new(),
            classes: BTreeMap::new(),
            bins: BTreeMap::new(),
            coverage: BTreeMap::new(),
            shift: [0.0; GAS_CHANNELS],
            scalers: BTreeMap::new(),
            schema: BTreeMap::new(),
            files: Vec::new(),
        }
    }

    /// Reads `manifest.json` at `path`.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|error| DatasetError::Io {
            file: path.to_path_buf(),
            error,
        })?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| DatasetError::Format {
            file: path.to_path_buf(),
            message: format!("not a dataset manifest: {e}"),
        })?;
        if m.format != MANIFEST_FORMAT {
            return Err(DatasetError::Format {
                file: path.to_path_buf(),
                message: format!(
                    "manifest format {} (this build reads {MANIFEST_FORMAT})",
                    m.format
                ),
            });
        }
        Ok(m)
    }

    /// `NAME@vN`.
    pub fn id(&self) -> String {
        format!("{}@v{}", self.name, self.version)
    }

    /// Rows of `table` in `split`.
    pub fn rows_of(&self, table: Table, split: Split) -> u64 {
        self.rows
            .get(&table)
            .and_then(|r| r.get(&split))
            .copied()
            .unwrap_or(0)
    }

    /// The source of trial `id`.
    pub fn source(&self, id: &str) -> Option<&Source> {
        self.sources.iter().find(|s| s.trial_id == id)
    }

    /// The campaigns the version's trials came from (imports without one aside).
    pub fn campaigns(&self) -> std::collections::BTreeSet<&str> {
        self.sources
            .iter()
            .filter_map(|s| s.campaign.as_deref())
            .collect()
    }

    /// What changed from `self` to `other`. Trials are matched by id; one whose recording
    /// differs is a content change, and a recording both have under different ids (an older
    /// recording, now named with its campaign) is a rename rather than a removal and an
    /// addition.
    pub fn diff(&self, other: &Manifest) -> Diff {
        let by_hash = |m: &Manifest, h: &str| {
            m.sources
                .iter()
                .find(|s| s.blake3 == h)
                .map(|s| s.trial_id.clone())
        };
        let mut renamed = Vec::new();
        let mut added = Vec::new();
        for s in &other.sources {
            if self.splits.contains_key(&s.trial_id) {
                continue;
            }
            match by_hash(self, &s.blake3) {
                Some(old) if !other.splits.contains_key(&old) => renamed.push(Rename {
                    from: old,
                    to: s.trial_id.clone(),
                }),
                _ => added.push(s.trial_id.clone()),
            }
        }
        let removed = self
            .sources
            .iter()
            .filter(|s| {
                !other.splits.contains_key(&s.trial_id)
                    && !renamed.iter().any(|r| r.from == s.trial_id)
            })
            .map(|s| s.trial_id.clone())
            .collect();
        let content_changes = self
            .sources
            .iter()
            .filter_map(|a| {
                let b = other.source(&a.trial_id)?;
                (a.blake3 != b.blake3).then(|| ContentChange {
                    trial: a.trial_id.clone(),
                    from: a.blake3.clone(),
                    to: b.blake3.clone(),
                    from_path: a.path.clone(),
                    to_path: b.path.clone(),
                })
            })
            .collect();
        let (ca, cb) = (self.campaigns(), other.campaigns());
        let campaigns_added = cb.difference(&ca).map(|c| c.to_string()).collect();
        let campaigns_removed = ca.difference(&cb).map(|c| c.to_string()).collect();
        let split_changes = self
            .splits
            .iter()
            .filter_map(|(t, a)| {
                other
                    .splits
                    .get(t)
                    .filter(|b| *b != a)
                    .map(|b| SplitChange {
                        trial: t.clone(),
                        from: *a,
                        to: *b,
                    })
            })
            .collect();
        let (mut ca, mut cb) = (BTreeMap::new(), BTreeMap::new());
        flatten(
            "",
            &serde_json::to_value(&self.config).unwrap_or_default(),
            &mut ca,
        );
        flatten(
            "",
            &serde_json::to_value(&other.config).unwrap_or_default(),
            &mut cb,
        );
        let keys: std::collections::BTreeSet<&String> = ca.keys().chain(cb.keys()).collect();
        let config_changes = keys
            .into_iter()
            .filter(|k| ca.get(*k) != cb.get(*k))
            .map(|k| ConfigChange {
                key: k.clone(),
                from: ca.get(k).cloned(),
                to: cb.get(k).cloned(),
            })
            .collect();
        let rows = Table::ALL
            .into_iter()
            .flat_map(|table| {
                Split::ALL.into_iter().map(move |split| RowDelta {
                    table,
                    split,
                    from: self.rows_of(table, split),
                    to: other.rows_of(table, split),
                })
            })
            .collect();
        Diff {
            from: self.id(),
            to: other.id(),
            added,
            removed,
            renamed,
            content_changes,
            campaigns_added,
            campaigns_removed,
            split_rule: other.split_rule.clone(),
            split_changes,
            config_changes,
            rows,
        }
    }
}

/// `a.b.c = value` for every leaf of `v`.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut BTreeMap<String, String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        leaf => {
            out.insert(prefix.to_string(), leaf.to_string());
        }
    }
}

/// A trial both versions have under different ids (the same recording).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rename {
    /// Its id in the first version.
    pub from: String,
    /// Its id in the second.
    pub to: String,
}

/// A trial both versions have, built from different recordings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContentChange {
    /// Trial id.
    pub trial: String,
    /// blake3 of the first version's recording.
    pub from: String,
    /// blake3 of the second's.
    pub to: String,
    /// Where the first version's recording lay (as its build was given it).
    pub from_path: String,
    /// Where the second's lay.
    pub to_path: String,
}

/// A trial whose split differs between two versions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitChange {
    /// Trial id.
    pub trial: String,
    /// Split in the first version.
    pub from: Split,
    /// Split in the second.
    pub to: Split,
}

/// A configuration value that differs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConfigChange {
    /// Dotted key, e.g. `windows.stride`.
    pub key: String,
    /// Value in the first version (JSON), if set.
    pub from: Option<String>,
    /// Value in the second.
    pub to: Option<String>,
}

/// Rows of one table and split in two versions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RowDelta {
    /// Table.
    pub table: Table,
    /// Split.
    pub split: Split,
    /// Rows in the first version.
    pub from: u64,
    /// Rows in the second.
    pub to: u64,
}

/// What changed between two versions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Diff {
    /// `NAME@vA`.
    pub from: String,
    /// `NAME@vB`.
    pub to: String,
    /// Trials only in the second.
    pub added: Vec<String>,
    /// Trials only in the first.
    pub removed: Vec<String>,
    /// Trials both have from the same recording under different ids.
    pub renamed: Vec<Rename>,
    /// Trials both have from different recordings.
    pub content_changes: Vec<ContentChange>,
    /// Campaigns only the second draws on.
    pub campaigns_added: Vec<String>,
    /// Campaigns only the first draws on.
    pub campaigns_removed: Vec<String>,
    /// Where the second version's split rule came from (its config changes show the values).
    pub split_rule: RuleOrigin,
    /// Trials in both whose split changed.
    pub split_changes: Vec<SplitChange>,
    /// Configuration keys that differ.
    pub config_changes: Vec<ConfigChange>,
    /// Rows per table and split, in both.
    pub rows: Vec<RowDelta>,
}
