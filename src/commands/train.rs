//! `scensory train`: one model on one task of a dataset version, a run per seed, with a progress
//! bar per epoch; prints the paper-style table (or JSON) and where the run was written.
//! `scensory train compare`: two finished runs side by side, or why they cannot be compared.
//! `scensory train ablate`: the leave-one-channel-out ablation, a table of drops per channel.

use crate::Outcome;
use crate::cli::{CompareArgs, ModelArg, RunArgs, TaskArg, TrainArgs, TrainCommand};
use crate::output::json;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use scensory_dataset::store::DatasetRef;
use scensory_train::ablate::{self, Ablation};
use scensory_train::compare::{self, Comparison, FinishedRun};
use scensory_train::fit::{Epoch, RegressionEpoch};
use scensory_train::run::{
    self, DistanceMetrics, Measured, ModelKind, Observer, RunConfig, RunMetrics, RunRecord,
    SeedResult, SpeciesSeed, Task,
};
use std::path::PathBuf;

/// `STORE/NAME@vN` (the value of `flag`) -> the store folder and the version.
pub(crate) fn split_dataset(flag: &str, arg: &str) -> Result<(PathBuf, DatasetRef)> {
    let Some((store, name)) = arg.rsplit_once('/') else {
        bail!("{flag} `{arg}`: expected STORE/NAME@vN (the store folder, a `/`, the version)");
    };
    let r: DatasetRef = name
        .parse()
        .map_err(|e: String| anyhow::anyhow!("{flag}: {e}"))?;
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

impl Observer for Bars {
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
        self.finished(
            r.epochs,
            r.best_epoch,
            format!(
                "seed {:>5} {}: test MAE {:.4} m, RMSE {:.4} m",
                r.seed, r.species, r.test.mae, r.test.rmse,
            ),
        );
    }

    fn ablation_step(&mut self, label: &str, index: usize, total: usize) {
        if !self.quiet {
            tell!("== run {index} of {total}: {label}");
        }
    }

    fn seed_finished(&mut self, r: &SeedResult) {
        self.finished(
            r.epochs,
            r.best_epoch,
            format!(
                "seed {:>5}: test accuracy {:.2} %, macro F1 {:.2} %",
                r.seed,
                r.test.accuracy * 100.0,
                r.test.macro_f1 * 100.0,
            ),
        );
    }
}

impl Bars {
    /// Clears the bar and, unless quiet, prints `line` with the epochs run (none for a forest).
    fn finished(&mut self, epochs: usize, best_epoch: usize, line: String) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        if !self.quiet {
            let epochs = if epochs == 0 {
                String::new()
            } else {
                format!(" ({epochs} epochs, best {})", best_epoch + 1)
            };
            tell!("{line}{epochs}");
        }
    }
}

/// A flag clap requires whenever no subcommand is given.
fn required<T>(value: Option<T>, flag: &str) -> Result<T> {
    value.with_context(|| format!("{flag} is required to train"))
}

/// A run's dataset (as given, and split into store and version), config and folder.
struct Planned {
    dataset: String,
    store: PathBuf,
    r: DatasetRef,
    config: RunConfig,
    out: PathBuf,
}

fn plan(args: &RunArgs) -> Result<Planned> {
    let dataset = required(args.dataset.clone(), "--dataset")?;
    let out = required(args.out.clone(), "--out")?;
    let (store, r) = split_dataset("--dataset", &dataset)?;
    let task = match required(args.task, "--task")? {
        TaskArg::Species => Task::Species,
        TaskArg::Direction => Task::Direction,
        TaskArg::Distance => Task::Distance,
        TaskArg::MultiSpecies => Task::MultiSpecies,
        TaskArg::MultiDirection => Task::MultiDirection,
    };
    let model = match args.model {
        ModelArg::Scensory => ModelKind::Scensory,
        ModelArg::Mlp => ModelKind::Mlp,
        ModelArg::Rf => ModelKind::Rf,
        ModelArg::RfTextured => ModelKind::RfTextured,
        ModelArg::Drosophila => ModelKind::Drosophila,
    };
    let mut config = RunConfig::paper(task, model);
    config.seeds = args.seeds.clone();
    config.fit.epochs = usize::try_from(args.epochs).context("--epochs")?;
    config.device = args.device;
    config.verify_dataset = !args.no_verify;
    Ok(Planned {
        dataset,
        store,
        r,
        config,
        out,
    })
}

pub fn run(args: TrainArgs) -> Result<Outcome> {
    match args.command {
        Some(TrainCommand::Compare(c)) => return compare(c),
        Some(TrainCommand::Ablate(a)) => return run_ablation(&a),
        None => {}
    }
    let args = args.run;
    let Planned {
        dataset,
        store,
        r,
        config,
        out,
    } = plan(&args)?;
    let mut bars = Bars::new(args.json);
    // What the whole protocol cost, for the operator (run.json stays free of it, so that the
    // same config and seed write the same files).
    let started = std::time::Instant::now();
    let (record, measured) = run::train(&store, &r, &config, &out, &mut bars)
        .with_context(|| format!("training on {dataset}"))?;
    let wall_s = started.elapsed().as_secs_f64();
    if args.json {
        let metrics = match &measured {
            Measured::Classes(m) => serde_json::to_value(m),
            Measured::Distance(m) => serde_json::to_value(m),
        }?;
        json(&serde_json::json!({ "run": record, "metrics": metrics, "wall_s": wall_s }))?;
        return Ok(Outcome::Done);
    }
    match measured {
        Measured::Classes(m) => print_classes(&record, &m)?,
        Measured::Distance(m) => print_distance(&record, &m)?,
    }
    let dir = out.display();
    let seed_files = match config.task {
        Task::Distance => "seed-N/<species>/",
        _ => "seed-N/",
    };
    say!("wrote {dir}/run.json, {dir}/metrics.json, {dir}/report.md, {dir}/{seed_files}")?;
    say!(
        "{} seed(s) trained in {} of wall time",
        config.seeds.len(),
        super::plan::duration(wall_s)
    )?;
    Ok(Outcome::Done)
}

/// A classification run's headline numbers.
fn print_classes(record: &RunRecord, metrics: &RunMetrics) -> std::io::Result<()> {
    let c = &record.config;
    let s = &metrics.summary;
    say!(
        "{} on {} ({} seed(s)), test split of {}:",
        c.model.label(),
        c.task.name(),
        c.seeds.len(),
        record.manifest_id
    )?;
    say!("  accuracy  {} %", s.accuracy)?;
    say!("  precision {} %  (macro)", s.macro_precision)?;
    say!("  recall    {} %  (macro)", s.macro_recall)?;
    say!("  F1        {} %  (macro)", s.macro_f1)?;
    Ok(())
}

/// A distance run's Table 2 row per species.
fn print_distance(record: &RunRecord, metrics: &DistanceMetrics) -> std::io::Result<()> {
    let c = &record.config;
    say!(
        "{} on distance ({} seed(s)), test split of {} (m, mean ± std over seeds):",
        c.model.label(),
        c.seeds.len(),
        record.manifest_id
    )?;
    say!(
        "  {:<16} {:>17} {:>17} {:>17} {:>15}",
        "species",
        "MAE",
        "MSE",
        "RMSE",
        "resolution"
    )?;
    for s in &metrics.species {
        let f = |m: &scensory_train::metrics::MeanStd| format!("{:.4} ± {:.4}", m.mean, m.std);
        let ratio = format!(
            "{:.2} ± {:.2}",
            s.resolution_ratio.mean, s.resolution_ratio.std
        );
        say!(
            "  {:<16} {:>17} {:>17} {:>17} {ratio:>15}",
            s.species,
            f(&s.mae),
            f(&s.mse),
            f(&s.rmse),
        )?;
    }
    Ok(())
}

fn compare(args: CompareArgs) -> Result<Outcome> {
    let read = |dir: &std::path::Path, name: &str| {
        FinishedRun::read(dir).with_context(|| format!("reading run {name} ({})", dir.display()))
    };
    let (a, b) = (read(&args.a, "A")?, read(&args.b, "B")?);
    let c = match compare::compare(&a, &b) {
        Ok(c) => c,
        Err(refused) => {
            if args.json {
                json(&serde_json::json!({ "compatible": false, "refused": refused }))?;
            }
            tell!(
                "refused: {} and {} cannot be compared:",
                args.a.display(),
                args.b.display()
            );
            for reason in &refused.reasons {
                tell!("  - {reason}");
            }
            for d in &refused.dropped {
                tell!("  test trial {} left out: {}", d.trial, d.why.text());
            }
            return Ok(Outcome::Refused);
        }
    };
    if args.json {
        json(&serde_json::json!({ "compatible": true, "comparison": c }))?;
        return Ok(Outcome::Done);
    }
    print_comparison(&c, &args)?;
    Ok(Outcome::Done)
}

fn print_comparison(c: &Comparison, args: &CompareArgs) -> std::io::Result<()> {
    let side = |name: &str, dir: &std::path::Path, s: &compare::Side| -> std::io::Result<()> {
        say!(
            "{name}: {}  {} on {} ({} seed(s), {} test windows)",
            dir.display(),
            s.model,
            s.dataset,
            s.seeds.len(),
            s.test_windows
        )
    };
    side("A", &args.a, &c.a)?;
    side("B", &args.b, &c.b)?;
    if c.different_versions {
        say!(
            "different dataset versions: A {}, B {}",
            c.a.dataset,
            c.b.dataset
        )?;
    }
    say!(
        "scored on the {} test trial(s) both ran on the same recording ({} test windows in A, {} in B); {} dropped",
        c.common_trials.len(),
        c.common_windows[0],
        c.common_windows[1],
        c.dropped.len()
    )?;
    for d in &c.dropped {
        say!("  dropped {}: {}", d.trial, d.why.text())?;
    }
    say!()?;
    say!(
        "{:<16} {:>16} {:>16} {:>9}",
        "metric (%)",
        "A",
        "B",
        "B - A"
    )?;
    for r in &c.rows {
        say!(
            "{:<16} {:>16} {:>16} {:>+9.2}",
            r.metric,
            r.a.to_string(),
            r.b.to_string(),
            r.difference * 100.0
        )?;
    }
    say!()?;
    for p in &c.pairs {
        say!(
            "seeds {} / {}: accuracy {:.2} % / {:.2} %, B - A {:+.2}",
            p.seed_a,
            p.seed_b,
            p.a * 100.0,
            p.b * 100.0,
            p.difference * 100.0
        )?;
    }
    say!("verdict (accuracy, paired by seed): {}", c.verdict.text())?;
    say!("rule: {}", c.rule)?;
    Ok(())
}

/// `train ablate`: the ten runs, then the table of drops (or the ablation as JSON).
fn run_ablation(args: &RunArgs) -> Result<Outcome> {
    let p = plan(args)?;
    let mut bars = Bars::new(args.json);
    let a: Ablation = ablate::ablate(&p.store, &p.r, &p.config, &p.out, &mut bars)
        .with_context(|| format!("ablation on {}", p.dataset))?;
    if args.json {
        json(&a)?;
        return Ok(Outcome::Done);
    }
    say!(
        "{} on {}, leave one channel out ({} seed(s)), test split of {}:",
        a.model.label(),
        a.task.name(),
        a.seeds.len(),
        a.dataset
    )?;
    say!(
        "  all channels: accuracy {} %, macro F1 {} %",
        a.accuracy,
        a.macro_f1
    )?;
    say!(
        "  {:<12} {:>16} {:>9} {:>16} {:>9}",
        "without",
        "accuracy %",
        "drop",
        "macro F1 %",
        "drop"
    )?;
    for c in &a.channels {
        say!(
            "  {:<12} {:>16} {:>+9.2} {:>16} {:>+9.2}",
            c.channel,
            c.accuracy.to_string(),
            c.accuracy_drop * 100.0,
            c.macro_f1.to_string(),
            c.macro_f1_drop * 100.0
        )?;
    }
    let dir = p.out.display();
    say!("wrote {dir}/ablation.json, {dir}/ablation.md, {dir}/all/, {dir}/without-<channel>/")?;
    Ok(Outcome::Done)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_store_is_before_the_last_slash() {
        let (store, r) = split_dataset("--dataset", "runs/a/datasets/demo@v2").unwrap();
        assert_eq!(store, PathBuf::from("runs/a/datasets"));
        assert_eq!(r, DatasetRef::new("demo", Some(2)));
        assert!(split_dataset("--dataset", "demo@v1").is_err());
        assert!(split_dataset("--dataset", "store/demo@x").is_err());
    }
}
