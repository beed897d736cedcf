//! burn's `Conv1d` and `GroupNorm` layers applied to step-major sequences (`[steps, batch,
//! channels]`), each convolution computed as one matmul over the whole batch.
//!
//! Why: on the `flex` backend a `Conv1d` runs one small matmul per batch element (an output
//! of ~34 steps per call, too narrow for the matmul kernels to run at speed) and its input
//! gradient goes through a transposed convolution. Here the taps are gathered into
//! `[steps * batch, kernel * channels]` ([`taps`]), so the forward and both gradients are
//! single large matmuls; with the steps outermost every tap is a contiguous block of its input.
//! The parameters stay burn's modules, so weights saved either way load into the other.

use super::flex::{record, tensor, values};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::{Autodiff, Flex};
use burn::nn::conv::Conv1d;
use burn::nn::{GroupNorm, PaddingConfig1d};
use burn::prelude::*;

/// `conv` (stride 1, one group, zero-padded as its `padding` says) over `x` `[steps, batch,
/// in]`: `[steps + padding - dilation (kernel - 1), batch, out]`.
pub fn conv1d(conv: &Conv1d, x: Tensor<3>) -> Tensor<3> {
    let [steps, batch, channels] = x.dims();
    let [out, _, kernel] = conv.weight.dims();
    let dilation = conv.dilation;
    let span = dilation * (kernel - 1);
    let (left, right) = match conv.padding {
        PaddingConfig1d::Valid => (0, 0),
        PaddingConfig1d::Same => (span / 2, span - span / 2),
        PaddingConfig1d::Explicit(left, right) => (left, right),
    };
    let len = (steps + left + right).saturating_sub(span);
    let cols = taps(x, kernel, dilation, [left, right]);
    let weight = conv
        .weight
        .val()
        .swap_dims(1, 2)
        .reshape([out, kernel * channels])
        .transpose();
    let y = cols.matmul(weight);
    let y = match &conv.bias {
        Some(bias) => y + bias.val().unsqueeze_dim(0),
        None => y,
    };
    y.reshape([len, batch, out])
}

/// The convolution's input columns: `x` `[steps, batch, channels]`, zero-padded by `pad`
/// steps before and after, -> `[len batch, kernel channels]`, where row `t batch + b` holds
/// padded steps `t, t + dilation, ..` of window `b`, tap-major (`len = steps + pad - dilation
/// (kernel - 1)`).
///
/// On flex one pass writes the columns and one pass adds their gradient back (`TapsBackward`);
/// as tensor ops (other backends) the padding, every tap's slice and the join each copy the
/// input again, and each slice's backward writes a zeroed copy of it: in the multi-array species
/// model's encoder that traffic was a third of its training time.
pub fn taps(x: Tensor<3>, kernel: usize, dilation: usize, pad: [usize; 2]) -> Tensor<2> {
    let geometry = Taps::of(&x, kernel, dilation, pad);
    fused_taps(x.clone(), geometry).unwrap_or_else(|| taps_as_ops(x, geometry))
}

/// How the columns are cut from the input.
#[derive(Clone, Copy, Debug)]
struct Taps {
    steps: usize,
    batch: usize,
    channels: usize,
    kernel: usize,
    dilation: usize,
    left: usize,
    len: usize,
}

impl Taps {
    fn of(x: &Tensor<3>, kernel: usize, dilation: usize, [left, right]: [usize; 2]) -> Self {
        let [steps, batch, channels] = x.dims();
        let len = (steps + left + right).saturating_sub(dilation * (kernel.max(1) - 1));
        Self {
            steps,
            batch,
            channels,
            kernel,
            dilation,
            left,
            len,
        }
    }

    /// For output step `t` and tap `j`, the input step it reads, or `None` in the padding.
    fn source(&self, t: usize, j: usize) -> Option<usize> {
        (t + j * self.dilation)
            .checked_sub(self.left)
            .filter(|&s| s < self.steps)
    }

    fn shape(&self) -> [usize; 2] {
        [self.len * self.batch, self.kernel * self.channels]
    }

    /// The columns of `x` (row-major `[steps, batch, channels]`).
    fn forward(&self, x: &[f32]) -> Vec<f32> {
        let (b, c, k) = (self.batch, self.channels, self.kernel);
        let mut cols = vec![0.0f32; self.len * b * k * c];
        for (t, rows) in cols.chunks_exact_mut(b * k * c).enumerate() {
            for j in 0..k {
                let Some(s) = self.source(t, j) else { continue };
                let window = &x[s * b * c..(s + 1) * b * c];
                for (row, from) in rows.chunks_exact_mut(k * c).zip(window.chunks_exact(c)) {
                    row[j * c..(j + 1) * c].copy_from_slice(from);
                }
            }
        }
        cols
    }

    /// The input's gradient from the columns': each column added back where it was read.
    fn backward(&self, grad: &[f32]) -> Vec<f32> {
        let (b, c, k) = (self.batch, self.channels, self.kernel);
        let mut dx = vec![0.0f32; self.steps * b * c];
        for (t, rows) in grad.chunks_exact(b * k * c).enumerate() {
            for j in 0..k {
                let Some(s) = self.source(t, j) else { continue };
                let window = &mut dx[s * b * c..(s + 1) * b * c];
                for (row, to) in rows.chunks_exact(k * c).zip(window.chunks_exact_mut(c)) {
                    for (d, g) in to.iter_mut().zip(&row[j * c..(j + 1) * c]) {
                        *d += g;
                    }
                }
            }
        }
        dx
    }
}

/// [`taps`] as tensor ops, for any backend.
fn taps_as_ops(x: Tensor<3>, g: Taps) -> Tensor<2> {
    let device = x.device();
    let right = (g.len + g.dilation * (g.kernel.max(1) - 1)).saturating_sub(g.steps + g.left);
    let zeros = |n| Tensor::<3>::zeros([n, g.batch, g.channels], &device);
    let x = match (g.left, right) {
        (0, 0) => x,
        (0, r) => Tensor::cat(vec![x, zeros(r)], 0),
        (l, 0) => Tensor::cat(vec![zeros(l), x], 0),
        (l, r) => Tensor::cat(vec![zeros(l), x, zeros(r)], 0),
    };
    // flex copies a join across a new last axis value by value, so the taps are joined along
    // the channels.
    let taps: Vec<Tensor<3>> = (0..g.kernel)
        .map(|j| {
            x.clone()
                .slice(s![j * g.dilation..j * g.dilation + g.len, .., ..])
        })
        .collect();
    Tensor::cat(taps, 2).reshape(g.shape())
}

/// [`taps`] on flex (with autodiff or without); `None` elsewhere.
fn fused_taps(x: Tensor<3>, g: Taps) -> Option<Tensor<2>> {
    if let Ok(x) = x.clone().try_into_primitive::<Autodiff<Flex>>() {
        let node = [x.node()];
        let cols = tensor(g.forward(&values(x.primitive())?), g.shape());
        let out = record(TapsBackward, node, g, cols);
        return Some(Tensor::from_primitive::<Autodiff<Flex>>(out));
    }
    let x = x.try_into_primitive::<Flex>().ok()?;
    let cols = tensor(g.forward(&values(&x)?), g.shape());
    Some(Tensor::from_primitive::<Flex>(cols))
}

#[derive(Debug)]
struct TapsBackward;

impl Backward<Flex, 1> for TapsBackward {
    type State = Taps;

    fn backward(self, ops: Ops<Taps, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let g = ops.state;
        let grad = grads.consume::<Flex>(&ops.node);
        let [parent] = ops.parents;
        if let (Some(node), Some(grad)) = (parent, values(&grad)) {
            let dx = g.backward(&grad);
            grads.register::<Flex>(node.id, tensor(dx, [g.steps, g.batch, g.channels]));
        }
    }
}

/// `norm` over `x` `[steps, batch, channels]`.
pub fn group_norm(norm: &GroupNorm, x: Tensor<3>) -> Tensor<3> {
    if norm.num_groups != 1 {
        return norm.forward(x.permute([1, 2, 0])).permute([2, 0, 1]);
    }
    // One group: all the values of a window share one mean and variance (means over the
    // channels, then over the steps: equal counts, so the mean of the means is the mean).
    let [_, _, channels] = x.dims();
    let centred = x.clone() - x.mean_dim(2).mean_dim(0);
    let var = centred.clone().square().mean_dim(2).mean_dim(0);
    let y = centred / var.add_scalar(norm.epsilon).sqrt();
    match (&norm.gamma, &norm.beta) {
        (Some(gamma), Some(beta)) => {
            y * gamma.val().reshape([1, 1, channels]) + beta.val().reshape([1, 1, channels])
        }
        _ => y,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv1dConfig;
    use burn::nn::{GroupNormConfig, PaddingConfig1d};
    use burn::tensor::Distribution;

    fn close(a: Tensor<3>, b: Tensor<3>) {
        assert_eq!(a.dims(), b.dims());
        let a = a.into_data().try_to_vec::<f32>().unwrap_or_default();
        let b = b.into_data().try_to_vec::<f32>().unwrap_or_default();
        assert!(!a.is_empty() && a.len() == b.len());
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-4, "{p} vs {q}");
        }
    }

    #[test]
    fn matches_burns_conv1d_for_dilations_paddings_and_the_1x1() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex();
        for (input, output, kernel, dilation, pad) in [
            (9, 8, 5, 1, 4),
            (8, 8, 5, 2, 8),
            (9, 8, 1, 1, 0),
            (3, 2, 3, 2, 0),
        ] {
            let conv = Conv1dConfig::new(input, output, kernel)
                .with_dilation(dilation)
                .with_padding(PaddingConfig1d::Explicit(pad, pad))
                .init(&device);
            let x = Tensor::<3>::random([11, 3, input], Distribution::Normal(0.0, 1.0), &device);
            let theirs = conv
                .forward(x.clone().permute([1, 2, 0]))
                .permute([2, 0, 1]);
            close(conv1d(&conv, x), theirs);
        }
    }

    #[test]
    fn the_fused_taps_are_the_tensor_ops_taps_values_and_gradient() {
        let _rng = crate::fit::backend_rng();
        // Padding on both sides, one side and none, dilations 1 and 2, a 1x1; the loss weighs
        // every column differently so each tap's gradient counts.
        let device = Device::flex().autodiff();
        device.seed(7);
        for (kernel, dilation, pad) in [
            (5, 1, [4, 4]),
            (5, 2, [8, 8]),
            (3, 1, [1, 0]),
            (1, 1, [0, 0]),
            (3, 2, [0, 0]),
        ] {
            let x = Tensor::<3>::random([6, 4, 3], Distribution::Normal(0.0, 1.0), &device);
            let g = Taps::of(&x, kernel, dilation, pad);
            let weights = Tensor::<2>::random(g.shape(), Distribution::Normal(0.0, 1.0), &device);
            let run = |f: &dyn Fn(Tensor<3>) -> Tensor<2>| {
                let x = x.clone().require_grad();
                let cols = f(x.clone());
                let grads = (cols.clone() * weights.clone()).sum().backward();
                let Some(dx) = x.grad(&grads) else {
                    panic!("the input has a gradient");
                };
                let v = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
                (
                    v(cols),
                    dx.into_data().try_to_vec::<f32>().unwrap_or_default(),
                )
            };
            let Some(_) = fused_taps(x.clone(), g) else {
                panic!("flex takes the fused taps");
            };
            let (cols, dx) = run(&|x| taps(x, kernel, dilation, pad));
            let (cols_ops, dx_ops) = run(&|x| taps_as_ops(x, g));
            assert_eq!(cols.len(), g.len * 4 * kernel * 3);
            assert_eq!(cols, cols_ops, "k {kernel} d {dilation} pad {pad:?}");
            assert_eq!(dx.len(), 6 * 4 * 3);
            for (a, b) in dx.iter().zip(&dx_ops) {
                assert!((a - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn taps_by_hand() {
        // One window, one channel, x = [1, 2, 3], kernel 2, dilation 1, one zero step on the
        // left: padded [0, 1, 2, 3] gives rows [0, 1], [1, 2], [2, 3]. Without autodiff.
        let device = Device::flex();
        let x = Tensor::<3>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0], [3, 1, 1]), &device);
        let cols = taps(x, 2, 1, [1, 0]);
        assert_eq!(cols.dims(), [3, 2]);
        let cols = cols.into_data().try_to_vec::<f32>().unwrap_or_default();
        assert_eq!(cols, vec![0.0, 1.0, 1.0, 2.0, 2.0, 3.0]);
    }

    #[test]
    fn a_two_tap_kernel_by_hand() {
        let _rng = crate::fit::backend_rng();
        // One channel, weights [1, 10], bias 0.5, dilation 2, no padding: y_t = x_t + 10 x_{t+2}
        // + 0.5, so x = [1, 2, 3, 4] gives [1 + 30 + 0.5, 2 + 40 + 0.5].
        let device = Device::flex();
        let mut conv = Conv1dConfig::new(1, 1, 2).with_dilation(2).init(&device);
        conv.weight = burn::module::Param::from_tensor(Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 10.0], [1, 1, 2]),
            &device,
        ));
        conv.bias = Some(burn::module::Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(vec![0.5f32], [1]),
            &device,
        )));
        let x = Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [4, 1, 1]),
            &device,
        );
        let y = conv1d(&conv, x)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        assert_eq!(y, vec![31.5, 42.5]);
    }

    #[test]
    fn matches_burns_group_norm_with_one_group_and_several() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex();
        for groups in [1, 2] {
            let norm = GroupNormConfig::new(groups, 4).init(&device);
            let norm = GroupNorm {
                gamma: Some(burn::module::Param::from_tensor(Tensor::<1>::random(
                    [4],
                    Distribution::Normal(1.0, 0.5),
                    &device,
                ))),
                ..norm
            };
            let x = Tensor::<3>::random([7, 2, 4], Distribution::Normal(3.0, 2.0), &device);
            let theirs = norm
                .forward(x.clone().permute([1, 2, 0]))
                .permute([2, 0, 1]);
            close(group_norm(&norm, x), theirs);
        }
    }
}
