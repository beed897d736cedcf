//! A stacked bidirectional LSTM with PyTorch's semantics (`nn.LSTM(bidirectional=True,
//! batch_first=True)`: gates in the order input, forget, cell, output; zero initial state;
//! dropout between layers, not after the last), written for speed on the CPU.
//!
//! Why not burn's `BiLstm`: it runs eight small matmuls per time step (one per gate for the
//! input and for the hidden state) and writes each step's output into the full sequence tensor
//! with `slice_assign`, whose backward copies the whole tensor again per step. Here each
//! direction projects the inputs of all steps in one matmul, and on flex the recurrence over
//! the whole sequence is one operation (`lstm_sequence`); elsewhere it runs step by step with
//! one hidden matmul for all four gates.
//! Initialisation follows the reference direction model: He-normal weights, zero biases.

use super::dropout::Dropout;
use super::kaiming_relu;
use super::lstm_cell;
use super::lstm_sequence;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;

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

    /// The hidden states of every step `[steps, batch, hidden]` (in time order) for the
    /// inputs of every step `[steps, batch, input]`, run backwards in time when `reverse`.
    fn forward(&self, x: Tensor<3>, reverse: bool) -> Tensor<3> {
        let projected = self.input.forward(x);
        let recurrent = self.recurrent.weight.val();
        lstm_sequence::run(projected.clone(), recurrent, reverse)
            .unwrap_or_else(|| self.step_by_step(projected, reverse))
    }

    /// The same as tensor ops, one step at a time, for other backends than flex.
    fn step_by_step(&self, projected: Tensor<3>, reverse: bool) -> Tensor<3> {
        let [steps, batch, _] = projected.dims();
        let device = projected.device();
        let hd = self.hidden;
        // h then c, one tensor (see `lstm_cell`).
        let mut state = Tensor::<2>::zeros([batch, 2 * hd], &device);
        let mut outputs = Vec::with_capacity(steps);
        let order: Vec<usize> = if reverse {
            (0..steps).rev().collect()
        } else {
            (0..steps).collect()
        };
        for t in order {
            let h = state.clone().slice(s![.., 0..hd]);
            let x = projected.clone().slice(s![t..t + 1, .., ..]).squeeze_dim(0);
            state = lstm_cell::step(x + self.recurrent.forward(h), state);
            outputs.push(state.clone().slice(s![.., 0..hd]));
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
            dropout: Dropout::new(self.dropout),
        }
    }
}

impl BiLstmStack {
    /// `[batch, steps, input]` -> `[batch, steps, 2 hidden]` (forward then reverse features).
    ///
    /// Between layers the sequence runs step-major, `[steps, batch, features]`, so that each
    /// direction's input projection is one matmul over every step (see `lstm_sequence`).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [_, steps, _] = x.dims();
        let mut x = x.swap_dims(0, 1);
        for (i, layer) in self.layers.iter().enumerate() {
            if i > 0 {
                // A mask per step, as when the steps were separate tensors.
                x = self.dropout.forward_parts(x, steps);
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

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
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
        let h = values(d.forward(x.clone(), false));
        assert!((h[0] - 0.388_847).abs() < 1e-5, "{h:?}");
        let h = values(d.step_by_step(d.input.forward(x), false));
        assert!((h[0] - 0.388_847).abs() < 1e-5, "{h:?}");
    }

    #[test]
    fn the_reverse_direction_reads_the_sequence_backwards() {
        let _rng = crate::fit::backend_rng();
        // The reverse pass over a sequence equals the forward pass over the reversed sequence,
        // with its outputs put back in time order.
        let device = Device::flex();
        let d = LstmDirection::new(3, 4, &device);
        let x = Tensor::<3>::random([5, 2, 3], Distribution::Normal(0.0, 1.0), &device);
        let a = values(d.forward(x.clone(), true));
        let b = values(d.forward(x.flip([0]), false).flip([0]));
        assert_eq!(a.len(), 5 * 2 * 4);
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-6);
        }
    }

    #[test]
    fn the_sequence_operation_gives_the_step_by_step_values_and_gradients() {
        let _rng = crate::fit::backend_rng();
        // Both directions, several steps, a batch and units enough for the matmuls to block:
        // the hidden states, and the gradients of the input and of both weights, against the
        // tensor ops one step at a time. The loss weighs every step and unit differently.
        let device = Device::flex().autodiff();
        device.seed(7);
        let d = LstmDirection::new(5, 6, &device);
        let x = Tensor::<3>::random([7, 3, 5], Distribution::Normal(0.0, 1.0), &device);
        let weights = Tensor::<3>::random([7, 3, 6], Distribution::Normal(0.0, 1.0), &device);
        for reverse in [false, true] {
            let grads = |fused: bool| {
                let x = x.clone().require_grad();
                let projected = d.input.forward(x.clone());
                let h = if fused {
                    let Some(h) = lstm_sequence::run(projected, d.recurrent.weight.val(), reverse)
                    else {
                        panic!("autodiff flex takes the sequence operation");
                    };
                    h
                } else {
                    d.step_by_step(projected, reverse)
                };
                let g = (h.clone() * weights.clone()).sum().backward();
                let (Some(dx), Some(dwi), Some(dwh)) = (
                    x.grad(&g),
                    d.input.weight.grad(&g),
                    d.recurrent.weight.grad(&g),
                ) else {
                    panic!("the input and both weights have a gradient");
                };
                [values(h), values(dx), values(dwi), values(dwh)]
            };
            let (ours, theirs) = (grads(true), grads(false));
            for (what, (a, b)) in ["h", "dx", "dW_ih", "dW_hh"]
                .iter()
                .zip(ours.iter().zip(&theirs))
            {
                assert!(!a.is_empty() && a.len() == b.len(), "{what}");
                for (p, q) in a.iter().zip(b) {
                    assert!(
                        (p - q).abs() <= 1e-5 * (1.0 + q.abs()),
                        "{what}: {p} vs {q}"
                    );
                }
            }
        }
    }

    #[test]
    fn shapes_that_do_not_pair_take_the_tensor_ops() {
        let device = Device::flex();
        let x = Tensor::<3>::zeros([2, 3, 8], &device);
        assert!(
            lstm_sequence::run(x.clone(), Tensor::<2>::zeros([2, 6], &device), false).is_none()
        );
        assert!(lstm_sequence::run(x, Tensor::<2>::zeros([3, 8], &device), false).is_none());
    }

    #[test]
    fn a_step_sees_the_past_forwards_and_the_future_backwards() {
        let _rng = crate::fit::backend_rng();
        // In one layer, changing the last step leaves the forward features of earlier steps
        // alone and moves the reverse ones. (Past one layer both see everything.)
        let device = Device::flex();
        let lstm = BiLstmStackConfig::new(2, 3).init(&device);
        let x = Tensor::<3>::random([1, 4, 2], Distribution::Normal(0.0, 1.0), &device);
        let changed = x.clone().slice_assign(
            s![.., 3..4, ..],
            Tensor::<3>::from_data(TensorData::new(vec![5.0f32, -5.0], [1, 1, 2]), &device),
        );
        let (a, b) = (lstm.forward(x), lstm.forward(changed));
        let part = |t: Tensor<3>, range: std::ops::Range<usize>| {
            t.slice(s![.., 0..3, range])
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_default()
        };
        assert_eq!(part(a.clone(), 0..3), part(b.clone(), 0..3));
        let (ra, rb) = (part(a, 3..6), part(b, 3..6));
        assert!(ra.iter().zip(&rb).any(|(p, q)| (p - q).abs() > 1e-4));
    }

    #[test]
    fn tanh_through_sigmoid_matches_tanh() {
        let device = Device::flex();
        let xs: Vec<f32> = (-200..=200).map(|i| i as f32 * 0.05).collect();
        let t = lstm_cell::tanh(Tensor::<2>::from_data(
            TensorData::new(xs.clone(), [1, xs.len()]),
            &device,
        ));
        let t = t.into_data().try_to_vec::<f32>().unwrap_or_default();
        assert_eq!(t.len(), xs.len());
        for (x, y) in xs.iter().zip(&t) {
            assert!(
                (x.tanh() - y).abs() < 1e-6,
                "tanh({x}) = {} vs {y}",
                x.tanh()
            );
        }
    }

    #[test]
    fn the_stack_gives_both_directions_for_every_step() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex();
        let lstm = BiLstmStackConfig::new(9, 8).with_layers(3).init(&device);
        let x = Tensor::<3>::random([2, 30, 9], Distribution::Normal(0.0, 1.0), &device);
        assert_eq!(lstm.forward(x).dims(), [2, 30, 16]);
    }
}
