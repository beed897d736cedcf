//! A small synthetic dataset version written into a store as the build writes one (a manifest and
//! hive-partitioned `windows_single` and `windows_multi` Parquet), for tests, examples and
//! benchmarks that must not wait for a simulated campaign. Species differ in one channel's level
//! each, direction bins shift channel 7, and uniform noise covers both; the distance is a
//! function of the bin (0.10 to 0.25 m), so it too shows in channel 7's level and a regressor
//! can learn it. In the multi-array windows every array carries the species level and the bin
//! shows as a raised channel 7 in array `bin` only. The scalers are fitted on the training rows.
//! Only the columns training reads are written (`trial_id`, `species`, `features`, `bin`,
//! `distance_m`). Not a model of real VOC data.

use crate::{Result, TrainError};
use arrow::array::{
    ArrayRef, FixedSizeListArray, Float32Array, Float64Array, StringArray, UInt8Array,
};
use arrow::datatypes::{DataType, Field, Schema};
use arrow::record_batch::RecordBatch;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scensory_dataset::build::finish::Scaler;
use scensory_dataset::build::manifest::MANIFEST_FORMAT;
use scensory_dataset::build::{BuildConfig, Manifest, Split};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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

struct Rows {
    trial: Vec<String>,
    species: Vec<String>,
    bin: Vec<u8>,
    distance: Vec<f64>,
    features: Vec<f32>,
}

fn fail(file: &Path, message: impl std::fmt::Display) -> TrainError {
    TrainError::Format {
        file: file.to_path_buf(),
        message: message.to_string(),
    }
}

impl Synthetic {
    /// Rows of one split with `arrays` arrays per window (`None`: the single-array table).
    fn rows(&self, split: Split, n: usize, arrays: Option<usize>, rng: &mut ChaCha8Rng) -> Rows {
        let mut r = Rows {
            trial: vec![],
            species: vec![],
            bin: vec![],
            distance: vec![],
            features: vec![],
        };
        for (s, name) in self.species.iter().enumerate() {
            if self.absent.iter().any(|(a, sp)| a == name && *sp == split) {
                continue;
            }
            for i in 0..n {
                let bin = (i % 4) as u8;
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
                            r.features
                                .push(2.0 + species_level + bin_level + wave + noise);
                        }
                    }
                }
                r.trial.push(format!("{}-{name}", split.as_str()));
                r.species.push(name.clone());
                r.bin.push(bin);
                r.distance.push(0.1 + 0.05 * f64::from(bin));
            }
        }
        r
    }

    /// Writes `NAME@v1` into the store at `root`; returns the version folder.
    pub fn write(&self, root: &Path) -> Result<PathBuf> {
        let dir = root.join(&self.name).join("v0001");
        let mut rows = BTreeMap::new();
        let mut classes = BTreeMap::new();
        let mut scalers = BTreeMap::new();
        let mut splits = BTreeMap::new();
        let mut tables = vec![(crate::data::WINDOWS_SINGLE, None)];
        if self.multi {
            tables.push((crate::data::WINDOWS_MULTI, Some(ARRAYS)));
        }
        for (index, (table, arrays)) in tables.into_iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed + index as u64);
            let (mut t_rows, mut t_classes) = (BTreeMap::new(), BTreeMap::new());
            for (split, n) in Split::ALL.into_iter().zip(self.windows) {
                let r = self.rows(split, n, arrays, &mut rng);
                let file = dir
                    .join(table)
                    .join(format!("split={}", split.as_str()))
                    .join(format!("part-{}.parquet", split.as_str()));
                write_parquet(&file, &r, arrays.unwrap_or(1))?;
                if split == Split::Train {
                    scalers.insert(table.to_string(), fit_scaler(&r.features));
                }
                t_rows.insert(split, r.species.len() as u64);
                let mut counts = BTreeMap::new();
                for s in &r.species {
                    *counts.entry(s.clone()).or_insert(0u64) += 1;
                }
                t_classes.insert(split, counts);
                for t in &r.trial {
                    splits.insert(t.clone(), split);
                }
            }
            rows.insert(table.to_string(), t_rows);
            classes.insert(table.to_string(), t_classes);
        }
        let manifest = Manifest {
            format: MANIFEST_FORMAT,
            name: self.name.clone(),
            version: 1,
            parent: None,
            created: "2026-01-01T00:00:00Z".into(),
            tool: "scensory-train synthetic".into(),
            config: BuildConfig::default(),
            sources: vec![],
            skipped: vec![],
            splits,
            rows,
            classes,
            bins: BTreeMap::new(),
            shift: [0.0; 7],
            scalers,
            schema: BTreeMap::new(),
            files: vec![],
        };
        let file = dir.join("manifest.json");
        let text = serde_json::to_string_pretty(&manifest).map_err(|e| fail(&file, e))?;
        std::fs::write(&file, text).map_err(|error| TrainError::Io { file, error })?;
        Ok(dir)
    }
}

fn fit_scaler(features: &[f32]) -> Scaler {
    let count = features.len() / CHANNELS;
    let n = count.max(1) as f64;
    let mut min = vec![f64::INFINITY; CHANNELS];
    let mut max = vec![f64::NEG_INFINITY; CHANNELS];
    let mut mean = vec![0.0; CHANNELS];
    let mut var = vec![0.0; CHANNELS];
    for (i, &v) in features.iter().enumerate() {
        let v = f64::from(v);
        let c = i % CHANNELS;
        if let (Some(lo), Some(hi), Some(m)) = (min.get_mut(c), max.get_mut(c), mean.get_mut(c)) {
            *lo = lo.min(v);
            *hi = hi.max(v);
            *m += v / n;
        }
    }
    for (i, &v) in features.iter().enumerate() {
        let c = i % CHANNELS;
        if let (Some(s), Some(m)) = (var.get_mut(c), mean.get(c)) {
            *s += (f64::from(v) - m).powi(2) / n;
        }
    }
    Scaler {
        count: count as u64,
        min,
        max,
        mean,
        std: var.into_iter().map(f64::sqrt).collect(),
    }
}

fn write_parquet(file: &Path, r: &Rows, arrays: usize) -> Result<()> {
    let len = (STEPS * arrays * CHANNELS) as i32;
    let item = Arc::new(Field::new("item", DataType::Float32, false));
    let features = FixedSizeListArray::try_new(
        item.clone(),
        len,
        Arc::new(Float32Array::from(r.features.clone())),
        None,
    )
    .map_err(|e| fail(file, e))?;
    let schema = Arc::new(Schema::new(vec![
        Field::new("trial_id", DataType::Utf8, false),
        Field::new("species", DataType::Utf8, false),
        Field::new("features", DataType::FixedSizeList(item, len), false),
        Field::new("bin", DataType::UInt8, false),
        Field::new("distance_m", DataType::Float64, false),
    ]));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from(r.trial.clone())),
        Arc::new(StringArray::from(r.species.clone())),
        Arc::new(features),
        Arc::new(UInt8Array::from(r.bin.clone())),
        Arc::new(Float64Array::from(r.distance.clone())),
    ];
    let batch = RecordBatch::try_new(schema.clone(), columns).map_err(|e| fail(file, e))?;
    let io = |error| TrainError::Io {
        file: file.to_path_buf(),
        error,
    };
    if let Some(parent) = file.parent() {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    let f = std::fs::File::create(file).map_err(io)?;
    let mut w = parquet::arrow::ArrowWriter::try_new(f, schema, None).map_err(|e| fail(file, e))?;
    w.write(&batch).map_err(|e| fail(file, e))?;
    w.close().map_err(|e| fail(file, e))?;
    Ok(())
}
