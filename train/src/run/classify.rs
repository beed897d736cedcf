//! The classification tasks (species, direction, and their multi-array forms): per seed, the
//! model the config names is trained with early stopping on validation (the forest is fitted),
//! saved, and scored once on the test split, which is read after the first seed has trained;
//! then the metrics over seeds, the report and the plots are written.

use super::config::{RunConfig, Task, Validation};
use super::files::{self, io, json, save, write};
use super::models::{WithClassifier, inputs, with_classifier};
use super::observe::Observer;
use super::plots;
use super::record::{RunMetrics, RunRecord, SeedResult, Summary, mean_rate};
use super::report;
use crate::baselines::rf::RandomForest;
use crate::data::{Dataset, Windows};
use crate::fit::{self, Epoch, Samples};
use crate::metrics::{ClassMetrics, Confusion, MeanStd};
use crate::models::Classifier;
use crate::{Result, TrainError};
use burn::prelude::*;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use scensory_dataset::store::DatasetRef;
use std::fmt::Write as _;
use std::path::Path;

/// The labels of `w` for `task`.
fn labels(w: &Windows, task: Task) -> &[u8] {
    if task.is_direction() {
        &w.bin
    } else {
        &w.species
    }
}

/// Predicts the labels of a split.
type Scorer = Box<dyn Fn(&Samples) -> Result<Vec<usize>>>;

/// A trained model of any kind, ready to score.
enum Trained {
    Burn(Scorer),
    Forest(RandomForest),
}

/// Trains the visited classifier and saves its best weights in the seed's folder.
struct Fit<'a> {
    config: &'a RunConfig,
    train: &'a Samples<'a>,
    validation: &'a Samples<'a>,
    classes: usize,
    seed: u64,
    dir: &'a Path,
    progress: &'a mut dyn Observer,
}

impl WithClassifier for Fit<'_> {
    type Out = Result<(Trained, Vec<Epoch>, usize)>;

    fn with<M: Classifier + 'static>(
        self,
        init: impl FnOnce(&Device) -> M,
        _dim: usize,
    ) -> Self::Out {
        let device = self.config.device.device()?;
        let (seed, classes) = (self.seed, self.classes);
        let progress = self.progress;
        let fitted = fit::fit(
            init,
            &self.config.fit,
            self.train,
            self.validation,
            classes,
            seed,
            &device,
            |e| progress.epoch(seed, e),
        )?;
        save(fitted.model.clone(), &self.dir.join("model.bpk"))?;
        let model = fitted.model;
        let score = move |s: &Samples| fit::predict(&model, s, classes, &device);
        Ok((
            Trained::Burn(Box::new(score)),
            fitted.history,
            fitted.best_epoch,
        ))
    }
}

fn history_csv(history: &[Epoch]) -> String {
    let mut out = String::from("epoch,train_loss,val_loss,val_accuracy,lr,samples_per_s\n");
    for e in history {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{:.1}",
            e.epoch, e.train_loss, e.val_loss, e.val_accuracy, e.lr, e.samples_per_s
        );
    }
    out
}

/// Trains `config` (a classification task) on the dataset `r` of the store at `root`, writing
/// the run to `out` (checked by the caller to hold no run).
pub(super) fn train(
    root: &Path,
    r: &DatasetRef,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn Observer,
) -> Result<(RunRecord, RunMetrics)> {
    let data = Dataset::open(root, r, config.task.table(), config.task.scaling())?
        .without(config.drop_channel)?;
    let classes: Vec<String> = if config.task.is_direction() {
        (0..4).map(|b| format!("bin {b}")).collect()
    } else {
        data.classes.clone()
    };
    if classes.len() < 2 {
        return Err(TrainError::Missing {
            dataset: data.manifest.id(),
            table: data.table.name().into(),
            split: "train (fewer than two classes)".into(),
        });
    }
    let k = classes.len();
    std::fs::create_dir_all(out).map_err(io(out))?;
    let manifest_blake3 = super::manifest_hash(&data)?;

    let (tr, va) = (data.train(), data.validation());
    let (tx, dim) = inputs(&tr.features, tr.shape, config.model);
    let (vx, _) = inputs(&va.features, va.shape, config.model);
    let (ty, vy) = (labels(tr, config.task), labels(va, config.task));
    let pooled = match config.task.validation() {
        Validation::Redrawn { fraction } => {
            Some((fraction, [tx.as_slice(), &vx].concat(), [ty, vy].concat()))
        }
        Validation::Version => None,
    };

    let mut test: Option<(Windows, Vec<f32>)> = None;
    let mut results = Vec::new();
    let mut sizes = [ty.len(), vy.len()];
    for &seed in &config.seeds {
        let drawn = pooled
            .as_ref()
            .map(|(fraction, x, y)| redraw(x, y, dim, *fraction, seed));
        let (train_s, val_s) = match &drawn {
            Some(d) => (
                Samples {
                    x: &d.train_x,
                    dim,
                    labels: &d.train_y,
                },
                Samples {
                    x: &d.val_x,
                    dim,
                    labels: &d.val_y,
                },
            ),
            None => (
                Samples {
                    x: &tx,
                    dim,
                    labels: ty,
                },
                Samples {
                    x: &vx,
                    dim,
                    labels: vy,
                },
            ),
        };
        sizes = [train_s.labels.len(), val_s.labels.len()];
        let dir = out.join(format!("seed-{seed}"));
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        progress.seed_started(seed, config.fit.epochs);
        let fit = Fit {
            config,
            train: &train_s,
            validation: &val_s,
            classes: k,
            seed,
            dir: &dir,
            progress: &mut *progress,
        };
        let (trained, history, best_epoch) = match with_classifier(config, tr.shape, k, fit)? {
            Some(fitted) => fitted?,
            None => {
                let rf = RandomForest::fit(train_s.x, dim, train_s.labels, &config.rf, seed)?;
                rf.save(&files::forest_file(out, seed))?;
                (Trained::Forest(rf), Vec::new(), 0)
            }
        };
        if !history.is_empty() {
            write(&dir.join("history.csv"), &history_csv(&history))?;
            plots::curves(&dir.join("curves.png"), seed, &history, best_epoch)?;
        }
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
        let test_s = Samples {
            x: txs,
            dim,
            labels: labels(tw, config.task),
        };
        let predicted = match &trained {
            Trained::Burn(score) => score(&test_s)?,
            Trained::Forest(rf) => rf.predict(txs)?,
        };
        let truth: Vec<usize> = test_s.labels.iter().map(|&l| usize::from(l)).collect();
        let metrics = ClassMetrics::from_confusion(Confusion::from_labels(k, &truth, &predicted));
        let result = SeedResult {
            seed,
            epochs: history.len(),
            best_epoch,
            samples_per_s: mean_rate(history.iter().map(|e| e.samples_per_s)),
            test: metrics,
            test_trials: per_trial(k, &tw.trial_id, &truth, &predicted),
        };
        progress.seed_finished(&result);
        results.push(result);
    }

    let test_w = test.map(|(w, _)| w).unwrap_or_default();
    let mut record = RunRecord::new(&data, manifest_blake3, &classes, config, &test_w);
    [record.windows[0], record.windows[1]] = sizes;
    record.weights = files::hash_weights(out, &config.seeds)?;
    let metrics = RunMetrics {
        summary: summarise(&results, k),
        seeds: results,
    };
    json(&out.join(files::RUN_FILE), &record)?;
    json(&out.join(files::METRICS_FILE), &metrics)?;
    files::write_inputs(out, &data)?;
    plots::confusion(&out.join("confusion.png"), &record, &metrics)?;
    let report = report::classification(&record, &metrics) + &report::plots(&metrics);
    write(&out.join("report.md"), &report)?;
    Ok((record, metrics))
}

/// One seed's training and validation windows, redrawn from the pooled ones.
#[derive(Debug, Clone, PartialEq)]
struct Drawn {
    train_x: Vec<f32>,
    train_y: Vec<u8>,
    val_x: Vec<f32>,
    val_y: Vec<u8>,
}

/// The pooled windows (rows of `dim` values in `x`, their labels in `y`) shuffled with `seed`:
/// the first floor(`fraction` x N) are held for validation, the rest train; each keeps the
/// pool's order (training shuffles its own).
fn redraw(x: &[f32], y: &[u8], dim: usize, fraction: f64, seed: u64) -> Drawn {
    let n = y.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let held = ((fraction.clamp(0.0, 1.0) * n as f64).floor() as usize).min(n);
    let mut validation = vec![false; n];
    for &i in &order[..held] {
        validation[i] = true;
    }
    let mut d = Drawn {
        train_x: Vec::with_capacity((n - held) * dim),
        train_y: Vec::with_capacity(n - held),
        val_x: Vec::with_capacity(held * dim),
        val_y: Vec::with_capacity(held),
    };
    for (i, (&held, &label)) in validation.iter().zip(y).enumerate() {
        let row = x.get(i * dim..(i + 1) * dim).unwrap_or(&[]);
        let (xs, ys) = if held {
            (&mut d.val_x, &mut d.val_y)
        } else {
            (&mut d.train_x, &mut d.train_y)
        };
        xs.extend_from_slice(row);
        ys.push(label);
    }
    d
}

/// The test confusion of each trial (`trials[i]` is window `i`'s).
fn per_trial(
    k: usize,
    trials: &[String],
    truth: &[usize],
    predicted: &[usize],
) -> std::collections::BTreeMap<String, Confusion> {
    let mut out: std::collections::BTreeMap<String, Confusion> = Default::default();
    for ((t, &y), &p) in trials.iter().zip(truth).zip(predicted) {
        let c = out.entry(t.clone()).or_insert_with(|| Confusion::new(k));
        if let Some(cell) = c.counts.get_mut(y).and_then(|row| row.get_mut(p)) {
            *cell += 1;
        }
    }
    out
}

fn summarise(results: &[SeedResult], k: usize) -> Summary {
    let over = |f: &dyn Fn(&ClassMetrics) -> f64| {
        MeanStd::of(&results.iter().map(|r| f(&r.test)).collect::<Vec<_>>())
    };
    let per_class = |f: &dyn Fn(&ClassMetrics) -> &Vec<f64>| {
        (0..k)
            .map(|c| over(&|m| f(m).get(c).copied().unwrap_or(0.0)))
            .collect()
    };
    let mut confusion = Confusion::new(k);
    for r in results {
        for (row, add) in confusion.counts.iter_mut().zip(&r.test.confusion.counts) {
            for (cell, v) in row.iter_mut().zip(add) {
                *cell += v;
            }
        }
    }
    Summary {
        accuracy: over(&|m| m.accuracy),
        macro_precision: over(&|m| m.macro_precision),
        macro_recall: over(&|m| m.macro_recall),
        macro_f1: over(&|m| m.macro_f1),
        precision: per_class(&|m| &m.precision),
        recall: per_class(&|m| &m.recall),
        f1: per_class(&|m| &m.f1),
        confusion,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_is_redrawn_per_seed_from_the_pool() {
        // Ten windows of two values, row i = (i, -i), labelled i % 3.
        let x: Vec<f32> = (0..10).flat_map(|i| [i as f32, -(i as f32)]).collect();
        let y: Vec<u8> = (0..10).map(|i| (i % 3) as u8).collect();
        let a = redraw(&x, &y, 2, 0.3, 15795);
        // floor(0.3 x 10) = 3 held, 7 train; every window in exactly one, rows kept whole.
        assert_eq!((a.val_y.len(), a.train_y.len()), (3, 7));
        let mut seen: Vec<i64> = a
            .val_x
            .iter()
            .chain(&a.train_x)
            .step_by(2)
            .map(|v| *v as i64)
            .collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
        for (row, label) in a.val_x.chunks(2).zip(&a.val_y) {
            assert_eq!(row[1], -row[0]);
            assert_eq!(*label, (row[0] as u8) % 3);
        }
        // The same seed draws the same split; the paper's other seeds draw others.
        assert_eq!(redraw(&x, &y, 2, 0.3, 15795), a);
        let others: Vec<Drawn> = [860, 76820, 54886, 6265]
            .iter()
            .map(|&s| redraw(&x, &y, 2, 0.3, s))
            .collect();
        assert!(others.iter().any(|d| d.val_x != a.val_x));
        // 20 % of 10 is 2; an empty pool holds nothing.
        assert_eq!(redraw(&x, &y, 2, 0.2, 1).val_y.len(), 2);
        assert_eq!(redraw(&[], &[], 2, 0.2, 1).val_y.len(), 0);
    }

    #[test]
    fn only_the_multi_array_tasks_redraw() {
        assert_eq!(
            Task::MultiSpecies.validation(),
            Validation::Redrawn { fraction: 0.2 }
        );
        assert_eq!(
            Task::MultiDirection.validation(),
            Validation::Redrawn { fraction: 0.3 }
        );
        for t in [Task::Species, Task::Direction, Task::Distance] {
            assert_eq!(t.validation(), Validation::Version);
        }
    }
}
