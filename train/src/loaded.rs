//! A finished run loaded once and applied to windows, in batches (`predict` on a file) or one
//! window at a time (live perception). [`LoadedRun`] is a classification run (species,
//! direction, the multi-array tasks): one seed's weights, the run's scaler and input transform;
//! [`LoadedDistance`] a distance run: one regressor per species. Both take windows as a dataset
//! version stores them (the gas channels shifted by the version's shift, unscaled), so what the
//! caller cuts from a recording or a live stream goes in as the build would have written it.
//! Each weights file is checked against the hash `run.json` gives it before it is used.

use crate::baselines::rf::{RandomForest, RandomForestRegression};
use crate::data::{self, Shape};
use crate::fit::{self, Targets};
use crate::models::Classifier;
use crate::models::mlp::MlpConfig;
use crate::run::files::{
    INPUTS_FILE, check_weights, forest_file, load_weights, read_json, read_record, species_dir,
    weights_file,
};
use crate::run::models::{self, WithClassifier, distance_config, with_classifier};
use crate::run::{FromRecording, Inputs, ModelKind, RunRecord, Task};
use crate::{Result, TrainError};
use burn::prelude::*;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Softmax probabilities of one row of logits.
pub(crate) fn softmax(logits: &[f32]) -> Vec<f64> {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let exp: Vec<f64> = logits.iter().map(|&v| f64::from(v - max).exp()).collect();
    let sum: f64 = exp.iter().sum();
    exp.into_iter()
        .map(|e| e / sum.max(f64::MIN_POSITIVE))
        .collect()
}

/// Softmax probabilities per row of `x` (`dim` values per row), [`fit::EVAL_BATCH`] rows at a
/// time on parallel threads, in row order.
pub(crate) fn probabilities<M: Classifier>(
    model: &M,
    x: &[f32],
    dim: usize,
    classes: usize,
    device: &Device,
) -> Result<Vec<Vec<f64>>> {
    let parts = x
        .par_chunks(fit::EVAL_BATCH * dim.max(1))
        .map(|chunk| {
            let rows = chunk.len() / dim.max(1);
            let t = Tensor::<2>::from_data(TensorData::new(chunk.to_vec(), [rows, dim]), device);
            let logits = fit::to_f32(model.logits(t), "predict")?;
            Ok(logits.chunks_exact(classes.max(1)).map(softmax).collect())
        })
        .collect::<Result<Vec<Vec<_>>>>()?;
    Ok(parts.concat())
}

/// Probabilities per row of model inputs.
type ScoreRows = Box<dyn Fn(&[f32]) -> Result<Vec<Vec<f64>>>>;
/// Predictions per row of model inputs.
type RegressRows = Box<dyn Fn(&[f32]) -> Result<Vec<f32>>>;

/// A classifier ready to score: a burn model (probabilities) or a forest (labels only, since
/// smartcore exposes no per-tree votes).
enum Scorer {
    Burn(ScoreRows),
    Forest(RandomForest, PathBuf),
}

/// Loads a seed's weights into the visited classifier.
struct Load<'a> {
    weights: &'a Path,
    classes: usize,
}

impl WithClassifier for Load<'_> {
    type Out = Result<Scorer>;

    fn with<M: Classifier + 'static>(
        self,
        init: impl FnOnce(&Device) -> M,
        dim: usize,
    ) -> Self::Out {
        let device = Device::flex();
        let model = load_weights(fit::blank(init, &device), self.weights)?;
        let classes = self.classes;
        Ok(Scorer::Burn(Box::new(move |x| {
            probabilities(&model, x, dim, classes, &device)
        })))
    }
}

/// One window's call: the predicted class, its probability and the two most probable classes.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Call {
    /// The predicted label (index into the run's classes).
    pub label: usize,
    /// Its name.
    pub class: String,
    /// Its softmax probability (none for the forest).
    pub probability: Option<f64>,
    /// The two most probable classes with their probabilities (empty for the forest).
    pub top: Vec<(String, f64)>,
    /// Every class's probability, in label order; for the forest, 1 for its class and 0 for
    /// the others.
    #[serde(skip)]
    pub probabilities: Vec<f64>,
}

/// The seed to use: `seed` if the run has it, else the run's first.
fn pick_seed(record: &RunRecord, seed: Option<u64>, run_dir: &Path) -> Result<u64> {
    let seeds = &record.config.seeds;
    match seed {
        None => seeds.first().copied().ok_or_else(|| TrainError::Format {
            file: run_dir.join("run.json"),
            message: "the run lists no seeds".into(),
        }),
        Some(s) if seeds.contains(&s) => Ok(s),
        Some(s) => {
            let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
            Err(TrainError::Config {
                field: "seed".into(),
                message: format!(
                    "seed {s} is not in the run at {} (its seeds: {})",
                    run_dir.display(),
                    list.join(", ")
                ),
            })
        }
    }
}

/// The window shape the model itself takes: the stored one less an ablated channel.
fn model_shape(inputs: &Inputs) -> Shape {
    let shape = inputs.shape();
    match inputs.dropped_channel {
        Some(_) => Shape {
            channels: shape.channels.saturating_sub(1),
            ..shape
        },
        None => shape,
    }
}

/// Stored windows (`features`, of `shape`) made into the model's inputs as training made them:
/// scaled with the run's scaler, the ablated channel left out, static features for the forest
/// and the MLP. `source` names the input in errors.
fn model_inputs(
    inputs: &Inputs,
    model: ModelKind,
    mut features: Vec<f32>,
    shape: Shape,
    source: &Path,
) -> Result<Vec<f32>> {
    if shape != inputs.shape() {
        let s = |s: Shape| {
            format!(
                "{} steps x {} arrays x {} channels",
                s.steps, s.arrays, s.channels
            )
        };
        return Err(TrainError::Format {
            file: source.to_path_buf(),
            message: format!(
                "windows of {}, but the model takes {} ({} rows)",
                s(shape),
                s(inputs.shape()),
                inputs.table.name()
            ),
        });
    }
    data::scale(
        &mut features,
        shape.channels,
        &inputs.scaler,
        inputs.scaling,
        source,
    )?;
    let (features, shape) = match inputs.dropped_channel {
        Some(c) => data::without_channel(&features, shape, c),
        None => (features, shape),
    };
    Ok(models::inputs(&features, shape, model).0)
}

/// A classification run loaded for scoring.
pub struct LoadedRun {
    /// The run folder.
    pub dir: PathBuf,
    /// Its `run.json`.
    pub record: RunRecord,
    /// Its `inputs.json`.
    pub inputs: Inputs,
    /// The seed whose weights are loaded.
    pub seed: u64,
    scorer: Scorer,
}

impl std::fmt::Debug for LoadedRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadedRun")
            .field("dir", &self.dir)
            .field("seed", &self.seed)
            .finish_non_exhaustive()
    }
}

impl LoadedRun {
    /// Loads seed `seed` (default: the run's first) of the classification run at `run_dir`.
    pub fn load(run_dir: &Path, seed: Option<u64>) -> Result<Self> {
        let record: RunRecord = read_record(run_dir)?;
        let seed = pick_seed(&record, seed, run_dir)?;
        let inputs: Inputs = read_json(&run_dir.join(INPUTS_FILE))?;
        let c = &record.config;
        if c.task == Task::Distance {
            return Err(TrainError::Config {
                field: "model".into(),
                message: format!(
                    "{} is a distance run (one regressor per species), not a classifier",
                    run_dir.display()
                ),
            });
        }
        let weights = weights_file(run_dir, seed);
        let forest = forest_file(run_dir, seed);
        let file = if weights.exists() { &weights } else { &forest };
        check_weights(run_dir, &record, file)?;
        let shape = model_shape(&inputs);
        let load = Load {
            weights: &weights,
            classes: record.classes.len(),
        };
        let scorer = match with_classifier(c, shape, record.classes.len(), load)? {
            Some(burn) => burn?,
            None => Scorer::Forest(RandomForest::load(&forest)?, forest),
        };
        Ok(Self {
            dir: run_dir.to_path_buf(),
            record,
            inputs,
            seed,
            scorer,
        })
    }

    /// How the run's dataset cut recordings (absent for runs from before MCAP input).
    pub fn how(&self) -> Option<&FromRecording> {
        self.inputs.recording.as_ref()
    }

    /// The task.
    pub fn task(&self) -> Task {
        self.record.config.task
    }

    /// The class names in label order.
    pub fn classes(&self) -> &[String] {
        &self.record.classes
    }

    /// The call for every window of `features` (stored windows of `shape`, row after row);
    /// `source` names the input in errors.
    pub fn classify(&self, features: Vec<f32>, shape: Shape, source: &Path) -> Result<Vec<Call>> {
        let x = model_inputs(
            &self.inputs,
            self.record.config.model,
            features,
            shape,
            source,
        )?;
        let classes = &self.record.classes;
        let name = |i: usize| {
            classes
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("class {i}"))
        };
        match &self.scorer {
            Scorer::Burn(score) => {
                let probs = score(&x)?;
                if let Some(row) = probs.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
                    return Err(TrainError::Model {
                        model: weights_file(&self.dir, self.seed).display().to_string(),
                        message: format!(
                            "window {row}: the model gives no finite probabilities (damaged weights?)"
                        ),
                    });
                }
                Ok(probs
                    .iter()
                    .map(|p| {
                        let mut order: Vec<usize> = (0..p.len()).collect();
                        let at = |i: usize| p.get(i).copied().unwrap_or(0.0);
                        order.sort_by(|&a, &b| at(b).total_cmp(&at(a)).then(a.cmp(&b)));
                        let best = order.first().copied().unwrap_or(0);
                        Call {
                            label: best,
                            class: name(best),
                            probability: p.get(best).copied(),
                            top: order.iter().take(2).map(|&i| (name(i), at(i))).collect(),
                            probabilities: p.clone(),
                        }
                    })
                    .collect())
            }
            Scorer::Forest(forest, file) => {
                let labels = forest.predict(&x)?;
                if let Some(label) = labels.iter().find(|&&l| l >= classes.len()) {
                    return Err(TrainError::Format {
                        file: file.clone(),
                        message: format!(
                            "the forest predicts class {label}, but the run has {} classes: not this run's forest",
                            classes.len()
                        ),
                    });
                }
                Ok(labels
                    .into_iter()
                    .map(|label| Call {
                        label,
                        class: name(label),
                        probability: None,
                        top: Vec::new(),
                        probabilities: (0..classes.len())
                            .map(|i| if i == label { 1.0 } else { 0.0 })
                            .collect(),
                    })
                    .collect())
            }
        }
    }
}

/// A distance run loaded for scoring: one regressor per species.
pub struct LoadedDistance {
    /// The run folder.
    pub dir: PathBuf,
    /// Its `run.json` (the classes are the species).
    pub record: RunRecord,
    /// Its `inputs.json`.
    pub inputs: Inputs,
    /// The seed whose regressors are loaded.
    pub seed: u64,
    per_species: BTreeMap<String, RegressRows>,
}

impl std::fmt::Debug for LoadedDistance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadedDistance")
            .field("dir", &self.dir)
            .field("seed", &self.seed)
            .field("species", &self.per_species.keys().collect::<Vec<_>>())
            .finish_non_exhaustive()
    }
}

impl LoadedDistance {
    /// Loads seed `seed` (default: the run's first) of the distance run at `run_dir`.
    pub fn load(run_dir: &Path, seed: Option<u64>) -> Result<Self> {
        let record: RunRecord = read_record(run_dir)?;
        let seed = pick_seed(&record, seed, run_dir)?;
        let c = &record.config;
        if c.task != Task::Distance {
            return Err(TrainError::Config {
                field: "distance".into(),
                message: format!(
                    "{} is a {} run, not a distance run",
                    run_dir.display(),
                    c.task.name()
                ),
            });
        }
        let inputs: Inputs = read_json(&run_dir.join(INPUTS_FILE)).map_err(|e| match e {
            TrainError::Io { file, .. } => TrainError::Format {
                file,
                message: "missing: the distance run is from before distance runs kept their \
                          inputs; retrain it to apply it"
                    .into(),
            },
            e => e,
        })?;
        let shape = model_shape(&inputs);
        let (_, dim) = models::inputs(&[], shape, c.model);
        let mut per_species = BTreeMap::new();
        for species in &record.classes {
            let dir = species_dir(run_dir, seed, species);
            let regress: RegressRows = match c.model {
                ModelKind::Rf | ModelKind::RfTextured => {
                    let file = dir.join("model.rf.json");
                    check_weights(run_dir, &record, &file)?;
                    let rf = RandomForestRegression::load(&file)?;
                    Box::new(move |x| rf.predict(x))
                }
                ModelKind::Scensory => {
                    let file = dir.join("model.bpk");
                    check_weights(run_dir, &record, &file)?;
                    let cfg = distance_config(&c.sizes, shape.steps, shape.channels);
                    burn_regressor(|d| cfg.init(d), &file, dim)?
                }
                ModelKind::Mlp => {
                    let file = dir.join("model.bpk");
                    check_weights(run_dir, &record, &file)?;
                    let cfg = MlpConfig::new(dim, 1).with_hidden(c.sizes.hidden);
                    burn_regressor(|d| cfg.init(d), &file, dim)?
                }
                ModelKind::Drosophila => {
                    return Err(TrainError::Config {
                        field: "model".into(),
                        message: "the Drosophila baseline is a classifier".into(),
                    });
                }
            };
            per_species.insert(species.clone(), regress);
        }
        Ok(Self {
            dir: run_dir.to_path_buf(),
            record,
            inputs,
            seed,
            per_species,
        })
    }

    /// How the run's dataset cut recordings.
    pub fn how(&self) -> Option<&FromRecording> {
        self.inputs.recording.as_ref()
    }

    /// The species it has a regressor for.
    pub fn species(&self) -> impl Iterator<Item = &str> {
        self.per_species.keys().map(String::as_str)
    }

    /// The distance (m) of every window of `features` (stored windows of `shape`) by the
    /// regressor of `species`; `None` if the run has none for it.
    pub fn distance(
        &self,
        species: &str,
        features: Vec<f32>,
        shape: Shape,
        source: &Path,
    ) -> Result<Option<Vec<f32>>> {
        let Some(regress) = self.per_species.get(species) else {
            return Ok(None);
        };
        let x = model_inputs(
            &self.inputs,
            self.record.config.model,
            features,
            shape,
            source,
        )?;
        regress(&x).map(Some)
    }
}

/// A burn regressor loaded from `file`, applied to rows of `dim` inputs.
fn burn_regressor<M: crate::models::Regressor + 'static>(
    init: impl FnOnce(&Device) -> M,
    file: &Path,
    dim: usize,
) -> Result<RegressRows> {
    let device = Device::flex();
    let model = load_weights(fit::blank(init, &device), file)?;
    Ok(Box::new(move |x: &[f32]| {
        let rows = x.len() / dim.max(1);
        let y = vec![0.0; rows];
        fit::regress(&model, &Targets { x, dim, y: &y }, &device)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_sums_to_one_and_keeps_the_order() {
        let p = softmax(&[1.0, 3.0, 2.0]);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(p[1] > p[2] && p[2] > p[0]);
        // By hand: e^0 / (e^-2 + e^0 + e^-1) for the largest.
        let want = 1.0 / ((-2.0f64).exp() + 1.0 + (-1.0f64).exp());
        assert!((p[1] - want).abs() < 1e-12);
    }

    #[test]
    fn probabilities_come_back_in_row_order_across_parallel_batches() {
        let _rng = fit::backend_rng();
        // 600 rows make three batches (256, 256, 88), scored on whichever threads; each row's
        // probabilities equal those of the row scored alone.
        let device = Device::flex();
        let model = MlpConfig::new(3, 4).init(&device);
        let x: Vec<f32> = (0..600 * 3)
            .map(|i| ((i * 37) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let all = probabilities(&model, &x, 3, 4, &device).unwrap();
        assert_eq!(all.len(), 600);
        for row in [0, 255, 256, 511, 512, 599] {
            let alone = probabilities(&model, &x[row * 3..row * 3 + 3], 3, 4, &device).unwrap();
            for (a, b) in all[row].iter().zip(&alone[0]) {
                assert!((a - b).abs() < 1e-6, "row {row}: {a} vs {b}");
            }
        }
    }
}
