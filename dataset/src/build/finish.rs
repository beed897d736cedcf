//! The build's second pass over one trial's spilled windows: add the positive shift fitted on
//! the training split to the seven gas channels, send each row to its split's partition (the
//! trial's split, or the stratified window draw), and accumulate the training rows' channel
//! statistics, from which the scalers are fitted.

use super::splits::{Split, WindowDraw, hash};
use super::table::{close_parquet, parquet_writer, read_spill};
use super::windows::FEATURES;
use crate::{DatasetError, Result};
use arrow::array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, StringArray, UInt8Array,
};
use arrow::compute::filter_record_batch;
use arrow::datatypes::DataType;
use arrow::record_batch::RecordBatch;
use scensory_labeling::GAS_CHANNELS;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Running per-channel statistics (Welford, merged pairwise in a fixed order, so the result
/// does not depend on how trials were scheduled).
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    count: u64,
    min: [f64; FEATURES],
    max: [f64; FEATURES],
    mean: [f64; FEATURES],
    m2: [f64; FEATURES],
}

impl Default for Stats {
    fn default() -> Self {
        Self {
            count: 0,
            min: [f64::INFINITY; FEATURES],
            max: [f64::NEG_INFINITY; FEATURES],
            mean: [0.0; FEATURES],
            m2: [0.0; FEATURES],
        }
    }
}

impl Stats {
    /// Adds one time step of one array (9 channels).
    pub fn push(&mut self, row: &[f32]) {
        self.count += 1;
        let n = self.count as f64;
        for (c, &v) in row.iter().take(FEATURES).enumerate() {
            let v = f64::from(v);
            self.min[c] = self.min[c].min(v);
            self.max[c] = self.max[c].max(v);
            let d = v - self.mean[c];
            self.mean[c] += d / n;
            self.m2[c] += d * (v - self.mean[c]);
        }
    }

    /// Folds `other` in (Chan et al.'s pairwise update).
    pub fn merge(&mut self, other: &Stats) {
        if other.count == 0 {
            return;
        }
        let (na, nb) = (self.count as f64, other.count as f64);
        let n = na + nb;
        for c in 0..FEATURES {
            let d = other.mean[c] - self.mean[c];
            self.mean[c] += d * nb / n;
            self.m2[c] += other.m2[c] + d * d * na * nb / n;
            self.min[c] = self.min[c].min(other.min[c]);
            self.max[c] = self.max[c].max(other.max[c]);
        }
        self.count += other.count;
    }

    /// The fitted scaler (`None` without rows).
    pub fn scaler(&self) -> Option<Scaler> {
        (self.count > 0).then(|| Scaler {
            count: self.count,
            min: self.min.to_vec(),
            max: self.max.to_vec(),
            mean: self.mean.to_vec(),
            std: self
                .m2
                .iter()
                .map(|m| (m / self.count as f64).sqrt())
                .collect(),
        })
    }
}

/// Per-channel scalers fitted on a table's training rows (every time step, and every array for
/// multi-array windows): min-max (`(x - min) / (max - min)`) and standard (`(x - mean) / std`,
/// population std). The stored features are not scaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scaler {
    /// Time steps seen.
    pub count: u64,
    /// Per channel minimum.
    pub min: Vec<f64>,
    /// Per channel maximum.
    pub max: Vec<f64>,
    /// Per channel mean.
    pub mean: Vec<f64>,
    /// Per channel population standard deviation.
    pub std: Vec<f64>,
}

/// Where a trial's windows go.
#[derive(Debug, Clone, Copy)]
pub struct Routing<'a> {
    /// The trial's split.
    pub trial: Split,
    /// For window-level validation: the draw over the training trials' windows.
    pub draw: Option<&'a WindowDraw>,
    /// The split seed (window hashes).
    pub seed: u64,
}

/// The class a window is stratified by: species and bin.
pub fn class(species: &str, bin: u8) -> String {
    format!("{species}/{bin}")
}

/// The hash a window is drawn by.
pub fn window_hash(seed: u64, window_id: &str) -> u64 {
    hash(seed, "window", window_id)
}

/// What one trial's table contributed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Finished {
    /// Rows per split.
    pub rows: BTreeMap<Split, u64>,
    /// Rows per split and species.
    pub classes: BTreeMap<Split, BTreeMap<String, u64>>,
    /// Rows per split and bin.
    pub bins: BTreeMap<Split, [u64; 4]>,
    /// Statistics of the training rows.
    pub train: Stats,
}

fn column<'a, T: 'static>(b: &'a RecordBatch, name: &str, file: &Path) -> Result<&'a T> {
    b.column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| DatasetError::Format {
            file: file.to_path_buf(),
            message: format!("spill file lacks column `{name}` of the expected type"),
        })
}

/// Adds `shift` to the gas channels of every time step of `features`.
fn shifted(
    features: &FixedSizeListArray,
    shift: &[f64; GAS_CHANNELS],
    file: &Path,
) -> Result<ArrayRef> {
    let values = features
        .values()
        .as_any()
        .downcast_ref::<Float32Array>()
        .ok_or_else(|| DatasetError::Format {
            file: file.to_path_buf(),
            message: "features are not float32".into(),
        })?;
    let out: Float32Array = values
        .values()
        .iter()
        .enumerate()
        .map(|(i, &v)| match shift.get(i % FEATURES) {
            Some(s) => (f64::from(v) + s) as f32,
            None => v,
        })
        .collect();
    let DataType::FixedSizeList(field, len) = features.data_type() else {
        return Err(DatasetError::Format {
            file: file.to_path_buf(),
            message: "features are not a fixed-size list".into(),
        });
    };
    FixedSizeListArray::try_new(field.clone(), *len, Arc::new(out), None)
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(|e| DatasetError::Format {
            file: file.to_path_buf(),
            message: format!("arrow: {e}"),
        })
}

/// Finishes the spilled table `spill` of trial `trial_id`: writes
/// `<table_dir>/split=<s>/part-<trial_id>.parquet` for every split that gets rows.
pub fn finish(
    spill: &Path,
    table_dir: &Path,
    trial_id: &str,
    route: Routing<'_>,
    shift: &[f64; GAS_CHANNELS],
) -> Result<Finished> {
    let mut out = Finished::default();
    let mut writers = BTreeMap::new();
    for batch in read_spill(spill)? {
        let features = column::<FixedSizeListArray>(&batch, "features", spill)?;
        let feature_col =
            batch
                .schema()
                .index_of("features")
                .map_err(|e| DatasetError::Format {
                    file: spill.to_path_buf(),
                    message: format!("arrow: {e}"),
                })?;
        let mut columns = batch.columns().to_vec();
        columns[feature_col] = shifted(features, shift, spill)?;
        let batch =
            RecordBatch::try_new(batch.schema(), columns).map_err(|e| DatasetError::Format {
                file: spill.to_path_buf(),
                message: format!("arrow: {e}"),
            })?;
        let ids = column::<StringArray>(&batch, "window_id", spill)?;
        let species = column::<StringArray>(&batch, "species", spill)?;
        let bins = column::<UInt8Array>(&batch, "bin", spill)?;
        let splits: Vec<Split> = (0..batch.num_rows())
            .map(|i| match (route.trial, route.draw) {
                (Split::Train, Some(draw))
                    if draw.is_validation(
                        &class(species.value(i), bins.value(i)),
                        window_hash(route.seed, ids.value(i)),
                    ) =>
                {
                    Split::Validation
                }
                (s, _) => s,
            })
            .collect();
        let features = column::<FixedSizeListArray>(&batch, "features", spill)?;
        let values: &[f32] = features
            .values()
            .as_any()
            .downcast_ref::<Float32Array>()
            .map_or(&[], |v| v.values());
        let per_row = features.value_length() as usize;
        for split in Split::ALL {
            let mask: BooleanArray = splits.iter().map(|s| Some(*s == split)).collect();
            let n = mask.true_count() as u64;
            if n == 0 {
                continue;
            }
            *out.rows.entry(split).or_default() += n;
            for (i, _) in splits.iter().enumerate().filter(|(_, s)| **s == split) {
                *out.classes
                    .entry(split)
                    .or_default()
                    .entry(species.value(i).to_string())
                    .or_default() += 1;
                if let Some(b) = out
                    .bins
                    .entry(split)
                    .or_default()
                    .get_mut(usize::from(bins.value(i)))
                {
                    *b += 1;
                }
                if split == Split::Train
                    && let Some(row) = values.get(i * per_row..(i + 1) * per_row)
                {
                    for step in row.chunks_exact(FEATURES) {
                        out.train.push(step);
                    }
                }
            }
            let part = filter_record_batch(&batch, &mask).map_err(|e| DatasetError::Format {
                file: spill.to_path_buf(),
                message: format!("arrow: {e}"),
            })?;
            let path = table_dir
                .join(format!("split={split}"))
                .join(format!("part-{trial_id}.parquet"));
            let (w, _) = match writers.entry(split) {
                std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::btree_map::Entry::Vacant(e) => {
                    e.insert((parquet_writer(&path, batch.schema())?, path.clone()))
                }
            };
            w.write(&part).map_err(|e| DatasetError::Format {
                file: path.clone(),
                message: format!("parquet: {e}"),
            })?;
        }
    }
    for (_, (w, path)) in writers {
        close_parquet(&path, w)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_statistics_equal_one_pass() {
        let rows: Vec<[f32; 9]> = (0..50)
            .map(|i| std::array::from_fn(|c| ((i * 7 + c * 3) % 11) as f32 * 0.5 - c as f32))
            .collect();
        let mut all = Stats::default();
        rows.iter().for_each(|r| all.push(r));
        let (mut a, mut b) = (Stats::default(), Stats::default());
        rows[..17].iter().for_each(|r| a.push(r));
        rows[17..].iter().for_each(|r| b.push(r));
        a.merge(&b);
        let (Some(x), Some(y)) = (all.scaler(), a.scaler()) else {
            panic!("no rows");
        };
        assert_eq!(x.count, 50);
        assert_eq!((x.min.clone(), x.max.clone()), (y.min, y.max));
        for c in 0..9 {
            let col: Vec<f64> = rows.iter().map(|r| f64::from(r[c])).collect();
            let mean = col.iter().sum::<f64>() / 50.0;
            let std = (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 50.0).sqrt();
            assert!((x.mean[c] - mean).abs() < 1e-12 && (y.mean[c] - mean).abs() < 1e-12);
            assert!((x.std[c] - std).abs() < 1e-12 && (y.std[c] - std).abs() < 1e-12);
        }
        assert_eq!(Stats::default().scaler(), None);
    }
}
