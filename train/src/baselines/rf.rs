//! The random-forest baseline: smartcore's `RandomForestClassifier` on the static features
//! (`features`). The paper gives no forest settings, so these are sklearn's defaults, which the
//! baseline most likely used: 100 trees, Gini, unlimited depth, `sqrt(features)` candidates per
//! split, bootstrap samples. The seed fixes the bootstrap and the split candidates. The distance
//! baseline is smartcore's `RandomForestRegressor` with the same settings, except that every
//! feature is a split candidate (sklearn's regressor default, `max_features = 1.0`).

use crate::{Result, TrainError};
use smartcore::ensemble::random_forest_classifier::{
    RandomForestClassifier, RandomForestClassifierParameters,
};
use smartcore::ensemble::random_forest_regressor::{
    RandomForestRegressor, RandomForestRegressorParameters,
};
use smartcore::linalg::basic::matrix::DenseMatrix;
use std::path::Path;

/// Forest settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RfConfig {
    /// Number of trees.
    pub trees: u16,
    /// Depth limit (`None`: grow until pure).
    pub max_depth: Option<u16>,
    /// Fewest samples in a leaf.
    pub min_samples_leaf: usize,
}

impl Default for RfConfig {
    fn default() -> Self {
        Self {
            trees: 100,
            max_depth: None,
            min_samples_leaf: 1,
        }
    }
}

/// A fitted forest.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct RandomForest {
    forest: RandomForestClassifier<f32, u32, DenseMatrix<f32>, Vec<u32>>,
    dim: usize,
}

fn failed(e: smartcore::error::Failed) -> TrainError {
    TrainError::Model {
        model: "random forest".into(),
        message: e.to_string(),
    }
}

fn matrix(x: &[f32], dim: usize) -> Result<DenseMatrix<f32>> {
    let rows = x.len().checked_div(dim).unwrap_or(0);
    DenseMatrix::new(rows, dim, x.to_vec(), false).map_err(failed)
}

fn save_json<T: serde::Serialize>(forest: &T, file: &Path) -> Result<()> {
    let text = serde_json::to_string(forest).map_err(|e| TrainError::Format {
        file: file.to_path_buf(),
        message: format!("writing the forest: {e}"),
    })?;
    crate::run::files::write_whole(file, text.as_bytes())
}

fn load_json<T: serde::de::DeserializeOwned>(file: &Path) -> Result<T> {
    let text = std::fs::read(file).map_err(|error| TrainError::Io {
        file: file.to_path_buf(),
        error,
    })?;
    serde_json::from_slice(&text).map_err(|e| TrainError::Format {
        file: file.to_path_buf(),
        message: format!("not a saved random forest: {e}"),
    })
}

impl RandomForest {
    /// Fits on `x` (`dim` features per row, row after row) with labels `y`.
    pub fn fit(x: &[f32], dim: usize, y: &[u8], config: &RfConfig, seed: u64) -> Result<Self> {
        let mut params = RandomForestClassifierParameters::default()
            .with_n_trees(config.trees)
            .with_min_samples_leaf(config.min_samples_leaf)
            .with_seed(seed);
        if let Some(d) = config.max_depth {
            params = params.with_max_depth(d);
        }
        let labels: Vec<u32> = y.iter().map(|&v| u32::from(v)).collect();
        let forest =
            RandomForestClassifier::fit(&matrix(x, dim)?, &labels, params).map_err(failed)?;
        Ok(Self { forest, dim })
    }

    /// Features per row.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Writes the forest to `file` (JSON).
    pub fn save(&self, file: &Path) -> Result<()> {
        save_json(self, file)
    }

    /// Reads a forest [`save`](Self::save) wrote; a damaged file is an error naming it.
    pub fn load(file: &Path) -> Result<Self> {
        load_json(file)
    }

    /// The predicted label of every row of `x`.
    pub fn predict(&self, x: &[f32]) -> Result<Vec<usize>> {
        if x.is_empty() {
            return Ok(Vec::new());
        }
        let p = self.forest.predict(&matrix(x, self.dim)?).map_err(failed)?;
        Ok(p.into_iter().map(|v| v as usize).collect())
    }
}

/// A fitted regression forest.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct RandomForestRegression {
    forest: RandomForestRegressor<f32, f32, DenseMatrix<f32>, Vec<f32>>,
    dim: usize,
}

impl RandomForestRegression {
    /// Fits on `x` (`dim` features per row, row after row) with targets `y`.
    pub fn fit(x: &[f32], dim: usize, y: &[f32], config: &RfConfig, seed: u64) -> Result<Self> {
        let mut params = RandomForestRegressorParameters::default()
            .with_n_trees(usize::from(config.trees))
            .with_min_samples_leaf(config.min_samples_leaf)
            .with_m(dim.max(1))
            .with_seed(seed);
        if let Some(d) = config.max_depth {
            params = params.with_max_depth(d);
        }
        let forest =
            RandomForestRegressor::fit(&matrix(x, dim)?, &y.to_vec(), params).map_err(failed)?;
        Ok(Self { forest, dim })
    }

    /// Writes the forest to `file` (JSON).
    pub fn save(&self, file: &Path) -> Result<()> {
        save_json(self, file)
    }

    /// Reads a forest [`save`](Self::save) wrote; a damaged file is an error naming it.
    pub fn load(file: &Path) -> Result<Self> {
        load_json(file)
    }

    /// The prediction for every row of `x`.
    pub fn predict(&self, x: &[f32]) -> Result<Vec<f32>> {
        if x.is_empty() {
            return Ok(Vec::new());
        }
        self.forest.predict(&matrix(x, self.dim)?).map_err(failed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_two_clusters_and_is_seeded() -> Result<()> {
        // Class 0 near (0, 0), class 1 near (5, 5), 20 points each.
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..40u8 {
            let c = i % 2;
            let jitter = f32::from(i) * 0.01;
            x.extend([f32::from(c) * 5.0 + jitter, f32::from(c) * 5.0 - jitter]);
            y.push(c);
        }
        let config = RfConfig {
            trees: 5,
            ..RfConfig::default()
        };
        let rf = RandomForest::fit(&x, 2, &y, &config, 860)?;
        assert_eq!(rf.predict(&[0.1, 0.1, 4.9, 5.2])?, vec![0, 1]);
        let again = RandomForest::fit(&x, 2, &y, &config, 860)?;
        assert_eq!(again.predict(&x)?, rf.predict(&x)?);
        Ok(())
    }

    #[test]
    fn a_saved_forest_loads_back_to_the_same_predictions() -> Result<()> {
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..30u8 {
            let c = i % 3;
            x.extend([f32::from(c) + f32::from(i) * 0.013, f32::from(i % 5)]);
            y.push(c);
        }
        let config = RfConfig {
            trees: 7,
            ..RfConfig::default()
        };
        let rf = RandomForest::fit(&x, 2, &y, &config, 6265)?;
        let tmp = tempfile::tempdir().map_err(|error| TrainError::Io {
            file: "tempdir".into(),
            error,
        })?;
        let file = tmp.path().join("model.rf.json");
        rf.save(&file)?;
        let back = RandomForest::load(&file)?;
        assert_eq!(back.dim(), 2);
        let probe: Vec<f32> = (0..40).map(|i| i as f32 * 0.07).collect();
        assert_eq!(back.predict(&probe)?, rf.predict(&probe)?);
        std::fs::write(&file, b"{\"forest\": 3").map_err(|error| TrainError::Io {
            file: file.clone(),
            error,
        })?;
        let Err(e) = RandomForest::load(&file) else {
            return Err(TrainError::Config {
                field: "test".into(),
                message: "a damaged forest file loaded".into(),
            });
        };
        assert!(e.to_string().contains("model.rf.json"), "{e}");
        assert!(e.to_string().contains("not a saved random forest"), "{e}");
        Ok(())
    }
}
