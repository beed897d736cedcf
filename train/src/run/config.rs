//! What a run is parameterised by (recorded in `run.json`): the task, the model, the seeds, the
//! loop, the forest and the model widths, with the paper's recipe per task and model
//! ([`RunConfig::paper`]).

use crate::baselines::rf::RfConfig;
use crate::data::{Scaling, Table};
use crate::device::Compute;
use crate::fit::FitConfig;
use crate::recipe::Recipe;
use serde::{Deserialize, Serialize};

/// The paper's five seeds.
pub const PAPER_SEEDS: [u64; 5] = [860, 6265, 15795, 54886, 76820];

/// What is predicted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// The species (classes: the dataset's species names).
    Species,
    /// The direction bin (classes: bins 0..=3).
    Direction,
    /// The source distance (m), one regressor per species.
    Distance,
    /// The species, from one synchronized window of every array (`windows_multi`).
    MultiSpecies,
    /// The direction bin about the testbed centre, from every array at once (`windows_multi`).
    MultiDirection,
}

/// Where a task's validation windows come from ([`Task::validation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Validation {
    /// The version's validation split.
    Version,
    /// Per seed, this fraction of the pooled train and validation windows, drawn at random.
    Redrawn {
        /// Of the pooled windows (0..1).
        fraction: f64,
    },
}

/// Which model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// The paper's model for the task (TCN + attention for species, BiLSTM + attention for
    /// direction).
    Scensory,
    /// The static-feature MLP baseline.
    Mlp,
    /// The static-feature random forest baseline.
    Rf,
    /// The random forest on the static features and the window's texture
    /// (`features::textured_features`): ours, not the paper's.
    RfTextured,
    /// The Drosophila-inspired denoise-aggregate-MLP baseline (`models::drosophila`).
    Drosophila,
}

impl Task {
    /// The name on the command line (`--task`).
    pub fn name(self) -> &'static str {
        match self {
            Task::Species => "species",
            Task::Direction => "direction",
            Task::Distance => "distance",
            Task::MultiSpecies => "multi-species",
            Task::MultiDirection => "multi-direction",
        }
    }

    /// The name in reports.
    pub fn label(self) -> &'static str {
        match self {
            Task::Species => "Species",
            Task::Direction => "Directions",
            Task::Distance => "Distance",
            Task::MultiSpecies => "Multi-array species",
            Task::MultiDirection => "Multi-array directions",
        }
    }

    /// The window table the task reads.
    pub fn table(self) -> Table {
        match self {
            Task::Species | Task::Direction | Task::Distance => Table::WindowsSingle,
            Task::MultiSpecies | Task::MultiDirection => Table::WindowsMulti,
        }
    }

    /// How the task's inputs are scaled (with the manifest's scaler of the training rows): min-
    /// max for distance, as the paper's code scales its single-array data (its task 2), and
    /// standard for the classifiers, as it scales the multi-array data (its task 1), also the
    /// single-array ones, where the paper used min-max. Measured side by side (a 12-trial twin
    /// version, Scensory models, the five seeds, 40 epochs): min-max gave species 45.1 ± 7.8 %
    /// against 48.9 ± 0.8 % and direction 34.3 ± 4.8 % against 35.3 ± 3.1 %, no better and far
    /// less steady from seed to seed, so the classifiers keep the standard scaler.
    pub fn scaling(self) -> Scaling {
        if self == Task::Distance {
            Scaling::MinMax
        } else {
            Scaling::Standard
        }
    }

    /// Where the task's validation windows come from. The multi-array tasks redraw them per
    /// seed as the paper's task 1 did (reference-code-facts.md section 1: per seed, the train
    /// and validation windows pooled, shuffled with the run seed, the first 20 % (species) or
    /// 30 % (direction) held for validation); the single-array tasks use the version's
    /// validation split, as its task 2 used a fixed one.
    pub fn validation(self) -> Validation {
        match self {
            Task::MultiSpecies => Validation::Redrawn { fraction: 0.2 },
            Task::MultiDirection => Validation::Redrawn { fraction: 0.3 },
            Task::Species | Task::Direction | Task::Distance => Validation::Version,
        }
    }

    /// Whether the classes are the direction bins (else the species).
    pub fn is_direction(self) -> bool {
        matches!(self, Task::Direction | Task::MultiDirection)
    }
}

impl ModelKind {
    /// The name on the command line (`--model`).
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Scensory => "scensory",
            ModelKind::Mlp => "mlp",
            ModelKind::Rf => "rf",
            ModelKind::RfTextured => "rf-textured",
            ModelKind::Drosophila => "drosophila",
        }
    }

    /// The name in reports.
    pub fn label(self) -> &'static str {
        match self {
            ModelKind::Scensory => "Scensory",
            ModelKind::Mlp => "Static MLP",
            ModelKind::Rf => "Random Forest",
            ModelKind::RfTextured => "Textured Forest",
            ModelKind::Drosophila => "Drosophila",
        }
    }
}

/// Model widths (the defaults are the paper's; tests shrink them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sizes {
    /// Hidden width (TCN/attention for species, LSTM units for direction and distance, MLP
    /// units).
    pub hidden: usize,
    /// Attention heads (for distance: the first attention's; the second has half as many).
    pub heads: usize,
    /// Stacked BiLSTM layers (direction, distance).
    pub lstm_layers: usize,
}

impl Default for Sizes {
    fn default() -> Self {
        Self {
            hidden: 64,
            heads: 4,
            lstm_layers: 3,
        }
    }
}

/// Everything a run is parameterised by (recorded in `run.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// What is predicted.
    pub task: Task,
    /// Which model.
    pub model: ModelKind,
    /// One training per seed.
    pub seeds: Vec<u64>,
    /// The loop (burn models).
    pub fit: FitConfig,
    /// The forest (random forest).
    pub rf: RfConfig,
    /// Model widths.
    pub sizes: Sizes,
    /// A channel left out of every window (`train ablate`), as an index into the nine.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drop_channel: Option<usize>,
    /// Where the burn models train (runs from before devices were recorded trained on the CPU).
    #[serde(default)]
    pub device: Compute,
    /// Whether the version's files were checked against its manifest (set, sizes and BLAKE3
    /// hashes) before training; runs from before the check read as `false`.
    #[serde(default)]
    pub verify_dataset: bool,
}

impl RunConfig {
    /// The paper's recipe for `task` and `model` (ref/reference-code-facts.md 4.6): batch 32
    /// for species, 64 for direction and distance; lr 1e-4 for the paper's classifiers, 1e-3
    /// for the distance regressor and the MLP and Drosophila baselines (the paper gives none for
    /// them); the
    /// direction recipe (weighted sampler, bin-specific loss, gradient scaling) for the paper's
    /// direction model; for distance the reference's widths (128 LSTM units, 2 layers, 8 + 4
    /// heads). The multi-array models train as the reference's task 1 did: Adam without weight
    /// decay (AdamW with none is Adam), no schedule, no clipping, plain cross-entropy, lr 1e-4
    /// for species (8 heads) and 1e-5 for direction.
    pub fn paper(task: Task, model: ModelKind) -> Self {
        let mut fit = FitConfig {
            batch: match task {
                Task::Species | Task::MultiSpecies => 32,
                Task::Direction | Task::Distance | Task::MultiDirection => 64,
            },
            // Two shards per batch train on two threads (fit::FitConfig::shards); the
            // multi-array models' BatchNorm needs the whole batch.
            shards: match task {
                Task::MultiSpecies | Task::MultiDirection => 1,
                Task::Species | Task::Direction | Task::Distance => 2,
            },
            ..FitConfig::default()
        };
        if matches!(model, ModelKind::Mlp | ModelKind::Drosophila) || task == Task::Distance {
            fit.lr = 1e-3;
        }
        let mut sizes = Sizes::default();
        match (task, model) {
            (Task::Direction, ModelKind::Scensory) => fit.recipe = Recipe::Direction,
            (Task::Distance, ModelKind::Scensory) => {
                sizes = Sizes {
                    hidden: 128,
                    heads: 8,
                    lstm_layers: 2,
                };
            }
            (Task::MultiSpecies | Task::MultiDirection, ModelKind::Scensory) => {
                fit.weight_decay = 0.0;
                fit.plateau = false;
                fit.grad_clip = None;
                fit.class_weights = false;
                if task == Task::MultiDirection {
                    fit.lr = 1e-5;
                } else {
                    sizes.heads = 8;
                }
            }
            _ => {}
        }
        Self {
            task,
            model,
            seeds: PAPER_SEEDS.to_vec(),
            fit,
            rf: RfConfig::default(),
            sizes,
            drop_channel: None,
            device: Compute::Cpu,
            verify_dataset: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_is_min_max_scaled_and_the_classifiers_standard() {
        assert_eq!(Task::Distance.scaling(), Scaling::MinMax);
        for t in [
            Task::Species,
            Task::Direction,
            Task::MultiSpecies,
            Task::MultiDirection,
        ] {
            assert_eq!(t.scaling(), Scaling::Standard, "{t:?}");
        }
    }
}
