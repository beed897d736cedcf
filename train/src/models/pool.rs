//! Max-pooling by two over the steps of `[steps, batch, channels]` (an odd last step dropped,
//! as `MaxPool1d(2)` does): as tensor ops (any backend) and, on burn's CPU backend (flex), as
//! one operation with its own backward.
//!
//! Why: as tensor ops the pool is a `max_dim` over a new axis of two, which flex computes
//! through its generic reduction with indices, and whose backward is a generic scatter of the
//! gradient into a zeroed copy of the input: the multi-direction model's four pools (two in
//! each of six branches) were a third of its training time on two threads, more than its
//! convolutions. Here step `2t` and step `2t + 1` are two contiguous blocks of
//! `[batch, channels]`, one pass keeps the larger of each pair and which one it was, and the
//! backward writes each gradient to that one. Ties go to the first step and a NaN wins, as
//! flex's `max_dim` picks them, so values and gradients are the tensor ops' exactly.

use super::flex::{record, tensor, values};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;
use std::sync::Arc;

/// The maximum of each pair of steps of `x` `[steps, batch, channels]`: `[steps / 2, batch,
/// channels]`.
pub fn pairs(x: Tensor<3>) -> Tensor<3> {
    fused(&x).unwrap_or_else(|| pairs_as_ops(x))
}

/// [`pairs`] as tensor ops.
fn pairs_as_ops(x: Tensor<3>) -> Tensor<3> {
    let [steps, batch, channels] = x.dims();
    let half = steps / 2;
    x.slice(s![0..2 * half, .., ..])
        .reshape([half, 2, batch, channels])
        .max_dim(1)
        .reshape([half, batch, channels])
}

/// The sizes of one call and, per output value, whether the second step of its pair won.
#[derive(Clone)]
struct Saved {
    input: [usize; 3],
    block: usize,
    second: Arc<[bool]>,
}

impl std::fmt::Debug for Saved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Saved[{:?}]", self.input)
    }
}

/// Whether `b` replaces `a` as the maximum, as flex's `max_dim` decides.
fn wins(a: f32, b: f32) -> bool {
    !a.is_nan() && (b.is_nan() || b > a)
}

/// The pooled values and which step of each pair they came from; `x` holds `steps` blocks of
/// `block` values.
fn forward(x: &[f32], block: usize) -> (Vec<f32>, Vec<bool>) {
    let block = block.max(1);
    let n = x.len() / block / 2 * block;
    let mut out = vec![0.0f32; n];
    let mut second = vec![false; n];
    // Written in place, not pushed, so that the comparison and the select vectorise.
    for ((pair, out), second) in x
        .chunks_exact(2 * block)
        .zip(out.chunks_exact_mut(block))
        .zip(second.chunks_exact_mut(block))
    {
        let (a, b) = pair.split_at(block);
        for (((o, s), &a), &b) in out.iter_mut().zip(second.iter_mut()).zip(a).zip(b) {
            let w = wins(a, b);
            *o = if w { b } else { a };
            *s = w;
        }
    }
    (out, second)
}

/// The input's gradient: each output's gradient at the step it came from, zero elsewhere.
fn backward(s: &Saved, grad: &[f32]) -> Vec<f32> {
    let mut dx = vec![0.0f32; s.input.iter().product()];
    for ((pair, g), w) in dx
        .chunks_exact_mut(2 * s.block.max(1))
        .zip(grad.chunks_exact(s.block.max(1)))
        .zip(s.second.chunks_exact(s.block.max(1)))
    {
        let (a, b) = pair.split_at_mut(s.block);
        for (((a, b), g), w) in a.iter_mut().zip(b).zip(g).zip(w) {
            if *w {
                *b = *g;
            } else {
                *a = *g;
            }
        }
    }
    dx
}

/// [`pairs`] on flex (with autodiff or without); `None` elsewhere or for an empty input.
fn fused(x: &Tensor<3>) -> Option<Tensor<3>> {
    let [steps, batch, channels] = x.dims();
    let (half, block) = (steps / 2, batch * channels);
    if half == 0 || block == 0 {
        return None;
    }
    let shape = [half, batch, channels];
    if let Ok(x) = x.clone().try_into_primitive::<Autodiff<Flex>>() {
        let node = [x.node()];
        let (out, second) = forward(&values(x.primitive())?, block);
        let saved = Saved {
            input: [steps, batch, channels],
            block,
            second: second.into(),
        };
        let out = record(PairsBackward, node, saved, tensor(out, shape));
        return Some(Tensor::from_primitive::<Autodiff<Flex>>(out));
    }
    let x = x.clone().try_into_primitive::<Flex>().ok()?;
    let (out, _) = forward(&values(&x)?, block);
    Some(Tensor::from_primitive::<Flex>(tensor(out, shape)))
}

#[derive(Debug)]
struct PairsBackward;

impl Backward<Flex, 1> for PairsBackward {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let saved = ops.state;
        let grad = grads.consume::<Flex>(&ops.node);
        let [parent] = ops.parents;
        if let (Some(node), Some(grad)) = (parent, values(&grad)) {
            let dx = backward(&saved, &grad);
            grads.register::<Flex>(node.id, tensor(dx, saved.input));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap_or_default()
    }

    #[test]
    fn five_steps_by_hand() {
        // One window, one channel: steps [1, 3, 2, 2, 9] -> pairs (1, 3) and (2, 2), the odd
        // last step dropped: [3, 2]. The gradient [10, 20] goes to step 1 (the 3) and to step
        // 2 (the tie's first), none to the dropped step.
        let device = Device::flex().autodiff();
        let x = Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 3.0, 2.0, 2.0, 9.0], [5, 1, 1]),
            &device,
        )
        .require_grad();
        let y = pairs(x.clone());
        assert_eq!(vec(y.clone()), vec![3.0, 2.0]);
        let g = Tensor::<3>::from_data(TensorData::new(vec![10.0f32, 20.0], [2, 1, 1]), &device);
        let grads = (y * g).sum().backward();
        let dx = x.grad(&grads).map(vec).unwrap_or_default();
        assert_eq!(dx, vec![0.0, 10.0, 20.0, 0.0, 0.0]);
    }

    #[test]
    fn it_gives_the_tensor_ops_values_and_gradient() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex().autodiff();
        device.seed(4);
        // ReLU'd values, so ties at zero are common, as in the model.
        let x0 =
            Tensor::<3>::random([15, 4, 3], Distribution::Normal(0.0, 1.0), &device).clamp_min(0.0);
        let g = Tensor::<3>::random([7, 4, 3], Distribution::Normal(0.0, 1.0), &device);
        let run = |fused_path: bool| {
            let x = x0.clone().require_grad();
            let y = if fused_path {
                pairs(x.clone())
            } else {
                pairs_as_ops(x.clone())
            };
            let grads = (y.clone() * g.clone()).sum().backward();
            (vec(y), x.grad(&grads).map(vec).unwrap_or_default())
        };
        let (a, b) = (run(true), run(false));
        assert_eq!(a, b, "values and gradient, exactly");
        assert!(
            a.1.iter().filter(|v| **v == 0.0).count() >= 4 * 3 * 8,
            "the losers get zero"
        );
        // Without autodiff, the same values.
        let plain = Device::flex();
        let x = Tensor::<3>::from_data(x0.clone().into_data(), &plain);
        assert_eq!(vec(pairs(x)), a.0);
    }
}
