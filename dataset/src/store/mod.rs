//! The versioned dataset store (DESIGN section 7): `<store>/<name>/vNNNN/`, each version
//! written into a staging folder and published by one atomic rename, so a reader sees a whole
//! version or none, and an interrupted build leaves no partial version. A lock file keeps two
//! builders of one dataset apart; nothing rewrites a published version.
//!
//! This module is the store's contract with everyone who reads or writes a version: the tables,
//! their partitions, columns and schemas ([`table`]), the rows the window tables hold
//! ([`rows`]), the manifest ([`manifest`]) and its scalers ([`scaler`]), the typed reader of a
//! window table ([`read`]), and the staging and publishing of a version ([`StagedVersion`]).
//! How a version's rows are made from recordings is the [`crate::pipeline`]'s business.

pub mod manifest;
pub mod read;
pub mod rows;
pub mod scaler;
pub mod table;

pub use manifest::{ArrayWindows, Diff, Manifest, Source, SpeciesCells};
pub use read::{
    ReadOptions, Shape, StoredLabels, StoredSamples, StoredWindows, read_samples, read_windows,
};
pub use rows::{MultiWindow, SingleWindow, TrialKeys};
pub use scaler::{Scaler, Stats};
pub use table::{FEATURES, Table, add_shift, column};

use crate::lock::FolderLock;
use crate::{DatasetError, Result};
use manifest::FileEntry;
use std::path::{Path, PathBuf};

/// A store root.
#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
}

/// Held while a dataset is being built (one builder per name); see [`crate::lock`].
pub type Lock = FolderLock;

fn io(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    }
}

/// A dataset version as users name it: `NAME@vN`, `NAME@latest` or `NAME` (the latest).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetRef {
    /// Dataset name.
    pub name: String,
    /// Version; `None` for the latest.
    pub version: Option<u32>,
}

impl DatasetRef {
    /// `name` at `version` (`None`: the latest).
    pub fn new(name: &str, version: Option<u32>) -> Self {
        Self {
            name: name.to_string(),
            version,
        }
    }
}

impl std::str::FromStr for DatasetRef {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (name, version) = s.split_once('@').unwrap_or((s, "latest"));
        if let Err(e) = scensory_labeling::check_id(name) {
            return Err(format!("`{s}`: a dataset name is a folder name: {e}"));
        }
        let version = match version {
            "latest" => None,
            v => Some(
                v.strip_prefix('v')
                    .and_then(|n| n.parse::<u32>().ok())
                    .filter(|&n| n > 0)
                    .ok_or_else(|| {
                        format!("`{s}`: expected NAME@vN (N >= 1), NAME@latest or NAME")
                    })?,
            ),
        };
        Ok(Self::new(name, version))
    }
}

impl std::fmt::Display for DatasetRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.version {
            Some(v) => write!(f, "{}@v{v}", self.name),
            None => write!(f, "{}@latest", self.name),
        }
    }
}

/// What `verify` found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Verified {
    /// `NAME@vN`.
    pub version: String,
    /// Files checked against the manifest.
    pub checked: usize,
    /// Each file that is missing, altered or unlisted, with what is wrong.
    pub problems: Vec<String>,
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

    /// The datasets in the store (folders with at least one version), by name.
    pub fn datasets(&self) -> Result<Vec<String>> {
        let Ok(entries) = std::fs::read_dir(&self.root) else {
            return Ok(Vec::new());
        };
        let mut out = Vec::new();
        for e in entries {
            let e = e.map_err(io(&self.root))?;
            if let Some(name) = e.file_name().to_str()
                && !name.starts_with('.')
                && !self.versions(name)?.is_empty()
            {
                out.push(name.to_string());
            }
        }
        out.sort();
        Ok(out)
    }

    /// The version `r` names and its folder; an error says which versions exist.
    pub fn resolve(&self, r: &DatasetRef) -> Result<(u32, PathBuf)> {
        let versions = self.versions(&r.name)?;
        let found = match r.version {
            None => versions.last().copied(),
            Some(v) => versions.contains(&v).then_some(v),
        };
        let Some(v) = found else {
            let have = if versions.is_empty() {
                format!("there is no dataset `{}` here", r.name)
            } else {
                let list: Vec<String> = versions.iter().map(|v| format!("v{v}")).collect();
                format!("`{}` has {}", r.name, list.join(", "))
            };
            return Err(DatasetError::Format {
                file: self.root.clone(),
                message: format!("no version {r}: {have}"),
            });
        };
        Ok((v, self.dataset(&r.name).join(version_dir(v))))
    }

    /// The manifest of the version `r` names.
    pub fn manifest(&self, r: &DatasetRef) -> Result<Manifest> {
        let (_, dir) = self.resolve(r)?;
        Manifest::load(&dir.join(MANIFEST_FILE))
    }

    /// The latest version of `name`, with its manifest, when it was built from exactly the
    /// recordings `files` (by content, none skipped) with `config`: what a build of the same
    /// inputs would publish again. `None` when there is no version, its manifest does not
    /// read, or anything differs; an input that cannot be read is an error naming it.
    pub fn built_from(
        &self,
        name: &str,
        files: &[PathBuf],
        config: &crate::BuildConfig,
    ) -> Result<Option<(PathBuf, Manifest)>> {
        if self.versions(name)?.is_empty() {
            return Ok(None);
        }
        let (_, dir) = self.resolve(&DatasetRef::new(name, None))?;
        let Ok(manifest) = Manifest::load(&dir.join(MANIFEST_FILE)) else {
            return Ok(None);
        };
        if manifest.config != *config || !manifest.skipped.is_empty() {
            return Ok(None);
        }
        let mut have: Vec<&str> = manifest.sources.iter().map(|s| s.blake3.as_str()).collect();
        let mut want = files
            .iter()
            .map(|f| hash_file(f).map(|(h, _)| h))
            .collect::<Result<Vec<_>>>()?;
        have.sort_unstable();
        want.sort_unstable();
        want.dedup();
        Ok((have == want).then_some((dir, manifest)))
    }

    /// Re-hashes every file of the version against its manifest.
    pub fn verify(&self, r: &DatasetRef) -> Result<Verified> {
        let (_, dir) = self.resolve(r)?;
        let m = Manifest::load(&dir.join(MANIFEST_FILE))?;
        let mut problems = Vec::new();
        for f in &m.files {
            let path = dir.join(&f.path);
            match std::fs::read(&path) {
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    problems.push(format!("{}: missing", f.path));
                }
                Err(e) => problems.push(format!("{}: {e}", f.path)),
                Ok(bytes) => {
                    let hash = blake3::hash(&bytes).to_hex().to_string();
                    if hash != f.blake3 || bytes.len() as u64 != f.bytes {
                        problems.push(format!(
                            "{}: altered ({} bytes, blake3 {}; the manifest says {} bytes, {})",
                            f.path,
                            bytes.len(),
                            &hash[..16],
                            f.bytes,
                            &f.blake3[..f.blake3.len().min(16)]
                        ));
                    }
                }
            }
        }
        let mut present = Vec::new();
        list_files(&dir, &dir, &mut present)?;
        for p in present {
            if p != MANIFEST_FILE && !m.files.iter().any(|f| f.path == p) {
                problems.push(format!("{p}: not in the manifest"));
            }
        }
        Ok(Verified {
            version: m.id(),
            checked: m.files.len(),
            problems,
        })
    }

    /// Takes the build lock of `name`: refused while another build of it runs; a lock left by
    /// a build that died is taken over ([`FolderLock::took_over`]).
    pub fn lock(&self, name: &str) -> Result<Lock> {
        FolderLock::acquire(&self.dataset(name), &format!("build of `{name}`"))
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

/// A version being written: its build lock, its staging folder and its number. Dropped
/// unpublished (an error on the way), the staging folder is removed and nothing is published.
#[derive(Debug)]
pub struct StagedVersion<'s> {
    store: &'s Store,
    name: String,
    lock: Lock,
    dir: PathBuf,
    version: u32,
    published: bool,
}

impl Store {
    /// Takes the build lock of `name` (a valid id, [`scensory_labeling::check_id`]) and stages
    /// its next version.
    pub fn begin(&self, name: &str) -> Result<StagedVersion<'_>> {
        scensory_labeling::check_id(name).map_err(|error| DatasetError::InvalidId {
            what: "dataset name".into(),
            error,
        })?;
        let lock = self.lock(name)?;
        let (dir, version) = self.stage(name, &lock)?;
        Ok(StagedVersion {
            store: self,
            name: name.to_string(),
            lock,
            dir,
            version,
            published: false,
        })
    }
}

impl StagedVersion<'_> {
    /// The staging folder, where the version's files are written.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The version number it will be published as.
    pub fn version(&self) -> u32 {
        self.version
    }

    /// The dataset's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The build lock (to say whose lock it took over, if any).
    pub fn lock(&self) -> &Lock {
        &self.lock
    }

    /// Hashes every file written into `manifest.files` (in path order), writes
    /// `manifest.json` and publishes the version by renaming it into place.
    pub fn publish(mut self, manifest: &mut Manifest) -> Result<PathBuf> {
        let mut files = Vec::new();
        list_files(&self.dir, &self.dir, &mut files)?;
        files.sort();
        manifest.files.clear();
        for rel in files {
            let (blake3, bytes) = hash_file(&self.dir.join(&rel))?;
            manifest.files.push(FileEntry {
                path: rel,
                blake3,
                bytes,
            });
        }
        write_json(&self.dir.join(MANIFEST_FILE), manifest)?;
        let published = self
            .store
            .publish(&self.name, &self.dir, self.version, &self.lock)?;
        self.published = true;
        Ok(published)
    }
}

impl Drop for StagedVersion<'_> {
    fn drop(&mut self) {
        if !self.published {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// The manifest's file name in a version folder.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The splits file's name in a version folder.
pub const SPLITS_FILE: &str = "splits.json";

/// The first 12 hex digits of a blake3, as messages show it.
pub fn short_blake3(blake3: &str) -> &str {
    blake3.get(..12).unwrap_or(blake3)
}

/// blake3 (hex) and size of a file.
pub(crate) fn hash_file(path: &Path) -> Result<(String, u64)> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    Ok((
        blake3::hash(&bytes).to_hex().to_string(),
        bytes.len() as u64,
    ))
}

/// Writes `value` as pretty JSON with a final newline.
pub(crate) fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut json = serde_json::to_vec_pretty(value).map_err(|e| DatasetError::Format {
        file: path.to_path_buf(),
        message: e.to_string(),
    })?;
    json.push(b'\n');
    std::fs::write(path, json).map_err(io(path))
}

/// Every file under `dir`, relative to `root`, `/`-separated.
pub(crate) fn list_files(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<()> {
    for e in std::fs::read_dir(dir).map_err(io(dir))? {
        let p = e.map_err(io(dir))?.path();
        if p.is_dir() {
            list_files(root, &p, out)?;
        } else if let Ok(rel) = p.strip_prefix(root) {
            let parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            out.push(parts.join("/"));
        }
    }
    Ok(())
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
        assert_eq!(store.datasets()?, ["demo"]);
        let latest: DatasetRef = "demo".parse().map_err(|m| DatasetError::Format {
            file: "ref".into(),
            message: m,
        })?;
        assert_eq!(store.resolve(&latest)?.0, 1);
        let missing = store.resolve(&DatasetRef::new("demo", Some(4))).err();
        let missing = missing.map(|e| e.to_string()).unwrap_or_default();
        assert!(
            missing.contains("no version demo@v4: `demo` has v1"),
            "{missing}"
        );
        Ok(())
    }

    #[test]
    fn refs_parse_as_users_write_them() {
        let p = |s: &str| s.parse::<DatasetRef>();
        assert_eq!(p("fungi@v3"), Ok(DatasetRef::new("fungi", Some(3))));
        assert_eq!(p("fungi@latest"), Ok(DatasetRef::new("fungi", None)));
        assert_eq!(p("fungi"), Ok(DatasetRef::new("fungi", None)));
        for bad in ["fungi@3", "fungi@v0", "a/b@v1", "@v1", "fungi@vx"] {
            assert!(p(bad).is_err(), "{bad}");
        }
    }
}
