//! The leave-one-channel-out ablation (the paper's Fig. 5a-d): a run with every channel, then one
//! run per channel with that channel removed from every window (and every array), with the same
//! task, model, recipe and seeds; per channel, the test accuracy and macro F1 over seeds and
//! their drop from the full run, most important channel first.
//!
//! ```text
//! <out>/all/                  the full run (a run folder as `scensory train` writes it)
//! <out>/without-<channel>/    one run folder per channel left out (run.json records it)
//! <out>/ablation.json         per channel: accuracy and macro F1 (mean ± std), the drops
//! <out>/ablation.md           the same as a table, sorted by the accuracy drop
//! ```
//!
//! A channel is removed, not zeroed, so the models are built one channel narrower, as the
//! reference's ablations did. Not here: the runs themselves (`run::train`).

use crate::metrics::MeanStd;
use crate::run::files::{json, write};
use crate::run::{self, ModelKind, Observer, RunConfig, RunMetrics, Task};
use crate::{Result, TrainError};
use scensory_dataset::store::DatasetRef;
use scensory_labeling::CHANNELS;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// One channel's row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelDrop {
    /// Channel name (`mq3` ... `temperature`).
    pub channel: String,
    /// Its index in the windows.
    pub index: usize,
    /// Test accuracy without it.
    pub accuracy: MeanStd,
    /// Test macro F1 without it.
    pub macro_f1: MeanStd,
    /// Full-run mean accuracy minus this one (positive: the channel helped).
    pub accuracy_drop: f64,
    /// The same for macro F1.
    pub macro_f1_drop: f64,
}

/// `ablation.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ablation {
    /// `NAME@vN`.
    pub dataset: String,
    /// The task.
    pub task: Task,
    /// The model.
    pub model: ModelKind,
    /// The seeds of every run.
    pub seeds: Vec<u64>,
    /// The full run's test accuracy.
    pub accuracy: MeanStd,
    /// The full run's test macro F1.
    pub macro_f1: MeanStd,
    /// One row per channel, the largest accuracy drop first (ties by channel order).
    pub channels: Vec<ChannelDrop>,
}

/// Runs the ablation of `config` on `r` into `out`.
pub fn ablate(
    root: &Path,
    r: &DatasetRef,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn Observer,
) -> Result<Ablation> {
    if config.task == Task::Distance {
        return Err(TrainError::Config {
            field: "task".into(),
            message: "the ablation compares classification accuracy: use species, direction, \
                      multi-species or multi-direction"
                .into(),
        });
    }
    if out.join("ablation.json").exists() {
        return Err(TrainError::Config {
            field: "out".into(),
            message: format!(
                "{} already holds an ablation; choose a new folder",
                out.display()
            ),
        });
    }
    let total = CHANNELS.len() + 1;
    progress.ablation_step("all channels", 1, total);
    let (record, full) = run::train_classifier(root, r, config, &out.join("all"), progress)?;
    let mut channels = Vec::with_capacity(CHANNELS.len());
    for (index, name) in CHANNELS.iter().enumerate() {
        progress.ablation_step(&format!("without {name}"), index + 2, total);
        let c = RunConfig {
            drop_channel: Some(index),
            ..config.clone()
        };
        let (_, m) =
            run::train_classifier(root, r, &c, &out.join(format!("without-{name}")), progress)?;
        channels.push(row(name, index, &full, &m));
    }
    channels.sort_by(|a, b| {
        b.accuracy_drop
            .total_cmp(&a.accuracy_drop)
            .then(a.index.cmp(&b.index))
    });
    let ablation = Ablation {
        dataset: record.manifest_id,
        task: config.task,
        model: config.model,
        seeds: config.seeds.clone(),
        accuracy: full.summary.accuracy,
        macro_f1: full.summary.macro_f1,
        channels,
    };
    json(&out.join("ablation.json"), &ablation)?;
    write(&out.join("ablation.md"), &report(&ablation))?;
    Ok(ablation)
}

fn row(name: &str, index: usize, full: &RunMetrics, without: &RunMetrics) -> ChannelDrop {
    let (f, w) = (&full.summary, &without.summary);
    ChannelDrop {
        channel: name.to_string(),
        index,
        accuracy: w.accuracy,
        macro_f1: w.macro_f1,
        accuracy_drop: f.accuracy.mean - w.accuracy.mean,
        macro_f1_drop: f.macro_f1.mean - w.macro_f1.mean,
    }
}

/// `ablation.md`: the full run, then a row per channel in the order of importance.
pub fn report(a: &Ablation) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Leave-one-channel-out ablation — {} {} on {}\n",
        a.model.label(),
        a.task.label(),
        a.dataset
    );
    let _ = writeln!(
        out,
        "Test scores (%, mean ± sample std over seeds {}). All channels: accuracy {}, macro F1 {}. \
         Drop = all channels minus without the channel (positive: the channel helped).\n",
        run::record::seed_list(&a.seeds),
        a.accuracy,
        a.macro_f1
    );
    let _ = writeln!(
        out,
        "| Channel left out | Acc (%) | Acc drop (pts) | F1 (%) | F1 drop (pts) |"
    );
    let _ = writeln!(out, "| --- | --- | --- | --- | --- |");
    for c in &a.channels {
        let _ = writeln!(
            out,
            "| {} | {} | {:+.2} | {} | {:+.2} |",
            c.channel,
            c.accuracy,
            c.accuracy_drop * 100.0,
            c.macro_f1,
            c.macro_f1_drop * 100.0
        );
    }
    out
}
