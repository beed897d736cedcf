//! The paper's species-conditioned distance regressor (Supplementary Table "Single-array distance
//! regression architecture"; the reference `DistanceRegressor` as trained: hidden 128, two
//! bidirectional LSTM layers, dropout 0.2; facts 4.5). In order: an input projection
//! (Linear 9 -> 18, ReLU, Dropout 0.1, Linear 18 -> 9); the stacked BiLSTM ([`super::lstm`], two
//! layers with dropout between them) giving 2 x hidden features; sinusoidal
//! positional encoding and dropout; 8-head self-attention, then 4-head attention on its output
//! plus that output (the residual); attention pooling over time (Linear 2h -> h, ReLU,
//! Linear h -> 1, softmax over time, weighted sum); a shared block (Linear 2h -> 2h, GroupNorm,
//! ReLU, Dropout, Linear 2h -> h, GroupNorm, ReLU, Dropout) plus a linear residual projection of
//! the pooled vector; and the regressor (h -> h -> h/2 -> 1, ReLU and dropout between). No output
//! activation: trained with MSE on the distance in metres.
//!
//! Initialisation as in the reference where burn allows it: He-normal weights everywhere, zero
//! LSTM biases (the reference zeroes every bias; burn's `Linear` keeps its own bias initialiser). Not here: the
//! per-species training (`distance`), which builds one of these per species.

use super::attention::{SelfAttention, SelfAttentionConfig};
use super::dropout::Dropout;
use super::lstm::{BiLstmStack, BiLstmStackConfig};
use super::{Regressor, kaiming_relu, linear_rows};
use burn::nn::{
    GroupNorm, GroupNormConfig, Linear, LinearConfig, PositionalEncoding, PositionalEncodingConfig,
    Relu,
};
use burn::prelude::*;

/// [`DistanceModel`] settings; the defaults are the paper's.
#[derive(Config, Debug)]
pub struct DistanceConfig {
    /// Input channels.
    #[config(default = 9)]
    pub channels: usize,
    /// Time steps per window.
    #[config(default = 30)]
    pub steps: usize,
    /// LSTM units per direction (`h`; the sequence features are `2h` wide).
    #[config(default = 128)]
    pub hidden: usize,
    /// Stacked BiLSTM layers.
    #[config(default = 2)]
    pub layers: usize,
    /// Dropout between LSTM layers, after the encoding, in attention, the shared block and the
    /// regressor.
    #[config(default = 0.2)]
    pub dropout: f64,
    /// Dropout inside the input projection.
    #[config(default = 0.1)]
    pub input_dropout: f64,
    /// Heads of the first attention.
    #[config(default = 8)]
    pub heads: usize,
    /// Heads of the second (residual) attention.
    #[config(default = 4)]
    pub heads2: usize,
}

/// The single-array distance regressor.
#[derive(Module, Debug)]
pub struct DistanceModel {
    project_in: Linear,
    project_out: Linear,
    input_dropout: Dropout,
    lstm: BiLstmStack,
    encoding: PositionalEncoding,
    attention1: SelfAttention,
    attention2: SelfAttention,
    pool1: Linear,
    pool2: Linear,
    shared1: Linear,
    norm1: GroupNorm,
    shared2: Linear,
    norm2: GroupNorm,
    residual: Linear,
    reg1: Linear,
    reg2: Linear,
    reg3: Linear,
    relu: Relu,
    dropout: Dropout,
    steps: usize,
    channels: usize,
}

impl DistanceConfig {
    /// The model on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> DistanceModel {
        let h = self.hidden.max(2);
        let width = 2 * h;
        let linear = |i: usize, o: usize| {
            LinearConfig::new(i, o)
                .with_initializer(kaiming_relu())
                .init(device)
        };
        let lstm = BiLstmStackConfig::new(self.channels, h)
            .with_layers(self.layers)
            .with_dropout(self.dropout)
            .init(device);
        let attention = |heads: usize| {
            SelfAttentionConfig::new(width, heads)
                .with_dropout(self.dropout)
                .with_initializer(kaiming_relu())
                .init(device)
        };
        DistanceModel {
            project_in: linear(self.channels, 2 * self.channels),
            project_out: linear(2 * self.channels, self.channels),
            input_dropout: Dropout::new(self.input_dropout),
            lstm,
            encoding: PositionalEncodingConfig::new(width)
                .with_max_sequence_size(self.steps.max(1))
                .init(device),
            attention1: attention(self.heads),
            attention2: attention(self.heads2),
            pool1: linear(width, h),
            pool2: linear(h, 1),
            shared1: linear(width, width),
            norm1: GroupNormConfig::new(1, width).init(device),
            shared2: linear(width, h),
            norm2: GroupNormConfig::new(1, h).init(device),
            residual: linear(width, h),
            reg1: linear(h, h),
            reg2: linear(h, h / 2),
            reg3: linear(h / 2, 1),
            relu: Relu::new(),
            dropout: Dropout::new(self.dropout),
            steps: self.steps,
            channels: self.channels,
        }
    }
}

impl DistanceModel {
    /// `[batch, steps, channels]` -> distances `[batch]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<1> {
        let [batch, _, _] = x.dims();
        let x = self.relu.forward(linear_rows(&self.project_in, x));
        let x = self.lstm.forward(linear_rows(
            &self.project_out,
            self.input_dropout.forward(x),
        ));
        let x = self.dropout.forward(self.encoding.forward(x));
        let a1 = self.attention1.forward(x);
        let a2 = self.attention2.forward(a1.clone());
        let x = a2 + a1;
        // Attention pooling: one score per step, softmax over time, weighted sum.
        let scores = linear_rows(
            &self.pool2,
            self.relu.forward(linear_rows(&self.pool1, x.clone())),
        );
        let weights = burn::tensor::activation::softmax(scores, 1);
        let pooled: Tensor<2> = (x * weights).sum_dim(1).squeeze_dim(1);
        let y = self
            .relu
            .forward(self.norm1.forward(self.shared1.forward(pooled.clone())));
        let y = self.dropout.forward(y);
        let y = self
            .relu
            .forward(self.norm2.forward(self.shared2.forward(y)));
        let y = self.dropout.forward(y) + self.residual.forward(pooled);
        let y = self
            .dropout
            .forward(self.relu.forward(self.reg1.forward(y)));
        let y = self
            .dropout
            .forward(self.relu.forward(self.reg2.forward(y)));
        self.reg3.forward(y).reshape([batch])
    }
}

impl Regressor for DistanceModel {
    fn predict(&self, x: Tensor<2>) -> Tensor<1> {
        let [batch, _] = x.dims();
        self.forward(x.reshape([batch, self.steps, self.channels]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_regressor_maps_a_batch_of_windows_to_one_value_each() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex();
        let m = DistanceConfig::new()
            .with_hidden(8)
            .with_heads(4)
            .with_heads2(2)
            .with_steps(5)
            .init(&device);
        let x = Tensor::<2>::zeros([3, 5 * 9], &device);
        assert_eq!(m.predict(x).dims(), [3]);
    }
}
