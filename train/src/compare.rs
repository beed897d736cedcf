//! Comparing two finished runs (the retraining case of DESIGN section 8: the model trained on a
//! new dataset version against the previous one).
//!
//! Two runs compare only when they predict the same thing (the same task, the same classes in
//! the same order), and only on what both were tested on: the test trials they share *with the
//! same recording* (the blake3 each run recorded from its manifest). Every other test trial is
//! dropped, with why (only in one run, or recorded again); with none left, or a run from before
//! per-trial results were kept, the comparison is refused ([`Incompatible`], every reason).
//! Each seed's scores are recomputed on the common trials from the per-trial test confusions
//! each run keeps.
//!
//! The verdict is on test accuracy, paired by seed: A's i-th seed with B's i-th (runs trained
//! with the same `--seeds` pair seed with seed), and the deliberately cautious rule [`RULE`]:
//! B beats A when the mean of the paired differences exceeds their sample standard deviation
//! (A beats B the other way round); anything closer is "no clear difference", and fewer than
//! two pairs give no verdict. Not here: reading the dataset, or printing (the
//! `scensory train compare` command renders [`Comparison`]).

use crate::Result;
use crate::metrics::{ClassMetrics, Confusion, MeanStd};
use crate::run::files::{METRICS_FILE, read_json, read_record};
use crate::run::{RunMetrics, RunRecord, SeedResult, Task};
use serde::Serialize;
use std::collections::BTreeSet;
use std::path::Path;

/// A run directory's `run.json` and `metrics.json`.
#[derive(Debug, Clone)]
pub struct FinishedRun {
    /// `run.json`.
    pub record: RunRecord,
    /// `metrics.json`.
    pub metrics: RunMetrics,
}

impl FinishedRun {
    /// Reads the run at `dir`.
    pub fn read(dir: &Path) -> Result<Self> {
        Ok(Self {
            record: read_record(dir)?,
            metrics: read_json(&dir.join(METRICS_FILE))?,
        })
    }
}

/// Why two runs cannot be compared (every reason found).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Incompatible {
    /// One line per difference that rules the comparison out.
    pub reasons: Vec<String>,
    /// The test trials each run has that the comparison could not use, with why.
    pub dropped: Vec<Dropped>,
}

/// A test trial left out of the comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dropped {
    /// Trial id.
    pub trial: String,
    /// Why: only in one run, or each scored another recording of it.
    pub why: DropReason,
}

/// Why a test trial is left out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// Only run A tested on it.
    OnlyInA,
    /// Only run B tested on it.
    OnlyInB,
    /// Both did, from different recordings (the trial was recorded again).
    Rerecorded,
}

impl DropReason {
    /// As printed.
    pub fn text(self) -> &'static str {
        match self {
            DropReason::OnlyInA => "only in A",
            DropReason::OnlyInB => "only in B",
            DropReason::Rerecorded => "a different recording in each",
        }
    }
}

/// One seed pair's accuracies on the common test trials.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pair {
    /// A's seed.
    pub seed_a: u64,
    /// B's seed.
    pub seed_b: u64,
    /// A's accuracy.
    pub a: f64,
    /// B's accuracy.
    pub b: f64,
    /// `b - a`.
    pub difference: f64,
}

/// One metric side by side.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// `accuracy`, `macro_precision`, `macro_recall` or `macro_f1`.
    pub metric: String,
    /// Run A over its seeds.
    pub a: MeanStd,
    /// Run B over its seeds.
    pub b: MeanStd,
    /// `b.mean - a.mean`.
    pub difference: f64,
}

/// What the accuracies say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The paired differences' mean exceeds their std, for B.
    BBeatsA,
    /// The paired differences' mean exceeds their std, for A.
    ABeatsB,
    /// The mean paired difference is within its std.
    NoClearDifference,
    /// Fewer than two seed pairs: no spread to judge by.
    TooFewSeeds,
}

impl Verdict {
    /// As printed.
    pub fn text(self) -> &'static str {
        match self {
            Verdict::BBeatsA => "B beats A",
            Verdict::ABeatsB => "A beats B",
            Verdict::NoClearDifference => "no clear difference",
            Verdict::TooFewSeeds => "no verdict: fewer than two seed pairs",
        }
    }
}

/// One side's identity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Side {
    /// `NAME@vN`.
    pub dataset: String,
    /// The dataset version.
    pub version: u32,
    /// The model's report name.
    pub model: String,
    /// The seeds.
    pub seeds: Vec<u64>,
    /// Test windows.
    pub test_windows: usize,
}

impl Side {
    fn of(r: &RunRecord) -> Self {
        Self {
            dataset: r.manifest_id.clone(),
            version: r.version,
            model: r.config.model.label().to_string(),
            seeds: r.config.seeds.clone(),
            test_windows: r.windows[2],
        }
    }
}

/// Two compatible runs side by side.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// The task both predict.
    pub task: Task,
    /// Run A.
    pub a: Side,
    /// Run B.
    pub b: Side,
    /// Whether the runs trained on different dataset versions (or datasets).
    pub different_versions: bool,
    /// The test trials both scored from the same recording: every number here is on them.
    pub common_trials: Vec<String>,
    /// Test windows of the common trials, in A and in B (equal unless the windows were cut
    /// differently).
    pub common_windows: [u64; 2],
    /// The test trials left out, with why.
    pub dropped: Vec<Dropped>,
    /// Accuracy, then macro precision, recall and F1, over seeds on the common trials.
    pub rows: Vec<Row>,
    /// The seed pairs the verdict is on.
    pub pairs: Vec<Pair>,
    /// On accuracy.
    pub verdict: Verdict,
    /// The rule the verdict follows, in words.
    pub rule: String,
}

/// The verdict rule, in words (also in `--help` and the README).
pub const RULE: &str = "on the test trials both runs scored from the same recording, seeds paired \
     in order (A's i-th with B's i-th): B beats A when the mean of the paired accuracy \
     differences B - A exceeds their sample std, A beats B the other way round, otherwise no \
     clear difference; no verdict with fewer than two pairs";

/// The verdict on the paired accuracy differences `b - a`.
pub fn verdict(differences: &[f64]) -> Verdict {
    if differences.len() < 2 {
        return Verdict::TooFewSeeds;
    }
    let d = MeanStd::of(differences);
    if d.mean > d.std {
        Verdict::BBeatsA
    } else if -d.mean > d.std {
        Verdict::ABeatsB
    } else {
        Verdict::NoClearDifference
    }
}

/// The test trials the runs share with the same recording, and the others with why.
fn common_trials(ra: &RunRecord, rb: &RunRecord) -> (Vec<String>, Vec<Dropped>) {
    let ta: BTreeSet<&String> = ra.test_trials.iter().collect();
    let tb: BTreeSet<&String> = rb.test_trials.iter().collect();
    let mut common = Vec::new();
    let mut dropped = Vec::new();
    let drop = |trial: &String, why| Dropped {
        trial: trial.clone(),
        why,
    };
    for t in ta.union(&tb) {
        let why = match (ta.contains(t), tb.contains(t)) {
            (true, false) => DropReason::OnlyInA,
            (false, true) => DropReason::OnlyInB,
            _ => match (ra.test_recordings.get(*t), rb.test_recordings.get(*t)) {
                (Some(x), Some(y)) if x == y => {
                    common.push(t.to_string());
                    continue;
                }
                _ => DropReason::Rerecorded,
            },
        };
        dropped.push(drop(t, why));
    }
    (common, dropped)
}

/// A seed's test metrics on `trials` alone, from its per-trial confusions.
fn on_trials(r: &SeedResult, trials: &[String], k: usize) -> (ClassMetrics, u64) {
    let mut c = Confusion::new(k);
    for t in trials {
        if let Some(add) = r.test_trials.get(t) {
            for (row, a) in c.counts.iter_mut().zip(&add.counts) {
                for (cell, v) in row.iter_mut().zip(a) {
                    *cell += v;
                }
            }
        }
    }
    let n = c.counts.iter().flatten().sum();
    (ClassMetrics::from_confusion(c), n)
}

/// Compares run B with run A on their common test trials, or says why they cannot be compared.
pub fn compare(a: &FinishedRun, b: &FinishedRun) -> std::result::Result<Comparison, Incompatible> {
    let (ra, rb) = (&a.record, &b.record);
    let mut reasons = Vec::new();
    if ra.config.task != rb.config.task {
        reasons.push(format!(
            "the tasks differ: A predicts {:?}, B {:?}",
            ra.config.task, rb.config.task
        ));
    }
    if ra.classes != rb.classes {
        reasons.push(format!(
            "the classes differ: A has [{}], B [{}]",
            ra.classes.join(", "),
            rb.classes.join(", ")
        ));
    }
    for (name, run) in [("A", a), ("B", b)] {
        let has = |r: &SeedResult| !r.test_trials.is_empty();
        if run.record.test_recordings.is_empty() || !run.metrics.seeds.iter().all(has) {
            reasons.push(format!(
                "run {name} keeps no per-trial test results or recording hashes (a run from \
                 before they were recorded): train it again"
            ));
        }
    }
    let (common, dropped) = common_trials(ra, rb);
    if common.is_empty() {
        reasons.push(
            "no test trial was scored by both runs from the same recording (each left out is \
             listed with why)"
                .into(),
        );
    }
    if !reasons.is_empty() {
        return Err(Incompatible { reasons, dropped });
    }
    let k = ra.classes.len();
    let scored = |run: &FinishedRun| -> (Vec<ClassMetrics>, u64) {
        let all: Vec<(ClassMetrics, u64)> = run
            .metrics
            .seeds
            .iter()
            .map(|r| on_trials(r, &common, k))
            .collect();
        let windows = all.first().map_or(0, |(_, n)| *n);
        (all.into_iter().map(|(m, _)| m).collect(), windows)
    };
    let ((ma, wa), (mb, wb)) = (scored(a), scored(b));
    let over = |ms: &[ClassMetrics], f: &dyn Fn(&ClassMetrics) -> f64| {
        MeanStd::of(&ms.iter().map(f).collect::<Vec<_>>())
    };
    let row = |metric: &str, f: &dyn Fn(&ClassMetrics) -> f64| {
        let (x, y) = (over(&ma, f), over(&mb, f));
        Row {
            metric: metric.into(),
            a: x,
            b: y,
            difference: y.mean - x.mean,
        }
    };
    let rows = vec![
        row("accuracy", &|m| m.accuracy),
        row("macro_precision", &|m| m.macro_precision),
        row("macro_recall", &|m| m.macro_recall),
        row("macro_f1", &|m| m.macro_f1),
    ];
    let pairs: Vec<Pair> = a
        .metrics
        .seeds
        .iter()
        .zip(&ma)
        .zip(b.metrics.seeds.iter().zip(&mb))
        .map(|((sa, xa), (sb, xb))| Pair {
            seed_a: sa.seed,
            seed_b: sb.seed,
            a: xa.accuracy,
            b: xb.accuracy,
            difference: xb.accuracy - xa.accuracy,
        })
        .collect();
    let differences: Vec<f64> = pairs.iter().map(|p| p.difference).collect();
    Ok(Comparison {
        task: ra.config.task,
        a: Side::of(ra),
        b: Side::of(rb),
        different_versions: ra.manifest_id != rb.manifest_id,
        common_trials: common,
        common_windows: [wa, wb],
        dropped,
        rows,
        verdict: verdict(&differences),
        pairs,
        rule: RULE.into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paired_verdict_needs_a_mean_difference_beyond_its_spread() {
        // Differences 0.04, 0.05, 0.06: mean 0.05 against std 0.01: B beats A.
        assert_eq!(verdict(&[0.04, 0.05, 0.06]), Verdict::BBeatsA);
        assert_eq!(verdict(&[-0.04, -0.05, -0.06]), Verdict::ABeatsB);
        // Mean 0.01 against std 0.1: no clear difference.
        assert_eq!(verdict(&[0.11, -0.09]), Verdict::NoClearDifference);
        // Identical runs: differences of zero, no clear difference.
        assert_eq!(verdict(&[0.0, 0.0]), Verdict::NoClearDifference);
        // One pair: no spread, no verdict, however large the gap.
        assert_eq!(verdict(&[0.4]), Verdict::TooFewSeeds);
    }
}
