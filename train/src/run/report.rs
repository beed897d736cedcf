//! The Markdown reports of a run (`report.md`): the paper's Table 1 layout for the
//! classification tasks, its Table 2 layout for distance, each with per-seed rows and, for
//! classification, per-class scores, the confusion matrix and the plots.

use super::record::{DistanceMetrics, RunMetrics, RunRecord};
use crate::metrics::MeanStd;
use std::fmt::Write as _;

/// The best-epoch (counted from 1), epochs and training-rate cells of a seed's row; dashes for
/// a forest, which has no epochs.
pub(crate) fn epoch_cells(best_epoch: usize, epochs: usize, samples_per_s: f64) -> String {
    if epochs == 0 {
        "– | – | –".into()
    } else {
        format!("{} | {epochs} | {samples_per_s:.0}", best_epoch + 1)
    }
}

/// `report.md`: the paper's Table 1 layout (model | accuracy | macro P/R/F1, mean ± std in %),
/// then per seed, per class and the row-normalised confusion matrix summed over seeds.
pub fn classification(record: &RunRecord, metrics: &RunMetrics) -> String {
    let s = &metrics.summary;
    let c = &record.config;
    let task = c.task.label();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# {} — {} on {}\n",
        c.model.label(),
        task,
        record.manifest_id
    );
    let _ = writeln!(out, "{}.\n", record.dataset_line());
    let _ = writeln!(
        out,
        "## Test results (%, mean ± sample std over {} seed(s))\n",
        c.seeds.len()
    );
    let _ = writeln!(out, "| Method | Task | Acc (%) | P (%) | R (%) | F1 (%) |");
    let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- |");
    let _ = writeln!(
        out,
        "| {} | {} | {} | {} | {} | {} |\n",
        c.model.label(),
        task,
        s.accuracy,
        s.macro_precision,
        s.macro_recall,
        s.macro_f1
    );
    if let Some((c, share)) = s.confusion.majority() {
        let name = record.classes.get(c).map_or("?", String::as_str);
        let _ = writeln!(
            out,
            "Always guessing the test split's largest class (`{name}`) scores {:.2} %; \
             guessing uniformly, {:.2} %.\n",
            share * 100.0,
            100.0 / s.confusion.classes() as f64
        );
    }
    let _ = writeln!(out, "## Per seed\n");
    let _ = writeln!(
        out,
        "| Seed | Acc (%) | P (%) | R (%) | F1 (%) | Best epoch | Epochs | Train samples/s |"
    );
    let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- | --- | --- |");
    for r in &metrics.seeds {
        let t = &r.test;
        let _ = writeln!(
            out,
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {} |",
            r.seed,
            t.accuracy * 100.0,
            t.macro_precision * 100.0,
            t.macro_recall * 100.0,
            t.macro_f1 * 100.0,
            epoch_cells(r.best_epoch, r.epochs, r.samples_per_s)
        );
    }
    let _ = writeln!(out, "\n## Per class (%, mean ± std)\n");
    let _ = writeln!(out, "| Class | Precision | Recall | F1 |");
    let _ = writeln!(out, "| --- | --- | --- | --- |");
    for (i, name) in record.classes.iter().enumerate() {
        let get = |v: &Vec<MeanStd>| v.get(i).map(ToString::to_string).unwrap_or_default();
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} |",
            get(&s.precision),
            get(&s.recall),
            get(&s.f1)
        );
    }
    let _ = writeln!(
        out,
        "\n## Confusion matrix (% of each true class, summed over seeds; rows true, columns predicted)\n"
    );
    let _ = writeln!(
        out,
        "| true \\ predicted | {} |",
        record.classes.join(" | ")
    );
    let _ = writeln!(out, "| --- |{}", " --- |".repeat(record.classes.len()));
    for (name, row) in record.classes.iter().zip(s.confusion.row_normalised()) {
        let cells: Vec<String> = row.iter().map(|v| format!("{:.2}", v * 100.0)).collect();
        let _ = writeln!(out, "| {name} | {} |", cells.join(" | "));
    }
    out
}

/// `m ± s` with `digits` decimals (no percent scaling).
fn plain(v: &MeanStd, digits: usize) -> String {
    format!("{:.digits$} ± {:.digits$}", v.mean, v.std)
}

/// `report.md` of a distance run: the paper's Table 2 layout (one row per species: MAE, MSE,
/// RMSE, resolution ratio, mean ± sample std over seeds), then one row per species and seed.
pub fn distance(record: &RunRecord, metrics: &DistanceMetrics) -> String {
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

/// The report's plot section: the confusion matrix and each trained seed's curves.
pub fn plots(metrics: &RunMetrics) -> String {
    let mut out = String::from("\n## Plots\n\n![confusion](confusion.png)\n");
    for s in metrics.seeds.iter().filter(|s| s.epochs > 0) {
        out.push_str(&format!(
            "\n![seed {0} curves](seed-{0}/curves.png)\n",
            s.seed
        ));
    }
    out
}
