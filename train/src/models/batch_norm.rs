//! Batch normalisation over the rows of `[rows, channels]` while training, as one operation
//! with its own backward on burn's CPU backend (flex), on burn's `BatchNorm` module (its
//! parameters, running statistics and momentum, so records load either way).
//!
//! Why: burn's training path takes each channel's statistics over a transposed copy of the
//! input (`swap_dims(0, 1)` then a reshape, which copies), twice forward and again backward;
//! in the multi-array models, whose batch norms run over `[steps x batch, channels]`, those
//! copies were 7 % of the multi-array species model's profile. Here one pass over the rows
//! sums each channel, one normalises, and the backward is two passes. The arithmetic is
//! burn's: the biased variance normalises the batch and enters the running variance.
//! Evaluation, other backends and other shapes run burn's module.

use super::flex::{Tracked, record, tensor, values};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::{Autodiff, Flex};
use burn::module::{ParamId, RunningState};
use burn::nn::{BatchNorm, BatchNormConfig};
use burn::prelude::*;
use std::sync::Arc;

/// burn's `BatchNorm` over `channels` (burn's defaults), its running statistics under ids that
/// `ids` hands out rather than ids burn draws at random per process, so that a run's weights
/// file is the same bytes for the same seed (the other parameters are numbered when the run
/// saves them, which a module mapper cannot do for running statistics).
pub fn init(channels: usize, ids: &mut RunningIds, device: &Device) -> BatchNorm {
    let mut norm = BatchNormConfig::new(channels).init(device);
    norm.running_mean = RunningState::with_id(ids.next(), Tensor::zeros([channels], device));
    norm.running_var = RunningState::with_id(ids.next(), Tensor::ones([channels], device));
    norm
}

/// The ids of one model's running statistics, above any the saved parameters are numbered
/// with (a model has fewer than 2^32 parameters).
#[derive(Debug)]
pub struct RunningIds(u64);

impl Default for RunningIds {
    fn default() -> Self {
        Self(1 << 32)
    }
}

impl RunningIds {
    fn next(&mut self) -> ParamId {
        self.0 += 1;
        ParamId::from(self.0)
    }
}

/// `norm` over `x` `[rows, channels]`, each channel's statistics over the rows.
pub fn rows(norm: &BatchNorm, x: Tensor<2>) -> Tensor<2> {
    let training = x.device().is_autodiff() && norm.training.is_enabled();
    if training && let Some((y, mean, var)) = fused(norm, x.clone()) {
        let m = norm.momentum;
        let device = y.device();
        let blend = |running: Tensor<1>, batch: Vec<f32>| {
            let [n] = running.dims();
            let batch = Tensor::<1>::from_data(TensorData::new(batch, [n]), &device);
            running
                .mul_scalar(1.0 - m)
                .add(batch.mul_scalar(m))
                .detach()
        };
        norm.running_mean.update(blend(
            norm.running_mean.value_sync().to_device(&device),
            mean,
        ));
        norm.running_var
            .update(blend(norm.running_var.value_sync().to_device(&device), var));
        return y;
    }
    norm.forward(x)
}

/// The output and the batch's mean and (biased) variance per channel, on autodiff flex.
fn fused(norm: &BatchNorm, x: Tensor<2>) -> Option<(Tensor<2>, Vec<f32>, Vec<f32>)> {
    let prim = |t: Tensor<2>| t.try_into_primitive::<Autodiff<Flex>>().ok();
    let prim1 = |t: Tensor<1>| t.try_into_primitive::<Autodiff<Flex>>().ok();
    let (x, gamma, beta) = (prim(x)?, prim1(norm.gamma.val())?, prim1(norm.beta.val())?);
    let (out, mean, var) = tracked(x, gamma, beta, norm.epsilon as f32)?;
    Some((Tensor::from_primitive::<Autodiff<Flex>>(out), mean, var))
}

/// What the backward keeps.
#[derive(Clone)]
struct Saved {
    rows: usize,
    channels: usize,
    normalised: Arc<[f32]>,
    inv_std: Arc<[f32]>,
    gamma: Arc<[f32]>,
}

impl std::fmt::Debug for Saved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Saved[{} x {}]", self.rows, self.channels)
    }
}

/// Per channel over the rows: the mean and the mean squared deviation.
fn statistics(x: &[f32], channels: usize) -> (Vec<f32>, Vec<f32>) {
    let rows = (x.len() / channels).max(1) as f32;
    let mut mean = vec![0.0f32; channels];
    for row in x.chunks_exact(channels) {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m /= rows);
    let mut var = vec![0.0f32; channels];
    for row in x.chunks_exact(channels) {
        for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
            *s += (v - m) * (v - m);
        }
    }
    var.iter_mut().for_each(|s| *s /= rows);
    (mean, var)
}

/// The gradients of the input, gamma and beta from the output's.
fn backward(s: &Saved, grad: &[f32]) -> [Vec<f32>; 3] {
    let c = s.channels;
    let mut d_gamma = vec![0.0f32; c];
    let mut d_beta = vec![0.0f32; c];
    for (g, n) in grad.chunks_exact(c).zip(s.normalised.chunks_exact(c)) {
        for j in 0..c {
            d_beta[j] += g[j];
            d_gamma[j] += g[j] * n[j];
        }
    }
    // dx = gamma inv_std (g - mean(g) - n mean(g n)), the means over the rows.
    let rows = s.rows.max(1) as f32;
    let mut dx = vec![0.0f32; grad.len()];
    for ((d, g), n) in dx
        .chunks_exact_mut(c)
        .zip(grad.chunks_exact(c))
        .zip(s.normalised.chunks_exact(c))
    {
        for j in 0..c {
            let centred = g[j] - d_beta[j] / rows - n[j] * d_gamma[j] / rows;
            d[j] = s.gamma[j] * s.inv_std[j] * centred;
        }
    }
    [dx, d_gamma, d_beta]
}

#[derive(Debug)]
struct RowsBackward;

impl Backward<Flex, 3> for RowsBackward {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let saved = ops.state;
        let grad = grads.consume::<Flex>(&ops.node);
        let Some(grad) = values(&grad) else {
            return;
        };
        let [dx, d_gamma, d_beta] = backward(&saved, &grad);
        let [x, gamma, beta] = ops.parents;
        let c = saved.channels;
        if let Some(node) = x {
            grads.register::<Flex>(node.id, tensor(dx, [saved.rows, c]));
        }
        if let Some(node) = gamma {
            grads.register::<Flex>(node.id, tensor(d_gamma, [c]));
        }
        if let Some(node) = beta {
            grads.register::<Flex>(node.id, tensor(d_beta, [c]));
        }
    }
}

/// The normalisation on the inner tensors, registered as one node; `None` for shapes that do
/// not pair or an empty batch.
fn tracked(
    x: Tracked,
    gamma: Tracked,
    beta: Tracked,
    epsilon: f32,
) -> Option<(Tracked, Vec<f32>, Vec<f32>)> {
    let nodes = [x.node(), gamma.node(), beta.node()];
    let shape = x.primitive().layout().shape();
    let &[rows, channels] = &shape[..] else {
        return None;
    };
    let (g, b) = (values(gamma.primitive())?, values(beta.primitive())?);
    if rows == 0 || channels == 0 || g.len() != channels || b.len() != channels {
        return None;
    }
    let xs = values(x.primitive())?;
    let (mean, var) = statistics(&xs, channels);
    let inv_std: Vec<f32> = var.iter().map(|v| 1.0 / (v + epsilon).sqrt()).collect();
    let mut normalised = vec![0.0f32; xs.len()];
    let mut out = vec![0.0f32; xs.len()];
    for ((n, o), x) in normalised
        .chunks_exact_mut(channels)
        .zip(out.chunks_exact_mut(channels))
        .zip(xs.chunks_exact(channels))
    {
        for j in 0..channels {
            n[j] = (x[j] - mean[j]) * inv_std[j];
            o[j] = n[j] * g[j] + b[j];
        }
    }
    let saved = Saved {
        rows,
        channels,
        normalised: normalised.into(),
        inv_std: inv_std.into(),
        gamma: g.into_owned().into(),
    };
    let out = record(RowsBackward, nodes, saved, tensor(out, [rows, channels]));
    Some((out, mean, var))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap_or_default()
    }

    fn close(what: &str, a: &[f32], b: &[f32], tol: f32) {
        assert!(!a.is_empty() && a.len() == b.len(), "{what}");
        for (p, q) in a.iter().zip(b) {
            assert!((p - q).abs() <= tol * (1.0 + q.abs()), "{what}: {p} vs {q}");
        }
    }

    #[test]
    fn one_channel_by_hand() {
        let _rng = crate::fit::backend_rng();
        // Rows 1, 2, 3, 6: mean 3, biased variance (4 + 1 + 0 + 9) / 4 = 3.5, so the outputs
        // are (x - 3) / sqrt(3.5 + 1e-5) with gamma 1 and beta 0; the running mean moves a
        // tenth of the way to 3 (0.3) and the running variance from 1 to 0.9 + 0.35 = 1.25.
        let device = Device::flex().autodiff();
        let norm = BatchNormConfig::new(1).init(&device);
        let x = Tensor::<2>::from_data(
            TensorData::new(vec![1.0f32, 2.0, 3.0, 6.0], [4, 1]),
            &device,
        );
        let y = vec(rows(&norm, x));
        let s = (3.5f32 + 1e-5).sqrt();
        close("y", &y, &[-2.0 / s, -1.0 / s, 0.0, 3.0 / s], 1e-6);
        close("mean", &vec(norm.running_mean.value_sync()), &[0.3], 1e-6);
        close("var", &vec(norm.running_var.value_sync()), &[1.25], 1e-6);
    }

    #[test]
    fn it_gives_burns_values_gradients_and_running_statistics() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex().autodiff();
        device.seed(4);
        let (n, c) = (37, 6);
        let x = Tensor::<2>::random([n, c], Distribution::Normal(1.0, 2.0), &device);
        let weights = Tensor::<2>::random([n, c], Distribution::Normal(0.0, 1.0), &device);
        // Gamma away from its initial ones, so that its part of dx is tested; a layer each,
        // since a layer's clone shares its running statistics.
        let gamma = Tensor::<1>::random([c], Distribution::Normal(1.0, 0.5), &device);
        let run = |fused: bool| {
            let mut norm = BatchNormConfig::new(c).init(&device);
            norm.gamma = burn::module::Param::from_tensor(gamma.clone());
            let x = x.clone().require_grad();
            let y = if fused {
                rows(&norm, x.clone())
            } else {
                norm.forward(x.clone())
            };
            let g = (y.clone() * weights.clone()).sum().backward();
            let (Some(dx), Some(dg), Some(db)) =
                (x.grad(&g), norm.gamma.grad(&g), norm.beta.grad(&g))
            else {
                panic!("the input, gamma and beta have a gradient");
            };
            [
                vec(y),
                vec(dx),
                vec(dg),
                vec(db),
                vec(norm.running_mean.value_sync()),
                vec(norm.running_var.value_sync()),
            ]
        };
        let (ours, theirs) = (run(true), run(false));
        let names = [
            "y",
            "dx",
            "d_gamma",
            "d_beta",
            "running mean",
            "running var",
        ];
        for (what, (a, b)) in names.iter().zip(ours.iter().zip(&theirs)) {
            close(what, a, b, 1e-5);
        }
    }
}
