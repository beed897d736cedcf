//! The species-conditioned distance task (the paper's Table 2; reference
//! `training/main_task2_dist.py`): one regressor per species and seed, trained on that species'
//! training windows, selected on its validation windows and scored on its test windows only (the
//! species is the true one, as in the reference evaluation). Features are min-max scaled with the
//! manifest's training-split scaler, as the paper's distance pipeline; the target is the
//! `distance_m` column of `windows_single`, the source distance at the window's last step (the
//! reference's `distances[:, -1]`), in metres and unscaled.
//!
//! The recipe: MSE, AdamW lr 1e-3 and weight decay 1e-4, clipping at norm 1, batch 64, the plateau
//! schedule in mode min (factor 0.5, patience 5) and early stopping (min_delta 1e-6, patience 20)
//! on validation MAE with the best weights restored (`fit::fit_regressor`). Models: the paper's
//! regressor (`models::distance`), the static-feature MLP with one output, or a regression forest.
//!
//! Files (next to `run.json`, `metrics.json` and `report.md`, as `run` describes):
//! `seed-<N>/<species>/model.bpk` (the forest: `model.rf.json`), `inputs.json` (how
//! `scensory_train::loaded` makes a window the model's inputs), and
//! `seed-<N>/<species>/history.csv` (epoch, train_loss,
//! val_loss, val_mae, lr, samples_per_s; losses are MSE in m²). Not here: the classification
//! tasks (`super::classify`).

use super::config::{ModelKind, RunConfig, Task};
use super::files::{io, json, save, species_dir, write};
use super::models::{distance_config, inputs};
use super::observe::Observer;
use super::record::{DistanceMetrics, RunRecord, SpeciesSeed, SpeciesSummary, mean_rate};
use super::{files, report};
use crate::baselines::rf::RandomForestRegression;
use crate::data::{Dataset, Table, Windows};
use crate::fit::{self, RegressionEpoch, Targets};
use crate::metrics::{MeanStd, RegressionMetrics};
use crate::models::mlp::MlpConfig;
use crate::{Result, TrainError};
use burn::prelude::*;
use scensory_dataset::store::DatasetRef;
use std::fmt::Write as _;
use std::path::Path;

/// The windows of species `label` in `w`: (model inputs, targets).
fn of_species(w: &Windows, x: &[f32], dim: usize, label: u8) -> (Vec<f32>, Vec<f32>) {
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for (i, (&s, &d)) in w.species.iter().zip(&w.distance_m).enumerate() {
        if s == label {
            xs.extend_from_slice(x.get(i * dim..(i + 1) * dim).unwrap_or(&[]));
            ys.push(d);
        }
    }
    (xs, ys)
}

fn not_a_regressor() -> TrainError {
    TrainError::Config {
        field: "model".into(),
        message: "the Drosophila baseline is a classifier: distance takes scensory, mlp or rf"
            .into(),
    }
}

fn missing(data: &Dataset, species: &str, split: &str) -> TrainError {
    TrainError::Missing {
        dataset: data.manifest.id(),
        table: data.table.name().into(),
        split: format!("{split} for species `{species}`"),
    }
}

fn history_csv(history: &[RegressionEpoch]) -> String {
    let mut out = String::from("epoch,train_loss,val_loss,val_mae,lr,samples_per_s\n");
    for e in history {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{:.1}",
            e.epoch, e.train_loss, e.val_loss, e.val_mae, e.lr, e.samples_per_s
        );
    }
    out
}

/// A trained regressor, ready to score a split.
type Scorer = Box<dyn Fn(&Targets) -> Result<Vec<f32>>>;

/// Trains one regressor on `train`, selecting on `val`; saves burn weights and the history in
/// `dir`.
#[allow(clippy::too_many_arguments)]
fn train_one(
    config: &RunConfig,
    train: &Targets,
    val: &Targets,
    steps: usize,
    channels: usize,
    seed: u64,
    species: &str,
    dir: &Path,
    progress: &mut dyn Observer,
) -> Result<(Scorer, Vec<RegressionEpoch>, usize)> {
    let device = config.device.device()?;
    let mut on_epoch = |e: &RegressionEpoch| progress.distance_epoch(seed, species, e);
    macro_rules! burn_model {
        ($init:expr) => {{
            let fitted =
                fit::fit_regressor($init, &config.fit, train, val, seed, &device, &mut on_epoch)?;
            save(fitted.model.clone(), &dir.join("model.bpk"))?;
            write(&dir.join("history.csv"), &history_csv(&fitted.history))?;
            let model = fitted.model;
            let score: Scorer = Box::new(move |s: &Targets| fit::regress(&model, s, &device));
            (score, fitted.history, fitted.best_epoch)
        }};
    }
    Ok(match config.model {
        ModelKind::Scensory => {
            let c = distance_config(&config.sizes, steps, channels);
            burn_model!(|d: &Device| c.init(d))
        }
        ModelKind::Mlp => {
            let c = MlpConfig::new(train.dim, 1).with_hidden(config.sizes.hidden);
            burn_model!(|d: &Device| c.init(d))
        }
        ModelKind::Drosophila => return Err(not_a_regressor()),
        ModelKind::Rf | ModelKind::RfTextured => {
            let rf = RandomForestRegression::fit(train.x, train.dim, train.y, &config.rf, seed)?;
            rf.save(&dir.join("model.rf.json"))?;
            let score: Scorer = Box::new(move |s: &Targets| rf.predict(s.x));
            (score, Vec::new(), 0)
        }
    })
}

/// Trains `config` (task distance) on the dataset `r` of the store at `root`, writing the run to
/// `out` (checked by the caller to hold no run): per seed, one regressor per species.
pub(super) fn train(
    root: &Path,
    r: &DatasetRef,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn Observer,
) -> Result<(RunRecord, DistanceMetrics)> {
    if config.model == ModelKind::Drosophila {
        return Err(not_a_regressor());
    }
    let data = Dataset::open(root, r, Table::WindowsSingle, Task::Distance.scaling())?
        .without(config.drop_channel)?;
    let classes = data.classes.clone();
    let (tr, va) = (data.train(), data.validation());
    let (tx, dim) = inputs(&tr.features, tr.shape, config.model);
    let (vx, _) = inputs(&va.features, va.shape, config.model);
    let mut per_species = Vec::with_capacity(classes.len());
    for (label, name) in classes.iter().enumerate() {
        let label = u8::try_from(label).map_err(|_| TrainError::Config {
            field: "species".into(),
            message: "more than 256 species".into(),
        })?;
        let train = of_species(tr, &tx, dim, label);
        let val = of_species(va, &vx, dim, label);
        if train.1.is_empty() {
            return Err(missing(&data, name, "train"));
        }
        if val.1.is_empty() {
            // Trial-level validation takes one of every species' two or more non-test trials
            // since it is drawn per species; a version from before, a species with a single
            // such trial or a hand-edited splits file can still leave none, and a regressor per
            // species cannot be selected without them.
            return Err(TrainError::Missing {
                dataset: data.manifest.id(),
                table: data.table.name().into(),
                split: format!(
                    "validation for species `{name}` (none of its trials is in validation: \
                     rebuild the version with `dataset build --no-parent`, whose draw takes \
                     one of every species' two or more non-test trials, or with \
                     `--validate-by windows`)"
                ),
            });
        }
        per_species.push((label, name.clone(), train, val));
    }
    std::fs::create_dir_all(out).map_err(io(out))?;
    files::write_inputs(out, &data)?;
    let manifest_blake3 = super::manifest_hash(&data)?;

    let mut test: Option<(Windows, Vec<f32>)> = None;
    let mut results = Vec::new();
    for &seed in &config.seeds {
        for (label, name, (trx, tr_y), (vax, vay)) in &per_species {
            let dir = species_dir(out, seed, name);
            std::fs::create_dir_all(&dir).map_err(io(&dir))?;
            progress.seed_started(seed, config.fit.epochs);
            let train_t = Targets {
                x: trx,
                dim,
                y: tr_y,
            };
            let val_t = Targets {
                x: vax,
                dim,
                y: vay,
            };
            let (score, history, best_epoch) = train_one(
                config,
                &train_t,
                &val_t,
                tr.shape.steps,
                tr.shape.channels,
                seed,
                name,
                &dir,
                progress,
            )?;
            if test.is_none() {
                let w = data.test()?;
                let (x, _) = inputs(&w.features, w.shape, config.model);
                test = Some((w, x));
            }
            let Some((tw, txs)) = &test else {
                return Err(TrainError::Config {
                    field: "test".into(),
                    message: "the test split was not read".into(),
                });
            };
            let (tex, tey) = of_species(tw, txs, dim, *label);
            if tey.is_empty() {
                return Err(missing(&data, name, "test"));
            }
            let predicted = score(&Targets {
                x: &tex,
                dim,
                y: &tey,
            })?;
            let truth: Vec<f64> = tey.iter().map(|&v| f64::from(v)).collect();
            let predicted: Vec<f64> = predicted.iter().map(|&v| f64::from(v)).collect();
            let mean = tr_y.iter().map(|&v| f64::from(v)).sum::<f64>() / tr_y.len() as f64;
            let baseline = RegressionMetrics::new(&truth, &vec![mean; truth.len()]).mae;
            let result = SpeciesSeed {
                species: name.clone(),
                seed,
                epochs: history.len(),
                best_epoch,
                samples_per_s: mean_rate(history.iter().map(|e| e.samples_per_s)),
                windows: [tr_y.len(), vay.len(), tey.len()],
                test: RegressionMetrics::new(&truth, &predicted),
                mean_baseline_mae: baseline,
            };
            progress.distance_finished(&result);
            results.push(result);
        }
    }

    let test_w = test.map(|(w, _)| w).unwrap_or_default();
    let mut record = RunRecord::new(&data, manifest_blake3, &classes, config, &test_w);
    record.weights = files::hash_weights(out, &config.seeds)?;
    let metrics = DistanceMetrics {
        species: summarise(&classes, &results),
        seeds: results,
    };
    json(&out.join(files::RUN_FILE), &record)?;
    json(&out.join(files::METRICS_FILE), &metrics)?;
    write(&out.join("report.md"), &report::distance(&record, &metrics))?;
    Ok((record, metrics))
}

fn summarise(classes: &[String], results: &[SpeciesSeed]) -> Vec<SpeciesSummary> {
    classes
        .iter()
        .map(|name| {
            let rows: Vec<&SpeciesSeed> = results.iter().filter(|r| &r.species == name).collect();
            let over = |f: &dyn Fn(&RegressionMetrics) -> f64| {
                MeanStd::of(&rows.iter().map(|r| f(&r.test)).collect::<Vec<_>>())
            };
            SpeciesSummary {
                species: name.clone(),
                mae: over(&|m| m.mae),
                mse: over(&|m| m.mse),
                rmse: over(&|m| m.rmse),
                resolution_ratio: over(&|m| m.resolution_ratio),
                mean_baseline_mae: rows.first().map_or(0.0, |r| r.mean_baseline_mae),
            }
        })
        .collect()
}
