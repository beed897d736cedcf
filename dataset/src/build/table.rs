//! The dataset's Parquet tables (DESIGN section 7): Arrow schemas, record batches from the
//! build's rows, and files written with zstd and page statistics so DuckDB, Polars, pyarrow and
//! Spark read them as they are. The split is a hive partition (`split=<name>/` in the path),
//! not a column, as hive-partitioned readers expect.

use super::trial::{PHASES, TrialSignal};
use super::windows::{FEATURES, SingleWindow};
use crate::{DatasetError, Result};
use arrow::array::{
    ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, StringArray,
    TimestampNanosecondArray, UInt8Array, UInt32Array,
};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef, TimeUnit};
use arrow::record_batch::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use std::path::Path;
use std::sync::Arc;

/// What every row of a trial shares.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialKeys {
    /// Trial id.
    pub trial_id: String,
    /// Campaign day (1-based).
    pub day: u32,
    /// Species id (the class label).
    pub species: String,
    /// Sample (plate) id.
    pub sample: String,
}

fn time_type() -> DataType {
    DataType::Timestamp(TimeUnit::Nanosecond, Some("UTC".into()))
}

fn list(name: &str, len: usize) -> DataType {
    DataType::FixedSizeList(
        Arc::new(Field::new(name, DataType::Float32, false)),
        len as i32,
    )
}

/// `windows_single`: one row per kept single-array window.
pub fn windows_single_schema(length: usize) -> SchemaRef {
    let f = |n: &str, t: DataType| Field::new(n, t, false);
    Arc::new(Schema::new(vec![
        f("window_id", DataType::Utf8),
        f("trial_id", DataType::Utf8),
        f("day", DataType::UInt32),
        f("array_id", DataType::UInt8),
        f("species", DataType::Utf8),
        f("sample", DataType::Utf8),
        f("start_time", time_type()),
        f("end_time", time_type()),
        f("features", list("item", length * FEATURES)),
        f("bin", DataType::UInt8),
        f("bearing_rad", DataType::Float64),
        f("distance_m", DataType::Float64),
        f("mean_distance_m", DataType::Float64),
        f("local_x_m", DataType::Float64),
        f("local_y_m", DataType::Float64),
        f("local_z_m", DataType::Float64),
        f("source_x_m", DataType::Float64),
        f("source_y_m", DataType::Float64),
        f("source_z_m", DataType::Float64),
    ]))
}

fn arrow_err(file: &Path) -> impl Fn(arrow::error::ArrowError) -> DatasetError + '_ {
    move |e| DatasetError::Format {
        file: file.to_path_buf(),
        message: format!("arrow: {e}"),
    }
}

/// The rows of `windows` (all from one trial) as a batch of [`windows_single_schema`].
pub fn windows_single_batch(
    keys: &TrialKeys,
    windows: &[SingleWindow],
    length: usize,
    file: &Path,
) -> Result<RecordBatch> {
    let n = windows.len();
    let repeat = |s: &str| Arc::new(StringArray::from(vec![s; n])) as ArrayRef;
    let f64s = |f: &dyn Fn(&SingleWindow) -> f64| {
        Arc::new(Float64Array::from_iter_values(windows.iter().map(f))) as ArrayRef
    };
    let values: Vec<f32> = windows
        .iter()
        .flat_map(|w| w.features.iter().copied())
        .collect();
    let features = FixedSizeListArray::try_new(
        Arc::new(Field::new("item", DataType::Float32, false)),
        (length * FEATURES) as i32,
        Arc::new(Float32Array::from(values)),
        None,
    )
    .map_err(arrow_err(file))?;
    let times = |f: &dyn Fn(&SingleWindow) -> u64| {
        Arc::new(
            TimestampNanosecondArray::from_iter_values(
                windows
                    .iter()
                    .map(|w| i64::try_from(f(w)).unwrap_or(i64::MAX)),
            )
            .with_timezone("UTC"),
        ) as ArrayRef
    };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(
            windows
                .iter()
                .enumerate()
                .map(|(i, w)| format!("{}/a{}/{i:05}", keys.trial_id, w.array_id)),
        )),
        repeat(&keys.trial_id),
        Arc::new(UInt32Array::from(vec![keys.day; n])),
        Arc::new(UInt8Array::from_iter_values(
            windows.iter().map(|w| w.array_id),
        )),
        repeat(&keys.species),
        repeat(&keys.sample),
        times(&|w| w.start_ns),
        times(&|w| w.end_ns),
        Arc::new(features),
        Arc::new(UInt8Array::from_iter_values(
            windows.iter().map(|w| w.bin.index()),
        )),
        f64s(&|w| w.label.bearing_rad),
        f64s(&|w| w.label.target_distance_m),
        f64s(&|w| w.label.mean_distance_m),
        f64s(&|w| w.label.mean_local.x),
        f64s(&|w| w.label.mean_local.y),
        f64s(&|w| w.label.mean_local.z),
        f64s(&|w| w.source_bed_m[0]),
        f64s(&|w| w.source_bed_m[1]),
        f64s(&|w| w.source_bed_m[2]),
    ];
    RecordBatch::try_new(windows_single_schema(length), columns).map_err(arrow_err(file))
}

/// `samples`: the aligned 100 ms series of every usable array of one trial.
pub fn samples_schema() -> SchemaRef {
    let f = |n: &str, t: DataType, null: bool| Field::new(n, t, null);
    Arc::new(Schema::new(vec![
        f("trial_id", DataType::Utf8, false),
        f("array_id", DataType::UInt8, false),
        f("segment", DataType::UInt32, false),
        f("time", time_type(), false),
        f("phase", DataType::Utf8, true),
        f("interpolated", DataType::Boolean, false),
        f("raw", list("item", 9), false),
        f("gas", list("item", 7), false),
        f("source_x_m", DataType::Float64, true),
        f("source_y_m", DataType::Float64, true),
        f("source_z_m", DataType::Float64, true),
    ]))
}

/// The rows of `signal` as a batch of [`samples_schema`].
pub fn samples_batch(trial_id: &str, signal: &TrialSignal, file: &Path) -> Result<RecordBatch> {
    let (mut array, mut segment, mut time, mut phase, mut interp) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut raw, mut gas, mut xs, mut ys, mut zs) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for a in &signal.arrays {
        for (k, s) in a.segments.iter().enumerate() {
            for i in 0..s.raw.len() {
                array.push(a.array_id);
                segment.push(k as u32);
                time.push(i64::try_from(s.time(i).as_ns()).unwrap_or(i64::MAX));
                phase.push(s.phase[i].and_then(|p| PHASES.get(usize::from(p)).copied()));
                interp.push(s.interpolated[i]);
                raw.extend(s.raw[i].iter().map(|&v| v as f32));
                gas.extend(s.gas[i].iter().map(|&v| v as f32));
                let p = s.source_m[i];
                xs.push(p.map(|p| p[0]));
                ys.push(p.map(|p| p[1]));
                zs.push(p.map(|p| p[2]));
            }
        }
    }
    let n = array.len();
    let fixed = |values: Vec<f32>, len: usize| {
        FixedSizeListArray::try_new(
            Arc::new(Field::new("item", DataType::Float32, false)),
            len as i32,
            Arc::new(Float32Array::from(values)),
            None,
        )
        .map_err(arrow_err(file))
    };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from(vec![trial_id; n])),
        Arc::new(UInt8Array::from(array)),
        Arc::new(UInt32Array::from(segment)),
        Arc::new(TimestampNanosecondArray::from(time).with_timezone("UTC")),
        Arc::new(StringArray::from(phase)),
        Arc::new(BooleanArray::from(interp)),
        Arc::new(fixed(raw, 9)?),
        Arc::new(fixed(gas, 7)?),
        Arc::new(Float64Array::from(xs)),
        Arc::new(Float64Array::from(ys)),
        Arc::new(Float64Array::from(zs)),
    ];
    RecordBatch::try_new(samples_schema(), columns).map_err(arrow_err(file))
}

/// Writes `batch` to `path` as Parquet (zstd level 3, page statistics), creating its folder.
pub fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<()> {
    let io = |error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let file = std::fs::File::create(path).map_err(io)?;
    let parquet_err = |e: parquet::errors::ParquetError| DatasetError::Format {
        file: path.to_path_buf(),
        message: format!("parquet: {e}"),
    };
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).map_err(parquet_err)?,
        ))
        .set_statistics_enabled(EnabledStatistics::Page)
        .build();
    let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(parquet_err)?;
    w.write(batch).map_err(parquet_err)?;
    let file = w.into_inner().map_err(parquet_err)?;
    file.sync_all().map_err(io)?;
    Ok(())
}
