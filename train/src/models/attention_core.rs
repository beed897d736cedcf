//! The core of multi-head self-attention, between its projections: for each window and head,
//! `softmax(q kᵀ / sqrt(d)) · v` with the dropout mask on the weights. As tensor ops (any
//! backend) and, on burn's CPU backend (flex), as one operation of plain loops with its own
//! backward.
//!
//! Why the loops: as tensor ops each window's head is a matmul of its own, and over the
//! multi-array species model's six arrays with heads of 8 that is 7,680 products of 6 x 8 by
//! 8 x 6 a batch for each of its two stages, each again twice backward, plus the copies that
//! split the heads out and join them back: gemm's per-call cost is most of such a product. Here the heads stay interleaved in `[batch, steps, width]` (head `h` is
//! columns `h d .. (h + 1) d`), one pass per window computes every head's weights and context,
//! and the backward is one pass more. Windows are independent, so they run in parallel.
//!
//! The arithmetic is the tensor ops': the scores scaled by `1 / sqrt(d)`, the softmax less its
//! row's maximum, the mask (already scaled by [`super::dropout`]) on the softmax's output;
//! values agree within float rounding (the sums run in another order).

use super::flex::{Tracked, record, tensor, values};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use rayon::prelude::*;
use std::sync::Arc;

/// The longest sequence the loops take. Measured (one thread, interleaved): over six steps they
/// train the multi-array species model 20 % faster than the per-head matmuls; over 30, the
/// single-array models' windows, they were 5-15 % slower (gemm's products of 30 rows pay for
/// their call), so those stay tensor ops.
const MAX_FUSED_STEPS: usize = 16;

/// The attention of `q` over `k` and `v`, each `[batch, steps, width]`, split into `heads`
/// heads (`width` a multiple of it): the context `[batch, steps, width]`, heads joined back in
/// order. `mask` multiplies the weights, laid out `[batch, heads, steps, steps]`.
pub fn attend(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    heads: usize,
    mask: Option<Vec<f32>>,
) -> Tensor<3> {
    let [batch, steps, width] = q.dims();
    let shape = Shape {
        batch,
        steps,
        width,
        heads: heads.max(1),
    };
    let fits = steps <= MAX_FUSED_STEPS
        && width.is_multiple_of(shape.heads)
        && k.dims() == q.dims()
        && v.dims() == q.dims()
        && mask.as_ref().is_none_or(|m| m.len() == shape.weights());
    if fits && let Some(out) = fused(&q, &k, &v, shape, mask.as_deref()) {
        return out;
    }
    as_ops(q, k, v, shape.heads, mask)
}

/// [`attend`] as tensor ops.
fn as_ops(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    heads: usize,
    mask: Option<Vec<f32>>,
) -> Tensor<3> {
    let [batch, steps, width] = q.dims();
    let d = width / heads;
    let device = q.device();
    let split = |t: Tensor<3>| t.reshape([batch, steps, heads, d]).swap_dims(1, 2);
    let scores = split(q)
        .matmul(split(k).transpose())
        .div_scalar((d as f32).sqrt());
    let weights = softmax(scores, 3);
    let weights = match mask.filter(|m| m.len() == batch * heads * steps * steps) {
        Some(m) => {
            weights
                * Tensor::<4>::from_data(TensorData::new(m, [batch, heads, steps, steps]), &device)
        }
        None => weights,
    };
    weights
        .matmul(split(v))
        .swap_dims(1, 2)
        .reshape([batch, steps, width])
}

/// The sizes of one call.
#[derive(Clone, Copy, Debug)]
struct Shape {
    batch: usize,
    steps: usize,
    width: usize,
    heads: usize,
}

impl Shape {
    /// Values of one window's `[steps, width]`.
    fn window(&self) -> usize {
        self.steps * self.width
    }

    /// Weights of one window, every head: `heads x steps x steps`.
    fn window_weights(&self) -> usize {
        self.heads * self.steps * self.steps
    }

    /// Weights of the whole batch.
    fn weights(&self) -> usize {
        self.batch * self.window_weights()
    }
}

/// What the backward keeps: the inputs, the softmax's output and the mask.
#[derive(Clone)]
struct Saved {
    shape: Shape,
    q: Arc<[f32]>,
    k: Arc<[f32]>,
    v: Arc<[f32]>,
    probs: Arc<[f32]>,
    mask: Option<Arc<[f32]>>,
}

impl std::fmt::Debug for Saved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Saved[{:?}]", self.shape)
    }
}

/// One window's inputs, every head: its rows of `q`, `k` and `v` and its part of the mask.
struct Window<'a> {
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    mask: Option<&'a [f32]>,
}

impl Window<'_> {
    /// Fills `probs` (`heads x steps x steps`) and `out` (`steps x width`, zeroed).
    fn forward(&self, s: Shape, probs: &mut [f32], out: &mut [f32]) {
        let d = s.width / s.heads;
        let scale = 1.0 / (d as f32).sqrt();
        let l = s.steps;
        for h in 0..s.heads {
            let head = |i: usize| i * s.width + h * d..i * s.width + (h + 1) * d;
            for i in 0..l {
                let row = &mut probs[(h * l + i) * l..(h * l + i + 1) * l];
                let qi = &self.q[head(i)];
                for (j, r) in row.iter_mut().enumerate() {
                    *r = dot(qi, &self.k[head(j)]) * scale;
                }
                softmax_row(row);
                let oi = head(i);
                for (j, p) in row.iter().enumerate() {
                    let w = p * self.mask.map_or(1.0, |m| m[(h * l + i) * l + j]);
                    let vj = &self.v[head(j)];
                    for (o, x) in out[oi.clone()].iter_mut().zip(vj) {
                        *o += w * x;
                    }
                }
            }
        }
    }

    /// The gradients of `q`, `k` and `v` (`steps x width` each, zeroed) from the context's.
    fn backward(
        &self,
        s: Shape,
        probs: &[f32],
        grad: &[f32],
        dq: &mut [f32],
        dk: &mut [f32],
        dv: &mut [f32],
    ) {
        let d = s.width / s.heads;
        let scale = 1.0 / (d as f32).sqrt();
        let l = s.steps;
        let mut dp = vec![0.0f32; l];
        for h in 0..s.heads {
            let head = |i: usize| i * s.width + h * d..i * s.width + (h + 1) * d;
            for i in 0..l {
                let row = &probs[(h * l + i) * l..(h * l + i + 1) * l];
                let gi = &grad[head(i)];
                // The weights' gradient (through the mask), and v's.
                for (j, (p, g)) in row.iter().zip(dp.iter_mut()).enumerate() {
                    let m = self.mask.map_or(1.0, |m| m[(h * l + i) * l + j]);
                    *g = dot(gi, &self.v[head(j)]) * m;
                    let w = p * m;
                    for (x, y) in dv[head(j)].iter_mut().zip(gi) {
                        *x += w * y;
                    }
                }
                // Through the softmax: ds_j = p_j (dp_j - sum_k p_k dp_k), then the scale.
                let centre: f32 = row.iter().zip(&dp).map(|(p, g)| p * g).sum();
                for (j, (p, g)) in row.iter().zip(&dp).enumerate() {
                    let ds = p * (g - centre) * scale;
                    let (qi, kj) = (head(i), head(j));
                    for (x, y) in dq[qi.clone()].iter_mut().zip(&self.k[kj.clone()]) {
                        *x += ds * y;
                    }
                    for (x, y) in dk[kj].iter_mut().zip(&self.q[qi]) {
                        *x += ds * y;
                    }
                }
            }
        }
    }
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Softmax in place, less the row's maximum first, as burn's.
fn softmax_row(row: &mut [f32]) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f32;
    for r in row.iter_mut() {
        *r = (*r - max).exp();
        sum += *r;
    }
    row.iter_mut().for_each(|r| *r /= sum);
}

/// The window of batch index `b` in the saved or given slices.
fn window<'a>(
    s: Shape,
    b: usize,
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    mask: Option<&'a [f32]>,
) -> Window<'a> {
    let (n, w) = (s.window(), s.window_weights());
    Window {
        q: &q[b * n..(b + 1) * n],
        k: &k[b * n..(b + 1) * n],
        v: &v[b * n..(b + 1) * n],
        mask: mask.map(|m| &m[b * w..(b + 1) * w]),
    }
}

/// The softmax weights and the context of every window.
fn forward(
    s: Shape,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    mask: Option<&[f32]>,
) -> (Vec<f32>, Vec<f32>) {
    let mut probs = vec![0.0f32; s.weights()];
    let mut out = vec![0.0f32; s.batch * s.window()];
    probs
        .par_chunks_mut(s.window_weights().max(1))
        .zip(out.par_chunks_mut(s.window().max(1)))
        .enumerate()
        .for_each(|(b, (p, o))| window(s, b, q, k, v, mask).forward(s, p, o));
    (probs, out)
}

/// The attention on flex (with autodiff or without); `None` elsewhere.
fn fused(
    q: &Tensor<3>,
    k: &Tensor<3>,
    v: &Tensor<3>,
    s: Shape,
    mask: Option<&[f32]>,
) -> Option<Tensor<3>> {
    let tracked_prim = |t: &Tensor<3>| t.clone().try_into_primitive::<Autodiff<Flex>>().ok();
    if let (Some(q), Some(k), Some(v)) = (tracked_prim(q), tracked_prim(k), tracked_prim(v)) {
        return Some(Tensor::from_primitive::<Autodiff<Flex>>(tracked(
            q, k, v, s, mask,
        )?));
    }
    let prim = |t: &Tensor<3>| t.clone().try_into_primitive::<Flex>().ok();
    let (q, k, v) = (prim(q)?, prim(k)?, prim(v)?);
    let (_, out) = forward(s, &values(&q)?, &values(&k)?, &values(&v)?, mask);
    Some(Tensor::from_primitive::<Flex>(tensor(
        out,
        [s.batch, s.steps, s.width],
    )))
}

/// The attention on the inner tensors, registered as one node.
fn tracked(q: Tracked, k: Tracked, v: Tracked, s: Shape, mask: Option<&[f32]>) -> Option<Tracked> {
    let nodes = [q.node(), k.node(), v.node()];
    let q: Arc<[f32]> = values(q.primitive())?.into_owned().into();
    let k: Arc<[f32]> = values(k.primitive())?.into_owned().into();
    let v: Arc<[f32]> = values(v.primitive())?.into_owned().into();
    let (probs, out) = forward(s, &q, &k, &v, mask);
    let saved = Saved {
        shape: s,
        q,
        k,
        v,
        probs: probs.into(),
        mask: mask.map(Arc::from),
    };
    Some(record(
        AttendBackward,
        nodes,
        saved,
        tensor(out, [s.batch, s.steps, s.width]),
    ))
}

#[derive(Debug)]
struct AttendBackward;

impl Backward<Flex, 3> for AttendBackward {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let saved = ops.state;
        let s = saved.shape;
        let grad = grads.consume::<Flex>(&ops.node);
        let Some(grad) = values(&grad) else {
            return;
        };
        let n = s.batch * s.window();
        let (mut dq, mut dk, mut dv) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
        let chunk = s.window().max(1);
        dq.par_chunks_mut(chunk)
            .zip(dk.par_chunks_mut(chunk))
            .zip(dv.par_chunks_mut(chunk))
            .enumerate()
            .for_each(|(b, ((dq, dk), dv))| {
                let w = s.window_weights();
                let win = window(s, b, &saved.q, &saved.k, &saved.v, saved.mask.as_deref());
                let g = &grad[b * chunk..(b + 1) * chunk];
                win.backward(s, &saved.probs[b * w..(b + 1) * w], g, dq, dk, dv);
            });
        let dims = [s.batch, s.steps, s.width];
        let [q, k, v] = ops.parents;
        for (node, d) in [(q, dq), (k, dk), (v, dv)] {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, tensor(d, dims));
            }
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

    fn close(what: &str, a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len(), "{what}");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= tol * (1.0 + y.abs()),
                "{what}[{i}]: {x} vs {y}"
            );
        }
    }

    /// Values and all three gradients, fused against the tensor ops, with and without a mask.
    fn against_the_ops(batch: usize, steps: usize, width: usize, heads: usize, masked: bool) {
        let device = Device::flex().autodiff();
        let input = |seed: u64| {
            device.seed(seed);
            Tensor::<3>::random(
                [batch, steps, width],
                Distribution::Normal(0.0, 1.0),
                &device,
            )
        };
        let (q0, k0, v0) = (input(1), input(2), input(3));
        let mask: Option<Vec<f32>> = masked.then(|| {
            (0..batch * heads * steps * steps)
                .map(|i| if i % 7 == 3 { 0.0 } else { 1.0 / 0.9 })
                .collect()
        });
        // A fixed, uneven upstream gradient: the sum of the output times a ramp.
        let ramp = Tensor::<3>::from_data(
            TensorData::new(
                (0..batch * steps * width)
                    .map(|i| (i % 11) as f32 * 0.1 - 0.5)
                    .collect::<Vec<f32>>(),
                [batch, steps, width],
            ),
            &device,
        );
        let run = |fused_path: bool| {
            let (q, k, v) = (
                q0.clone().require_grad(),
                k0.clone().require_grad(),
                v0.clone().require_grad(),
            );
            let out = if fused_path {
                attend(q.clone(), k.clone(), v.clone(), heads, mask.clone())
            } else {
                as_ops(q.clone(), k.clone(), v.clone(), heads, mask.clone())
            };
            let grads = (out.clone() * ramp.clone()).sum().backward();
            let g = |t: &Tensor<3>| t.grad(&grads).map(vec).unwrap_or_default();
            (vec(out), g(&q), g(&k), g(&v))
        };
        let (a, b) = (run(true), run(false));
        close("context", &a.0, &b.0, 1e-5);
        close("dq", &a.1, &b.1, 1e-4);
        close("dk", &a.2, &b.2, 1e-4);
        close("dv", &a.3, &b.3, 1e-4);
        assert!(
            a.1.iter().any(|g| g.abs() > 1e-3),
            "q's gradient is not all zero"
        );
    }

    #[test]
    fn it_gives_the_tensor_ops_values_and_gradients() {
        let _rng = crate::fit::backend_rng();
        // The multi-array species model's shape (six arrays, heads of 8), the longest sequence
        // fused, one head, and the dropout mask on the weights.
        against_the_ops(3, 6, 64, 8, false);
        against_the_ops(2, MAX_FUSED_STEPS, 16, 2, true);
        against_the_ops(2, 5, 4, 1, true);
    }

    #[test]
    fn one_head_over_two_steps_by_hand() {
        let _rng = crate::fit::backend_rng();
        // Width 1: q = k = v = [0, 1], so step 0's scores are [0, 0] -> weights [1/2, 1/2] ->
        // context 0.5, and step 1's [0, 1] -> [1, e] / (1 + e) -> e / (1 + e) = 0.731059. With
        // the mask [2, 0; 0, 2] (drop the off-diagonal, keep the rest doubled): 0 and 2 e / (1 + e).
        let device = Device::flex();
        let x = || Tensor::<3>::from_data(TensorData::new(vec![0.0f32, 1.0], [1, 2, 1]), &device);
        let y = vec(attend(x(), x(), x(), 1, None));
        assert!(
            (y[0] - 0.5).abs() < 1e-6 && (y[1] - 0.731_059).abs() < 1e-5,
            "{y:?}"
        );
        let y = vec(attend(x(), x(), x(), 1, Some(vec![2.0, 0.0, 0.0, 2.0])));
        assert!(
            y[0].abs() < 1e-6 && (y[1] - 1.462_117).abs() < 1e-5,
            "{y:?}"
        );
    }
}
