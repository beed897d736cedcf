//! The paper's two multi-array models (Supplementary Tables "Multi-array species classification
//! architecture" and "Multi-array direction classification architecture"). Both read one
//! synchronized window of all six arrays, stored time-major as `[steps, arrays, channels]`
//! (`30 x 6 x 9`, the dataset's `windows_multi` layout).
//!
//! - [`MultiSpeciesModel`]: at each time step, a shared encoder runs across the ordered array
//!   axis (two residual Conv1d-BatchNorm-ReLU-Dropout blocks, 9 -> 64 with k 5, d 1 and a 1x1
//!   projection, then 64 -> 64 with d 2; padded `(k - 1) d` on both sides and cut to the first
//!   six positions, as the reference does), then two self-attention stages over the six arrays
//!   (8 heads, dropout 0.1, residual, LayerNorm), mean pooling over time, a sinusoidal encoding of
//!   the array positions, mean pooling over arrays and a Linear-ReLU-Dropout-Linear head.
//!   The paper's table transposes time and arrays between the two attention stages, yet both
//!   attend over arrays (ref/reference-code-facts.md 4.1); the second stage here does the same.
//! - [`MultiDirectionModel`]: six independently parameterised branches, one per array
//!   (Conv1d 9 -> 16, k 3, BatchNorm, ReLU, max-pool 2; Conv1d 16 -> 32, BatchNorm, ReLU,
//!   max-pool 2; flatten, Linear -> 32), concatenated and fused by Linear-ReLU-Linear
//!   (192 -> 64 -> 4). No dropout.

use super::attention::{SelfAttention, SelfAttentionConfig};
use super::batch_norm::{self, RunningIds};
use super::conv::conv1d;
use super::dropout::Dropout;
use super::pool::pairs;
use super::{Classifier, kaiming_relu};
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::pool::{MaxPool1d, MaxPool1dConfig};
use burn::nn::{
    BatchNorm, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig1d,
    PositionalEncoding, PositionalEncodingConfig, Relu,
};
use burn::prelude::*;

/// [`MultiSpeciesModel`] settings; the defaults are the paper's.
#[derive(Config, Debug)]
pub struct MultiSpeciesConfig {
    /// Classes (species).
    pub classes: usize,
    /// Arrays per window.
    #[config(default = 6)]
    pub arrays: usize,
    /// Channels per array.
    #[config(default = 9)]
    pub channels: usize,
    /// Time steps per window.
    #[config(default = 30)]
    pub steps: usize,
    /// Encoder and attention width.
    #[config(default = 64)]
    pub hidden: usize,
    /// Convolution kernel.
    #[config(default = 5)]
    pub kernel: usize,
    /// Dropout in the encoder blocks and the head.
    #[config(default = 0.3)]
    pub dropout: f64,
    /// Attention heads.
    #[config(default = 8)]
    pub heads: usize,
    /// Dropout in and after attention.
    #[config(default = 0.1)]
    pub attention_dropout: f64,
}

/// A residual block across the array axis: two Conv1d-BatchNorm-ReLU-Dropout layers, cut to the
/// input length, plus the input (through a 1x1 convolution when the widths differ), then ReLU.
#[derive(Module, Debug)]
pub struct ArrayBlock {
    conv1: Conv1d,
    norm1: BatchNorm,
    conv2: Conv1d,
    norm2: BatchNorm,
    downsample: Option<Conv1d>,
    relu: Relu,
    dropout: Dropout,
}

impl ArrayBlock {
    fn new(
        input: usize,
        output: usize,
        kernel: usize,
        dilation: usize,
        dropout: f64,
        ids: &mut RunningIds,
        device: &Device,
    ) -> Self {
        let pad = (kernel - 1) * dilation;
        let conv = |i, o| {
            Conv1dConfig::new(i, o, kernel)
                .with_dilation(dilation)
                .with_padding(PaddingConfig1d::Explicit(pad, pad))
                .init(device)
        };
        Self {
            conv1: conv(input, output),
            norm1: batch_norm::init(output, ids, device),
            conv2: conv(output, output),
            norm2: batch_norm::init(output, ids, device),
            downsample: (input != output).then(|| Conv1dConfig::new(input, output, 1).init(device)),
            relu: Relu::new(),
            dropout: Dropout::new(dropout),
        }
    }

    /// `[arrays, n, channels]` -> `[arrays, n, output]`: array-major, each convolution one
    /// matmul over all n sequences (`conv::conv1d`), as [`Branch`] runs.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [len, _, _] = x.dims();
        let y = conv1d(&self.conv1, x.clone());
        let y = self
            .dropout
            .forward(self.relu.forward(norm_over_steps(&self.norm1, y)));
        let y = conv1d(&self.conv2, y);
        let y = self
            .dropout
            .forward(self.relu.forward(norm_over_steps(&self.norm2, y)));
        let y = y.slice(s![0..len, .., ..]);
        let residual = match &self.downsample {
            Some(d) => conv1d(d, x),
            None => x,
        };
        self.relu.forward(y + residual)
    }
}

/// Self-attention over the array axis with dropout, a residual and LayerNorm.
#[derive(Module, Debug)]
pub struct ArrayAttention {
    attention: SelfAttention,
    dropout: Dropout,
    norm: LayerNorm,
}

impl ArrayAttention {
    fn new(width: usize, heads: usize, dropout: f64, device: &Device) -> Self {
        Self {
            // The initialiser of burn's attention, which this model used before.
            attention: SelfAttentionConfig::new(width, heads)
                .with_dropout(dropout)
                .with_initializer(Initializer::KaimingUniform {
                    gain: 1.0 / 3f64.sqrt(),
                    fan_out_only: false,
                })
                .init(device),
            dropout: Dropout::new(dropout),
            norm: LayerNormConfig::new(width).init(device),
        }
    }

    /// `[n, arrays, width]` -> the same shape.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let a = self.attention.forward(x.clone());
        self.norm.forward(x + self.dropout.forward(a))
    }
}

/// The multi-array species classifier.
#[derive(Module, Debug)]
pub struct MultiSpeciesModel {
    block1: ArrayBlock,
    block2: ArrayBlock,
    attention1: ArrayAttention,
    attention2: ArrayAttention,
    encoding: PositionalEncoding,
    fc1: Linear,
    fc2: Linear,
    relu: Relu,
    dropout: Dropout,
    steps: usize,
    arrays: usize,
    channels: usize,
}

impl MultiSpeciesConfig {
    /// The model on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> MultiSpeciesModel {
        let h = self.hidden;
        let ids = &mut RunningIds::default();
        MultiSpeciesModel {
            block1: ArrayBlock::new(self.channels, h, self.kernel, 1, self.dropout, ids, device),
            block2: ArrayBlock::new(h, h, self.kernel, 2, self.dropout, ids, device),
            attention1: ArrayAttention::new(h, self.heads, self.attention_dropout, device),
            attention2: ArrayAttention::new(h, self.heads, self.attention_dropout, device),
            encoding: PositionalEncodingConfig::new(h)
                .with_max_sequence_size(self.arrays.max(1))
                .init(device),
            fc1: LinearConfig::new(h, h)
                .with_initializer(kaiming_relu())
                .init(device),
            fc2: LinearConfig::new(h, self.classes)
                .with_initializer(kaiming_relu())
                .init(device),
            relu: Relu::new(),
            dropout: Dropout::new(self.dropout),
            steps: self.steps,
            arrays: self.arrays,
            channels: self.channels,
        }
    }
}

impl MultiSpeciesModel {
    /// `[batch, steps, arrays, channels]` -> logits `[batch, classes]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let [batch, steps, arrays, channels] = x.dims();
        // Every (window, time step) is one sequence over the arrays.
        let x = x.reshape([batch * steps, arrays, channels]).swap_dims(0, 1);
        let x = self.block2.forward(self.block1.forward(x)).swap_dims(0, 1);
        let x = self.attention2.forward(self.attention1.forward(x));
        let [_, _, width] = x.dims();
        let x: Tensor<3> = x
            .reshape([batch, steps, arrays, width])
            .mean_dim(1)
            .squeeze_dim(1);
        let x: Tensor<2> = self.encoding.forward(x).mean_dim(1).squeeze_dim(1);
        let x = self.dropout.forward(self.relu.forward(self.fc1.forward(x)));
        self.fc2.forward(x)
    }
}

impl Classifier for MultiSpeciesModel {
    fn input_dim(&self) -> usize {
        self.steps * self.arrays * self.channels
    }

    fn logits(&self, x: Tensor<2>) -> Tensor<2> {
        let [batch, _] = x.dims();
        self.forward(x.reshape([batch, self.steps, self.arrays, self.channels]))
    }
}

/// [`MultiDirectionModel`] settings; the defaults are the paper's.
#[derive(Config, Debug)]
pub struct MultiDirectionConfig {
    /// Classes (direction bins).
    #[config(default = 4)]
    pub classes: usize,
    /// Arrays per window (one branch each).
    #[config(default = 6)]
    pub arrays: usize,
    /// Channels per array.
    #[config(default = 9)]
    pub channels: usize,
    /// Time steps per window.
    #[config(default = 30)]
    pub steps: usize,
    /// Width of each branch's embedding (the second convolution has this many channels, the
    /// first half as many).
    #[config(default = 32)]
    pub branch: usize,
    /// Width of the fusion layer.
    #[config(default = 64)]
    pub fusion: usize,
}

/// One array's branch.
#[derive(Module, Debug)]
pub struct Branch {
    conv1: Conv1d,
    norm1: BatchNorm,
    conv2: Conv1d,
    norm2: BatchNorm,
    pool: MaxPool1d,
    projection: Linear,
    relu: Relu,
}

impl Branch {
    fn new(c: &MultiDirectionConfig, ids: &mut RunningIds, device: &Device) -> Self {
        let first = (c.branch / 2).max(1);
        let conv = |i, o| {
            Conv1dConfig::new(i, o, 3)
                .with_padding(PaddingConfig1d::Explicit(1, 1))
                .init(device)
        };
        Self {
            conv1: conv(c.channels, first),
            norm1: batch_norm::init(first, ids, device),
            conv2: conv(first, c.branch),
            norm2: batch_norm::init(c.branch, ids, device),
            pool: MaxPool1dConfig::new(2).init(),
            projection: LinearConfig::new(c.branch * (c.steps / 2 / 2), c.branch).init(device),
            relu: Relu::new(),
        }
    }

    /// `[steps, batch, channels]` -> `[batch, branch]`.
    ///
    /// Step-major, with each convolution one matmul over the batch (`conv::conv1d`) and the
    /// batch norm over `[steps * batch, channels]` (the same statistics: over everything but
    /// the channel); burn's `Conv1d` ran one small matmul per window and its input gradient
    /// through a transposed convolution. The flattened features keep burn's channel-major
    /// order, so the projection's weights mean what they meant.
    fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let x = pairs(
            self.relu
                .forward(norm_over_steps(&self.norm1, conv1d(&self.conv1, x))),
        );
        let x = pairs(
            self.relu
                .forward(norm_over_steps(&self.norm2, conv1d(&self.conv2, x))),
        );
        let [len, batch, channels] = x.dims();
        let x = x.permute([1, 2, 0]).reshape([batch, channels * len]);
        self.projection.forward(x)
    }
}

/// `norm` over `x` `[steps, batch, channels]`.
fn norm_over_steps(norm: &BatchNorm, x: Tensor<3>) -> Tensor<3> {
    let [steps, batch, channels] = x.dims();
    batch_norm::rows(norm, x.reshape([steps * batch, channels])).reshape([steps, batch, channels])
}

/// The multi-array direction classifier.
#[derive(Module, Debug)]
pub struct MultiDirectionModel {
    branches: Vec<Branch>,
    fc1: Linear,
    fc2: Linear,
    relu: Relu,
    steps: usize,
    arrays: usize,
    channels: usize,
}

impl MultiDirectionConfig {
    /// The model on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> MultiDirectionModel {
        let ids = &mut RunningIds::default();
        MultiDirectionModel {
            branches: (0..self.arrays)
                .map(|_| Branch::new(self, ids, device))
                .collect(),
            fc1: LinearConfig::new(self.arrays * self.branch, self.fusion).init(device),
            fc2: LinearConfig::new(self.fusion, self.classes).init(device),
            relu: Relu::new(),
            steps: self.steps,
            arrays: self.arrays,
            channels: self.channels,
        }
    }
}

impl MultiDirectionModel {
    /// `[batch, steps, arrays, channels]` -> logits `[batch, classes]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let [batch, steps, _, channels] = x.dims();
        let embeddings: Vec<Tensor<2>> = self
            .branches
            .iter()
            .enumerate()
            .map(|(i, branch)| {
                let xi: Tensor<3> = x
                    .clone()
                    .slice(s![.., .., i..i + 1, ..])
                    .reshape([batch, steps, channels]);
                branch.forward(xi.swap_dims(0, 1))
            })
            .collect();
        let x = Tensor::cat(embeddings, 1);
        self.fc2.forward(self.relu.forward(self.fc1.forward(x)))
    }
}

impl Classifier for MultiDirectionModel {
    fn input_dim(&self) -> usize {
        self.steps * self.arrays * self.channels
    }

    fn logits(&self, x: Tensor<2>) -> Tensor<2> {
        let [batch, _] = x.dims();
        self.forward(x.reshape([batch, self.steps, self.arrays, self.channels]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn both_models_map_a_batch_of_six_array_windows_to_logits() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex();
        let x = Tensor::<2>::random([3, 30 * 6 * 9], Distribution::Normal(0.0, 1.0), &device);
        let species = MultiSpeciesConfig::new(5)
            .with_hidden(16)
            .with_heads(2)
            .init(&device);
        assert_eq!(species.input_dim(), 1620);
        assert_eq!(species.logits(x.clone()).dims(), [3, 5]);
        let direction = MultiDirectionConfig::new().init(&device);
        assert_eq!(direction.logits(x).dims(), [3, 4]);
    }

    #[test]
    fn the_direction_branches_flatten_224_values_and_share_no_weights() {
        let _rng = crate::fit::backend_rng();
        // 30 steps -> max-pool 2 -> 15 -> max-pool 2 -> 7; 32 channels x 7 = 224, the paper's
        // flatten width.
        let device = Device::flex();
        let model = MultiDirectionConfig::new().init(&device);
        assert_eq!(model.branches.len(), 6);
        let weights = |b: &Branch| {
            b.projection
                .weight
                .val()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_default()
        };
        assert_eq!(model.branches[0].projection.weight.val().dims(), [224, 32]);
        assert_ne!(weights(&model.branches[0]), weights(&model.branches[1]));
    }

    #[test]
    fn a_branch_step_major_is_burns_layers_channel_major() {
        let _rng = crate::fit::backend_rng();
        // Burn's Conv1d, BatchNorm (batch statistics, as in training), ReLU and MaxPool1d on
        // `[batch, channels, steps]`, flattened channel-major: the reference the step-major
        // branch must equal, values and the gradient of its input.
        let device = Device::flex().autodiff();
        device.seed(9);
        let branch = Branch::new(
            &MultiDirectionConfig::new(),
            &mut RunningIds::default(),
            &device,
        );
        let x = Tensor::<3>::random([5, 30, 9], Distribution::Normal(0.0, 1.0), &device);
        let theirs = |x: Tensor<3>| {
            let b = &branch;
            let x = x.swap_dims(1, 2);
            let x = b
                .pool
                .forward(b.relu.forward(b.norm1.forward(b.conv1.forward(x))));
            let x = b
                .pool
                .forward(b.relu.forward(b.norm2.forward(b.conv2.forward(x))));
            b.projection.forward(x.flatten(1, 2))
        };
        let run = |f: &dyn Fn(Tensor<3>) -> Tensor<2>| {
            let x = x.clone().require_grad();
            let y = f(x.clone());
            let grads = y.clone().sum().backward();
            let Some(g) = x.grad(&grads) else {
                panic!("the input has a gradient");
            };
            let v = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
            let g = g.into_data().try_to_vec::<f32>().unwrap_or_default();
            (v(y), g)
        };
        let (y_ours, g_ours) = run(&|x| branch.forward(x.swap_dims(0, 1)));
        let (y_theirs, g_theirs) = run(&theirs);
        assert_eq!((y_ours.len(), g_ours.len()), (5 * 32, 5 * 30 * 9));
        for (a, b) in y_ours
            .iter()
            .zip(&y_theirs)
            .chain(g_ours.iter().zip(&g_theirs))
        {
            assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }
}
