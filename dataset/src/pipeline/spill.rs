//! The build's scratch between its two passes: one trial's window tables as Arrow IPC files
//! under the staging folder's `.spill/`, written unshifted in the first pass and read back in
//! the second (when the training split's shift is known). Removed before the version is
//! published.

use crate::store::table::arrow_err;
use crate::{DatasetError, Result};
use arrow::record_batch::RecordBatch;
use std::path::{Path, PathBuf};

/// The spill folder of a staging folder.
pub(crate) fn dir(staging: &Path) -> PathBuf {
    staging.join(".spill")
}

/// Where input `index`'s `what` (a table name, or `samples.parquet`) is spilled.
pub(crate) fn path(staging: &Path, index: usize, what: &str) -> PathBuf {
    dir(staging).join(format!("{index:05}.{what}"))
}

/// Writes `batch` to a spill file (Arrow IPC: the build's scratch between its two passes).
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
