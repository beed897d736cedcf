//! A small synthetic dataset version written into a store through the store's own writer (the
//! window rows, record batches, Parquet settings, partitions and the staged, hashed, published
//! version of `scensory_dataset::store`), for tests, examples and benchmarks that must not wait
//! for a simulated campaign. Species differ in one channel's level each, direction bins shift
//! channel 7, and uniform noise covers both; the distance is a function of the bin (0.10 to
//! 0.25 m), so it too shows in channel 7's level and a regressor can learn it. In the
//! multi-array windows every array carries the species level and the bin shows as a raised
//! channel 7 in array `bin` only. Each (split, species) pair is one trial. The scalers are
//! fitted on the training rows. The label columns training does not read (poses, bearings,
//! times) hold placeholders. Not a model of real VOC data.

use crate::{Result, TrainError};
use arrow::record_batch::RecordBatch;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_dataset::store::rows::{windows_multi_batch, windows_single_batch};
use scensory_dataset::store::table::{close_parquet, parquet_writer};
use scensory_dataset::store::{
    Manifest, MultiWindow, SingleWindow, Source, Stats, Store, Table, TrialKeys,
};
use scensory_dataset::{BuildConfig, Split};
use scensory_labeling::{DirectionBin, Vec3, WindowLabel};
use std::path::{Path, PathBuf};

/// Steps per window.
pub const STEPS: usize = 30;
/// Channels per array.
pub const CHANNELS: usize = 9;
/// Arrays in a multi-array window.
pub const ARRAYS: usize = 6;

/// What to write.
#[derive(Debug, Clone)]
pub struct Synthetic {
    /// Dataset name.
    pub name: String,
    /// Species names.
    pub species: Vec<String>,
    /// Windows per species in train, validation and test.
    pub windows: [usize; 3],
    /// Noise half-width (uniform).
    pub noise: f32,
    /// RNG seed.
    pub seed: u64,
    /// (species, split) pairs written with no windows (to test refusals).
    pub absent: Vec<(String, Split)>,
    /// Whether to write the multi-array table too (as many windows as the single-array one).
    pub multi: bool,
}

impl Default for Synthetic {
    fn default() -> Self {
        Self {
            name: "synth".into(),
            species: ["alpha", "beta", "gamma"].map(String::from).to_vec(),
            windows: [40, 12, 16],
            noise: 1.0,
            seed: 7,
            absent: Vec::new(),
            multi: true,
        }
    }
}

/// One trial's windows: its id, species, and per window the bin, distance and features.
struct Trial {
    id: String,
    species: String,
    windows: Vec<(u8, f64, Vec<f32>)>,
}

impl Synthetic {
    /// The trials of one split with `arrays` arrays per window (`None`: the single-array
    /// table), one per species.
    fn trials(
        &self,
        split: Split,
        n: usize,
        arrays: Option<usize>,
        rng: &mut ChaCha8Rng,
    ) -> Vec<Trial> {
        let mut out = Vec::new();
        for (s, name) in self.species.iter().enumerate() {
            if self.absent.iter().any(|(a, sp)| a == name && *sp == split) {
                continue;
            }
            let mut trial = Trial {
                id: format!("{}-{name}", split.as_str()),
                species: name.clone(),
                windows: Vec::with_capacity(n),
            };
            for i in 0..n {
                let bin = (i % 4) as u8;
                let mut features = Vec::with_capacity(STEPS * arrays.unwrap_or(1) * CHANNELS);
                for t in 0..STEPS {
                    for a in 0..arrays.unwrap_or(1) {
                        for c in 0..CHANNELS {
                            let species_level = if c == s % 7 { 1.5 } else { 0.0 };
                            let bin_level = match arrays {
                                None if c == 7 => f32::from(bin) * 0.8,
                                Some(_) if c == 7 && a == usize::from(bin) => 1.5,
                                _ => 0.0,
                            };
                            let wave = ((t as f32) * 0.3 + c as f32).sin() * 0.3;
                            let noise: f32 = rng.random_range(-1.0..1.0) * self.noise;
                            features.push(2.0 + species_level + bin_level + wave + noise);
                        }
                    }
                }
                trial
                    .windows
                    .push((bin, 0.1 + 0.05 * f64::from(bin), features));
            }
            out.push(trial);
        }
        out
    }

    /// Writes the next version of `NAME` into the store at `root` (`v1` in a new store) through
    /// the store's writer; returns the version folder.
    pub fn write(&self, root: &Path) -> Result<PathBuf> {
        let store = Store::new(root);
        let staged = store.begin(&self.name)?;
        let mut manifest = Manifest {
            created: "2026-01-01T00:00:00Z".into(),
            tool: "scensory-train synthetic".into(),
            ..Manifest::empty(&self.name, staged.version(), BuildConfig::default())
        };
        let mut tables = vec![(Table::WindowsSingle, None)];
        if self.multi {
            tables.push((Table::WindowsMulti, Some(ARRAYS)));
        }
        for (index, (table, arrays)) in tables.into_iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed + index as u64);
            let mut stats = Stats::default();
            for (split, n) in Split::ALL.into_iter().zip(self.windows) {
                let trials = self.trials(split, n, arrays, &mut rng);
                // One file per split, `part-<split>.parquet`, holding each trial's rows.
                write_split(
                    &table.part_file(staged.dir(), split, split.as_str()),
                    &trials,
                    arrays,
                )?;
                for trial in trials {
                    let count = trial.windows.len() as u64;
                    *manifest
                        .rows
                        .entry(table)
                        .or_default()
                        .entry(split)
                        .or_default() += count;
                    *manifest
                        .classes
                        .entry(table)
                        .or_default()
                        .entry(split)
                        .or_default()
                        .entry(trial.species.clone())
                        .or_default() += count;
                    if split == Split::Train {
                        for (_, _, f) in &trial.windows {
                            f.chunks_exact(CHANNELS).for_each(|step| stats.push(step));
                        }
                    }
                    if index == 0 {
                        manifest.sources.push(source(&trial, split));
                    }
                    manifest.splits.insert(trial.id.clone(), split);
                }
            }
            if let Some(scaler) = stats.scaler() {
                manifest.scalers.insert(table, scaler);
            }
        }
        Ok(staged.publish(&mut manifest)?)
    }
}

/// The manifest's source of a synthetic trial: no recording, so its "recording" hash is that
/// of its single-array window values (what it would differ in if it were recorded again).
fn source(trial: &Trial, split: Split) -> Source {
    let mut h = blake3::Hasher::new();
    for (bin, distance, features) in &trial.windows {
        h.update(&[*bin]);
        h.update(&distance.to_le_bytes());
        for v in features {
            h.update(&v.to_le_bytes());
        }
    }
    Source {
        file: format!("{}.synthetic", trial.id),
        blake3: h.finalize().to_hex().to_string(),
        day: 0,
        windows_single: trial.windows.len() as u64,
        ..Source::unrecorded(&trial.id, &trial.species, split)
    }
}

/// The trials of one split as one Parquet file of their table (`arrays` as in
/// [`Synthetic::trials`]).
fn write_split(file: &Path, trials: &[Trial], arrays: Option<usize>) -> Result<()> {
    let batches = trials
        .iter()
        .map(|t| trial_batch(file, t, arrays))
        .collect::<Result<Vec<_>>>()?;
    let Some(first) = batches.first() else {
        return Ok(());
    };
    let mut w = parquet_writer(file, first.schema())?;
    for b in &batches {
        w.write(b).map_err(|e| TrainError::Format {
            file: file.to_path_buf(),
            message: format!("parquet: {e}"),
        })?;
    }
    Ok(close_parquet(file, w)?)
}

/// The features of a trial's windows, row after row.
fn features(trial: &Trial) -> Vec<f32> {
    trial
        .windows
        .iter()
        .flat_map(|(_, _, f)| f.iter().copied())
        .collect()
}

/// One trial's windows as a record batch of its table.
fn trial_batch(file: &Path, trial: &Trial, arrays: Option<usize>) -> Result<RecordBatch> {
    let keys = TrialKeys {
        trial_id: trial.id.clone(),
        day: 1,
        species: trial.species.clone(),
        sample: format!("{}-plate", trial.species),
    };
    let bin_of = |b: u8| DirectionBin::from_index(b).unwrap_or(DirectionBin::FrontLeft);
    let batch = match arrays {
        None => {
            let windows: Vec<SingleWindow> = trial
                .windows
                .iter()
                .map(|(bin, distance, _)| SingleWindow {
                    array_id: 0,
                    start_ns: 0,
                    end_ns: 0,
                    label: WindowLabel {
                        mean_local: Vec3::default(),
                        bearing_rad: bin_of(*bin).centre_rad(),
                        bin: Some(bin_of(*bin)),
                        target_distance_m: *distance,
                        mean_distance_m: *distance,
                        last_local: Vec3::default(),
                    },
                    bin: bin_of(*bin),
                    source_bed_m: [0.0; 3],
                })
                .collect();
            windows_single_batch(&keys, &windows, features(trial), STEPS, file)
        }
        Some(arrays) => {
            let windows: Vec<MultiWindow> = trial
                .windows
                .iter()
                .map(|(bin, distance, _)| MultiWindow {
                    start_ns: 0,
                    end_ns: 0,
                    bin: bin_of(*bin),
                    bearing_rad: bin_of(*bin).centre_rad(),
                    mean_relative_m: [0.0; 3],
                    distance_m: *distance,
                    source_bed_m: [0.0; 3],
                })
                .collect();
            windows_multi_batch(&keys, &windows, features(trial), STEPS, arrays, file)
        }
    };
    Ok(batch?)
}
