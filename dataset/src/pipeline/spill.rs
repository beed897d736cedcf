//! The build's scratch between its two passes, as Arrow IPC files under the staging folder's
//! `.spill/`: per trial, its steps (`steps`) and each window table's rows without their
//! features, with where each row begins in the steps. Written in the first pass, read back in
//! the second (when the training split's shift is known and the features are gathered and
//! shifted); removed before the version is published.

use crate::store::table::arrow_err;
use crate::{DatasetError, Result};
use arrow::array::{Array, ArrayRef, FixedSizeListArray, Float32Array, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use arrow::record_batch::RecordBatch;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The column of a spilled window table that says where each row begins in the steps.
const FIRST_STEPS: &str = "first_steps";

/// The one column of a spilled steps file.
const STEPS: &str = "steps";

/// The spill folder of a staging folder.
pub(crate) fn dir(staging: &Path) -> PathBuf {
    staging.join(".spill")
}

/// Where input `index`'s `what` (a table name, `steps`, or `samples.parquet`) is spilled.
pub(crate) fn path(staging: &Path, index: usize, what: &str) -> PathBuf {
    dir(staging).join(format!("{index:05}.{what}"))
}

/// Writes `batch` to a spill file.
pub(crate) fn write(path: &Path, batch: &RecordBatch) -> Result<()> {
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
pub(crate) fn read(path: &Path) -> Result<Vec<RecordBatch>> {
    let file = std::fs::File::open(path).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })?;
    let r = arrow::ipc::reader::FileReader::try_new(std::io::BufReader::new(file), None)
        .map_err(arrow_err(path))?;
    r.map(|b| b.map_err(arrow_err(path))).collect()
}

fn malformed(path: &Path, what: &str) -> DatasetError {
    DatasetError::Format {
        file: path.to_path_buf(),
        message: format!("spill file: {what}"),
    }
}

/// Spills a trial's steps (`steps::steps`) to `path`.
pub(crate) fn write_steps(path: &Path, steps: Vec<f32>) -> Result<()> {
    let schema = Arc::new(Schema::new(vec![Field::new(
        STEPS,
        DataType::Float32,
        false,
    )]));
    let batch = RecordBatch::try_new(schema, vec![Arc::new(Float32Array::from(steps))])
        .map_err(arrow_err(path))?;
    write(path, &batch)
}

/// Reads back a trial's steps.
pub(crate) fn read_steps(path: &Path) -> Result<Vec<f32>> {
    let mut out = Vec::new();
    for b in read(path)? {
        let values = b
            .column_by_name(STEPS)
            .and_then(|c| c.as_any().downcast_ref::<Float32Array>())
            .ok_or_else(|| malformed(path, "no float32 `steps` column"))?;
        out.extend_from_slice(values.values());
    }
    Ok(out)
}

/// A window table's rows as they are spilled: `labels`, every column of `schema` (the table's)
/// but the features, in its order, then each row's `first_steps` (`arrays` a row).
pub(crate) fn windows_batch(
    schema: &SchemaRef,
    labels: Vec<ArrayRef>,
    first_steps: Vec<u64>,
    arrays: usize,
    file: &Path,
) -> Result<RecordBatch> {
    let mut fields: Vec<Arc<Field>> = schema
        .fields()
        .iter()
        .filter(|f| f.name() != crate::store::table::column::FEATURES)
        .cloned()
        .collect();
    let item = Arc::new(Field::new("item", DataType::UInt64, false));
    let width = i32::try_from(arrays.max(1)).map_err(|_| malformed(file, "too many arrays"))?;
    fields.push(Arc::new(Field::new(
        FIRST_STEPS,
        DataType::FixedSizeList(item.clone(), width),
        false,
    )));
    let firsts =
        FixedSizeListArray::try_new(item, width, Arc::new(UInt64Array::from(first_steps)), None)
            .map_err(arrow_err(file))?;
    let mut columns = labels;
    columns.push(Arc::new(firsts));
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).map_err(arrow_err(file))
}

/// A spilled window batch taken apart: its label columns and each row's first steps.
pub(crate) fn windows_of(batch: &RecordBatch, path: &Path) -> Result<(Vec<ArrayRef>, Vec<u64>)> {
    let mut labels = batch.columns().to_vec();
    let firsts = labels
        .pop()
        .filter(|_| {
            batch
                .schema()
                .fields()
                .last()
                .is_some_and(|f| f.name() == FIRST_STEPS)
        })
        .ok_or_else(|| malformed(path, "no `first_steps` column"))?;
    let values = firsts
        .as_any()
        .downcast_ref::<FixedSizeListArray>()
        .and_then(|l| l.values().as_any().downcast_ref::<UInt64Array>().cloned())
        .ok_or_else(|| malformed(path, "`first_steps` is not a list of uint64"))?;
    Ok((labels, values.values().to_vec()))
}
