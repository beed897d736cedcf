//! The paper's single-array direction model (Supplementary Table "Single-array direction
//! classification architecture"; the reference `SpatialBinClassifier`): a three-layer
//! bidirectional LSTM (64 per direction, dropout 0.4 between layers; [`super::lstm`]),
//! sinusoidal positional encoding and dropout 0.4, 4-head temporal
//! self-attention (dropout 0.4, no residual), mean pooling over time and a
//! Linear-GroupNorm-ReLU-Dropout-Linear head (128 -> 64 -> 4).
//!
//! Initialisation as in the reference: He-normal weights for the LSTMs, the attention and the
//! head, zero LSTM biases. Not here: the direction recipe that trains it (weighted sampler,
//! bin-specific loss, gradient scaling; `crate::recipe`).

use super::attention::{SelfAttention, SelfAttentionConfig};
use super::dropout::Dropout;
use super::lstm::{BiLstmStack, BiLstmStackConfig};
use super::{Classifier, kaiming_relu};
use burn::nn::{
    GroupNorm, GroupNormConfig, Linear, LinearConfig, PositionalEncoding, PositionalEncodingConfig,
    Relu,
};
use burn::prelude::*;

/// [`DirectionModel`] settings; the defaults are the paper's.
#[derive(Config, Debug)]
pub struct DirectionConfig {
    /// Classes (direction bins).
    #[config(default = 4)]
    pub classes: usize,
    /// Input channels.
    #[config(default = 9)]
    pub channels: usize,
    /// Time steps per window.
    #[config(default = 30)]
    pub steps: usize,
    /// LSTM units per direction.
    #[config(default = 64)]
    pub hidden: usize,
    /// Stacked BiLSTM layers.
    #[config(default = 3)]
    pub layers: usize,
    /// Dropout everywhere (between LSTM layers, after the encoding, in attention, in the head).
    #[config(default = 0.4)]
    pub dropout: f64,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
}

/// The single-array direction classifier.
#[derive(Module, Debug)]
pub struct DirectionModel {
    lstm: BiLstmStack,
    encoding: PositionalEncoding,
    attention: SelfAttention,
    fc1: Linear,
    norm: GroupNorm,
    fc2: Linear,
    relu: Relu,
    dropout: Dropout,
    steps: usize,
    channels: usize,
}

impl DirectionConfig {
    /// The model on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> DirectionModel {
        let width = 2 * self.hidden;
        let lstm = BiLstmStackConfig::new(self.channels, self.hidden)
            .with_layers(self.layers)
            .with_dropout(self.dropout)
            .init(device);
        DirectionModel {
            lstm,
            encoding: PositionalEncodingConfig::new(width)
                .with_max_sequence_size(self.steps.max(1))
                .init(device),
            attention: SelfAttentionConfig::new(width, self.heads)
                .with_dropout(self.dropout)
                .with_initializer(kaiming_relu())
                .init(device),
            fc1: LinearConfig::new(width, self.hidden)
                .with_initializer(kaiming_relu())
                .init(device),
            norm: GroupNormConfig::new(1, self.hidden).init(device),
            fc2: LinearConfig::new(self.hidden, self.classes)
                .with_initializer(kaiming_relu())
                .init(device),
            relu: Relu::new(),
            dropout: Dropout::new(self.dropout),
            steps: self.steps,
            channels: self.channels,
        }
    }
}

impl DirectionModel {
    /// `[batch, steps, channels]` -> logits `[batch, classes]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let x = self.lstm.forward(x);
        let x = self.dropout.forward(self.encoding.forward(x));
        let x = self.attention.forward(x);
        let x: Tensor<2> = x.mean_dim(1).squeeze_dim(1);
        let x = self.relu.forward(self.norm.forward(self.fc1.forward(x)));
        self.fc2.forward(self.dropout.forward(x))
    }
}

impl Classifier for DirectionModel {
    fn input_dim(&self) -> usize {
        self.steps * self.channels
    }

    fn logits(&self, x: Tensor<2>) -> Tensor<2> {
        let [batch, _] = x.dims();
        self.forward(x.reshape([batch, self.steps, self.channels]))
    }
}
