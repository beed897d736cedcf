//! The build's second pass over one trial's spilled windows: gather each row's features from
//! the trial's steps and add the positive shift fitted on the training split to the seven gas
//! channels ([`restore`]), send each row to its split's partition (the trial's split, or the
//! stratified window draw), and accumulate the training rows' channel statistics, from which
//! the scalers are fitted ([`route`]).

use super::{spill, steps};
use crate::split::{Split, WindowDraw, hash};
use crate::store::rows::{features, with_features};
use crate::store::table::{
    FEATURES, Table, add_shift, close_parquet, column, parquet_writer, windows_multi_schema,
    windows_single_schema,
};
use crate::store::{SpeciesCells, Stats};
use crate::{DatasetError, Result};
use arrow::array::{
    Array, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, StringArray, UInt8Array,
};
use arrow::compute::filter_record_batch;
use arrow::record_batch::RecordBatch;
use scensory_labeling::{DistanceBand, GAS_CHANNELS, PLANNING_DISTANCE_SLICES};
use std::collections::BTreeMap;
use std::path::Path;

/// Where a trial's windows go.
#[derive(Debug, Clone, Copy)]
pub struct Routing<'a> {
    /// The trial's split.
    pub trial: Split,
    /// For window-level validation: the draw over the training trials' windows.
    pub draw: Option<&'a WindowDraw>,
    /// The split seed (window hashes).
    pub seed: u64,
    /// The distance band, which the coverage cells slice.
    pub band: DistanceBand,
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
pub struct Routed {
    /// Rows per split.
    pub rows: BTreeMap<Split, u64>,
    /// Rows per split and species.
    pub classes: BTreeMap<Split, BTreeMap<String, u64>>,
    /// Rows per split and bin.
    pub bins: BTreeMap<Split, [u64; 4]>,
    /// Rows per split, species and coverage cell.
    pub cells: BTreeMap<Split, BTreeMap<String, SpeciesCells>>,
    /// Statistics of the training rows.
    pub train: Stats,
}

fn typed<'a, T: 'static>(b: &'a RecordBatch, name: &str, file: &Path) -> Result<&'a T> {
    b.column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| DatasetError::Format {
            file: file.to_path_buf(),
            message: format!("spill file lacks column `{name}` of the expected type"),
        })
}

/// Counts row `i` in its coverage cells: a single-array row (`single`: its array ids and mean
/// distances) in its array's bin and band slice, a multi-array row in its testbed bin.
fn count_cell(
    cells: &mut SpeciesCells,
    bin: u8,
    single: Option<(&UInt8Array, &Float64Array)>,
    i: usize,
    band: &DistanceBand,
) {
    let bin = usize::from(bin);
    match single {
        Some((arrays, distances)) => {
            let a = cells.arrays.entry(arrays.value(i)).or_default();
            a.slices.resize(PLANNING_DISTANCE_SLICES, 0);
            if let Some(n) = a.bins.get_mut(bin) {
                *n += 1;
            }
            if let Some(n) = band
                .slice_of(distances.value(i), PLANNING_DISTANCE_SLICES)
                .and_then(|s| a.slices.get_mut(s))
            {
                *n += 1;
            }
        }
        None => {
            if let Some(n) = cells.testbed_bins.get_mut(bin) {
                *n += 1;
            }
        }
    }
}

/// The rows of `table` spilled at `spill` with their features: gathered from the trial's
/// `steps` (windows of `length` steps; multi-array rows over `arrays` arrays) and shifted by
/// `shift`, in the table's schema.
pub fn restore(
    spill: &Path,
    steps: &[f32],
    table: Table,
    length: usize,
    arrays: usize,
    shift: &[f64; GAS_CHANNELS],
) -> Result<Vec<RecordBatch>> {
    let (schema, arrays) = match table {
        Table::WindowsMulti => (windows_multi_schema(length, arrays), arrays),
        _ => (windows_single_schema(length), 1),
    };
    let format = |message: String| DatasetError::Format {
        file: spill.to_path_buf(),
        message,
    };
    spill::read(spill)?
        .iter()
        .map(|batch| {
            let (labels, firsts) = spill::windows_of(batch, spill)?;
            let mut values = steps::gather(steps, &firsts, arrays, length)
                .ok_or_else(|| format("a window reaches past the trial's steps".into()))?;
            add_shift(&mut values, shift);
            let columns = with_features(
                &schema,
                labels,
                features(values, length * arrays * FEATURES, spill)?,
            );
            RecordBatch::try_new(schema.clone(), columns).map_err(|e| format(format!("arrow: {e}")))
        })
        .collect()
}

/// Routes the restored rows `batches` of `table` of trial `trial_id` (spilled at `spill`) into
/// the version folder `version`: writes [`Table::part_file`] for every split that gets rows.
pub fn route(
    batches: &[RecordBatch],
    spill: &Path,
    version: &Path,
    table: Table,
    trial_id: &str,
    route: Routing<'_>,
) -> Result<Routed> {
    let mut out = Routed::default();
    let mut writers = BTreeMap::new();
    for batch in batches {
        let ids = typed::<StringArray>(batch, column::WINDOW_ID, spill)?;
        let species = typed::<StringArray>(batch, column::SPECIES, spill)?;
        let bins = typed::<UInt8Array>(batch, column::BIN, spill)?;
        let single = match table {
            Table::WindowsSingle => Some((
                typed::<UInt8Array>(batch, column::ARRAY_ID, spill)?,
                typed::<Float64Array>(batch, column::DISTANCE_M, spill)?,
            )),
            _ => None,
        };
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
        let features = typed::<FixedSizeListArray>(batch, column::FEATURES, spill)?;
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
                let cells = out
                    .cells
                    .entry(split)
                    .or_default()
                    .entry(species.value(i).to_string())
                    .or_default();
                count_cell(cells, bins.value(i), single, i, &route.band);
                if split == Split::Train
                    && let Some(row) = values.get(i * per_row..(i + 1) * per_row)
                {
                    for step in row.chunks_exact(FEATURES) {
                        out.train.push(step);
                    }
                }
            }
            let part = filter_record_batch(batch, &mask).map_err(|e| DatasetError::Format {
                file: spill.to_path_buf(),
                message: format!("arrow: {e}"),
            })?;
            let path = table.part_file(version, split, trial_id);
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
