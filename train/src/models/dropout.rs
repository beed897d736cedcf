//! Dropout with burn's semantics (zero each element with probability `prob` while training on
//! an autodiff device, scale the kept ones by `1 / (1 - prob)`; identity otherwise) and the
//! same record (`prob`, `training`), so saved weights load either way.
//!
//! Why not burn's `Dropout`: on the `flex` backend it draws one Bernoulli float per element
//! through the backend's generic sampler, which profiled at a fifth of the species model's
//! training time, and it multiplies twice (mask, then scale). Here the mask, already scaled, is
//! drawn on the host from a ChaCha8 stream seeded by the backend RNG (so a run seed still fixes
//! every mask), and applied with one multiplication. Inside [`with_stream`] the seeds come from
//! a stream of the caller's instead, so the shards of a batch that train on parallel threads
//! draw the same masks however the threads interleave.

use burn::module::{Flag, Param};
use burn::prelude::*;
use burn::tensor::Distribution;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cell::RefCell;

thread_local! {
    /// Where this thread's mask seeds come from inside [`with_stream`]; `None`: the backend RNG.
    static STREAM: RefCell<Option<ChaCha8Rng>> = const { RefCell::new(None) };
}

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

    /// Whether the layer drops anything on `device`: while training, on an autodiff device.
    fn active(&self, device: &Device) -> bool {
        self.training.is_enabled() && device.is_autodiff() && self.prob != 0.0
    }

    /// Applies the layer; any shape.
    pub fn forward<const D: usize>(&self, input: Tensor<D>) -> Tensor<D> {
        let device = input.device();
        if !self.active(&device) {
            return input;
        }
        let shape = input.shape();
        let mask = mask(shape.num_elements(), self.prob, stream_seed(&device));
        input * Tensor::<D>::from_data(TensorData::new(mask, shape), &device)
    }

    /// The mask [`Dropout::forward`] would multiply `n` values by (scaled, from the same
    /// seeds), for an operation that applies it itself; `None` when the layer drops nothing.
    pub fn draw(&self, n: usize, device: &Device) -> Option<Vec<f32>> {
        self.active(device)
            .then(|| mask(n, self.prob, stream_seed(device)))
    }

    /// Applies the layer to `parts` equal slices of the input's first axis, each masked as if
    /// it were a tensor of its own, in order (a seed each): a sequence held step-major as one
    /// tensor draws the masks its steps drew as separate tensors.
    pub fn forward_parts<const D: usize>(&self, input: Tensor<D>, parts: usize) -> Tensor<D> {
        let device = input.device();
        if !self.active(&device) {
            return input;
        }
        let shape = input.shape();
        let n = shape.num_elements();
        let parts = parts.clamp(1, n.max(1));
        if !n.is_multiple_of(parts) {
            return self.forward(input);
        }
        let mask: Vec<f32> = (0..parts)
            .flat_map(|_| mask(n / parts, self.prob, stream_seed(&device)))
            .collect();
        input * Tensor::<D>::from_data(TensorData::new(mask, shape), &device)
    }
}

/// Runs `f` with this thread's mask seeds drawn from a ChaCha8 stream seeded with `seed`
/// rather than from the process-wide backend RNG. The previous stream is restored afterwards:
/// rayon may run another shard on this thread while `f` waits on a parallel kernel.
pub fn with_stream<R>(seed: u64, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<ChaCha8Rng>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let previous = self.0.take();
            STREAM.with_borrow_mut(|s| *s = previous);
        }
    }
    let previous = STREAM.with_borrow_mut(|s| s.replace(ChaCha8Rng::seed_from_u64(seed)));
    let _restore = Restore(previous);
    f()
}

/// A seed for one mask: the next of [`with_stream`]'s stream, else from the backend RNG.
fn stream_seed(device: &Device) -> u64 {
    STREAM
        .with_borrow_mut(|s| s.as_mut().map(RngCore::next_u64))
        .unwrap_or_else(|| backend_seed(device))
}

/// A seed drawn from `device`'s backend RNG (which the run seed fixes).
pub fn backend_seed(device: &Device) -> u64 {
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
    fn a_stream_fixes_the_masks_and_restores_the_one_before() {
        let _rng = crate::fit::backend_rng();
        // A thread pool of its own: in the global one, a task of another test that rayon steals
        // onto this thread while it waits on a kernel would draw a mask seed from this test's
        // stream (a stream is per thread).
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build();
        let Ok(pool) = pool else {
            panic!("no thread pool");
        };
        pool.install(stream_fixes_the_masks);
    }

    fn stream_fixes_the_masks() {
        let device = Device::flex().autodiff();
        let layer = Dropout::new(0.5);
        let x = || Tensor::<2>::ones([8, 32], &device);
        let twice = |seed| {
            with_stream(seed, || {
                (values(layer.forward(x())), values(layer.forward(x())))
            })
        };
        let (a1, a2) = twice(21);
        // The same stream seed gives the same masks whatever the backend RNG holds; each mask
        // draws the stream's next seed; another stream seed gives others.
        device.seed(1);
        assert_eq!(twice(21), (a1.clone(), a2.clone()));
        assert_ne!(a1, a2);
        assert_ne!(twice(22).0, a1);
        // Nested: the inner stream is the inner one's alone, and the outer stream goes on where
        // it was once the inner one ends.
        let (outer, inner, after) = with_stream(21, || {
            let first = values(layer.forward(x()));
            let inner = with_stream(22, || values(layer.forward(x())));
            (first, inner, values(layer.forward(x())))
        });
        assert_eq!((outer, inner, after), (a1, twice(22).0, a2));
        // Outside every stream the backend RNG decides again.
        device.seed(4);
        let b = values(layer.forward(x()));
        device.seed(4);
        assert_eq!(values(layer.forward(x())), b);
    }

    #[test]
    fn parts_are_masked_as_separate_tensors_in_order() {
        let _rng = crate::fit::backend_rng();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build();
        let Ok(pool) = pool else {
            panic!("no thread pool");
        };
        pool.install(|| {
            let device = Device::flex().autodiff();
            let layer = Dropout::new(0.5);
            let whole = with_stream(9, || {
                values(layer.forward_parts(Tensor::<3>::ones([3, 4, 5], &device), 3))
            });
            let separate: Vec<f32> = with_stream(9, || {
                (0..3)
                    .flat_map(|_| values(layer.forward(Tensor::<2>::ones([4, 5], &device))))
                    .collect()
            });
            assert_eq!(whole.len(), 60);
            assert_eq!(whole, separate);
            assert!(whole.contains(&0.0) && whole.contains(&2.0));
        });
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
