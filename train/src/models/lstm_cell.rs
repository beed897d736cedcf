//! The LSTM cell's elementwise step, from the four gates' pre-activations and the previous
//! state to the new state: as tensor ops ([`step`], for any backend), and as one loop over
//! slices with its own backward ([`forward`], [`backward`]), which `lstm_sequence` runs at
//! every step of a sequence on burn's CPU backend (flex).
//!
//! Why the loops: written with tensor ops the step is sixteen of them (a sigmoid over the
//! gates, four slices, the cell update, tanh as a sigmoid and two scalings, the output
//! product), each a pass over memory, an allocation and an autodiff node, and their backward
//! as many again: on one thread this was most of the direction model's time beside the two
//! matmuls. Here one loop computes the step and keeps what its backward needs (the gates'
//! activations, the old cell, the sigmoid of twice the new cell), and one loop computes the
//! backward.
//!
//! The loops are the tensor ops' arithmetic in their order (tanh as `2 sigmoid(2x) - 1`) with
//! a sigmoid that vectorises (see [`exp`]), equal to theirs within float rounding; the backward
//! is the same derivative.
//!
//! The state is one tensor, `[batch, 2 hidden]`: the hidden state then the cell. The next
//! step reads the cell from it directly; the hidden state is sliced out for the recurrent
//! matmul and the layer's output.

use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use std::sync::Arc;

/// One LSTM step as tensor ops: `gates` `[batch, 4 hidden]` (pre-activations in PyTorch's
/// order input, forget, cell, output) and `state` `[batch, 2 hidden]` (h then c) -> the new
/// state.
pub fn step(gates: Tensor<2>, state: Tensor<2>) -> Tensor<2> {
    let [_, four] = gates.dims();
    let hd = four / 4;
    let device = gates.device();
    // One sigmoid for all four gates, the cell gate's pre-activation doubled first so that
    // tanh(g) = 2 sigmoid(2 g) - 1 (see `tanh`).
    let mut scale = vec![1.0f32; 4 * hd];
    scale[2 * hd..3 * hd].fill(2.0);
    let scale = Tensor::<2>::from_data(TensorData::new(scale, [1, 4 * hd]), &device);
    let gates = sigmoid(gates * scale);
    let i = gates.clone().slice(s![.., 0..hd]);
    let f = gates.clone().slice(s![.., hd..2 * hd]);
    let g = gates
        .clone()
        .slice(s![.., 2 * hd..3 * hd])
        .mul_scalar(2.0)
        .sub_scalar(1.0);
    let o = gates.slice(s![.., 3 * hd..4 * hd]);
    let c = f * state.slice(s![.., hd..2 * hd]) + i * g;
    let h = o * tanh(c.clone());
    Tensor::cat(vec![h, c], 1)
}

/// `tanh(x) = 2 sigmoid(2 x) - 1`. On flex, tanh (glibc's `tanhf`) costs about three sigmoids
/// and its backward computes it again, where sigmoid's backward reuses the output.
pub fn tanh(x: Tensor<2>) -> Tensor<2> {
    sigmoid(x.mul_scalar(2.0)).mul_scalar(2.0).sub_scalar(1.0)
}

/// The logistic function without branches or library calls, so that a loop of them
/// vectorises: `1 / (1 + e^-x)` with [`exp`].
#[inline]
fn sigmoid_f32(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `out = sigmoid(scale x)`, one plain loop so that it vectorises.
fn sigmoids(out: &mut [f32], x: &[f32], scale: f32) {
    for (o, &x) in out.iter_mut().zip(x) {
        *o = sigmoid_f32(x * scale);
    }
}

/// `e^x` for f32 as Cephes' `expf` computes it (range reduction by ln 2 in two parts, a
/// degree-5 polynomial, the power of two set in the exponent bits), within a few ulp;
/// clamped to `[-87, 88]`, where the result stays a normal float, which leaves the sigmoid
/// exact to f32 beyond. glibc's `expf` is one call per value: in the fused step it took as
/// long as the rest of the step.
#[inline]
fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 = LN2_HI + LN2_LO, LN2_HI with few enough bits that n LN2_HI is exact.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding and taking away 1.5 x 2^23 rounds to the nearest integer.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_6e-1;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    // 2^n: n + 127 as the low mantissa bits of a float in [2^23, 2^24), whose ulp is 1,
    // moved into the exponent (a bit cast, where `as i32` saturates and does not vectorise).
    let biased = (n + (127.0 + 8_388_608.0)).to_bits() & 0x007f_ffff;
    e * f32::from_bits(biased << 23)
}

/// What the backward needs of one step: the four gates' sigmoids (the cell gate's of twice its
/// pre-activation), the old cell, and the sigmoid of twice the new cell.
#[derive(Clone)]
pub(super) struct Saved {
    batch: usize,
    hidden: usize,
    gates: Arc<[f32]>,
    c_prev: Arc<[f32]>,
    cell: Arc<[f32]>,
}

impl std::fmt::Debug for Saved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Saved[{} x {}]", self.batch, self.hidden)
    }
}

/// The step's values, `[batch, 2 hidden]`, and what its backward keeps (`gates`
/// `[batch, 4 hidden]`, `state` `[batch, 2 hidden]`).
pub(super) fn forward(gates: &[f32], state: &[f32], batch: usize, hd: usize) -> (Vec<f32>, Saved) {
    let mut out = vec![0.0f32; batch * 2 * hd];
    let mut act = vec![0.0f32; batch * 4 * hd];
    let mut c_prev = vec![0.0f32; batch * hd];
    let mut cell = vec![0.0f32; batch * hd];
    let rows = gates
        .chunks_exact(4 * hd)
        .zip(state.chunks_exact(2 * hd))
        .zip(act.chunks_exact_mut(4 * hd))
        .zip(out.chunks_exact_mut(2 * hd))
        .zip(c_prev.chunks_exact_mut(hd).zip(cell.chunks_exact_mut(hd)));
    for ((((pre, state), a), out), (c_prev, s_c)) in rows {
        // The cell gate's pre-activation doubled: tanh(g) = 2 sigmoid(2 g) - 1.
        let (input_forget, cell_output) = a.split_at_mut(2 * hd);
        let (cell_gate, output_gate) = cell_output.split_at_mut(hd);
        let (pre_input_forget, pre_cell_output) = pre.split_at(2 * hd);
        let (pre_cell, pre_output) = pre_cell_output.split_at(hd);
        sigmoids(input_forget, pre_input_forget, 1.0);
        sigmoids(cell_gate, pre_cell, 2.0);
        sigmoids(output_gate, pre_output, 1.0);
        let (i, rest) = a.split_at(hd);
        let (f, rest) = rest.split_at(hd);
        let (g, o) = rest.split_at(hd);
        c_prev.copy_from_slice(&state[hd..]);
        let (h_out, c_out) = out.split_at_mut(hd);
        let values = i.iter().zip(f).zip(g).zip(o).zip(c_prev.iter());
        let outputs = h_out.iter_mut().zip(c_out.iter_mut()).zip(s_c.iter_mut());
        for (((((&i, &f), &g), &o), &old), ((h, c), s)) in values.zip(outputs) {
            *c = f * old + i * (g * 2.0 - 1.0);
            *s = sigmoid_f32(*c * 2.0);
            *h = o * (*s * 2.0 - 1.0);
        }
    }
    let saved = Saved {
        batch,
        hidden: hd,
        gates: act.into(),
        c_prev: c_prev.into(),
        cell: cell.into(),
    };
    (out, saved)
}

/// The gradients of the gates' pre-activations `[batch, 4 hidden]` and of the old state
/// `[batch, 2 hidden]` (none reaches its h half, which the step does not read) from the new
/// state's.
pub(super) fn backward(saved: &Saved, grad: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (batch, hd) = (saved.batch, saved.hidden);
    let mut d_gates = vec![0.0f32; batch * 4 * hd];
    let mut d_state = vec![0.0f32; batch * 2 * hd];
    for b in 0..batch {
        let a = &saved.gates[b * 4 * hd..(b + 1) * 4 * hd];
        let (i, f, g, o) = (&a[..hd], &a[hd..2 * hd], &a[2 * hd..3 * hd], &a[3 * hd..]);
        let c_prev = &saved.c_prev[b * hd..(b + 1) * hd];
        let s_c = &saved.cell[b * hd..(b + 1) * hd];
        let (dh, dc_out) = grad[b * 2 * hd..(b + 1) * 2 * hd].split_at(hd);
        let dg = &mut d_gates[b * 4 * hd..(b + 1) * 4 * hd];
        let d_old = &mut d_state[b * 2 * hd + hd..(b + 1) * 2 * hd];
        for j in 0..hd {
            let tc = s_c[j] * 2.0 - 1.0;
            let gv = g[j] * 2.0 - 1.0;
            // tanh(c) = 2 s(2c) - 1: d tanh / dc = 4 s (1 - s).
            let dc = dc_out[j] + dh[j] * o[j] * 4.0 * s_c[j] * (1.0 - s_c[j]);
            dg[j] = dc * gv * i[j] * (1.0 - i[j]);
            dg[hd + j] = dc * c_prev[j] * f[j] * (1.0 - f[j]);
            dg[2 * hd + j] = dc * i[j] * 4.0 * g[j] * (1.0 - g[j]);
            dg[3 * hd + j] = dh[j] * tc * o[j] * (1.0 - o[j]);
            d_old[j] = dc * f[j];
        }
    }
    (d_gates, d_state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn vec(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap_or_default()
    }

    fn inputs(device: &Device, batch: usize, hd: usize) -> (Tensor<2>, Tensor<2>) {
        // Pre-activations wide enough to reach both of the sigmoid's branches and its tails.
        let gates = Tensor::<2>::random([batch, 4 * hd], Distribution::Normal(0.0, 3.0), device);
        let state = Tensor::<2>::random([batch, 2 * hd], Distribution::Normal(0.0, 1.0), device);
        (gates, state)
    }

    #[test]
    fn one_step_matches_the_lstm_equations_by_hand() {
        // One unit: pre-activations i 0.5, f -0.5, g 1.0, o 2.0; h0 = 0.3 (unread), c0 = 0.2.
        // i = s(0.5) = 0.622459, f = s(-0.5) = 0.377541, g = tanh(1) = 0.761594,
        // o = s(2) = 0.880797; c = 0.377541 x 0.2 + 0.622459 x 0.761594 = 0.549570;
        // h = 0.880797 tanh(0.549570) = 0.880797 x 0.500198 = 0.440573.
        let (gates, state) = ([0.5f32, -0.5, 1.0, 2.0], [0.3f32, 0.2]);
        let (loops, _) = forward(&gates, &state, 1, 1);
        let device = Device::flex();
        let ops = vec(step(
            Tensor::<2>::from_data(TensorData::new(gates.to_vec(), [1, 4]), &device),
            Tensor::<2>::from_data(TensorData::new(state.to_vec(), [1, 2]), &device),
        ));
        for out in [loops, ops] {
            assert!((out[0] - 0.440_573).abs() < 1e-5, "{out:?}");
            assert!((out[1] - 0.549_570).abs() < 1e-5, "{out:?}");
        }
    }

    #[test]
    fn the_loops_give_the_tensor_ops_values_and_gradients() {
        let _rng = crate::fit::backend_rng();
        // The loss weighs h and c differently so both halves of the new state's gradient
        // matter; the old state's h half gets none.
        let device = Device::flex().autodiff();
        device.seed(5);
        let (batch, hd) = (4, 6);
        let (gates, state) = inputs(&device, batch, hd);
        let weights = Tensor::<2>::random([batch, 2 * hd], Distribution::Normal(0.0, 1.0), &device);
        let (g, s) = (gates.require_grad(), state.require_grad());
        let out = step(g.clone(), s.clone());
        let grads = (out.clone() * weights.clone()).sum().backward();
        let (Some(dg_ops), Some(ds_ops)) = (g.grad(&grads), s.grad(&grads)) else {
            panic!("both inputs have a gradient");
        };
        let (values, saved) = forward(&vec(g.clone()), &vec(s.clone()), batch, hd);
        let (dg, ds) = backward(&saved, &vec(weights));
        let close = |a: &[f32], b: &[f32], tol: f32| {
            assert_eq!(a.len(), b.len());
            for (p, q) in a.iter().zip(b) {
                assert!((p - q).abs() <= tol * (1.0 + q.abs()), "{p} vs {q}");
            }
        };
        close(&values, &vec(out), 1e-6);
        close(&dg, &vec(dg_ops), 1e-5);
        close(&ds, &vec(ds_ops), 1e-5);
        assert_eq!(dg.len(), batch * 4 * hd);
        for row in ds.chunks(2 * hd) {
            assert!(row[..hd].iter().all(|&d| d == 0.0), "{row:?}");
            assert!(row[hd..].iter().any(|&d| d != 0.0), "{row:?}");
        }
    }

    #[test]
    fn exp_is_within_a_few_ulp_and_the_sigmoid_saturates() {
        for i in -8700..=8800 {
            let x = i as f32 * 0.01;
            let truth = (x as f64).exp();
            let rel = ((exp(x) as f64 - truth) / truth).abs();
            assert!(
                rel < 4.0 * f32::EPSILON as f64,
                "exp({x}): {} vs {truth}",
                exp(x)
            );
        }
        assert_eq!(sigmoid_f32(0.0), 0.5);
        assert_eq!(sigmoid_f32(200.0), 1.0);
        assert!(sigmoid_f32(-200.0) >= 0.0 && sigmoid_f32(-200.0) < 1e-37);
        assert!(sigmoid_f32(f32::INFINITY) == 1.0 && sigmoid_f32(f32::NEG_INFINITY) >= 0.0);
    }
}
