//! One writer per folder: an OS file lock on `<folder>/.lock`, held for as long as the writer
//! lives, with the holder's process id written in the file. The dataset store takes one per
//! dataset name (a build), the collector one per campaign folder (a collect session).
//!
//! The lock is the operating system's (`flock` through [`std::fs::File::try_lock`]), so it
//! goes with its holder: a process that is killed holds nothing, and leaves its file behind. A
//! holder that lets go removes the file, so a lock file found unlocked was left by a holder
//! that died: the next writer takes it over and says whose it was. A writer that locked a file
//! just as its holder removed it finds the path no longer names the file it locked, and tries
//! again, so two writers never hold the lock at once.

use crate::{DatasetError, Result};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The lock file's name in its folder.
pub const LOCK_FILE: &str = ".lock";

/// A held folder lock; let go (and emptied) on drop.
#[derive(Debug)]
pub struct FolderLock {
    file: File,
    path: PathBuf,
    /// The process id a dead holder left in the file, if the lock was taken over.
    took_over: Option<String>,
}

impl FolderLock {
    /// Takes the lock of `folder` (created if missing) for `what` (e.g. `a build of
    /// `fungi``, named in the refusal). Refused, naming the holder's process, while another
    /// writer holds it.
    pub fn acquire(folder: &Path, what: &str) -> Result<FolderLock> {
        std::fs::create_dir_all(folder).map_err(io(folder))?;
        let path = folder.join(LOCK_FILE);
        // A retry only follows a holder that let go in the middle of this call.
        for _ in 0..8 {
            if let Some(lock) = Self::try_acquire(&path, what)? {
                return Ok(lock);
            }
        }
        Err(DatasetError::Locked {
            file: path,
            what: what.to_string(),
            holder: "unknown: the lock changed hands eight times while this one waited".into(),
        })
    }

    /// One attempt: the lock, or `None` when the file was removed under it.
    fn try_acquire(path: &Path, what: &str) -> Result<Option<FolderLock>> {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(io(path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                return Err(DatasetError::Locked {
                    file: path.to_path_buf(),
                    what: what.to_string(),
                    holder: holder(&mut file),
                });
            }
            Err(TryLockError::Error(error)) => return Err(io(path)(error)),
        }
        if !same_file(&file, path) {
            return Ok(None);
        }
        let left = holder(&mut file);
        file.set_len(0).map_err(io(path))?;
        file.seek(SeekFrom::Start(0)).map_err(io(path))?;
        writeln!(file, "{}", std::process::id()).map_err(io(path))?;
        file.sync_data().map_err(io(path))?;
        Ok(Some(FolderLock {
            file,
            path: path.to_path_buf(),
            took_over: (!left.is_empty()).then_some(left),
        }))
    }

    /// The process id a holder that died left behind, when this lock was taken over from it.
    pub fn took_over(&self) -> Option<&str> {
        self.took_over.as_deref()
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Removed while still held, so a waiting writer that opened it sees it gone (see the
        // module docs); the OS lock goes with the descriptor.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

fn io(file: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |error| DatasetError::Io {
        file: file.to_path_buf(),
        error,
    }
}

/// Whether `path` still names the open `file` (the same inode on the same device).
#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Elsewhere a removed file cannot stay open, so the path names what was locked if it exists.
#[cfg(not(unix))]
fn same_file(_file: &File, path: &Path) -> bool {
    path.exists()
}

/// The process id written in a lock file (empty if none).
fn holder(file: &mut File) -> String {
    let mut text = String::new();
    let _ = file.seek(SeekFrom::Start(0));
    let _ = file.read_to_string(&mut text);
    text.trim().chars().take(32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_holder_at_a_time_and_a_dead_holders_lock_is_taken_over() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|error| DatasetError::Io {
            file: "tempdir".into(),
            error,
        })?;
        let first = FolderLock::acquire(dir.path(), "a build of `x`")?;
        assert_eq!(first.took_over(), None);
        // A second descriptor is refused while the first holds it (flock is per open file).
        let e = FolderLock::acquire(dir.path(), "a build of `x`").err();
        let e = e.map(|e| e.to_string()).unwrap_or_default();
        let me = std::process::id().to_string();
        assert!(e.contains("a build of `x`") && e.contains(&me), "{e}");
        drop(first);
        assert!(
            !dir.path().join(LOCK_FILE).exists(),
            "let go: the file is removed"
        );
        let second = FolderLock::acquire(dir.path(), "a build of `x`")?;
        assert_eq!(second.took_over(), None, "let go cleanly");
        // A holder that was killed leaves its pid and no OS lock.
        drop(second);
        std::fs::write(dir.path().join(LOCK_FILE), "4242\n").map_err(|error| DatasetError::Io {
            file: "lock".into(),
            error,
        })?;
        let third = FolderLock::acquire(dir.path(), "a build of `x`")?;
        assert_eq!(third.took_over(), Some("4242"));
        Ok(())
    }
}
