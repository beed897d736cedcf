//! The paper's single-array species model (Supplementary Table "Single-array species
//! classification architecture"; the reference `SingleSensorModel`): two dilated residual TCN
//! blocks with GroupNorm (9 -> 64, k 5, d 1 with a 1x1 residual projection; 64 -> 64, k 5, d 2),
//! the two block outputs added, sinusoidal positional encoding with dropout 0.1, 4-head temporal
//! self-attention (no residual, no norm, as in the reference), mean pooling over time and a
//! Linear-ReLU-Dropout-Linear head (64 -> 64 -> classes, dropout 0.3).
//!
//! Like the reference blocks, each convolution pads `(k - 1) * d` on both sides and the block
//! output is cut to its first `L` steps, which makes the block causal. Initialisation follows the
//! reference: He-normal convolutions and head, Xavier-normal attention projections. The blocks
//! run step-major ([`super::conv`]).

use super::attention::{SelfAttention, SelfAttentionConfig};
use super::conv::{conv1d, group_norm};
use super::dropout::Dropout;
use super::{Classifier, kaiming_relu};
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{
    GroupNorm, GroupNormConfig, Linear, LinearConfig, PaddingConfig1d, PositionalEncoding,
    PositionalEncodingConfig, Relu,
};
use burn::prelude::*;

/// [`SpeciesModel`] settings; the defaults are the paper's.
#[derive(Config, Debug)]
pub struct SpeciesConfig {
    /// Classes (species).
    pub classes: usize,
    /// Input channels.
    #[config(default = 9)]
    pub channels: usize,
    /// Time steps per window.
    #[config(default = 30)]
    pub steps: usize,
    /// TCN and attention width.
    #[config(default = 64)]
    pub hidden: usize,
    /// Convolution kernel.
    #[config(default = 5)]
    pub kernel: usize,
    /// Dropout in the TCN blocks and the head.
    #[config(default = 0.3)]
    pub dropout: f64,
    /// Dropout after the positional encoding.
    #[config(default = 0.1)]
    pub encoding_dropout: f64,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
}

/// A residual TCN block: two Conv1d-GroupNorm-ReLU-Dropout layers, the residual (a 1x1 conv when
/// the widths differ), ReLU of the sum.
#[derive(Module, Debug)]
pub struct TemporalBlock {
    conv1: Conv1d,
    norm1: GroupNorm,
    conv2: Conv1d,
    norm2: GroupNorm,
    downsample: Option<Conv1d>,
    relu: Relu,
    dropout: Dropout,
}

impl TemporalBlock {
    fn new(
        input: usize,
        output: usize,
        kernel: usize,
        dilation: usize,
        dropout: f64,
        device: &Device,
    ) -> Self {
        let pad = (kernel - 1) * dilation;
        let conv = |i, o| {
            Conv1dConfig::new(i, o, kernel)
                .with_dilation(dilation)
                .with_padding(PaddingConfig1d::Explicit(pad, pad))
                .with_initializer(kaiming_relu())
                .init(device)
        };
        Self {
            conv1: conv(input, output),
            norm1: GroupNormConfig::new(1, output).init(device),
            conv2: conv(output, output),
            norm2: GroupNormConfig::new(1, output).init(device),
            downsample: (input != output).then(|| {
                Conv1dConfig::new(input, output, 1)
                    .with_initializer(kaiming_relu())
                    .init(device)
            }),
            relu: Relu::new(),
            dropout: Dropout::new(dropout),
        }
    }

    /// `[steps, batch, channels]` -> `[steps, batch, output]`.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [steps, _, _] = x.dims();
        let y = conv1d(&self.conv1, x.clone());
        let y = self
            .dropout
            .forward(self.relu.forward(group_norm(&self.norm1, y)));
        let y = conv1d(&self.conv2, y);
        let y = self
            .dropout
            .forward(self.relu.forward(group_norm(&self.norm2, y)));
        let y = y.slice(s![0..steps, .., ..]);
        let residual = match &self.downsample {
            Some(d) => conv1d(d, x),
            None => x,
        };
        self.relu.forward(y + residual)
    }
}

/// The single-array species classifier.
#[derive(Module, Debug)]
pub struct SpeciesModel {
    tcn1: TemporalBlock,
    tcn2: TemporalBlock,
    encoding: PositionalEncoding,
    encoding_dropout: Dropout,
    attention: SelfAttention,
    fc1: Linear,
    fc2: Linear,
    relu: Relu,
    dropout: Dropout,
    steps: usize,
    channels: usize,
}

impl SpeciesConfig {
    /// The model on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> SpeciesModel {
        SpeciesModel {
            tcn1: TemporalBlock::new(
                self.channels,
                self.hidden,
                self.kernel,
                1,
                self.dropout,
                device,
            ),
            tcn2: TemporalBlock::new(
                self.hidden,
                self.hidden,
                self.kernel,
                2,
                self.dropout,
                device,
            ),
            encoding: PositionalEncodingConfig::new(self.hidden)
                .with_max_sequence_size(self.steps.max(1))
                .init(device),
            encoding_dropout: Dropout::new(self.encoding_dropout),
            attention: SelfAttentionConfig::new(self.hidden, self.heads).init(device),
            fc1: LinearConfig::new(self.hidden, self.hidden)
                .with_initializer(kaiming_relu())
                .init(device),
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

impl SpeciesModel {
    /// `[batch, steps, channels]` -> logits `[batch, classes]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let out1 = self.tcn1.forward(x.swap_dims(0, 1));
        let out2 = self.tcn2.forward(out1.clone());
        let x = (out1 + out2).swap_dims(0, 1);
        let x = self.encoding_dropout.forward(self.encoding.forward(x));
        let x = self.attention.forward(x);
        let x: Tensor<2> = x.mean_dim(1).squeeze_dim(1);
        let x = self.dropout.forward(self.relu.forward(self.fc1.forward(x)));
        self.fc2.forward(x)
    }
}

impl Classifier for SpeciesModel {
    fn input_dim(&self) -> usize {
        self.steps * self.channels
    }

    fn logits(&self, x: Tensor<2>) -> Tensor<2> {
        let [batch, _] = x.dims();
        self.forward(x.reshape([batch, self.steps, self.channels]))
    }
}
