//! Per-channel scalers of a window table (the manifest's `scalers`): the record training
//! reads ([`Scaler`]) and its running fit over the training rows ([`Stats`]), merged pairwise
//! in a fixed order so that the result does not depend on how trials were scheduled.

use super::table::FEATURES;
use serde::{Deserialize, Serialize};

/// Running per-channel statistics (Welford, merged pairwise in a fixed order, so the result
/// does not depend on how trials were scheduled).
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    count: u64,
    min: [f64; FEATURES],
    max: [f64; FEATURES],
    mean: [f64; FEATURES],
    m2: [f64; FEATURES],
}

impl Default for Stats {
    fn default() -> Self {
        Self {
            count: 0,
            min: [f64::INFINITY; FEATURES],
            max: [f64::NEG_INFINITY; FEATURES],
            mean: [0.0; FEATURES],
            m2: [0.0; FEATURES],
        }
    }
}

impl Stats {
    /// Adds one time step of one array (9 channels).
    pub fn push(&mut self, row: &[f32]) {
        self.count += 1;
        let n = self.count as f64;
        for (c, &v) in row.iter().take(FEATURES).enumerate() {
            let v = f64::from(v);
            self.min[c] = self.min[c].min(v);
            self.max[c] = self.max[c].max(v);
            let d = v - self.mean[c];
            self.mean[c] += d / n;
            self.m2[c] += d * (v - self.mean[c]);
        }
    }

    /// Folds `other` in (Chan et al.'s pairwise update).
    pub fn merge(&mut self, other: &Stats) {
        if other.count == 0 {
            return;
        }
        let (na, nb) = (self.count as f64, other.count as f64);
        let n = na + nb;
        for c in 0..FEATURES {
            let d = other.mean[c] - self.mean[c];
            self.mean[c] += d * nb / n;
            self.m2[c] += other.m2[c] + d * d * na * nb / n;
            self.min[c] = self.min[c].min(other.min[c]);
            self.max[c] = self.max[c].max(other.max[c]);
        }
        self.count += other.count;
    }

    /// The fitted scaler (`None` without rows).
    pub fn scaler(&self) -> Option<Scaler> {
        (self.count > 0).then(|| Scaler {
            count: self.count,
            min: self.min.to_vec(),
            max: self.max.to_vec(),
            mean: self.mean.to_vec(),
            std: self
                .m2
                .iter()
                .map(|m| (m / self.count as f64).sqrt())
                .collect(),
        })
    }
}

/// Per-channel scalers fitted on a table's training rows (every time step, and every array for
/// multi-array windows): min-max (`(x - min) / (max - min)`) and standard (`(x - mean) / std`,
/// population std). The stored features are not scaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scaler {
    /// Time steps seen.
    pub count: u64,
    /// Per channel minimum.
    pub min: Vec<f64>,
    /// Per channel maximum.
    pub max: Vec<f64>,
    /// Per channel mean.
    pub mean: Vec<f64>,
    /// Per channel population standard deviation.
    pub std: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_statistics_equal_one_pass() {
        let rows: Vec<[f32; 9]> = (0..50)
            .map(|i| std::array::from_fn(|c| ((i * 7 + c * 3) % 11) as f32 * 0.5 - c as f32))
            .collect();
        let mut all = Stats::default();
        rows.iter().for_each(|r| all.push(r));
        let (mut a, mut b) = (Stats::default(), Stats::default());
        rows[..17].iter().for_each(|r| a.push(r));
        rows[17..].iter().for_each(|r| b.push(r));
        a.merge(&b);
        let (Some(x), Some(y)) = (all.scaler(), a.scaler()) else {
            panic!("no rows");
        };
        assert_eq!(x.count, 50);
        assert_eq!((x.min.clone(), x.max.clone()), (y.min, y.max));
        for c in 0..9 {
            let col: Vec<f64> = rows.iter().map(|r| f64::from(r[c])).collect();
            let mean = col.iter().sum::<f64>() / 50.0;
            let std = (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 50.0).sqrt();
            assert!((x.mean[c] - mean).abs() < 1e-12 && (y.mean[c] - mean).abs() < 1e-12);
            assert!((x.std[c] - std).abs() < 1e-12 && (y.std[c] - std).abs() < 1e-12);
        }
        assert_eq!(Stats::default().scaler(), None);
    }
}
