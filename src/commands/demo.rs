//! `scensory demo`: plan and collect the small simulated campaign in simulated time, build its
//! dataset, train a quick model of each kind on it, say what was written and where, and end with
//! the campaign's report.

use super::collect::{outcome, print_summary, run_simulated};
use super::plan::{duration, load_and_plan};
use crate::Outcome;
use crate::cli::DemoArgs;
use anyhow::{Context, Result};
use scensory_collector::session::{self, Options};
use scensory_dataset::store::DatasetRef;
use scensory_train::run::{self, ModelKind, RunConfig, RunMetrics, Task};
use std::path::Path;

/// The demo's training is a smoke run, not a result: one seed and a few epochs.
const DEMO_SEED: u64 = 860;

pub fn run(args: DemoArgs) -> Result<Outcome> {
    let Some((campaign, plan)) = load_and_plan(&args.campaign, None)? else {
        return Ok(Outcome::Refused);
    };
    say!(
        "plan: campaign {}, {} trials over {} days, every waypoint checked; estimated {} of rig time",
        plan.campaign,
        plan.trials.len(),
        plan.days.len(),
        duration(plan.total_s)
    )?;
    // Run again on the same folder to finish an interrupted demo.
    let resume = session::Layout::new(&args.out).journal().exists();
    let summary = run_simulated(
        &campaign,
        &plan,
        &args.out,
        None,
        Options {
            resume,
            ..Options::default()
        },
        false,
    )?;
    print_summary(&summary)?;
    let status = session::status(&args.out)?;
    say!()?;
    say!(
        "{:<9} {:<14} {:<12} {:<10} {:>9}  recording",
        "trial",
        "species",
        "sample",
        "state",
        "recovery"
    )?;
    for t in &status.trials {
        let recovery =
            t.qc.as_ref()
                .and_then(|q| q.recovery_s)
                .map_or("-".into(), duration);
        say!(
            "{:<9} {:<14} {:<12} {:<10} {:>9}  {}",
            t.id,
            t.species,
            t.sample,
            t.state,
            recovery,
            t.file.as_deref().unwrap_or("-")
        )?;
    }
    // The dataset: day 2 held out for test.
    let files = super::dataset::recordings_in(&args.out)?;
    let mut config = scensory_dataset::BuildConfig::default();
    config.split.test = scensory_dataset::TestSplit::Days { days: vec![2] };
    // Too few trials to hold out whole ones for validation too: a stratified window draw.
    config.split.validation = scensory_dataset::Validation::Windows { fraction: 0.2 };
    let created = super::dataset::now_utc();
    let req = scensory_dataset::BuildRequest {
        recordings: &files,
        name: "demo",
        config: &config,
        parent: scensory_dataset::Parent::Latest,
        splits: None,
        policy: Default::default(),
        strict: false,
        created: &created,
        reader: &scensory_dataset::recording::Recording::read,
    };
    let store = args.out.join("datasets");
    let (version, manifest) = super::dataset::build_with_progress(&req, &store)?;
    say!()?;
    super::dataset::print_manifest(&version, &manifest)?;
    let runs = args.out.join("runs");
    quick_training(
        &store,
        &DatasetRef::new("demo", Some(manifest.version)),
        &runs,
        args.epochs,
    )?;
    let dir = args.out.display();
    say!()?;
    say!(
        "wrote {dir}/plan.json, {dir}/journal.jsonl, one MCAP file per trial in {dir}/recordings/"
    )?;
    say!(
        "  and the dataset {} (Parquet: samples/, windows_single/, windows_multi/, splits.json, manifest.json)",
        version.display()
    )?;
    say!(
        "  open a recording in Foxglove (ROS 2 profile: arrays, arm, dish pose, fan, events, tf)"
    )?;
    say!(
        "  and one training run per row above in {dir}/runs/ (run.json, metrics.json, report.md, seed-{DEMO_SEED}/)"
    )?;
    say!("  scensory campaign status {dir}     per-trial QC and where a resume would start")?;
    let written = super::campaign::write_report(&args.out, &args.out.join("report"))?;
    say!()?;
    super::campaign::say_report(&written)?;
    Ok(outcome(&summary))
}

/// Species and direction with the paper's models and the random forest, one seed, a few epochs,
/// each scored once on the test trials; a run already in `runs` (a demo run again) is read back,
/// not retrained.
fn quick_training(store: &Path, dataset: &DatasetRef, runs: &Path, epochs: usize) -> Result<()> {
    say!()?;
    say!(
        "quick training on {dataset}: seed {DEMO_SEED}, at most {epochs} epochs (a smoke run; `scensory train` runs the paper's protocol)"
    )?;
    let mut rows = Vec::new();
    for (task, model) in [
        (Task::Species, ModelKind::Scensory),
        (Task::Species, ModelKind::Rf),
        (Task::Direction, ModelKind::Scensory),
        (Task::Direction, ModelKind::Rf),
    ] {
        let out = runs.join(format!("{}-{}", task.name(), model.name()));
        let metrics: RunMetrics = if out.join("metrics.json").exists() {
            let file = out.join("metrics.json");
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("reading {}", file.display()))?;
            serde_json::from_str(&text).with_context(|| format!("{}", file.display()))?
        } else {
            let mut config = RunConfig::paper(task, model);
            config.seeds = vec![DEMO_SEED];
            config.fit.epochs = epochs;
            let mut bars = super::train::Bars::new(true);
            run::train_classifier(store, dataset, &config, &out, &mut bars)
                .with_context(|| format!("training {} on {dataset}", out.display()))?
                .1
        };
        rows.push((task, model, metrics));
    }
    say!()?;
    // Two floors: guessing uniformly, and always guessing the test split's largest class.
    say!(
        "{:<10} {:<14} {:>9} {:>9} {:>7} {:>9}",
        "task",
        "model",
        "test acc",
        "macro F1",
        "chance",
        "majority"
    )?;
    for (task, model, m) in &rows {
        let confusion = &m.summary.confusion;
        let majority = confusion.majority().map_or(0.0, |(_, share)| share);
        say!(
            "{:<10} {:<14} {:>8.1}% {:>8.1}% {:>6.1}% {:>8.1}%",
            task.name(),
            model.label(),
            m.summary.accuracy.mean * 100.0,
            m.summary.macro_f1.mean * 100.0,
            100.0 / confusion.classes().max(1) as f64,
            majority * 100.0
        )?;
    }
    Ok(())
}
