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
//! `seed-<N>/<species>/model.bpk` and `seed-<N>/<species>/history.csv` (epoch, train_loss,
//! val_loss, val_mae, lr, samples_per_s; losses are MSE in m²). Not here: the classification
//! tasks (`run::train`).

use crate::baselines::rf::RandomForestRegression;
use crate::data::{Dataset, Scaling, Table, Windows};
use crate::fit::{self, RegressionEpoch, Targets};
use crate::metrics::{MeanStd, RegressionMetrics};
use crate::models::distance::DistanceConfig;
use crate::models::mlp::MlpConfig;
use crate::run::{
    self, ModelKind, Progress, RunConfig, RunRecord, Sizes, Task, check_run, inputs, io, json,
    save, write,
};
use crate::{Result, TrainError};
use burn::prelude::*;
use scensory_dataset::store::DatasetRef;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One species' regressor of one seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeciesSeed {
    /// The species.
    pub species: String,
    /// The seed.
    pub seed: u64,
    /// Epochs run (0 for the forest).
    pub epochs: usize,
    /// The restored epoch (0-based).
    pub best_epoch: usize,
    /// Mean training samples per second over the epochs.
    pub samples_per_s: f64,
    /// Windows of the species per split (train, validation, test).
    pub windows: [usize; 3],
    /// Test errors (m).
    pub test: RegressionMetrics,
    /// Test MAE of predicting the species' mean training distance (m): the floor to beat.
    pub mean_baseline_mae: f64,
}

/// One species over seeds (a row of Table 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeciesSummary {
    /// The species.
    pub species: String,
    /// MAE (m).
    pub mae: MeanStd,
    /// MSE (m²).
    pub mse: MeanStd,
    /// RMSE (m).
    pub rmse: MeanStd,
    /// 0.045 m / MAE.
    pub resolution_ratio: MeanStd,
    /// Test MAE of the mean-distance predictor (m; the same for every seed).
    pub mean_baseline_mae: f64,
}

/// `metrics.json` of a distance run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistanceMetrics {
    /// Per species and seed, seed-major.
    pub seeds: Vec<SpeciesSeed>,
    /// Per species, in class order.
    pub species: Vec<SpeciesSummary>,
}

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

/// The folder of one species' model in a seed folder (the name with anything but letters,
/// digits, `.`, `-` and `_` replaced by `_`).
pub fn species_dir(run: &Path, seed: u64, species: &str) -> PathBuf {
    let safe: String = species
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') {
                c
            } else {
                '_'
            }
        })
        .collect();
    run.join(format!("seed-{seed}")).join(safe)
}

/// The paper's distance regressor a run with `sizes` trains (to load its weights into).
pub fn distance_config(sizes: &Sizes, steps: usize, channels: usize) -> DistanceConfig {
    DistanceConfig::new()
        .with_hidden(sizes.hidden)
        .with_layers(sizes.lstm_layers)
        .with_heads(sizes.heads.max(1))
        .with_heads2((sizes.heads / 2).max(1))
        .with_steps(steps)
        .with_channels(channels)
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
    progress: &mut dyn Progress,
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
        ModelKind::Rf => {
            let rf = RandomForestRegression::fit(train.x, train.dim, train.y, &config.rf, seed)?;
            let score: Scorer = Box::new(move |s: &Targets| rf.predict(s.x));
            (score, Vec::new(), 0)
        }
    })
}

/// Trains `config` (task distance) on the dataset `r` of the store at `root`, writing the run to
/// `out`: per seed, one regressor per species.
pub fn train(
    root: &Path,
    r: &DatasetRef,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<(RunRecord, DistanceMetrics)> {
    if config.task != Task::Distance {
        return Err(TrainError::Config {
            field: "task".into(),
            message: "distance::train trains the distance task only (see run::train)".into(),
        });
    }
    if config.model == ModelKind::Drosophila {
        return Err(not_a_regressor());
    }
    check_run(config, out)?;
    let data = Dataset::open(root, r, Table::WindowsSingle, Scaling::MinMax)?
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
            return Err(missing(&data, name, "validation"));
        }
        per_species.push((label, name.clone(), train, val));
    }
    std::fs::create_dir_all(out).map_err(io(out))?;
    let manifest_blake3 = run::manifest_hash(&data)?;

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
                samples_per_s: run::mean_rate(history.iter().map(|e| e.samples_per_s)),
                windows: [tr_y.len(), vay.len(), tey.len()],
                test: RegressionMetrics::new(&truth, &predicted),
                mean_baseline_mae: baseline,
            };
            progress.distance_finished(&result);
            results.push(result);
        }
    }

    let test_w = test.map(|(w, _)| w).unwrap_or_default();
    let record = RunRecord::new(&data, manifest_blake3, &classes, config, &test_w);
    let metrics = DistanceMetrics {
        species: summarise(&classes, &results),
        seeds: results,
    };
    json(&out.join("run.json"), &record)?;
    json(&out.join("metrics.json"), &metrics)?;
    write(&out.join("report.md"), &report(&record, &metrics))?;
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

/// `m ± s` with `digits` decimals (no percent scaling).
fn plain(v: &MeanStd, digits: usize) -> String {
    format!("{:.digits$} ± {:.digits$}", v.mean, v.std)
}

/// `report.md` of a distance run: the paper's Table 2 layout (one row per species: MAE, MSE,
/// RMSE, resolution ratio, mean ± sample std over seeds), then one row per species and seed.
pub fn report(record: &RunRecord, metrics: &DistanceMetrics) -> String {
    let c = &record.config;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# {} — Distance (per species) on {}\n",
        c.model.label(),
        record.manifest_id
    );
    let _ = writeln!(
        out,
        "{}. One regressor per species and seed, scored on that species' test windows.\n",
        record.dataset_line()
    );
    let _ = writeln!(
        out,
        "## Table 2: distance errors (m; mean ± sample std over {} seed(s))\n",
        c.seeds.len()
    );
    let _ = writeln!(
        out,
        "| Species | MAE (m) | MSE (m²) | RMSE (m) | Resolution ratio | Mean-predictor MAE (m) |"
    );
    let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- |");
    for s in &metrics.species {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {:.4} |",
            s.species,
            plain(&s.mae, 4),
            plain(&s.mse, 4),
            plain(&s.rmse, 4),
            plain(&s.resolution_ratio, 2),
            s.mean_baseline_mae
        );
    }
    let _ = writeln!(out, "\n## Per seed\n");
    let _ = writeln!(
        out,
        "| Species | Seed | MAE (m) | MSE (m²) | RMSE (m) | Resolution ratio | Best epoch | Epochs | Windows (train/val/test) |"
    );
    let _ = writeln!(
        out,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    for r in &metrics.seeds {
        let t = &r.test;
        let _ = writeln!(
            out,
            "| {} | {} | {:.4} | {:.4} | {:.4} | {:.2} | {} | {}/{}/{} |",
            r.species,
            r.seed,
            t.mae,
            t.mse,
            t.rmse,
            t.resolution_ratio,
            // A forest has no epochs: dashes.
            match r.epochs {
                0 => "– | –".to_string(),
                n => format!("{} | {n}", r.best_epoch + 1),
            },
            r.windows[0],
            r.windows[1],
            r.windows[2]
        );
    }
    out
}

/// Where a seed's weights for `species` are.
pub fn weights_file(run: &Path, seed: u64, species: &str) -> PathBuf {
    species_dir(run, seed, species).join("model.bpk")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn species_folders_are_safe_names() {
        let d = species_dir(Path::new("r"), 860, "P. toxicarum/x");
        assert_eq!(d, Path::new("r/seed-860/P._toxicarum_x"));
        assert_eq!(
            weights_file(Path::new("r"), 1, "X.510"),
            Path::new("r/seed-1/X.510/model.bpk")
        );
    }
}
