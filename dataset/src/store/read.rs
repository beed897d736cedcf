//! Reading a window table's Parquet files back, typed: the `features` column checked to hold
//! whole windows of [`FEATURES`] channels and returned with its [`Shape`], the ids, and the
//! labels when asked for. Training reads a version's files through this, `predict` reads any
//! file in a window table's layout through it, so the column names and types are checked in
//! one place.
//!
//! Not here: scaling, class indices or which files make a split (the caller's).

use super::table::{FEATURES, column};
use crate::recording::Phase;
use crate::{DatasetError, Result};
use arrow::array::{
    Array, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, StringArray,
    TimestampNanosecondArray, UInt8Array,
};
use arrow::record_batch::RecordBatch;
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};
use scensory_labeling::GAS_CHANNELS;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The shape of one window: `steps x arrays x channels`, time-major, then array, then channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shape {
    /// Time steps.
    pub steps: usize,
    /// Arrays per step (1 in the single-array table).
    pub arrays: usize,
    /// Channels per array.
    pub channels: usize,
}

impl Shape {
    /// Values per window.
    pub fn values(self) -> usize {
        self.steps * self.arrays * self.channels
    }

    /// Values per time step.
    pub fn per_step(self) -> usize {
        self.arrays * self.channels
    }
}

/// The labels of a window table's rows, as stored.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StoredLabels {
    /// `species`.
    pub species: Vec<String>,
    /// `bin` (not checked here).
    pub bin: Vec<u8>,
    /// `distance_m`.
    pub distance_m: Vec<f64>,
}

/// The rows of one window-table file, column by column.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StoredWindows {
    /// The shape of every window.
    pub shape: Shape,
    /// `len() * shape.values()` values as stored, window after window.
    pub features: Vec<f32>,
    /// `window_id` (`row N` where the file has no such column).
    pub window_id: Vec<String>,
    /// `trial_id`.
    pub trial_id: Vec<String>,
    /// `array_id`, where the file has the column.
    pub array_id: Vec<Option<u8>>,
    /// `start_time` and `end_time` (ns since the Unix epoch), where the file has the columns.
    pub times_ns: Vec<Option<(u64, u64)>>,
    /// The labels, when asked for.
    pub labels: Option<StoredLabels>,
}

impl StoredWindows {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.trial_id.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.trial_id.is_empty()
    }
}

/// What [`read_windows`] reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// The steps of a window (the multi-array table's `features` hold `steps x arrays x 9`
    /// values, so its steps must be given; the single-array table's follow from its rows).
    pub steps: Option<usize>,
    /// The shape earlier files had (`Shape::default()` for none): another is an error.
    pub known: Shape,
    /// Read `species`, `bin` and `distance_m` too (an error if they are missing).
    pub labels: bool,
}

fn bad(file: &Path, message: impl Into<String>) -> DatasetError {
    DatasetError::Format {
        file: file.to_path_buf(),
        message: message.into(),
    }
}

fn typed<'a, T: 'static>(batch: &'a RecordBatch, name: &str, file: &Path) -> Result<&'a T> {
    batch
        .column_by_name(name)
        .ok_or_else(|| bad(file, format!("no column `{name}`")))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| bad(file, format!("column `{name}` has the wrong type")))
}

fn optional<'a, T: 'static>(
    batch: &'a RecordBatch,
    name: &str,
    file: &Path,
) -> Result<Option<&'a T>> {
    match batch.column_by_name(name) {
        Some(_) => typed::<T>(batch, name, file).map(Some),
        None => Ok(None),
    }
}

/// The record batches of one Parquet file; an unreadable file is an error naming it.
fn batches(file: &Path) -> Result<ParquetRecordBatchReader> {
    let f = std::fs::File::open(file).map_err(|error| DatasetError::Io {
        file: file.to_path_buf(),
        error,
    })?;
    ParquetRecordBatchReaderBuilder::try_new(f)
        .and_then(|b| b.build())
        .map_err(|e| bad(file, format!("not a readable Parquet file: {e}")))
}

/// The `features` column of a batch and the shape of its windows, checked to hold whole steps
/// of the nine channels: `steps` given (the multi-array table), the rest is the array count;
/// not given, one array. The shape must equal `known` once that is known (non-empty).
fn features<'a>(
    batch: &'a RecordBatch,
    file: &Path,
    steps: Option<usize>,
    known: Shape,
) -> Result<(&'a FixedSizeListArray, Shape)> {
    let channels = FEATURES;
    let features = typed::<FixedSizeListArray>(batch, column::FEATURES, file)?;
    let len = usize::try_from(features.value_length()).unwrap_or(0);
    let per_array = steps.unwrap_or(1) * channels;
    if len == 0 || len % per_array != 0 {
        let what = match steps {
            Some(s) => format!("{s} steps x {channels} channels per array"),
            None => format!("{channels} channels"),
        };
        return Err(bad(
            file,
            format!("`features` holds {len} values, not a multiple of {what}"),
        ));
    }
    let found = match steps {
        Some(steps) => Shape {
            steps,
            arrays: len / per_array,
            channels,
        },
        None => Shape {
            steps: len / channels,
            arrays: 1,
            channels,
        },
    };
    if known != Shape::default() && known != found {
        return Err(bad(
            file,
            format!(
                "windows of {} steps x {} arrays where earlier files have {} x {}",
                found.steps, found.arrays, known.steps, known.arrays
            ),
        ));
    }
    Ok((features, found))
}

/// Appends the values of row `row` of `features` to `out`: every one a finite number, since no
/// model (nor the forest's third-party code) can be trusted with a NaN or an infinity.
fn push_row(
    features: &FixedSizeListArray,
    row: usize,
    file: &Path,
    out: &mut Vec<f32>,
) -> Result<()> {
    if features.is_null(row) {
        return Err(bad(file, format!("row {row}: `features` is null")));
    }
    let values = features.value(row);
    let values = values
        .as_any()
        .downcast_ref::<Float32Array>()
        .ok_or_else(|| bad(file, "`features` items are not float32"))?;
    if let Some(i) = values.values().iter().position(|v| !v.is_finite()) {
        return Err(bad(
            file,
            format!(
                "row {row}: `features` value {i} is {} (not a finite number)",
                values.value(i)
            ),
        ));
    }
    out.extend(values.values().iter().copied());
    Ok(())
}

/// Row `row` of a column that must not be null.
fn present<'a, A: Array>(column: &'a A, name: &str, row: usize, file: &Path) -> Result<&'a A> {
    if column.is_null(row) {
        Err(bad(file, format!("row {row}: `{name}` is null")))
    } else {
        Ok(column)
    }
}

/// Reads every row of one Parquet file in a window table's layout (columns `trial_id` and
/// `features`; `window_id`, `array_id`, `start_time` and `end_time` where present; the labels
/// if `options.labels`).
pub fn read_windows(file: &Path, options: ReadOptions) -> Result<StoredWindows> {
    let mut out = StoredWindows {
        shape: options.known,
        labels: options.labels.then(StoredLabels::default),
        ..StoredWindows::default()
    };
    for batch in batches(file)? {
        let batch = batch.map_err(|e| bad(file, format!("Parquet: {e}")))?;
        let trial = typed::<StringArray>(&batch, column::TRIAL_ID, file)?;
        let labels = if options.labels {
            Some((
                typed::<StringArray>(&batch, column::SPECIES, file)?,
                typed::<UInt8Array>(&batch, column::BIN, file)?,
                typed::<Float64Array>(&batch, column::DISTANCE_M, file)?,
            ))
        } else {
            None
        };
        let window = optional::<StringArray>(&batch, column::WINDOW_ID, file)?;
        let array = optional::<UInt8Array>(&batch, column::ARRAY_ID, file)?;
        let start = optional::<TimestampNanosecondArray>(&batch, column::START_TIME, file)?;
        let end = optional::<TimestampNanosecondArray>(&batch, column::END_TIME, file)?;
        let (features, shape) = features(&batch, file, options.steps, out.shape)?;
        out.shape = shape;
        for row in 0..batch.num_rows() {
            push_row(features, row, file, &mut out.features)?;
            out.window_id.push(match window {
                Some(w) => present(w, column::WINDOW_ID, row, file)?
                    .value(row)
                    .to_string(),
                None => format!("row {}", out.trial_id.len()),
            });
            let trial_id = present(trial, column::TRIAL_ID, row, file)?.value(row);
            out.trial_id.push(trial_id.to_string());
            out.array_id.push(match array {
                Some(a) => Some(present(a, column::ARRAY_ID, row, file)?.value(row)),
                None => None,
            });
            out.times_ns.push(match (start, end) {
                (Some(s), Some(e)) => {
                    let ns = |a: &TimestampNanosecondArray, name| -> Result<u64> {
                        let v = present(a, name, row, file)?.value(row);
                        u64::try_from(v)
                            .map_err(|_| bad(file, format!("row {row}: `{name}` is {v} ns")))
                    };
                    Some((ns(s, column::START_TIME)?, ns(e, column::END_TIME)?))
                }
                _ => None,
            });
            if let (Some((species, bin, distance)), Some(l)) = (labels, out.labels.as_mut()) {
                let d = present(distance, column::DISTANCE_M, row, file)?.value(row);
                if !(d.is_finite() && d >= 0.0) {
                    return Err(bad(file, format!("row {row}: `distance_m` is {d}")));
                }
                l.species.push(
                    present(species, column::SPECIES, row, file)?
                        .value(row)
                        .to_string(),
                );
                l.bin.push(present(bin, column::BIN, row, file)?.value(row));
                l.distance_m.push(d);
            }
        }
    }
    Ok(out)
}

/// The rows of one trial's `samples` file, column by column (row `i` of every field belongs
/// together).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StoredSamples {
    /// The trial of each row.
    pub trial_id: Vec<String>,
    /// The array of each row.
    pub array_id: Vec<u8>,
    /// Grid time (ns since the epoch).
    pub time_ns: Vec<u64>,
    /// The phase in force (`None` before the trial's first phase event).
    pub phase: Vec<Option<Phase>>,
    /// Whether the row was filled by interpolation.
    pub interpolated: Vec<bool>,
    /// The nine channels as received, row after row.
    pub raw: Vec<[f32; FEATURES]>,
    /// The seven gas channels smoothed and baseline-subtracted, row after row.
    pub gas: Vec<[f32; GAS_CHANNELS]>,
}

/// Row `row` of a fixed-size list column of `N` float32 (a null row or another length is an
/// error naming the column and row; values need not be finite: raw readings are as received).
fn fixed_row<const N: usize>(
    column: &FixedSizeListArray,
    name: &str,
    row: usize,
    file: &Path,
) -> Result<[f32; N]> {
    let values = present(column, name, row, file)?.value(row);
    let values = values
        .as_any()
        .downcast_ref::<Float32Array>()
        .ok_or_else(|| bad(file, format!("`{name}` items are not float32")))?;
    <[f32; N]>::try_from(values.values().as_ref()).map_err(|_| {
        bad(
            file,
            format!("row {row}: `{name}` holds {} values, not {N}", values.len()),
        )
    })
}

/// Reads every row of one `samples` file ([`super::table::samples_file`]).
pub fn read_samples(file: &Path) -> Result<StoredSamples> {
    let mut out = StoredSamples::default();
    for batch in batches(file)? {
        let batch = batch.map_err(|e| bad(file, format!("Parquet: {e}")))?;
        let trial = typed::<StringArray>(&batch, column::TRIAL_ID, file)?;
        let array = typed::<UInt8Array>(&batch, column::ARRAY_ID, file)?;
        let time = typed::<TimestampNanosecondArray>(&batch, column::TIME, file)?;
        let phase = typed::<StringArray>(&batch, column::PHASE, file)?;
        let interpolated = typed::<BooleanArray>(&batch, column::INTERPOLATED, file)?;
        let raw = typed::<FixedSizeListArray>(&batch, column::RAW, file)?;
        let gas = typed::<FixedSizeListArray>(&batch, column::GAS, file)?;
        for row in 0..batch.num_rows() {
            out.trial_id.push(
                present(trial, column::TRIAL_ID, row, file)?
                    .value(row)
                    .to_string(),
            );
            out.array_id
                .push(present(array, column::ARRAY_ID, row, file)?.value(row));
            let t = present(time, column::TIME, row, file)?.value(row);
            out.time_ns.push(
                u64::try_from(t).map_err(|_| bad(file, format!("row {row}: `time` is {t} ns")))?,
            );
            out.phase.push(if phase.is_null(row) {
                None
            } else {
                let word = phase.value(row);
                Some(
                    word.parse::<Phase>()
                        .map_err(|e| bad(file, format!("row {row}: `phase`: {e}")))?,
                )
            });
            out.interpolated
                .push(present(interpolated, column::INTERPOLATED, row, file)?.value(row));
            out.raw.push(fixed_row(raw, column::RAW, row, file)?);
            out.gas.push(fixed_row(gas, column::GAS, row, file)?);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::table::{list, write_parquet};
    use arrow::array::ArrayRef;
    use arrow::datatypes::{DataType, Field, Schema};
    use std::sync::Arc;

    /// A file with only `trial_id` and `features` of `values` per row, all 0.5.
    fn bare(dir: &Path, values: usize, rows: usize) -> Result<std::path::PathBuf> {
        with_values(dir, values, vec![0.5f32; values * rows])
    }

    /// A file with only `trial_id` and `features`: `data` cut into rows of `values`.
    fn with_values(dir: &Path, values: usize, data: Vec<f32>) -> Result<std::path::PathBuf> {
        let rows = data.len() / values;
        let file = dir.join("bare.parquet");
        let features = FixedSizeListArray::try_new(
            Arc::new(Field::new("item", DataType::Float32, false)),
            values as i32,
            Arc::new(Float32Array::from(data)),
            None,
        )
        .map_err(|e| bad(&file, e.to_string()))?;
        let schema = Arc::new(Schema::new(vec![
            Field::new(column::TRIAL_ID, DataType::Utf8, false),
            Field::new(column::FEATURES, list(values), false),
        ]));
        let columns: Vec<ArrayRef> = vec![
            Arc::new(StringArray::from(vec!["t"; rows])),
            Arc::new(features),
        ];
        let batch = RecordBatch::try_new(schema, columns).map_err(|e| bad(&file, e.to_string()))?;
        write_parquet(&file, &batch)?;
        Ok(file)
    }

    #[test]
    fn a_value_that_is_not_a_finite_number_is_refused_with_its_row() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|error| DatasetError::Io {
            file: "tempdir".into(),
            error,
        })?;
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut data = vec![0.5f32; 3 * FEATURES];
            // Row 1, value 4.
            data[FEATURES + 4] = bad;
            let file = with_values(dir.path(), FEATURES, data)?;
            let e = read_windows(&file, ReadOptions::default())
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(
                e.contains("bare.parquet") && e.contains("row 1: `features` value 4 is"),
                "{bad}: {e}"
            );
        }
        Ok(())
    }

    #[test]
    fn rows_without_ids_are_numbered_and_shapes_are_checked() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|error| DatasetError::Io {
            file: "tempdir".into(),
            error,
        })?;
        let file = bare(dir.path(), 30 * FEATURES, 2)?;
        let w = read_windows(&file, ReadOptions::default())?;
        assert_eq!(w.window_id, ["row 0", "row 1"]);
        assert_eq!(w.array_id, [None, None]);
        assert_eq!(w.labels, None);
        let want = Shape {
            steps: 30,
            arrays: 1,
            channels: FEATURES,
        };
        assert_eq!((w.shape, w.features.len()), (want, 2 * want.values()));
        // As multi-array rows of 5 steps: 6 arrays.
        let multi = ReadOptions {
            steps: Some(5),
            ..ReadOptions::default()
        };
        assert_eq!(read_windows(&file, multi)?.shape.arrays, 6);
        // Another shape than earlier files', labels that are not there, ragged values.
        let known = ReadOptions {
            known: Shape { steps: 10, ..want },
            ..ReadOptions::default()
        };
        let e = read_windows(&file, known).err().map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("where earlier files have 10 x 1")));
        let labels = ReadOptions {
            labels: true,
            ..ReadOptions::default()
        };
        let e = read_windows(&file, labels).err().map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("no column `species`")));
        let ragged = bare(dir.path(), 40, 1)?;
        let e = read_windows(&ragged, ReadOptions::default())
            .err()
            .map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("not a multiple of 9 channels")));
        Ok(())
    }
}
