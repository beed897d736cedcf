//! The tables of a dataset version (DESIGN section 7) as a contract: their names, their hive
//! partition paths, their column names and Arrow schemas, and the Parquet settings they are
//! written with (zstd, page statistics, dictionaries only where values repeat) so that DuckDB,
//! Polars, pyarrow and Spark read them as they are. The split is a hive partition
//! (`split=<name>/` in the path), not a column, as hive-partitioned readers expect.
//!
//! Not here: how rows are made (the [`crate::pipeline`]) or read for training
//! ([`super::read`]).

use crate::split::Split;
use crate::{DatasetError, Result};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef, TimeUnit};
use arrow::record_batch::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use scensory_labeling::{CHANNELS, GAS_CHANNELS};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Values per array per time step of a window's `features`: the seven preprocessed gas
/// channels, humidity, temperature.
pub const FEATURES: usize = CHANNELS.len();

/// Adds a version's positive `shift` to the gas channels of windows laid out as `features`
/// (`FEATURES` values a step), in the build's arithmetic (the sum in f64, rounded once), so a
/// window cut anywhere else carries the very values the version stores.
pub fn add_shift(features: &mut [f32], shift: &[f64; GAS_CHANNELS]) {
    for (i, v) in features.iter_mut().enumerate() {
        if let Some(s) = shift.get(i % FEATURES) {
            *v = (f64::from(*v) + s) as f32;
        }
    }
}

/// A table of a dataset version. Tables order by name, as the manifest's keys always have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Table {
    /// The aligned 100 ms series, one folder per trial (`trial_id=<id>/part-0.parquet`).
    #[serde(rename = "samples")]
    Samples,
    /// One array's window per row (`steps x 9`), labelled in that array's frame.
    #[serde(rename = "windows_single")]
    WindowsSingle,
    /// Every array's synchronized window per row (`steps x arrays x 9`), labelled in `bed`.
    #[serde(rename = "windows_multi")]
    WindowsMulti,
}

impl Table {
    /// Every table, in manifest order.
    pub const ALL: [Table; 3] = [Table::Samples, Table::WindowsSingle, Table::WindowsMulti];

    /// The two window tables, partitioned by split.
    pub const WINDOWS: [Table; 2] = [Table::WindowsSingle, Table::WindowsMulti];

    /// The table's folder name and manifest key.
    pub fn name(self) -> &'static str {
        match self {
            Table::Samples => "samples",
            Table::WindowsSingle => "windows_single",
            Table::WindowsMulti => "windows_multi",
        }
    }

    /// The table's folder in the version folder `version`.
    pub fn dir(self, version: &Path) -> PathBuf {
        version.join(self.name())
    }

    /// The hive partition of `split` of a window table: `<version>/<table>/split=<split>`.
    pub fn split_dir(self, version: &Path, split: Split) -> PathBuf {
        self.dir(version).join(format!("split={split}"))
    }

    /// The file of trial `trial_id` in `split` of a window table:
    /// `<version>/<table>/split=<split>/part-<trial_id>.parquet`.
    pub fn part_file(self, version: &Path, split: Split, trial_id: &str) -> PathBuf {
        self.split_dir(version, split)
            .join(format!("part-{trial_id}.parquet"))
    }
}

impl Ord for Table {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.name().cmp(other.name())
    }
}

impl PartialOrd for Table {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl std::fmt::Display for Table {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// The `samples` file of trial `trial_id`: `<version>/samples/trial_id=<id>/part-0.parquet`.
pub fn samples_file(version: &Path, trial_id: &str) -> PathBuf {
    Table::Samples
        .dir(version)
        .join(format!("trial_id={trial_id}"))
        .join("part-0.parquet")
}

/// Column names, spelt once.
pub mod column {
    /// `windows_*`: `<trial>/a<array>/<n>` or `<trial>/multi/<n>`.
    pub const WINDOW_ID: &str = "window_id";
    /// Every table.
    pub const TRIAL_ID: &str = "trial_id";
    /// `windows_*`: campaign day.
    pub const DAY: &str = "day";
    /// `windows_single`, `samples`.
    pub const ARRAY_ID: &str = "array_id";
    /// `windows_*`: the species id (the class label).
    pub const SPECIES: &str = "species";
    /// `windows_*`: the sample (plate) id.
    pub const SAMPLE: &str = "sample";
    /// `windows_*`: grid time of the first sample.
    pub const START_TIME: &str = "start_time";
    /// `windows_*`: grid time of the last sample.
    pub const END_TIME: &str = "end_time";
    /// `windows_*`: the window's values, time-major.
    pub const FEATURES: &str = "features";
    /// `windows_*`: direction bin, 0..=3.
    pub const BIN: &str = "bin";
    /// `windows_*`: bearing of the mean source position.
    pub const BEARING_RAD: &str = "bearing_rad";
    /// `windows_*`: distance at the last sample.
    pub const DISTANCE_M: &str = "distance_m";
    /// `windows_single`: mean distance over the window.
    pub const MEAN_DISTANCE_M: &str = "mean_distance_m";
    /// `windows_single`: mean local source position.
    pub const LOCAL_M: [&str; 3] = ["local_x_m", "local_y_m", "local_z_m"];
    /// `windows_multi`: mean source position relative to the testbed centre.
    pub const RELATIVE_M: [&str; 3] = ["relative_x_m", "relative_y_m", "relative_z_m"];
    /// `windows_*`, `samples`: the source in `bed`.
    pub const SOURCE_M: [&str; 3] = ["source_x_m", "source_y_m", "source_z_m"];
    /// `samples`: segment index within the array's trial.
    pub const SEGMENT: &str = "segment";
    /// `samples`: grid time.
    pub const TIME: &str = "time";
    /// `samples`: the phase in force.
    pub const PHASE: &str = "phase";
    /// `samples`: filled by interpolation.
    pub const INTERPOLATED: &str = "interpolated";
    /// `samples`: the nine channels as received.
    pub const RAW: &str = "raw";
    /// `samples`: the seven gas channels, smoothed and baseline-subtracted.
    pub const GAS: &str = "gas";
}

fn time_type() -> DataType {
    DataType::Timestamp(TimeUnit::Nanosecond, Some("UTC".into()))
}

/// The type of a `features`-like column: a fixed-size list of `len` float32.
pub(crate) fn list(len: usize) -> DataType {
    DataType::FixedSizeList(
        Arc::new(Field::new("item", DataType::Float32, false)),
        len as i32,
    )
}

/// `windows_single`: one row per kept single-array window of `length` steps.
pub fn windows_single_schema(length: usize) -> SchemaRef {
    use column as c;
    let f = |n: &str, t: DataType| Field::new(n, t, false);
    Arc::new(Schema::new(vec![
        f(c::WINDOW_ID, DataType::Utf8),
        f(c::TRIAL_ID, DataType::Utf8),
        f(c::DAY, DataType::UInt32),
        f(c::ARRAY_ID, DataType::UInt8),
        f(c::SPECIES, DataType::Utf8),
        f(c::SAMPLE, DataType::Utf8),
        f(c::START_TIME, time_type()),
        f(c::END_TIME, time_type()),
        f(c::FEATURES, list(length * FEATURES)),
        f(c::BIN, DataType::UInt8),
        f(c::BEARING_RAD, DataType::Float64),
        f(c::DISTANCE_M, DataType::Float64),
        f(c::MEAN_DISTANCE_M, DataType::Float64),
        f(c::LOCAL_M[0], DataType::Float64),
        f(c::LOCAL_M[1], DataType::Float64),
        f(c::LOCAL_M[2], DataType::Float64),
        f(c::SOURCE_M[0], DataType::Float64),
        f(c::SOURCE_M[1], DataType::Float64),
        f(c::SOURCE_M[2], DataType::Float64),
    ]))
}

/// `windows_multi`: one row per kept multi-array window of `length` steps over `arrays`.
pub fn windows_multi_schema(length: usize, arrays: usize) -> SchemaRef {
    use column as c;
    let f = |n: &str, t: DataType| Field::new(n, t, false);
    Arc::new(Schema::new(vec![
        f(c::WINDOW_ID, DataType::Utf8),
        f(c::TRIAL_ID, DataType::Utf8),
        f(c::DAY, DataType::UInt32),
        f(c::SPECIES, DataType::Utf8),
        f(c::SAMPLE, DataType::Utf8),
        f(c::START_TIME, time_type()),
        f(c::END_TIME, time_type()),
        f(c::FEATURES, list(length * arrays * FEATURES)),
        f(c::BIN, DataType::UInt8),
        f(c::BEARING_RAD, DataType::Float64),
        f(c::DISTANCE_M, DataType::Float64),
        f(c::RELATIVE_M[0], DataType::Float64),
        f(c::RELATIVE_M[1], DataType::Float64),
        f(c::RELATIVE_M[2], DataType::Float64),
        f(c::SOURCE_M[0], DataType::Float64),
        f(c::SOURCE_M[1], DataType::Float64),
        f(c::SOURCE_M[2], DataType::Float64),
    ]))
}

/// `samples`: the aligned 100 ms series of every usable array of one trial.
pub fn samples_schema() -> SchemaRef {
    use column as c;
    let f = |n: &str, t: DataType, null: bool| Field::new(n, t, null);
    Arc::new(Schema::new(vec![
        f(c::TRIAL_ID, DataType::Utf8, false),
        f(c::ARRAY_ID, DataType::UInt8, false),
        f(c::SEGMENT, DataType::UInt32, false),
        f(c::TIME, time_type(), false),
        f(c::PHASE, DataType::Utf8, true),
        f(c::INTERPOLATED, DataType::Boolean, false),
        f(c::RAW, list(9), false),
        f(c::GAS, list(7), false),
        f(c::SOURCE_M[0], DataType::Float64, true),
        f(c::SOURCE_M[1], DataType::Float64, true),
        f(c::SOURCE_M[2], DataType::Float64, true),
    ]))
}

/// Every table's schema as the manifest records it (column, Arrow type), for windows of
/// `length` steps over `arrays` arrays.
pub fn schemas(length: usize, arrays: usize) -> BTreeMap<Table, Vec<(String, String)>> {
    Table::ALL
        .into_iter()
        .map(|t| {
            let schema = match t {
                Table::Samples => samples_schema(),
                Table::WindowsSingle => windows_single_schema(length),
                Table::WindowsMulti => windows_multi_schema(length, arrays),
            };
            let columns = schema
                .fields()
                .iter()
                .map(|f| (f.name().clone(), f.data_type().to_string()))
                .collect();
            (t, columns)
        })
        .collect()
}

/// Columns whose values repeat within a file.
const DICTIONARY_COLUMNS: [&str; 8] = [
    column::TRIAL_ID,
    column::SPECIES,
    column::SAMPLE,
    column::PHASE,
    column::ARRAY_ID,
    column::DAY,
    column::SEGMENT,
    column::BIN,
];

pub(crate) fn arrow_err(file: &Path) -> impl Fn(arrow::error::ArrowError) -> DatasetError + '_ {
    move |e| DatasetError::Format {
        file: file.to_path_buf(),
        message: format!("arrow: {e}"),
    }
}

pub(crate) fn parquet_err(
    path: &Path,
) -> impl Fn(parquet::errors::ParquetError) -> DatasetError + '_ {
    move |e| DatasetError::Format {
        file: path.to_path_buf(),
        message: format!("parquet: {e}"),
    }
}

/// A Parquet writer for `path` (zstd level 1, page statistics), creating its folder.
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
    // Grid times step by 100 ms: as deltas they take a few bits a row (plain, a quarter of a
    // samples file even after zstd).
    for column in [column::TIME, column::START_TIME, column::END_TIME] {
        props = props.set_column_encoding(ColumnPath::from(column), Encoding::DELTA_BINARY_PACKED);
    }
    let props = props.build();
    ArrowWriter::try_new(file, schema, Some(props)).map_err(parquet_err(path))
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
