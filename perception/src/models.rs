//! The run set `perceive` applies: a species run, a direction run and a distance run (one
//! regressor per species, chosen by the predicted species, as the paper's distance models are
//! species-conditioned), each a finished run folder. Any may be left out but distance needs
//! species. They must be single-array runs whose datasets preprocessed recordings and cut
//! windows alike, since one live stream per array serves them all; their gas shifts and
//! scalers may differ (each run's own are applied).
//!
//! A models file names them (paths relative to the file):
//!
//! ```toml
//! species = "runs/species-mlp"
//! direction = "runs/direction-rf"
//! distance = "runs/distance-mlp"
//! seed = 860        # optional: which seed's weights (default: each run's first)
//! ```

use crate::{PerceptionError, Result};
use scensory_dataset::PreprocessConfig;
use scensory_train::Task;
use scensory_train::data::Table;
use scensory_train::loaded::{LoadedDistance, LoadedRun};
use scensory_train::run::FromRecording;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Where the runs are.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelPaths {
    /// The species run.
    #[serde(default)]
    pub species: Option<PathBuf>,
    /// The direction run.
    #[serde(default)]
    pub direction: Option<PathBuf>,
    /// The distance run.
    #[serde(default)]
    pub distance: Option<PathBuf>,
    /// The seed whose weights to load (default: each run's first).
    #[serde(default)]
    pub seed: Option<u64>,
}

impl ModelPaths {
    /// Reads a models file; its paths are taken relative to the file's folder.
    pub fn load(file: &Path) -> Result<Self> {
        let bad = |reason: String| PerceptionError::Models {
            run: file.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(file).map_err(|e| bad(e.to_string()))?;
        let mut paths: ModelPaths = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let dir = file.parent().unwrap_or(Path::new(""));
        for p in [
            &mut paths.species,
            &mut paths.direction,
            &mut paths.distance,
        ]
        .into_iter()
        .flatten()
        {
            *p = dir.join(&*p);
        }
        Ok(paths)
    }
}

/// The loaded runs.
#[derive(Debug)]
pub struct ModelSet {
    /// Species classifier.
    pub species: Option<LoadedRun>,
    /// Direction classifier.
    pub direction: Option<LoadedRun>,
    /// Per-species distance regressors.
    pub distance: Option<LoadedDistance>,
}

fn refuse(run: &Path, reason: impl Into<String>) -> PerceptionError {
    PerceptionError::Models {
        run: run.to_path_buf(),
        reason: reason.into(),
    }
}

/// Loads a classification run for `role`, checking its task and table.
fn classifier(run: &Path, seed: Option<u64>, role: Task) -> Result<LoadedRun> {
    let loaded = LoadedRun::load(run, seed)?;
    if loaded.task() != role {
        return Err(refuse(
            run,
            format!(
                "a {} run where a {} run was asked for",
                loaded.task().name(),
                role.name()
            ),
        ));
    }
    if loaded.inputs.table != Table::WindowsSingle {
        return Err(refuse(
            run,
            "not a single-array run: perceive reads one array's windows",
        ));
    }
    Ok(loaded)
}

impl ModelSet {
    /// Loads every run `paths` names and checks they can share one stream per array.
    pub fn load(paths: &ModelPaths) -> Result<Self> {
        let species = paths
            .species
            .as_deref()
            .map(|p| classifier(p, paths.seed, Task::Species))
            .transpose()?;
        let direction = paths
            .direction
            .as_deref()
            .map(|p| classifier(p, paths.seed, Task::Direction))
            .transpose()?;
        let distance = paths
            .distance
            .as_deref()
            .map(|p| LoadedDistance::load(p, paths.seed))
            .transpose()?;
        let set = Self {
            species,
            direction,
            distance,
        };
        set.check()?;
        Ok(set)
    }

    /// Every run with its folder and how its dataset cut recordings.
    fn hows(&self) -> Vec<(&Path, Option<&FromRecording>)> {
        let mut out = Vec::new();
        for r in [&self.species, &self.direction].into_iter().flatten() {
            out.push((r.dir.as_path(), r.how()));
        }
        if let Some(d) = &self.distance {
            out.push((d.dir.as_path(), d.how()));
        }
        out
    }

    fn check(&self) -> Result<()> {
        let hows = self.hows();
        if hows.is_empty() {
            return Err(refuse(
                Path::new("models"),
                "no run given: name a species, direction or distance run",
            ));
        }
        if let (Some(d), None) = (&self.distance, &self.species) {
            return Err(refuse(
                &d.dir,
                "a distance run needs a species run: its regressor is chosen by the predicted species",
            ));
        }
        let mut shared: Option<(&Path, &FromRecording)> = None;
        for (run, how) in hows {
            let Some(how) = how else {
                return Err(refuse(
                    run,
                    "does not say how its dataset cut recordings (a run from before MCAP input): retrain it",
                ));
            };
            match shared {
                None => shared = Some((run, how)),
                Some((other, h))
                    if h.preprocess != how.preprocess || h.windows.length != how.windows.length =>
                {
                    return Err(refuse(
                        run,
                        format!(
                            "its dataset preprocessed or cut windows unlike {}'s; one live stream cannot serve both",
                            other.display()
                        ),
                    ));
                }
                Some(_) => {}
            }
        }
        if let (Some(d), Some(s)) = (&self.distance, &self.species) {
            let missing: Vec<&String> = s
                .classes()
                .iter()
                .filter(|c| !d.species().any(|x| x == c.as_str()))
                .collect();
            if !missing.is_empty() {
                return Err(refuse(
                    &d.dir,
                    format!(
                        "has no regressor for species {} that {} can predict",
                        missing
                            .iter()
                            .map(|s| s.as_str())
                            .collect::<Vec<_>>()
                            .join(", "),
                        s.dir.display()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// How the runs' datasets cut recordings (the first run's; [`ModelSet::load`] checked
    /// that the others preprocess and cut alike).
    pub fn shared(&self) -> Option<&FromRecording> {
        self.hows().first().and_then(|(_, h)| *h)
    }

    /// The preprocessing and window length the runs share.
    pub fn stream_settings(&self) -> Option<(PreprocessConfig, usize)> {
        self.shared()
            .map(|h| (h.preprocess.clone(), h.windows.length))
    }
}
