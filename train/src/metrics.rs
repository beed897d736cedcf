//! Evaluation metrics: the confusion matrix and what is read off it (accuracy, per-class and
//! macro precision/recall/F1, the row-normalised matrix), the regression errors (MAE, MSE, RMSE
//! and the paper's resolution ratio), and mean ± std over seeds.
//!
//! Conventions (sklearn's, which the reference evaluation used): a ratio whose denominator is
//! zero (precision of a class never predicted, recall of a class absent from the truth, F1 when
//! both are zero) is 0; the macro averages are unweighted means over every class, present or
//! not; a confusion row with no windows normalises to zeros. The spread over seeds is the
//! *sample* standard deviation (n - 1 in the denominator); it is 0 for a single seed. This is not
//! what the reference evaluators printed (np.std, n in the denominator), so a paper number with
//! five seeds reads about 11 % (sqrt(5/4)) smaller there than here.
//!
//! Not here: producing predictions (see `fit`) or writing reports (see `run`).

use serde::{Deserialize, Serialize};

/// The plate radius of the paper's Petri dishes (90 mm diameter), the unit of the resolution
/// ratio.
pub const PLATE_RADIUS_M: f64 = 0.045;

/// Counts of (true class, predicted class) pairs; row = truth, column = prediction.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Rows of counts: `counts[truth][prediction]`.
    pub counts: Vec<Vec<u64>>,
}

/// 0 when `den` is 0 (the convention above).
fn ratio(num: f64, den: f64) -> f64 {
    if den == 0.0 { 0.0 } else { num / den }
}

impl Confusion {
    /// A zero matrix for `classes` classes.
    pub fn new(classes: usize) -> Self {
        Self {
            counts: vec![vec![0; classes]; classes],
        }
    }

    /// The matrix of `truth` against `predicted` (pairs with a label `>= classes` are ignored;
    /// the callers only produce labels below it).
    pub fn from_labels(classes: usize, truth: &[usize], predicted: &[usize]) -> Self {
        let mut m = Self::new(classes);
        for (&t, &p) in truth.iter().zip(predicted) {
            if let Some(cell) = m.counts.get_mut(t).and_then(|row| row.get_mut(p)) {
                *cell += 1;
            }
        }
        m
    }

    /// Number of classes.
    pub fn classes(&self) -> usize {
        self.counts.len()
    }

    /// All counted windows.
    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().sum()
    }

    fn diagonal(&self, c: usize) -> f64 {
        self.counts
            .get(c)
            .and_then(|r| r.get(c))
            .copied()
            .unwrap_or(0) as f64
    }

    fn row_sum(&self, c: usize) -> f64 {
        self.counts.get(c).map_or(0, |r| r.iter().sum::<u64>()) as f64
    }

    fn column_sum(&self, c: usize) -> f64 {
        self.counts
            .iter()
            .map(|r| r.get(c).copied().unwrap_or(0))
            .sum::<u64>() as f64
    }

    /// Correct / all (0 for an empty matrix).
    pub fn accuracy(&self) -> f64 {
        let correct: f64 = (0..self.classes()).map(|c| self.diagonal(c)).sum();
        ratio(correct, self.total() as f64)
    }

    /// The most common true class and its share of the windows: the accuracy of always
    /// guessing it, the floor a model must beat on an unbalanced split (`None` when empty).
    /// Ties go to the first class.
    pub fn majority(&self) -> Option<(usize, f64)> {
        (0..self.classes())
            .map(|c| (c, self.row_sum(c)))
            .fold(None, |best: Option<(usize, f64)>, (c, n)| match best {
                Some((_, m)) if m >= n => best,
                _ => Some((c, n)),
            })
            .filter(|_| self.total() > 0)
            .map(|(c, n)| (c, ratio(n, self.total() as f64)))
    }

    /// Precision of class `c`: TP / (TP + FP), the diagonal over the column.
    pub fn precision(&self, c: usize) -> f64 {
        ratio(self.diagonal(c), self.column_sum(c))
    }

    /// Recall of class `c`: TP / (TP + FN), the diagonal over the row.
    pub fn recall(&self, c: usize) -> f64 {
        ratio(self.diagonal(c), self.row_sum(c))
    }

    /// F1 of class `c`: the harmonic mean of its precision and recall.
    pub fn f1(&self, c: usize) -> f64 {
        let (p, r) = (self.precision(c), self.recall(c));
        ratio(2.0 * p * r, p + r)
    }

    fn macro_of(&self, f: impl Fn(usize) -> f64) -> f64 {
        ratio((0..self.classes()).map(f).sum(), self.classes() as f64)
    }

    /// Unweighted mean of the per-class precisions.
    pub fn macro_precision(&self) -> f64 {
        self.macro_of(|c| self.precision(c))
    }

    /// Unweighted mean of the per-class recalls.
    pub fn macro_recall(&self) -> f64 {
        self.macro_of(|c| self.recall(c))
    }

    /// Unweighted mean of the per-class F1 scores (sklearn's macro F1, not the F1 of the macro
    /// precision and recall).
    pub fn macro_f1(&self) -> f64 {
        self.macro_of(|c| self.f1(c))
    }

    /// Each row divided by its sum (the recall per true class along the diagonal); empty rows
    /// stay zero.
    pub fn row_normalised(&self) -> Vec<Vec<f64>> {
        (0..self.classes())
            .map(|t| {
                let sum = self.row_sum(t);
                self.counts
                    .get(t)
                    .map(|r| r.iter().map(|&v| ratio(v as f64, sum)).collect())
                    .unwrap_or_default()
            })
            .collect()
    }
}

/// What a classifier scored on one split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassMetrics {
    /// Fraction correct.
    pub accuracy: f64,
    /// Per-class precision, in label order.
    pub precision: Vec<f64>,
    /// Per-class recall, in label order.
    pub recall: Vec<f64>,
    /// Per-class F1, in label order.
    pub f1: Vec<f64>,
    /// Macro precision.
    pub macro_precision: f64,
    /// Macro recall.
    pub macro_recall: f64,
    /// Macro F1.
    pub macro_f1: f64,
    /// The confusion counts.
    pub confusion: Confusion,
    /// The row-normalised confusion matrix.
    pub confusion_normalised: Vec<Vec<f64>>,
}

impl ClassMetrics {
    /// Everything read off `m`.
    pub fn from_confusion(m: Confusion) -> Self {
        let k = m.classes();
        Self {
            accuracy: m.accuracy(),
            precision: (0..k).map(|c| m.precision(c)).collect(),
            recall: (0..k).map(|c| m.recall(c)).collect(),
            f1: (0..k).map(|c| m.f1(c)).collect(),
            macro_precision: m.macro_precision(),
            macro_recall: m.macro_recall(),
            macro_f1: m.macro_f1(),
            confusion_normalised: m.row_normalised(),
            confusion: m,
        }
    }
}

/// Regression errors (metres for distance).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RegressionMetrics {
    /// Mean absolute error.
    pub mae: f64,
    /// Mean squared error.
    pub mse: f64,
    /// Root mean squared error.
    pub rmse: f64,
    /// [`PLATE_RADIUS_M`] / MAE (the paper's source-size-normalised resolution ratio; the
    /// reference code has no such metric). Infinite for a perfect regressor.
    pub resolution_ratio: f64,
}

impl RegressionMetrics {
    /// Errors of `predicted` against `truth` (all zero when there are no pairs).
    pub fn new(truth: &[f64], predicted: &[f64]) -> Self {
        let n = truth.len().min(predicted.len());
        let (mut abs, mut sq) = (0.0, 0.0);
        for (t, p) in truth.iter().zip(predicted) {
            abs += (p - t).abs();
            sq += (p - t) * (p - t);
        }
        let mae = ratio(abs, n as f64);
        let mse = ratio(sq, n as f64);
        Self {
            mae,
            mse,
            rmse: mse.sqrt(),
            resolution_ratio: PLATE_RADIUS_M / mae,
        }
    }
}

/// Mean and sample standard deviation of one number over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (n - 1); 0 for fewer than two values.
    pub std: f64,
}

impl MeanStd {
    /// Over `values` (mean 0 when empty).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len() as f64;
        let mean = ratio(values.iter().sum(), n);
        let std = if values.len() < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        Self { mean, std }
    }
}

impl std::fmt::Display for MeanStd {
    /// As percentages with two decimals: `69.94 ± 1.20`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.2} ± {:.2}", self.mean * 100.0, self.std * 100.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    /// Three classes, 10 windows:
    ///
    /// ```text
    ///            pred 0  pred 1  pred 2   row sum
    /// true 0       3       1       0        4
    /// true 1       1       2       1        4
    /// true 2       0       0       2        2
    /// col sum      4       3       3       10
    /// ```
    fn three() -> Confusion {
        let truth = [0, 0, 0, 0, 1, 1, 1, 1, 2, 2];
        let pred = [0, 0, 0, 1, 0, 1, 1, 2, 2, 2];
        Confusion::from_labels(3, &truth, &pred)
    }

    #[test]
    fn counts_land_in_truth_rows_and_prediction_columns() {
        assert_eq!(
            three().counts,
            vec![vec![3, 1, 0], vec![1, 2, 1], vec![0, 0, 2]]
        );
        assert_eq!(three().total(), 10);
    }

    #[test]
    fn accuracy_precision_recall_f1_by_hand() {
        let m = three();
        // Diagonal 3 + 2 + 2 = 7 of 10.
        close(m.accuracy(), 0.7);
        // Precision = diagonal / column sum: 3/4, 2/3, 2/3.
        close(m.precision(0), 0.75);
        close(m.precision(1), 2.0 / 3.0);
        close(m.precision(2), 2.0 / 3.0);
        // Recall = diagonal / row sum: 3/4, 2/4, 2/2.
        close(m.recall(0), 0.75);
        close(m.recall(1), 0.5);
        close(m.recall(2), 1.0);
        // F1 = 2pr/(p+r): class 0: 0.75; class 1: 2(2/3)(1/2)/(2/3+1/2) = (2/3)/(7/6) = 4/7;
        // class 2: 2(2/3)(1)/(5/3) = 4/5.
        close(m.f1(0), 0.75);
        close(m.f1(1), 4.0 / 7.0);
        close(m.f1(2), 0.8);
        // Macro: (3/4 + 2/3 + 2/3)/3 = 25/36; (3/4 + 1/2 + 1)/3 = 3/4;
        // (3/4 + 4/7 + 4/5)/3 = (105 + 80 + 112)/140/3 = 297/420.
        close(m.macro_precision(), 25.0 / 36.0);
        close(m.macro_recall(), 0.75);
        close(m.macro_f1(), 297.0 / 420.0);
    }

    #[test]
    fn the_majority_class_is_the_largest_row_and_ties_go_first() {
        // Rows sum to 4, 4, 2: classes 0 and 1 tie, so class 0, with 4 of 10.
        let (c, share) = three().majority().unwrap();
        assert_eq!(c, 0);
        close(share, 0.4);
        // Truth 2, 2, 2, 0: class 2 with 3 of 4, whatever was predicted.
        let m = Confusion::from_labels(3, &[2, 2, 2, 0], &[0, 0, 1, 1]);
        assert_eq!(m.majority().map(|(c, _)| c), Some(2));
        close(m.majority().unwrap().1, 0.75);
        assert_eq!(Confusion::new(3).majority(), None);
    }

    #[test]
    fn row_normalised_divides_by_the_true_count() {
        let n = three().row_normalised();
        assert_eq!(n[0], vec![0.75, 0.25, 0.0]);
        assert_eq!(n[1], vec![0.25, 0.5, 0.25]);
        assert_eq!(n[2], vec![0.0, 0.0, 1.0]);
    }

    /// Class 2 never occurs and is never predicted:
    ///
    /// ```text
    ///            pred 0  pred 1  pred 2
    /// true 0       2       0       0
    /// true 1       1       1       0
    /// true 2       0       0       0
    /// ```
    #[test]
    fn undefined_ratios_are_zero_and_still_count_in_the_macro_mean() {
        let m = Confusion::from_labels(3, &[0, 0, 1, 1], &[0, 0, 0, 1]);
        // Class 2: 0/0 precision, 0/0 recall, hence F1 0.
        close(m.precision(2), 0.0);
        close(m.recall(2), 0.0);
        close(m.f1(2), 0.0);
        // Class 0: p = 2/3, r = 1; class 1: p = 1, r = 1/2.
        // Macro precision (2/3 + 1 + 0)/3 = 5/9; macro recall (1 + 1/2 + 0)/3 = 1/2.
        close(m.macro_precision(), 5.0 / 9.0);
        close(m.macro_recall(), 0.5);
        // F1: class 0 = 2(2/3)/(5/3) = 4/5, class 1 = 2(1/2)/(3/2) = 2/3; macro (4/5+2/3)/3 = 22/45.
        close(m.macro_f1(), 22.0 / 45.0);
        assert_eq!(m.row_normalised()[2], vec![0.0, 0.0, 0.0]);
        close(Confusion::new(2).accuracy(), 0.0);
    }

    #[test]
    fn class_metrics_collect_the_same_numbers() {
        let c = ClassMetrics::from_confusion(three());
        close(c.accuracy, 0.7);
        assert_eq!(c.recall, vec![0.75, 0.5, 1.0]);
        close(c.macro_f1, 297.0 / 420.0);
    }

    #[test]
    fn regression_errors_by_hand() {
        // Errors: +0.1, -0.2, 0.0 -> MAE 0.3/3 = 0.1, MSE (0.01 + 0.04)/3 = 1/60.
        let r = RegressionMetrics::new(&[0.5, 0.3, 0.2], &[0.6, 0.1, 0.2]);
        close(r.mae, 0.1);
        close(r.mse, 0.05 / 3.0);
        close(r.rmse, (0.05f64 / 3.0).sqrt());
        // 0.045 / 0.1.
        close(r.resolution_ratio, 0.45);
    }

    #[test]
    fn mean_and_sample_std() {
        // Mean 2.5; squared deviations 2.25, 0.25, 0.25, 2.25 sum to 5; 5/(4-1) = 5/3.
        let m = MeanStd::of(&[1.0, 2.0, 3.0, 4.0]);
        close(m.mean, 2.5);
        close(m.std, (5.0f64 / 3.0).sqrt());
        assert_eq!(
            MeanStd::of(&[0.7]),
            MeanStd {
                mean: 0.7,
                std: 0.0
            }
        );
        assert_eq!(
            MeanStd {
                mean: 0.6994,
                std: 0.012
            }
            .to_string(),
            "69.94 ± 1.20"
        );
    }
}
