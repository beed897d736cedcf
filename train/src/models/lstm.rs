//! A stacked bidirectional LSTM with PyTorch's semantics (`nn.LSTM(bidirectional=True,
//! batch_first=True)`: gates in the order input, forget, cell, output; zero initial state;
//! dropout between layers, not after the last), written for speed on the CPU.
//!
//! Why not burn's `BiLstm`: it runs eight small matmuls per time step (one per gate for the
//! input and for the hidden state) and writes each step's output into the full sequence tensor
//! with `slice_assign`, whose backward copies the whole tensor again per step. Here the input
//! projection of every step is one matmul (`[batch * steps, input] x [input, 4 hidden]`), each
//! step adds one hidden matmul for all four gates, and the outputs are stacked once at the end.
//! Initialisation follows the reference direction model: He-normal weights, zero biases.

use super::kaiming_relu;
use burn::nn::{Dropout, DropoutConfig, Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, tanh};

/// [`BiLstmStack`] settings.
#[derive(Config, Debug)]
pub struct BiLstmStackConfig {
    /// Input features per step.
    pub input: usize,
    /// Units per direction.
    pub hidden: usize,
    /// Stacked bidirectional layers.
    #[config(default = 1)]
    pub layers: usize,
    /// Dropout on the input of every layer after the first.
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// One direction of one layer: the input projection (with the bias) and the recurrent one.
#[derive(Module, Debug)]
pub struct LstmDirection {
    input: Linear,
    recurrent: Linear,
    hidden: usize,
}

impl LstmDirection {
    fn new(input: usize, hidden: usize, device: &Device) -> Self {
        Self {
            input: LinearConfig::new(input, 4 * hidden)
                .with_initializer(kaiming_relu())
                .with_bias(true)
                .init(device)
                .with_zero_bias(device),
            recurrent: LinearConfig::new(hidden, 4 * hidden)
                .with_initializer(kaiming_relu())
                .with_bias(false)
                .init(device),
            hidden,
        }
    }

    /// `[steps, batch, input]` (time-major) -> `[steps, batch, hidden]`, run backwards in time
    /// when `reverse`.
    fn forward(&self, x: Tensor<3>, reverse: bool) -> Tensor<3> {
        let [steps, batch, _] = x.dims();
        let h4 = 4 * self.hidden;
        let projected = self.input.forward(x);
        let device = projected.device();
        let mut h = Tensor::<2>::zeros([batch, self.hidden], &device);
        let mut c = Tensor::<2>::zeros([batch, self.hidden], &device);
        let mut outputs = Vec::with_capacity(steps);
        let order: Vec<usize> = if reverse {
            (0..steps).rev().collect()
        } else {
            (0..steps).collect()
        };
        let hd = self.hidden;
        for t in order {
            let gates: Tensor<2> = projected
                .clone()
                .slice(s![t..t + 1, .., ..])
                .reshape([batch, h4])
                + self.recurrent.forward(h);
            let i = sigmoid(gates.clone().slice(s![.., 0..hd]));
            let f = sigmoid(gates.clone().slice(s![.., hd..2 * hd]));
            let g = tanh(gates.clone().slice(s![.., 2 * hd..3 * hd]));
            let o = sigmoid(gates.slice(s![.., 3 * hd..4 * hd]));
            c = f * c + i * g;
            h = o * tanh(c.clone());
            outputs.push(h.clone());
        }
        if reverse {
            outputs.reverse();
        }
        Tensor::stack(outputs, 0)
    }
}

/// One bidirectional layer.
#[derive(Module, Debug)]
pub struct BiLstmLayer {
    forward: LstmDirection,
    reverse: LstmDirection,
}

/// Stacked bidirectional LSTM layers.
#[derive(Module, Debug)]
pub struct BiLstmStack {
    layers: Vec<BiLstmLayer>,
    dropout: Dropout,
}

impl BiLstmStackConfig {
    /// The layers on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> BiLstmStack {
        let layers = (0..self.layers.max(1))
            .map(|i| {
                let input = if i == 0 { self.input } else { 2 * self.hidden };
                BiLstmLayer {
                    forward: LstmDirection::new(input, self.hidden, device),
                    reverse: LstmDirection::new(input, self.hidden, device),
                }
            })
            .collect();
        BiLstmStack {
            layers,
            dropout: DropoutConfig::new(self.dropout).init(),
        }
    }
}

impl BiLstmStack {
    /// `[batch, steps, input]` -> `[batch, steps, 2 hidden]` (forward then reverse features).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let mut x = x.swap_dims(0, 1);
        for (i, layer) in self.layers.iter().enumerate() {
            if i > 0 {
                x = self.dropout.forward(x);
            }
            let f = layer.forward.forward(x.clone(), false);
            let r = layer.reverse.forward(x, true);
            x = Tensor::cat(vec![f, r], 2);
        }
        x.swap_dims(0, 1)
    }
}

trait ZeroBias {
    fn with_zero_bias(self, device: &Device) -> Self;
}

impl ZeroBias for Linear {
    /// The reference zeroes every LSTM bias; burn's `Linear` draws its bias from the weight
    /// initialiser's fan-in rule, so reset it.
    fn with_zero_bias(mut self, device: &Device) -> Self {
        if let Some(bias) = self.bias.as_ref() {
            let [n] = bias.val().dims();
            self.bias = Some(Initializer::Zeros.init([n], device));
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn values(t: Tensor<3>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap_or_default()
    }

    #[test]
    fn one_step_matches_the_lstm_equations_by_hand() {
        // One unit, one input, one step, weights set by hand (gate order i, f, g, o):
        // W_ih = [0.5, -0.5, 1.0, 2.0], W_hh irrelevant at h0 = 0, zero bias, x = 1.
        // i = s(0.5) = 0.622459, f = s(-0.5) (times c0 = 0), g = tanh(1) = 0.761594,
        // o = s(2) = 0.880797; c = i g = 0.474058; h = o tanh(c) = 0.880797 x 0.441470 = 0.388847.
        let device = Device::flex();
        let mut d = LstmDirection::new(1, 1, &device);
        d.input.weight = burn::module::Param::from_tensor(Tensor::<2>::from_data(
            TensorData::new(vec![0.5f32, -0.5, 1.0, 2.0], [1, 4]),
            &device,
        ));
        let x = Tensor::<3>::from_data(TensorData::new(vec![1.0f32], [1, 1, 1]), &device);
        let h = values(d.forward(x, false));
        assert!((h[0] - 0.388_847).abs() < 1e-5, "{h:?}");
    }

    #[test]
    fn the_reverse_direction_reads_the_sequence_backwards() {
        // The reverse pass over a sequence equals the forward pass over the reversed sequence,
        // with its outputs put back in time order.
        let device = Device::flex();
        let d = LstmDirection::new(3, 4, &device);
        let x = Tensor::<3>::random([5, 2, 3], Distribution::Normal(0.0, 1.0), &device);
        let flipped = x.clone().flip([0]);
        let a = values(d.forward(x, true));
        let b = values(d.forward(flipped, false).flip([0]));
        assert_eq!(a.len(), 5 * 2 * 4);
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-6);
        }
    }

    #[test]
    fn the_stack_gives_both_directions_for_every_step() {
        let device = Device::flex();
        let lstm = BiLstmStackConfig::new(9, 8).with_layers(3).init(&device);
        let x = Tensor::<3>::random([2, 30, 9], Distribution::Normal(0.0, 1.0), &device);
        assert_eq!(lstm.forward(x).dims(), [2, 30, 16]);
    }
}
