//! The dataset's Parquet tables (DESIGN section 7): Arrow schemas, record batches from the
//! build's rows, and files written with zstd and page statistics so DuckDB, Polars, pyarrow and
//! Spark read them as they are. The split is a hive partition (`split=<name>/` in the path),
//! not a column, as hive-partitioned readers expect.

use super::multi::MultiWindow;
use super::trial::TrialSignal;
use super::windows::{FEATURES, SingleWindow};
use crate::recording::Phase;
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
use parquet::schema::types::ColumnPath;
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

/// `windows_multi`: one row per kept multi-array window.
pub fn windows_multi_schema(length: usize, arrays: usize) -> SchemaRef {
    let f = |n: &str, t: DataType| Field::new(n, t, false);
    Arc::new(Schema::new(vec![
        f("window_id", DataType::Utf8),
        f("trial_id", DataType::Utf8),
        f("day", DataType::UInt32),
        f("species", DataType::Utf8),
        f("sample", DataType::Utf8),
        f("start_time", time_type()),
        f("end_time", time_type()),
        f("features", list("item", length * arrays * FEATURES)),
        f("bin", DataType::UInt8),
        f("bearing_rad", DataType::Float64),
        f("distance_m", DataType::Float64),
        f("relative_x_m", DataType::Float64),
        f("relative_y_m", DataType::Float64),
        f("relative_z_m", DataType::Float64),
        f("source_x_m", DataType::Float64),
        f("source_y_m", DataType::Float64),
        f("source_z_m", DataType::Float64),
    ]))
}

fn timestamps(ns: impl Iterator<Item = u64>) -> ArrayRef {
    Arc::new(
        TimestampNanosecondArray::from_iter_values(
            ns.map(|t| i64::try_from(t).unwrap_or(i64::MAX)),
        )
        .with_timezone("UTC"),
    )
}

fn features(values: Vec<f32>, len: usize, file: &Path) -> Result<ArrayRef> {
    Ok(Arc::new(
        FixedSizeListArray::try_new(
            Arc::new(Field::new("item", DataType::Float32, false)),
            len as i32,
            Arc::new(Float32Array::from(values)),
            None,
        )
        .map_err(arrow_err(file))?,
    ))
}

/// The rows of `windows` (all from one trial) as a batch of [`windows_multi_schema`].
pub fn windows_multi_batch(
    keys: &TrialKeys,
    windows: &[MultiWindow],
    length: usize,
    arrays: usize,
    file: &Path,
) -> Result<RecordBatch> {
    let n = windows.len();
    let repeat = |s: &str| Arc::new(StringArray::from(vec![s; n])) as ArrayRef;
    let f64s = |f: &dyn Fn(&MultiWindow) -> f64| {
        Arc::new(Float64Array::from_iter_values(windows.iter().map(f))) as ArrayRef
    };
    let values = windows
        .iter()
        .flat_map(|w| w.features.iter().copied())
        .collect();
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(
            (0..n).map(|i| format!("{}/multi/{i:05}", keys.trial_id)),
        )),
        repeat(&keys.trial_id),
        Arc::new(UInt32Array::from(vec![keys.day; n])),
        repeat(&keys.species),
        repeat(&keys.sample),
        timestamps(windows.iter().map(|w| w.start_ns)),
        timestamps(windows.iter().map(|w| w.end_ns)),
        features(values, length * arrays * FEATURES, file)?,
        Arc::new(UInt8Array::from_iter_values(
            windows.iter().map(|w| w.bin.index()),
        )),
        f64s(&|w| w.bearing_rad),
        f64s(&|w| w.distance_m),
        f64s(&|w| w.mean_relative_m[0]),
        f64s(&|w| w.mean_relative_m[1]),
        f64s(&|w| w.mean_relative_m[2]),
        f64s(&|w| w.source_bed_m[0]),
        f64s(&|w| w.source_bed_m[1]),
        f64s(&|w| w.source_bed_m[2]),
    ];
    RecordBatch::try_new(windows_multi_schema(length, arrays), columns).map_err(arrow_err(file))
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
    let values = windows
        .iter()
        .flat_map(|w| w.features.iter().copied())
        .collect();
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
        timestamps(windows.iter().map(|w| w.start_ns)),
        timestamps(windows.iter().map(|w| w.end_ns)),
        features(values, length * FEATURES, file)?,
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
                phase.push(s.phase[i].map(Phase::as_str));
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
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from(vec![trial_id; n])),
        Arc::new(UInt8Array::from(array)),
        Arc::new(UInt32Array::from(segment)),
        Arc::new(TimestampNanosecondArray::from(time).with_timezone("UTC")),
        Arc::new(StringArray::from(phase)),
        Arc::new(BooleanArray::from(interp)),
        features(raw, 9, file)?,
        features(gas, 7, file)?,
        Arc::new(Float64Array::from(xs)),
        Arc::new(Float64Array::from(ys)),
        Arc::new(Float64Array::from(zs)),
    ];
    RecordBatch::try_new(samples_schema(), columns).map_err(arrow_err(file))
}

/// Columns whose values repeat within a file.
const DICTIONARY_COLUMNS: [&str; 8] = [
    "trial_id", "species", "sample", "phase", "array_id", "day", "segment", "bin",
];

/// A Parquet writer for `path` (zstd level 3, page statistics), creating its folder.
pub fn parquet_writer(path: &Path, schema: SchemaRef) -> Result<ArrowWriter<std::fs::File>> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|error| DatasetError::Io {
            file: dir.to_path_buf(),
            error,
        })?;
    }
    let file = std::fs::File::create(path).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    // Dictionaries only where values repeat (ids, names, phases, bins): on sensor floats they
    // cost time and buy nothing.
    let mut props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(1).map_err(parquet_err(path))?,
        ))
        .set_statistics_enabled(EnabledStatistics::Page)
        .set_dictionary_enabled(false);
    for column in DICTIONARY_COLUMNS {
        props = props.set_column_dictionary_enabled(ColumnPath::from(column), true);
    }
    let props = props.build();
    ArrowWriter::try_new(file, schema, Some(props)).map_err(parquet_err(path))
}

fn parquet_err(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> DatasetError + '_ {
    move |e| DatasetError::Format {
        file: path.to_path_buf(),
        message: format!("parquet: {e}"),
    }
}

/// Finishes a file begun with [`parquet_writer`] and syncs it to disk.
pub fn close_parquet(path: &Path, w: ArrowWriter<std::fs::File>) -> Result<()> {
    let file = w.into_inner().map_err(parquet_err(path))?;
    file.sync_all().map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })
}

/// Writes `batch` to `path` as one Parquet file.
pub fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<()> {
    let mut w = parquet_writer(path, batch.schema())?;
    w.write(batch).map_err(parquet_err(path))?;
    close_parquet(path, w)
}

/// Writes `batch` to a spill file (Arrow IPC: the build's scratch between its two passes).
pub fn write_spill(path: &Path, batch: &RecordBatch) -> Result<()> {
    let io = |error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w =
        arrow::ipc::writer::FileWriter::try_new(std::io::BufWriter::new(file), &batch.schema())
            .map_err(arrow_err(path))?;
    w.write(batch).map_err(arrow_err(path))?;
    w.finish().map_err(arrow_err(path))
}

/// Reads a spill file back.
pub fn read_spill(path: &Path) -> Result<Vec<RecordBatch>> {
    let file = std::fs::File::open(path).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    let r = arrow::ipc::reader::FileReader::try_new(std::io::BufReader::new(file), None)
        .map_err(arrow_err(path))?;
    r.map(|b| b.map_err(arrow_err(path))).collect()
}
