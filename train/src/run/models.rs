//! The model a run's config names: which burn module (or the forest) a task and model kind
//! train, built for the windows' shape, and the inputs it takes (the scaled windows, or their
//! static features). Training builds models through it and `predict` rebuilds them to load
//! their weights, so the two cannot disagree.

use super::config::{ModelKind, RunConfig, Sizes, Task};
use crate::data::Shape;
use crate::features::{self, each_window, static_features, textured_features};
use crate::models::Classifier;
use crate::models::direction::DirectionConfig;
use crate::models::distance::DistanceConfig;
use crate::models::drosophila::DrosophilaConfig;
use crate::models::mlp::MlpConfig;
use crate::models::multi::{MultiDirectionConfig, MultiSpeciesConfig};
use crate::models::species::SpeciesConfig;
use crate::{Result, TrainError};
use burn::prelude::*;

/// The model inputs of windows of `shape`: the scaled windows, or their static features (for
/// a multi-array window, those of every array's channels), with their texture for the textured
/// forest.
pub(crate) fn inputs(windows: &[f32], shape: Shape, model: ModelKind) -> (Vec<f32>, usize) {
    let (len, channels) = (shape.values(), shape.per_step());
    match model {
        ModelKind::Scensory | ModelKind::Drosophila => (windows.to_vec(), len),
        ModelKind::Mlp | ModelKind::Rf => (
            each_window(windows, len, channels, static_features),
            features::PER_CHANNEL * channels,
        ),
        ModelKind::RfTextured => (
            each_window(windows, len, channels, textured_features),
            (features::PER_CHANNEL + features::TEXTURE_PER_CHANNEL) * channels,
        ),
    }
}

/// What to do with a run's burn classifier once it is built (train it, or load weights into
/// it and apply it). A visitor, since every model is its own type.
pub trait WithClassifier {
    /// What it gives.
    type Out;
    /// Called with the model's initialiser and its input width.
    fn with<M: Classifier + 'static>(
        self,
        init: impl FnOnce(&Device) -> M,
        dim: usize,
    ) -> Self::Out;
}

/// Builds the burn classifier a run of `config` trains on windows of `shape` with `classes`
/// classes and hands it to `f`; `None` for the forest, and an error for distance (its
/// regressors are built by the distance run).
pub fn with_classifier<F: WithClassifier>(
    config: &RunConfig,
    shape: Shape,
    classes: usize,
    f: F,
) -> Result<Option<F::Out>> {
    let sz = &config.sizes;
    let k = classes;
    let (_, dim) = inputs(&[], shape, config.model);
    let out = match (config.model, config.task) {
        (_, Task::Distance) => {
            return Err(TrainError::Config {
                field: "task".into(),
                message:
                    "distance is a regression task: its regressors are built by the distance run"
                        .into(),
            });
        }
        (ModelKind::Rf | ModelKind::RfTextured, _) => return Ok(None),
        (ModelKind::Mlp, _) => {
            let c = MlpConfig::new(dim, k).with_hidden(sz.hidden);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Drosophila, _) => {
            let c = DrosophilaConfig::new(k)
                .with_steps(shape.steps)
                .with_channels(shape.per_step())
                .with_glomeruli(sz.hidden);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Scensory, Task::Species) => {
            let c = species_config(sz, k, shape.steps, shape.channels);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Scensory, Task::Direction) => {
            let c = DirectionConfig::new()
                .with_classes(k)
                .with_hidden(sz.hidden)
                .with_heads(sz.heads)
                .with_layers(sz.lstm_layers)
                .with_steps(shape.steps)
                .with_channels(shape.channels);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Scensory, Task::MultiSpecies) => {
            let c = MultiSpeciesConfig::new(k)
                .with_arrays(shape.arrays)
                .with_steps(shape.steps)
                .with_channels(shape.channels)
                .with_hidden(sz.hidden)
                .with_heads(sz.heads);
            f.with(|d| c.init(d), dim)
        }
        (ModelKind::Scensory, Task::MultiDirection) => {
            let c = MultiDirectionConfig::new()
                .with_classes(k)
                .with_arrays(shape.arrays)
                .with_steps(shape.steps)
                .with_channels(shape.channels);
            f.with(|d| c.init(d), dim)
        }
    };
    Ok(Some(out))
}

/// The species model a run with `sizes` and `classes` trains (to load its weights into).
pub fn species_config(
    sizes: &Sizes,
    classes: usize,
    steps: usize,
    channels: usize,
) -> SpeciesConfig {
    SpeciesConfig::new(classes)
        .with_hidden(sizes.hidden)
        .with_heads(sizes.heads)
        .with_steps(steps)
        .with_channels(channels)
}

/// The paper's distance regressor a run with `sizes` trains (to load its weights into).
pub fn distance_config(sizes: &Sizes, steps: usize, channels: usize) -> DistanceConfig {
    DistanceConfig::new()
        .with_hidden(sizes.hidden)
        .with_layers(sizes.lstm_layers)
        .with_heads(sizes.heads.max(1))
        .with_heads2((sizes.heads / 2).max(1))
        .with_steps(steps)
        .with_channels(channels)
}
