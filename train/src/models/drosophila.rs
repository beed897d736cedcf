//! The Drosophila-inspired denoise-aggregate-MLP baseline. The paper cites Yue et al. (2024) for
//! it and gives no architecture, so this one is ours, built on the fly olfactory pathway the
//! name refers to and kept as small as the static MLP:
//!
//! 1. **Denoise** (receptor neurons): a depthwise Conv1d over time per channel (k 5, no bias),
//!    initialised as a 5-sample moving average and trained from there.
//! 2. **Aggregate** (glomeruli and projection neurons): at every step a shared Linear from the
//!    channels to `glomeruli` units with ReLU, then divisive normalisation across the glomeruli,
//!    `y_i = x_i / (1 + mean_j x_j)` (the lateral inhibition that makes the code depend on the
//!    odour's pattern more than its strength); mean over the window's steps.
//! 3. **MLP** (Kenyon cells and output neurons): an 8x expansion with ReLU and dropout 0.3, then
//!    a Linear to the classes.
//!
//! Unlike the static baselines it sees the whole time series (smoothed); unlike the paper's model
//! it has no temporal convolutions or attention past the denoising filter. A multi-array window
//! is taken as one series of `arrays x channels` channels.

use super::dropout::Dropout;
use super::{Classifier, kaiming_relu, linear_rows};
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Initializer, Linear, LinearConfig, PaddingConfig1d, Relu};
use burn::prelude::*;

/// Kenyon cells per glomerulus.
const EXPANSION: usize = 8;

/// Width of the denoising filter (samples).
const DENOISE: usize = 5;

/// [`Drosophila`] settings.
#[derive(Config, Debug)]
pub struct DrosophilaConfig {
    /// Classes.
    pub classes: usize,
    /// Time steps per window.
    #[config(default = 30)]
    pub steps: usize,
    /// Channels per step (every array's, for a multi-array window).
    #[config(default = 9)]
    pub channels: usize,
    /// Glomeruli (projection-neuron units).
    #[config(default = 64)]
    pub glomeruli: usize,
    /// Dropout after the expansion.
    #[config(default = 0.3)]
    pub dropout: f64,
}

/// Denoise, aggregate, MLP.
#[derive(Module, Debug)]
pub struct Drosophila {
    denoise: Conv1d,
    glomeruli: Linear,
    kenyon: Linear,
    out: Linear,
    relu: Relu,
    dropout: Dropout,
    steps: usize,
    channels: usize,
}

impl DrosophilaConfig {
    /// The model on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> Drosophila {
        let c = self.channels.max(1);
        let pad = DENOISE / 2;
        let linear = |i, o| {
            LinearConfig::new(i, o)
                .with_initializer(kaiming_relu())
                .init(device)
        };
        Drosophila {
            denoise: Conv1dConfig::new(c, c, DENOISE)
                .with_groups(c)
                .with_padding(PaddingConfig1d::Explicit(pad, pad))
                .with_bias(false)
                .with_initializer(Initializer::Constant {
                    value: 1.0 / DENOISE as f64,
                })
                .init(device),
            glomeruli: linear(c, self.glomeruli),
            kenyon: linear(self.glomeruli, EXPANSION * self.glomeruli),
            out: LinearConfig::new(EXPANSION * self.glomeruli, self.classes).init(device),
            relu: Relu::new(),
            dropout: Dropout::new(self.dropout),
            steps: self.steps,
            channels: c,
        }
    }
}

impl Drosophila {
    /// `[batch, steps, channels]` -> logits `[batch, classes]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let smooth = self.denoise.forward(x.swap_dims(1, 2)).swap_dims(1, 2);
        let pn = self.relu.forward(linear_rows(&self.glomeruli, smooth));
        let inhibition = pn.clone().mean_dim(2).add_scalar(1.0);
        let pooled: Tensor<2> = (pn / inhibition).mean_dim(1).squeeze_dim(1);
        let kc = self
            .dropout
            .forward(self.relu.forward(self.kenyon.forward(pooled)));
        self.out.forward(kc)
    }
}

impl Classifier for Drosophila {
    fn input_dim(&self) -> usize {
        self.steps * self.channels
    }

    fn logits(&self, x: Tensor<2>) -> Tensor<2> {
        let [batch, _] = x.dims();
        self.forward(x.reshape([batch, self.steps, self.channels]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_starts_as_a_moving_average_and_the_model_gives_logits() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex();
        let m = DrosophilaConfig::new(3)
            .with_steps(10)
            .with_channels(2)
            .with_glomeruli(4)
            .init(&device);
        // A step from 0 to 5 in channel 0: the filter's output at step 5 averages steps 3..=7,
        // three fives and two zeros = 3; channel 1 stays zero.
        let mut v = vec![0.0f32; 20];
        for t in 5..10 {
            v[t * 2] = 5.0;
        }
        let x = Tensor::<3>::from_data(TensorData::new(v.clone(), [1, 10, 2]), &device);
        let smooth = m.denoise.forward(x.swap_dims(1, 2)).swap_dims(1, 2);
        let s: Vec<f32> = smooth.into_data().try_to_vec::<f32>().unwrap();
        assert!((s[5 * 2] - 3.0).abs() < 1e-5, "{}", s[10]);
        assert!((s[7 * 2] - 5.0).abs() < 1e-5, "{}", s[14]);
        assert!(s.iter().skip(1).step_by(2).all(|&v| v == 0.0));
        let x = Tensor::<2>::from_data(TensorData::new([v.clone(), v].concat(), [2, 20]), &device);
        assert_eq!(m.logits(x).dims(), [2, 3]);
    }
}
