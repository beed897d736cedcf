//! Dropout with burn's semantics (zero each element with probability `prob` while training on
//! an autodiff device, scale the kept ones by `1 / (1 - prob)`; identity otherwise) and the
//! same record (`prob`, `training`), so saved weights load either way.
//!
//! Why not burn's `Dropout`: on the `flex` backend it draws one Bernoulli float per element
//! through the backend's generic sampler, which profiled at a fifth of the species model's
//! training time, and it multiplies twice (mask, then scale). Here the mask, already scaled, is
//! drawn on the host from a ChaCha8 stream seeded by the backend RNG (so a run seed still fixes
//! every mask), and applied with one multiplication.

use burn::module::{Flag, Param};
use burn::prelude::*;
use burn::tensor::Distribution;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A dropout layer; build it with [`Dropout::new`].
#[derive(Module, Debug)]
pub struct Dropout {
    /// The probability of zeroing an element.
    pub prob: f64,
    /// Whether to behave as during training (cleared by `valid()` and `freeze`).
    pub training: Param<Flag>,
}

impl Dropout {
    /// A layer zeroing with probability `prob`, clamped into `[0, 1)`.
    pub fn new(prob: f64) -> Self {
        let prob = if prob.is_finite() {
            prob.clamp(0.0, 1.0 - f64::EPSILON)
        } else {
            0.0
        };
        Self {
            prob,
            training: Param::from_bool(true),
        }
    }

    /// Applies the layer; any shape.
    pub fn forward<const D: usize>(&self, input: Tensor<D>) -> Tensor<D> {
        let device = input.device();
        if !self.training.is_enabled() || !device.is_autodiff() || self.prob == 0.0 {
            return input;
        }
        let shape = input.shape();
        let mask = mask(shape.num_elements(), self.prob, stream_seed(&device));
        input * Tensor::<D>::from_data(TensorData::new(mask, shape), &device)
    }
}

/// A seed for one mask, drawn from the backend RNG (which the run seed fixes).
fn stream_seed(device: &Device) -> u64 {
    let draws = Tensor::<1>::random([2], Distribution::Default, device)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    draws
        .iter()
        .fold(0u64, |s, d| (s << 32) | u64::from(d.to_bits()))
}

/// `n` mask values: `1 / (1 - prob)` kept, `0` dropped, each kept with probability `1 - prob`
/// (`prob` in `(0, 1)`).
fn mask(n: usize, prob: f64, seed: u64) -> Vec<f32> {
    let keep = 1.0 - prob;
    // Kept when a uniform u32 falls below keep * 2^32. The draws are made a block at a time
    // into a buffer that stays in cache, then compared, which the compiler vectorises.
    let threshold = (keep * 4_294_967_296.0) as u32;
    let scale = (1.0 / keep) as f32;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![0.0f32; n];
    let mut draws = [0u32; 256];
    for chunk in out.chunks_mut(draws.len()) {
        let draws = &mut draws[..chunk.len()];
        rng.fill(&mut *draws);
        for (o, r) in chunk.iter_mut().zip(draws.iter()) {
            *o = if *r < threshold { scale } else { 0.0 };
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mask_keeps_the_right_share_scaled() {
        let m = mask(100_000, 0.4, 7);
        let kept: Vec<&f32> = m.iter().filter(|v| **v != 0.0).collect();
        // 60 000 expected; the binomial std is ~155, so 1 000 off would be a bug.
        assert!((kept.len() as i64 - 60_000).abs() < 1_000, "{}", kept.len());
        assert!(kept.iter().all(|v| (**v - 1.0 / 0.6).abs() < 1e-6));
        assert_eq!(m, mask(100_000, 0.4, 7), "a seed fixes the mask");
        assert_ne!(m, mask(100_000, 0.4, 8));
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap_or_default()
    }

    #[test]
    fn training_drops_and_scales_evaluation_passes_through() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex().autodiff();
        device.seed(3);
        let x = Tensor::<2>::ones([50, 40], &device);
        let layer = Dropout::new(0.5);
        let y = values(layer.forward(x.clone()));
        assert_eq!(y.len(), 2000);
        assert!(y.iter().all(|v| *v == 0.0 || (*v - 2.0).abs() < 1e-6));
        let zeros = y.iter().filter(|v| **v == 0.0).count();
        assert!((800..1200).contains(&zeros), "{zeros} of 2000 dropped");

        // The same backend seed gives the same mask; validation mode and plain devices pass
        // the input through unchanged.
        device.seed(3);
        assert_eq!(y, values(layer.forward(x.clone())));
        let ones = vec![1.0f32; 2000];
        let valid = layer.valid();
        assert_eq!(
            values(valid.forward(Tensor::<2>::ones([50, 40], &Device::flex()))),
            ones
        );
        assert_eq!(
            values(layer.forward(Tensor::<2>::ones([50, 40], &Device::flex()))),
            ones
        );
    }

    #[test]
    fn the_gradient_flows_through_kept_elements_only() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex().autodiff();
        device.seed(11);
        let x = Tensor::<1>::ones([64], &device).require_grad();
        let y = Dropout::new(0.25).forward(x.clone());
        let out = values(y.clone());
        assert_eq!(out.len(), 64);
        let grads = y.sum().backward();
        let Some(g) = x.grad(&grads) else {
            panic!("x has no gradient");
        };
        assert_eq!(values(g), out, "d(x * mask)/dx = mask");
    }
}
