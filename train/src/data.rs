//! Reading a dataset version for training: the rows of one window table (`windows_single`, or
//! `windows_multi` for the multi-array tasks) for each split, from the version's hive-partitioned
//! Parquet (`<table>/split=<s>/*.parquet`), scaled with the scaler its manifest fitted on that
//! table's training rows.
//!
//! The training and validation splits are read by [`Dataset::open`]; the test split only by an
//! explicit [`Dataset::test`], which the training loop calls once, after model selection, for
//! the final evaluation. Labels: species as an index into [`Dataset::classes`] (the species
//! names of the manifest, sorted), the direction bin (0..=3) and the distance (m). Not here:
//! any fitting of scalers (the build does that).

use crate::{Result, TrainError};
use scensory_dataset::store::{
    DatasetRef, Manifest, ReadOptions, Scaler, Store, StoredWindows, read_windows,
};
pub use scensory_dataset::store::{Shape, Table};
use scensory_dataset::{Split, store};
use std::path::{Path, PathBuf};

/// How the features are scaled, with the manifest's per-channel scaler.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scaling {
    /// `(x - mean) / std` (a channel with std 0 is only centred, as sklearn does).
    Standard,
    /// `(x - min) / (max - min)` (a constant channel is only shifted).
    MinMax,
    /// As stored.
    None,
}

/// Windows of one split, row by row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Windows {
    /// `len() * shape.values()` scaled values, window after window.
    pub features: Vec<f32>,
    /// The shape of every window.
    pub shape: Shape,
    /// Species label: an index into [`Dataset::classes`].
    pub species: Vec<u8>,
    /// Direction bin, 0..=3.
    pub bin: Vec<u8>,
    /// Source distance at the window's end (m).
    pub distance_m: Vec<f32>,
    /// The trial each window came from.
    pub trial_id: Vec<String>,
}

impl Windows {
    /// Number of windows.
    pub fn len(&self) -> usize {
        self.species.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.species.is_empty()
    }

    /// Values per window.
    pub fn window_len(&self) -> usize {
        self.shape.values()
    }

    /// The features of window `i`.
    pub fn window(&self, i: usize) -> &[f32] {
        let n = self.window_len();
        self.features.get(i * n..(i + 1) * n).unwrap_or(&[])
    }
}

/// A dataset version opened for training.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The version's manifest.
    pub manifest: Manifest,
    /// The version's folder.
    pub dir: PathBuf,
    /// Species names in label order (sorted).
    pub classes: Vec<String>,
    /// The scaling applied.
    pub scaling: Scaling,
    /// The table read.
    pub table: Table,
    /// The channel left out of every window (the ablation), if any.
    pub dropped: Option<usize>,
    train: Windows,
    validation: Windows,
}

impl Dataset {
    /// Opens `r` in the store at `root` and reads the training and validation windows of
    /// `table`. A version with no rows of that table in a split (a campaign whose arrays were
    /// never all usable at once has no multi-array windows) is an error naming table and split.
    pub fn open(root: &Path, r: &DatasetRef, table: Table, scaling: Scaling) -> Result<Self> {
        let store = Store::new(root);
        let (_, dir) = store.resolve(r)?;
        let manifest = store.manifest(r)?;
        let classes: Vec<String> = manifest
            .classes
            .get(&table)
            .into_iter()
            .flat_map(|by_split| by_split.values())
            .flat_map(|by_species| by_species.keys().cloned())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let mut d = Self {
            manifest,
            dir,
            classes,
            scaling,
            table,
            dropped: None,
            train: Windows::default(),
            validation: Windows::default(),
        };
        d.train = d.read(Split::Train)?;
        d.validation = d.read(Split::Validation)?;
        Ok(d)
    }

    /// Leaves channel `c` out of every window, of the test split too (after scaling: the
    /// other channels keep their scaler); an error if the windows have no channel `c`.
    pub fn without_channel(mut self, c: usize) -> Result<Self> {
        let channels = self.train.shape.channels;
        if c >= channels {
            return Err(TrainError::Config {
                field: "channel".into(),
                message: format!("channel {c} is not one of the windows' {channels}"),
            });
        }
        self.dropped = Some(c);
        drop_channel(&mut self.train, c);
        drop_channel(&mut self.validation, c);
        Ok(self)
    }

    /// [`Self::without_channel`] when `c` is given.
    pub fn without(self, c: Option<usize>) -> Result<Self> {
        match c {
            Some(c) => self.without_channel(c),
            None => Ok(self),
        }
    }

    /// The training windows.
    pub fn train(&self) -> &Windows {
        &self.train
    }

    /// The validation windows.
    pub fn validation(&self) -> &Windows {
        &self.validation
    }

    /// Reads the held-out test windows: call once, for the final evaluation.
    pub fn test(&self) -> Result<Windows> {
        self.read(Split::Test)
    }

    fn missing(&self, split: Split) -> TrainError {
        TrainError::Missing {
            dataset: self.manifest.id(),
            table: self.table.name().into(),
            split: split.to_string(),
        }
    }

    /// The manifest's scaler of the table read (fitted on its training rows).
    pub fn scaler(&self) -> Result<&Scaler> {
        let table = self.table;
        self.manifest
            .scalers
            .get(&table)
            .ok_or_else(|| TrainError::Format {
                file: self.dir.join(store::MANIFEST_FILE),
                message: format!("no scaler for {table}"),
            })
    }

    /// The time steps of a window as the manifest's build configured them: the multi-array
    /// table's features hold `steps x arrays x 9` values, so the split needs it; the
    /// single-array table's steps follow from its `9`-channel rows.
    fn steps(&self) -> Option<usize> {
        (self.table == Table::WindowsMulti).then_some(self.manifest.config.windows.length)
    }

    /// Reads and scales every row of `split`.
    fn read(&self, split: Split) -> Result<Windows> {
        let part = self.table.split_dir(&self.dir, split);
        let Ok(entries) = std::fs::read_dir(&part) else {
            return Err(self.missing(split));
        };
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "parquet"))
            .collect();
        files.sort();
        let mut out = Windows::default();
        for file in &files {
            read_file(file, &self.classes, self.steps(), &mut out)?;
        }
        if out.is_empty() {
            return Err(self.missing(split));
        }
        self.scale(&mut out)?;
        if let Some(c) = self.dropped {
            drop_channel(&mut out, c);
        }
        Ok(out)
    }

    fn scale(&self, w: &mut Windows) -> Result<()> {
        if self.scaling == Scaling::None {
            return Ok(());
        }
        let manifest = self.dir.join(store::MANIFEST_FILE);
        scale(
            &mut w.features,
            w.shape.channels,
            self.scaler()?,
            self.scaling,
            &manifest,
        )
    }
}

/// Removes channel `c` from every step (and array) of `w`.
fn drop_channel(w: &mut Windows, c: usize) {
    let (features, shape) = without_channel(&w.features, w.shape, c);
    w.features = features;
    w.shape = shape;
}

/// `features` of windows of `shape` without channel `c` (of every array at every step), and
/// the shape that leaves; `c` past the last channel leaves them as they are.
pub fn without_channel(features: &[f32], shape: Shape, c: usize) -> (Vec<f32>, Shape) {
    if c >= shape.channels {
        return (features.to_vec(), shape);
    }
    let kept = features
        .iter()
        .enumerate()
        .filter(|(i, _)| i % shape.channels != c)
        .map(|(_, &v)| v)
        .collect();
    let shape = Shape {
        channels: shape.channels - 1,
        ..shape
    };
    (kept, shape)
}

/// Scales `features` (channel-minor: value `i` is channel `i % channels`, in both tables) in
/// place with `scaler`, as training does; `source` names where the scaler came from, for errors.
pub fn scale(
    features: &mut [f32],
    channels: usize,
    s: &Scaler,
    scaling: Scaling,
    source: &Path,
) -> Result<()> {
    if scaling == Scaling::None || channels == 0 {
        return Ok(());
    }
    let pick = |v: &[f64], c: usize| v.get(c).copied();
    let mut coef = Vec::with_capacity(channels);
    for c in 0..channels {
        let (offset, span) = match scaling {
            Scaling::Standard => (pick(&s.mean, c), pick(&s.std, c)),
            Scaling::MinMax => (
                pick(&s.min, c),
                pick(&s.max, c).zip(pick(&s.min, c)).map(|(hi, lo)| hi - lo),
            ),
            Scaling::None => (Some(0.0), Some(1.0)),
        };
        let (Some(offset), Some(span)) = (offset, span) else {
            return Err(TrainError::Format {
                file: source.to_path_buf(),
                message: format!(
                    "the scaler has fewer than the {channels} channels of the features"
                ),
            });
        };
        if !offset.is_finite() {
            return Err(TrainError::Format {
                file: source.to_path_buf(),
                message: format!("the scaler's offset of channel {c} is {offset}"),
            });
        }
        let span = if span > 0.0 && span.is_finite() {
            span
        } else {
            1.0
        };
        coef.push((offset as f32, (1.0 / span) as f32));
    }
    for (i, x) in features.iter_mut().enumerate() {
        if let Some(&(offset, inv)) = coef.get(i % channels) {
            *x = (*x - offset) * inv;
        }
    }
    Ok(())
}

fn bad(file: &Path, message: impl Into<String>) -> TrainError {
    TrainError::Format {
        file: file.to_path_buf(),
        message: message.into(),
    }
}

/// Appends the rows of one Parquet file of a window table to `out`, their species as indices
/// into `classes` (`steps`: the multi-array table's, see [`ReadOptions::steps`]).
fn read_file(
    file: &Path,
    classes: &[String],
    steps: Option<usize>,
    out: &mut Windows,
) -> Result<()> {
    let stored = read_windows(
        file,
        ReadOptions {
            steps,
            known: out.shape,
            labels: true,
        },
    )?;
    let labels = stored.labels.unwrap_or_default();
    for (row, ((name, &b), &distance)) in labels
        .species
        .iter()
        .zip(&labels.bin)
        .zip(&labels.distance_m)
        .enumerate()
    {
        let label = classes
            .iter()
            .position(|c| c == name)
            .and_then(|p| u8::try_from(p).ok())
            .ok_or_else(|| {
                bad(
                    file,
                    format!("row {row}: species `{name}` is not in the manifest's classes"),
                )
            })?;
        if b > 3 {
            return Err(bad(file, format!("row {row}: bin {b} is not 0..=3")));
        }
        out.species.push(label);
        out.bin.push(b);
        out.distance_m.push(distance as f32);
    }
    out.shape = stored.shape;
    out.features.extend(stored.features);
    out.trial_id.extend(stored.trial_id);
    Ok(())
}

/// Windows read for prediction: the features as stored (not scaled) and what identifies each
/// window; no labels are needed.
pub type Unlabelled = StoredWindows;

/// Reads every row of one Parquet file in a window table's layout (columns `trial_id`,
/// `features`, and `window_id` and `array_id` where present), unscaled; `steps` as for
/// [`ReadOptions::steps`] (given for the multi-array table).
pub fn read_unlabelled(file: &Path, steps: Option<usize>) -> Result<Unlabelled> {
    Ok(read_windows(
        file,
        ReadOptions {
            steps,
            ..ReadOptions::default()
        },
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leaving_a_channel_out_removes_it_from_every_step_and_array() {
        // Two steps x two arrays x three channels, value = 100 step + 10 array + channel.
        let shape = Shape {
            steps: 2,
            arrays: 2,
            channels: 3,
        };
        let features: Vec<f32> = [0.0, 1.0, 2.0, 10.0, 11.0, 12.0, 100.0, 101.0, 102.0]
            .into_iter()
            .chain([110.0, 111.0, 112.0])
            .collect();
        let (kept, s) = without_channel(&features, shape, 1);
        assert_eq!(kept, [0.0, 2.0, 10.0, 12.0, 100.0, 102.0, 110.0, 112.0]);
        assert_eq!((s.steps, s.arrays, s.channels), (2, 2, 2));
        assert_eq!(without_channel(&features, shape, 3), (features, shape));
    }
}
