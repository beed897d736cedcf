//! The burn models, each a `#[derive(Module)]` struct with a `#[derive(Config)]` and
//! `init(&device)`: the single-array species model ([`species`]), the direction model
//! ([`direction`]), the species-conditioned distance regressor ([`distance`]), the two
//! multi-array models ([`multi`]), the static-feature MLP baseline ([`mlp`]) and the
//! Drosophila-inspired denoise-aggregate-MLP baseline ([`drosophila`]); [`lstm`] is the
//! stacked BiLSTM the recurrent ones share, [`attention`], [`conv`] and [`dropout`] the layers
//! that stand in for burn's where those were slow, and [`lstm_cell`], [`lstm_sequence`],
//! [`attention_core`], [`batch_norm`] and [`pool`] operations fused on burn's CPU backend.
//! Every model takes its input flattened, `[batch, values per window]`, and returns logits
//! `[batch, classes]` ([`Classifier`]) or one value per row ([`Regressor`]), so one training
//! loop serves them all. Not here: training (`fit`).

pub mod attention;
pub mod attention_core;
pub mod batch_norm;
pub mod conv;
pub mod direction;
pub mod distance;
pub mod dropout;
pub mod drosophila;
pub mod flex;
pub mod lstm;
pub mod lstm_cell;
pub mod lstm_sequence;
pub mod mlp;
pub mod multi;
pub mod pool;
pub mod species;

use burn::nn::{Initializer, Linear};
use burn::prelude::*;

/// A model that maps flattened inputs `[batch, dim]` to class logits `[batch, classes]` (`Sync`:
/// the shards of a batch read it from parallel threads).
pub trait Classifier: Module + Sync {
    /// Values per input row.
    fn input_dim(&self) -> usize;
    /// Logits for a batch.
    fn logits(&self, x: Tensor<2>) -> Tensor<2>;
}

/// A model that maps flattened inputs `[batch, dim]` to one value per row `[batch]`.
pub trait Regressor: Module + Sync {
    /// Predictions for a batch.
    fn predict(&self, x: Tensor<2>) -> Tensor<1>;
}

/// `linear` over the last axis of `[batch, steps, features]`, every (window, step) one row of a
/// single matmul. burn's `Linear` folds the leading axes into rows only where that makes the
/// product squarer, so a 6- or 30-step window stays a batched matmul of one small product per
/// window (960 a batch), and so does the input's gradient. The same products, row for row.
pub(crate) fn linear_rows(linear: &Linear, x: Tensor<3>) -> Tensor<3> {
    let [batch, steps, features] = x.dims();
    let y = linear.forward(x.reshape([batch * steps, features]));
    let [_, out] = y.dims();
    y.reshape([batch, steps, out])
}

/// He-normal (`kaiming_normal_` with ReLU gain) initialisation, as the reference code uses for
/// its convolutions and linear layers.
pub(crate) fn kaiming_relu() -> Initializer {
    Initializer::KaimingNormal {
        gain: std::f64::consts::SQRT_2,
        fan_out_only: false,
    }
}
