//! burn's `Conv1d` and `GroupNorm` layers applied to step-major sequences (`[steps, batch,
//! channels]`), each convolution computed as one matmul over the whole batch.
//!
//! Why: on the `flex` backend a `Conv1d` runs one small matmul per batch element (an output
//! of ~34 steps per call, too narrow for the matmul kernels to run at speed) and its input
//! gradient goes through a transposed convolution. Here the taps are gathered into
//! `[steps * batch, kernel * channels]`, so the forward and both gradients are single large
//! matmuls; with the steps outermost every tap is a contiguous block of its input, which flex
//! copies (and its backward writes) in one run. The parameters stay burn's modules, so weights
//! saved either way load into the other.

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
    let device = x.device();
    let zeros = |n| Tensor::<3>::zeros([n, batch, channels], &device);
    let x = match (left, right) {
        (0, 0) => x,
        (0, r) => Tensor::cat(vec![x, zeros(r)], 0),
        (l, 0) => Tensor::cat(vec![zeros(l), x], 0),
        (l, r) => Tensor::cat(vec![zeros(l), x, zeros(r)], 0),
    };
    let len = (steps + left + right).saturating_sub(span);
    // Tap j of output step t reads padded step t + j * dilation. The taps are joined along the
    // channels, `[.., kernel * channels]` (flex copies a join across a new last axis value by
    // value), so the weights are reordered to match.
    let taps: Vec<Tensor<3>> = (0..kernel)
        .map(|j| {
            x.clone()
                .slice(s![j * dilation..j * dilation + len, .., ..])
        })
        .collect();
    let cols = Tensor::cat(taps, 2).reshape([len * batch, kernel * channels]);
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
    fn a_two_tap_kernel_by_hand() {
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
