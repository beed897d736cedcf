//! What a calibration reads of a version: the single- and multi-array windows of every split (a
//! calibration judges the twin, not a model, so it folds over all trials itself), each trial's
//! species and day, and per trial and array the pre-trial baseline the build subtracted, from the
//! `samples` table.

use super::marginals::{Marginals, Tally};
use crate::{Result, TrainError};
use scensory_dataset::Split;
use scensory_dataset::recording::Phase;
use scensory_dataset::store::{
    self, Manifest, ReadOptions, Shape, StoredSamples, Table, read_samples, read_windows,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The windows of one table, all splits, in file order.
#[derive(Debug, Clone, Default)]
pub struct Rows {
    /// The windows' values as stored (unscaled), window after window.
    pub features: Vec<f32>,
    /// Their shape.
    pub shape: Shape,
    /// Species label: an index into [`Set::classes`].
    pub species: Vec<u8>,
    /// Direction bin, 0..=3 (the array's frame, or `bed` for multi-array windows).
    pub bin: Vec<u8>,
    /// Source distance at the window's end (m).
    pub distance_m: Vec<f32>,
    /// The trial: an index into [`Set::trials`].
    pub trial: Vec<usize>,
    /// The array (single-array windows; 0 for multi-array ones).
    pub array: Vec<u8>,
    /// Grid time of the first sample (ns since the epoch).
    pub start_ns: Vec<u64>,
}

impl Rows {
    /// Number of windows.
    pub fn len(&self) -> usize {
        self.species.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.species.is_empty()
    }

    /// The values of window `i`.
    pub fn window(&self, i: usize) -> &[f32] {
        let n = self.shape.values();
        self.features.get(i * n..(i + 1) * n).unwrap_or(&[])
    }
}

/// A trial of the version.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// Its id.
    pub id: String,
    /// Species label: an index into [`Set::classes`].
    pub species: u8,
    /// Campaign day.
    pub day: u32,
}

/// A version opened for calibration.
#[derive(Debug, Clone)]
pub struct Set {
    /// Species ids in label order (sorted).
    pub classes: Vec<String>,
    /// The trials with windows.
    pub trials: Vec<Trial>,
    /// Every single-array window.
    pub single: Rows,
    /// Every multi-array window.
    pub multi: Rows,
    /// Per (trial, array): the mean of each raw channel over the trial's baseline phase.
    pub baselines: BTreeMap<(usize, u8), [f32; store::FEATURES]>,
    /// The samples' marginals (`None` without presented samples).
    pub marginals: Option<Marginals>,
}

fn parquet_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "parquet"))
        .collect();
    files.sort();
    files
}

impl Set {
    /// Reads the version in `dir` whose manifest is `manifest`. A version without single-array
    /// windows is an error; one without multi-array windows leaves [`Set::multi`] empty.
    pub fn load(dir: &Path, manifest: &Manifest) -> Result<Self> {
        let classes: Vec<String> = manifest
            .sources
            .iter()
            .map(|s| s.species.clone())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let mut set = Self {
            classes,
            trials: Vec::new(),
            single: Rows::default(),
            multi: Rows::default(),
            baselines: BTreeMap::new(),
            marginals: None,
        };
        let mut tally = Tally::default();
        let mut index = BTreeMap::new();
        for s in &manifest.sources {
            let species = set.label(&s.species, dir)?;
            index.insert(s.trial_id.clone(), set.trials.len());
            set.trials.push(Trial {
                id: s.trial_id.clone(),
                species,
                day: s.day,
            });
        }
        let steps = manifest.config.windows.length;
        for (table, steps) in [
            (Table::WindowsSingle, None),
            (Table::WindowsMulti, Some(steps)),
        ] {
            let mut rows = Rows::default();
            for split in Split::ALL {
                for file in parquet_files(&table.split_dir(dir, split)) {
                    let options = ReadOptions {
                        steps,
                        known: rows.shape,
                        labels: true,
                    };
                    set.append(&mut rows, &file, options, &index)?;
                }
            }
            match table {
                Table::WindowsMulti => set.multi = rows,
                _ => set.single = rows,
            }
        }
        if set.single.is_empty() {
            return Err(TrainError::Missing {
                dataset: manifest.id(),
                table: Table::WindowsSingle.name().into(),
                split: "any".into(),
            });
        }
        for (trial, t) in set.trials.iter().enumerate() {
            let file = store::table::samples_file(dir, &t.id);
            if file.exists() {
                let samples = read_samples(&file)?;
                tally.add(&samples);
                for (array, means) in baseline_means(&samples) {
                    set.baselines.insert((trial, array), means);
                }
            }
        }
        set.marginals = tally.finish();
        Ok(set)
    }

    fn label(&self, species: &str, dir: &Path) -> Result<u8> {
        self.classes
            .iter()
            .position(|c| c == species)
            .and_then(|i| u8::try_from(i).ok())
            .ok_or_else(|| TrainError::Format {
                file: dir.join(store::MANIFEST_FILE),
                message: format!("species `{species}` is not one of the manifest's sources"),
            })
    }

    fn append(
        &self,
        rows: &mut Rows,
        file: &Path,
        options: ReadOptions,
        index: &BTreeMap<String, usize>,
    ) -> Result<()> {
        let w = read_windows(file, options)?;
        let Some(labels) = &w.labels else {
            return Ok(());
        };
        rows.shape = w.shape;
        rows.features.extend_from_slice(&w.features);
        for i in 0..w.len() {
            let trial = *index
                .get(&w.trial_id[i])
                .ok_or_else(|| TrainError::Format {
                    file: file.to_path_buf(),
                    message: format!(
                        "row {i}: trial `{}` is not among the manifest's sources",
                        w.trial_id[i]
                    ),
                })?;
            rows.trial.push(trial);
            rows.species.push(self.label(&labels.species[i], file)?);
            rows.bin.push(labels.bin[i]);
            rows.distance_m.push(labels.distance_m[i] as f32);
            rows.array.push(w.array_id[i].unwrap_or(0));
            rows.start_ns.push(w.times_ns[i].map_or(0, |(s, _)| s));
        }
        Ok(())
    }
}

/// The marginals of the version in `dir` whose manifest is `manifest`, from its `samples`
/// table alone (what `--against` reads of a lab's version); `None` without presented samples.
pub fn read_marginals(dir: &Path, manifest: &Manifest) -> Result<Option<Marginals>> {
    let mut tally = Tally::default();
    for s in &manifest.sources {
        let file = store::table::samples_file(dir, &s.trial_id);
        if file.exists() {
            tally.add(&read_samples(&file)?);
        }
    }
    Ok(tally.finish())
}

/// Per array, the mean of each raw channel over the baseline phase's rows (measured, not
/// interpolated); arrays without such rows are left out.
pub fn baseline_means(s: &StoredSamples) -> BTreeMap<u8, [f32; store::FEATURES]> {
    let mut sums: BTreeMap<u8, ([f64; store::FEATURES], usize)> = BTreeMap::new();
    for i in 0..s.trial_id.len() {
        if s.phase[i] != Some(Phase::Baseline) || s.interpolated[i] {
            continue;
        }
        let (sum, n) = sums
            .entry(s.array_id[i])
            .or_insert(([0.0; store::FEATURES], 0));
        for (acc, v) in sum.iter_mut().zip(s.raw[i]) {
            *acc += f64::from(v);
        }
        *n += 1;
    }
    sums.into_iter()
        .map(|(a, (sum, n))| (a, sum.map(|v| (v / n as f64) as f32)))
        .collect()
}
