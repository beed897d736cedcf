//! The rows of the window tables as the build writes them (and test fixtures may write them,
//! through the same builders): what a trial's rows share ([`TrialKeys`]), the labels of one kept
//! single-array window ([`SingleWindow`]) or multi-array window ([`MultiWindow`]), and the Arrow
//! record batches of [`super::table`]'s schemas made from them and their features. A window's
//! features travel apart from its labels: the build gathers them from its trial's steps only
//! when it writes them (`pipeline::steps`).

use super::table::{FEATURES, arrow_err, column, windows_multi_schema, windows_single_schema};
use crate::Result;
use arrow::array::{
    ArrayRef, FixedSizeListArray, Float32Array, Float64Array, StringArray,
    TimestampNanosecondArray, UInt8Array, UInt32Array,
};
use arrow::datatypes::{DataType, Field, SchemaRef};
use arrow::record_batch::RecordBatch;
use scensory_labeling::{DirectionBin, WindowLabel};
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

/// One kept single-array window.
#[derive(Debug, Clone, PartialEq)]
pub struct SingleWindow {
    /// Array id.
    pub array_id: u8,
    /// Grid time of the first and the last sample (ns).
    pub start_ns: u64,
    /// Grid time of the last sample (ns).
    pub end_ns: u64,
    /// The labels.
    pub label: WindowLabel,
    /// Its bin (the filters guarantee one).
    pub bin: DirectionBin,
    /// Source at the last sample, in `bed` (m).
    pub source_bed_m: [f64; 3],
}

/// One kept multi-array window.
#[derive(Debug, Clone, PartialEq)]
pub struct MultiWindow {
    /// Grid time of the first sample (ns).
    pub start_ns: u64,
    /// Grid time of the last sample (ns).
    pub end_ns: u64,
    /// Bin of the mean source position about the testbed centre.
    pub bin: DirectionBin,
    /// Its bearing (rad).
    pub bearing_rad: f64,
    /// Mean source position relative to the centre (m, `bed` axes).
    pub mean_relative_m: [f64; 3],
    /// Distance from the centre at the last sample (m).
    pub distance_m: f64,
    /// Source at the last sample, in `bed` (m).
    pub source_bed_m: [f64; 3],
}

/// The `window_id` of the `index`-th window a build keeps of trial `trial` (over all its
/// arrays, in the order the build cuts them), from array `array`: `TRIAL/aA/IIIII`.
pub fn single_window_id(trial: &str, array: u8, index: usize) -> String {
    format!("{trial}/a{array}/{index:05}")
}

pub(crate) fn timestamps(ns: impl Iterator<Item = u64>) -> ArrayRef {
    Arc::new(
        TimestampNanosecondArray::from_iter_values(
            ns.map(|t| i64::try_from(t).unwrap_or(i64::MAX)),
        )
        .with_timezone("UTC"),
    )
}

pub(crate) fn features(values: Vec<f32>, len: usize, file: &Path) -> Result<ArrayRef> {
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

/// The rows of `windows` (all from one trial) and their `features` (`length x 9` values a
/// row, time-major, row after row) as a batch of [`windows_single_schema`].
pub fn windows_single_batch(
    keys: &TrialKeys,
    windows: &[SingleWindow],
    features: Vec<f32>,
    length: usize,
    file: &Path,
) -> Result<RecordBatch> {
    let schema = windows_single_schema(length);
    let columns = with_features(
        &schema,
        single_labels(keys, windows),
        self::features(features, length * FEATURES, file)?,
    );
    RecordBatch::try_new(schema, columns).map_err(arrow_err(file))
}

/// `columns` (every column of `schema` but the features, in its order) with `features` put in
/// their place.
pub(crate) fn with_features(
    schema: &SchemaRef,
    mut columns: Vec<ArrayRef>,
    features: ArrayRef,
) -> Vec<ArrayRef> {
    let at = schema
        .index_of(column::FEATURES)
        .map_or(columns.len(), |i| i.min(columns.len()));
    columns.insert(at, features);
    columns
}

/// Every column of [`windows_single_schema`] but the features, for `windows`.
pub(crate) fn single_labels(keys: &TrialKeys, windows: &[SingleWindow]) -> Vec<ArrayRef> {
    let n = windows.len();
    let repeat = |s: &str| Arc::new(StringArray::from(vec![s; n])) as ArrayRef;
    let f64s = |f: &dyn Fn(&SingleWindow) -> f64| {
        Arc::new(Float64Array::from_iter_values(windows.iter().map(f))) as ArrayRef
    };
    vec![
        Arc::new(StringArray::from_iter_values(
            windows
                .iter()
                .enumerate()
                .map(|(i, w)| single_window_id(&keys.trial_id, w.array_id, i)),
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
    ]
}

/// The rows of `windows` (all from one trial) and their `features` (`length x arrays x 9`
/// values a row: time, then array in rig order, then channel; row after row) as a batch of
/// [`windows_multi_schema`].
pub fn windows_multi_batch(
    keys: &TrialKeys,
    windows: &[MultiWindow],
    features: Vec<f32>,
    length: usize,
    arrays: usize,
    file: &Path,
) -> Result<RecordBatch> {
    let schema = windows_multi_schema(length, arrays);
    let columns = with_features(
        &schema,
        multi_labels(keys, windows),
        self::features(features, length * arrays * FEATURES, file)?,
    );
    RecordBatch::try_new(schema, columns).map_err(arrow_err(file))
}

/// Every column of [`windows_multi_schema`] but the features, for `windows`.
pub(crate) fn multi_labels(keys: &TrialKeys, windows: &[MultiWindow]) -> Vec<ArrayRef> {
    let n = windows.len();
    let repeat = |s: &str| Arc::new(StringArray::from(vec![s; n])) as ArrayRef;
    let f64s = |f: &dyn Fn(&MultiWindow) -> f64| {
        Arc::new(Float64Array::from_iter_values(windows.iter().map(f))) as ArrayRef
    };
    vec![
        Arc::new(StringArray::from_iter_values(
            (0..n).map(|i| format!("{}/multi/{i:05}", keys.trial_id)),
        )),
        repeat(&keys.trial_id),
        Arc::new(UInt32Array::from(vec![keys.day; n])),
        repeat(&keys.species),
        repeat(&keys.sample),
        timestamps(windows.iter().map(|w| w.start_ns)),
        timestamps(windows.iter().map(|w| w.end_ns)),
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
    ]
}
