//! The versioned dataset store (DESIGN section 7): `<store>/<name>/vNNNN/`, each version
//! written into a staging folder and published by one atomic rename, so a reader sees a whole
//! version or none, and an interrupted build leaves no partial version. A lock file keeps two
//! builders of one dataset apart; nothing rewrites a published version.

use crate::{DatasetError, Result};
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A store root.
#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
}

/// Held while a dataset is being built; released (the file removed) on drop.
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    }
}

/// `v0003` for 3.
pub fn version_dir(version: u32) -> String {
    format!("v{version:04}")
}

impl Store {
    /// The store at `root` (created when a version is first published).
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_path_buf(),
        }
    }

    /// The folder of dataset `name`.
    pub fn dataset(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// Published versions of `name`, ascending.
    pub fn versions(&self, name: &str) -> Result<Vec<u32>> {
        let dir = self.dataset(name);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return Ok(Vec::new());
        };
        let mut out = Vec::new();
        for e in entries {
            let e = e.map_err(io(&dir))?;
            let name = e.file_name();
            if let Some(n) = name
                .to_str()
                .and_then(|s| s.strip_prefix('v'))
                .filter(|s| s.len() == 4)
                .and_then(|s| s.parse().ok())
            {
                out.push(n);
            }
        }
        out.sort_unstable();
        Ok(out)
    }

    /// Takes the build lock of `name`.
    pub fn lock(&self, name: &str) -> Result<Lock> {
        let dir = self.dataset(name);
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let path = dir.join(".lock");
        match OpenOptions::new().write(true).create_new(true).open(&path) {
            Ok(mut f) => {
                let _ = writeln!(f, "{}", std::process::id());
                Ok(Lock { path })
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let holder = std::fs::read_to_string(&path).unwrap_or_default();
                Err(DatasetError::Format {
                    file: path.clone(),
                    message: format!(
                        "another build of `{name}` holds the lock (process {}); if none is running, remove this file",
                        holder.trim()
                    ),
                })
            }
            Err(e) => Err(io(&path)(e)),
        }
    }

    /// A fresh staging folder for the next version of `name` (under the lock), and its number.
    pub fn stage(&self, name: &str, _lock: &Lock) -> Result<(PathBuf, u32)> {
        let next = self.versions(name)?.last().map_or(1, |v| v + 1);
        let staging = self
            .dataset(name)
            .join(format!(".staging-{}", version_dir(next)));
        if staging.exists() {
            // Left by a build that died: never published, so nothing refers to it.
            std::fs::remove_dir_all(&staging).map_err(io(&staging))?;
        }
        std::fs::create_dir_all(&staging).map_err(io(&staging))?;
        Ok((staging, next))
    }

    /// Publishes a staged version by renaming it into place.
    pub fn publish(
        &self,
        name: &str,
        staging: &Path,
        version: u32,
        _lock: &Lock,
    ) -> Result<PathBuf> {
        let to = self.dataset(name).join(version_dir(version));
        std::fs::rename(staging, &to).map_err(io(staging))?;
        if let Ok(d) = std::fs::File::open(self.dataset(name)) {
            let _ = d.sync_all();
        }
        Ok(to)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_count_up_and_the_lock_keeps_builders_apart() -> Result<()> {
        let dir = tempfile::tempdir().map_err(io(Path::new("tempdir")))?;
        let store = Store::new(dir.path());
        assert!(store.versions("demo")?.is_empty());
        let lock = store.lock("demo")?;
        let second = store
            .lock("demo")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(second.contains("holds the lock"), "{second}");
        let (staging, v) = store.stage("demo", &lock)?;
        assert_eq!(v, 1);
        std::fs::write(staging.join("manifest.json"), "{}").map_err(io(&staging))?;
        let published = store.publish("demo", &staging, v, &lock)?;
        assert!(published.ends_with("demo/v0001") && published.join("manifest.json").exists());
        let (_, v) = store.stage("demo", &lock)?;
        assert_eq!(v, 2);
        drop(lock);
        assert!(store.lock("demo").is_ok(), "released on drop");
        assert_eq!(store.versions("demo")?, [1]);
        Ok(())
    }
}
