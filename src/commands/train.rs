//! `scensory train`: one model on one task of a dataset version, a run per seed, with a progress
//! bar per epoch; prints the paper-style table (or JSON) and where the run was written.

use crate::Outcome;
use crate::cli::{ModelArg, TaskArg, TrainArgs};
use crate::output::json;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use scensory_dataset::store::DatasetRef;
use scensory_train::fit::Epoch;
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
pub(crate) struct Bars {
    bar: Option<ProgressBar>,
    quiet: bool,
}

impl Bars {
    /// `quiet`: no line per finished seed (the bars still show).
    pub(crate) fn new(quiet: bool) -> Self {
        Self { bar: None, quiet }
    }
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
    };
    let model = match args.model {
        ModelArg::Scensory => ModelKind::Scensory,
        ModelArg::Mlp => ModelKind::Mlp,
        ModelArg::Rf => ModelKind::Rf,
    };
    let mut config = RunConfig::paper(task, model);
    config.seeds = args.seeds.clone();
    config.fit.epochs = usize::try_from(args.epochs).context("--epochs")?;
    let mut bars = Bars::new(args.json);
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
        task.name(),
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
