//! `scensory train`: one model on one task of a dataset version, a run per seed, with a progress
//! bar per epoch; prints the paper-style table (or JSON) and where the run was written.

use crate::Outcome;
use crate::cli::{ModelArg, TaskArg, TrainArgs};
use crate::output::json;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use scensory_dataset::store::DatasetRef;
use scensory_train::distance::{self, SpeciesSeed};
use scensory_train::fit::{Epoch, RegressionEpoch};
use scensory_train::run::{self, ModelKind, Progress, RunConfig, SeedResult, Task};
use std::path::PathBuf;

/// `STORE/NAME@vN` -> the store folder and the version.
fn split_dataset(arg: &str) -> Result<(PathBuf, DatasetRef)> {
    let Some((store, name)) = arg.rsplit_once('/') else {
        bail!("--dataset `{arg}`: expected STORE/NAME@vN (the store folder, a `/`, the version)");
    };
    let r: DatasetRef = name
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--dataset: {e}"))?;
    let store = if store.is_empty() { "/" } else { store };
    Ok((PathBuf::from(store), r))
}

/// One bar per seed, one tick per epoch, on stderr.
struct Bars {
    bar: Option<ProgressBar>,
    quiet: bool,
}

impl Progress for Bars {
    fn seed_started(&mut self, seed: u64, epochs: usize) {
        let bar = ProgressBar::new(epochs as u64).with_style(
            ProgressStyle::with_template(&format!(
                "seed {seed:>5} {{bar:30.cyan/blue}} {{pos}}/{{len}} epochs  {{msg}}"
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        self.bar = Some(bar);
    }

    fn epoch(&mut self, _seed: u64, e: &Epoch) {
        if let Some(bar) = &self.bar {
            bar.inc(1);
            bar.set_message(format!(
                "loss {:.4}  val acc {:.2} %  lr {:.1e}  {:.0} samples/s",
                e.train_loss,
                e.val_accuracy * 100.0,
                e.lr,
                e.samples_per_s
            ));
        }
    }

    fn distance_epoch(&mut self, _seed: u64, species: &str, e: &RegressionEpoch) {
        if let Some(bar) = &self.bar {
            bar.inc(1);
            bar.set_message(format!(
                "{species}: loss {:.4}  val MAE {:.4} m  lr {:.1e}  {:.0} samples/s",
                e.train_loss, e.val_mae, e.lr, e.samples_per_s
            ));
        }
    }

    fn distance_finished(&mut self, r: &SpeciesSeed) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        if !self.quiet {
            let epochs = if r.epochs == 0 {
                String::new()
            } else {
                format!(" ({} epochs, best {})", r.epochs, r.best_epoch + 1)
            };
            eprintln!(
                "seed {:>5} {}: test MAE {:.4} m, RMSE {:.4} m{epochs}",
                r.seed, r.species, r.test.mae, r.test.rmse,
            );
        }
    }

    fn seed_finished(&mut self, r: &SeedResult) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        if !self.quiet {
            let epochs = if r.epochs == 0 {
                String::new()
            } else {
                format!(" ({} epochs, best {})", r.epochs, r.best_epoch + 1)
            };
            eprintln!(
                "seed {:>5}: test accuracy {:.2} %, macro F1 {:.2} %{epochs}",
                r.seed,
                r.test.accuracy * 100.0,
                r.test.macro_f1 * 100.0,
            );
        }
    }
}

pub fn run(args: TrainArgs) -> Result<Outcome> {
    let (store, r) = split_dataset(&args.dataset)?;
    let task = match args.task {
        TaskArg::Species => Task::Species,
        TaskArg::Direction => Task::Direction,
        TaskArg::Distance => Task::Distance,
    };
    let model = match args.model {
        ModelArg::Scensory => ModelKind::Scensory,
        ModelArg::Mlp => ModelKind::Mlp,
        ModelArg::Rf => ModelKind::Rf,
    };
    let mut config = RunConfig::paper(task, model);
    config.seeds = args.seeds.clone();
    config.fit.epochs = usize::try_from(args.epochs).context("--epochs")?;
    let mut bars = Bars {
        bar: None,
        quiet: args.json,
    };
    if task == Task::Distance {
        return run_distance(&args, &store, &r, &config, &mut bars);
    }
    let (record, metrics) = run::train(&store, &r, &config, &args.out, &mut bars)
        .with_context(|| format!("training on {}", args.dataset))?;
    if args.json {
        json(&serde_json::json!({ "run": record, "metrics": metrics }))?;
        return Ok(Outcome::Done);
    }
    let s = &metrics.summary;
    println!(
        "{} on {} ({} seed(s)), test split of {}:",
        model.label(),
        match task {
            Task::Species => "species",
            Task::Direction => "direction",
            Task::Distance => "distance",
        },
        config.seeds.len(),
        record.manifest_id
    );
    println!("  accuracy  {} %", s.accuracy);
    println!("  precision {} %  (macro)", s.macro_precision);
    println!("  recall    {} %  (macro)", s.macro_recall);
    println!("  F1        {} %  (macro)", s.macro_f1);
    let dir = args.out.display();
    println!("wrote {dir}/run.json, {dir}/metrics.json, {dir}/report.md, {dir}/seed-N/");
    Ok(Outcome::Done)
}

/// The distance task: one regressor per species; prints a Table 2 row per species.
fn run_distance(
    args: &TrainArgs,
    store: &std::path::Path,
    r: &DatasetRef,
    config: &RunConfig,
    bars: &mut Bars,
) -> Result<Outcome> {
    let (record, metrics) = distance::train(store, r, config, &args.out, bars)
        .with_context(|| format!("training on {}", args.dataset))?;
    if args.json {
        json(&serde_json::json!({ "run": record, "metrics": metrics }))?;
        return Ok(Outcome::Done);
    }
    println!(
        "{} on distance ({} seed(s)), test split of {} (m, mean ± std over seeds):",
        config.model.label(),
        config.seeds.len(),
        record.manifest_id
    );
    println!(
        "  {:<16} {:>17} {:>17} {:>17} {:>15}",
        "species", "MAE", "MSE", "RMSE", "resolution"
    );
    for s in &metrics.species {
        let f = |m: &scensory_train::metrics::MeanStd| format!("{:.4} ± {:.4}", m.mean, m.std);
        let ratio = format!(
            "{:.2} ± {:.2}",
            s.resolution_ratio.mean, s.resolution_ratio.std
        );
        println!(
            "  {:<16} {:>17} {:>17} {:>17} {ratio:>15}",
            s.species,
            f(&s.mae),
            f(&s.mse),
            f(&s.rmse),
        );
    }
    let dir = args.out.display();
    println!("wrote {dir}/run.json, {dir}/metrics.json, {dir}/report.md, {dir}/seed-N/<species>/");
    Ok(Outcome::Done)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_store_is_before_the_last_slash() {
        let (store, r) = split_dataset("runs/a/datasets/demo@v2").unwrap();
        assert_eq!(store, PathBuf::from("runs/a/datasets"));
        assert_eq!(r, DatasetRef::new("demo", Some(2)));
        assert!(split_dataset("demo@v1").is_err());
        assert!(split_dataset("store/demo@x").is_err());
    }
}
