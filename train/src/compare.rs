//! Comparing two finished runs (the retraining case of DESIGN section 8: the model trained on a
//! new dataset version against the previous one, on the same sticky test trials).
//!
//! Two runs compare only when they predict the same thing: the same task, the same classes in
//! the same order and the same test trials. Anything else is an [`Incompatible`] listing every
//! reason (the trials only in one run by name). The dataset versions, models and seeds may differ
//! and are reported.
//!
//! The verdict is on test accuracy, the headline number, with a deliberately cautious rule:
//! B beats A when B's mean accuracy over seeds exceeds A's by more than the sum of the two
//! sample standard deviations (and A beats B the other way round); anything closer is "no clear
//! difference". A run with fewer than two seeds has no spread to judge by, so the verdict is then
//! "too few seeds". Not here: reading the dataset, or printing (the `scensory train compare`
//! command renders [`Comparison`]).

use crate::Result;
use crate::metrics::MeanStd;
use crate::run::files::{METRICS_FILE, read_json, read_record};
use crate::run::{RunMetrics, RunRecord, Task};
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
    /// Test trials only in run A.
    pub only_in_a: Vec<String>,
    /// Test trials only in run B.
    pub only_in_b: Vec<String>,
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
    /// B's mean accuracy is higher by more than the two stds together.
    BBeatsA,
    /// A's mean accuracy is higher by more than the two stds together.
    ABeatsB,
    /// The means are closer than the two stds together.
    NoClearDifference,
    /// A run has fewer than two seeds: no spread to judge by.
    TooFewSeeds,
}

impl Verdict {
    /// As printed.
    pub fn text(self) -> &'static str {
        match self {
            Verdict::BBeatsA => "B beats A",
            Verdict::ABeatsB => "A beats B",
            Verdict::NoClearDifference => "no clear difference",
            Verdict::TooFewSeeds => "no verdict: a run has fewer than two seeds",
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
    /// Accuracy, then macro precision, recall and F1.
    pub rows: Vec<Row>,
    /// On accuracy.
    pub verdict: Verdict,
    /// The rule the verdict follows, in words.
    pub rule: String,
}

/// The verdict rule, in words (also in `--help` and the README).
pub const RULE: &str = "B beats A when mean accuracy(B) - mean accuracy(A) > std(A) + std(B) \
     (sample stds over seeds), A beats B the other way round, otherwise no clear difference; \
     no verdict with fewer than two seeds in a run";

/// The verdict on two accuracies.
pub fn verdict(a: &MeanStd, a_seeds: usize, b: &MeanStd, b_seeds: usize) -> Verdict {
    if a_seeds < 2 || b_seeds < 2 {
        return Verdict::TooFewSeeds;
    }
    let margin = a.std + b.std;
    let d = b.mean - a.mean;
    if d > margin {
        Verdict::BBeatsA
    } else if -d > margin {
        Verdict::ABeatsB
    } else {
        Verdict::NoClearDifference
    }
}

/// Compares run B with run A, or says why they cannot be compared.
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
    let ta: BTreeSet<&String> = ra.test_trials.iter().collect();
    let tb: BTreeSet<&String> = rb.test_trials.iter().collect();
    let only_in_a: Vec<String> = ta.difference(&tb).map(|s| s.to_string()).collect();
    let only_in_b: Vec<String> = tb.difference(&ta).map(|s| s.to_string()).collect();
    if !only_in_a.is_empty() || !only_in_b.is_empty() {
        let list = |v: &[String]| {
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        reasons.push(format!(
            "the test trials differ: only in A: {}; only in B: {}",
            list(&only_in_a),
            list(&only_in_b)
        ));
    }
    if !reasons.is_empty() {
        return Err(Incompatible {
            reasons,
            only_in_a,
            only_in_b,
        });
    }
    let (sa, sb) = (&a.metrics.summary, &b.metrics.summary);
    let row = |metric: &str, x: &MeanStd, y: &MeanStd| Row {
        metric: metric.into(),
        a: *x,
        b: *y,
        difference: y.mean - x.mean,
    };
    let rows = vec![
        row("accuracy", &sa.accuracy, &sb.accuracy),
        row("macro_precision", &sa.macro_precision, &sb.macro_precision),
        row("macro_recall", &sa.macro_recall, &sb.macro_recall),
        row("macro_f1", &sa.macro_f1, &sb.macro_f1),
    ];
    Ok(Comparison {
        task: ra.config.task,
        a: Side::of(ra),
        b: Side::of(rb),
        different_versions: ra.manifest_id != rb.manifest_id,
        rows,
        verdict: verdict(
            &sa.accuracy,
            a.metrics.seeds.len(),
            &sb.accuracy,
            b.metrics.seeds.len(),
        ),
        rule: RULE.into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(mean: f64, std: f64) -> MeanStd {
        MeanStd { mean, std }
    }

    #[test]
    fn the_verdict_needs_a_gap_wider_than_both_spreads() {
        // Gap 0.05 against stds 0.01 + 0.02 = 0.03: B beats A; reversed, A beats B.
        assert_eq!(
            verdict(&ms(0.80, 0.01), 5, &ms(0.85, 0.02), 5),
            Verdict::BBeatsA
        );
        assert_eq!(
            verdict(&ms(0.85, 0.02), 5, &ms(0.80, 0.01), 5),
            Verdict::ABeatsB
        );
        // Gap 0.02 against 0.03: no clear difference.
        assert_eq!(
            verdict(&ms(0.80, 0.01), 5, &ms(0.82, 0.02), 5),
            Verdict::NoClearDifference
        );
        // One seed: no spread, no verdict, however large the gap.
        assert_eq!(
            verdict(&ms(0.5, 0.0), 1, &ms(0.9, 0.0), 5),
            Verdict::TooFewSeeds
        );
    }
}
