//! One direction of an LSTM layer over the whole sequence as one operation with its own
//! backward on burn's CPU backend (flex): the recurrence from the input projection of every
//! step to the hidden state of every step.
//!
//! Why: run step by step through autodiff, the recurrent weight's gradient is one matmul per
//! step with the batch (32 rows) as its inner dimension, each summed into the gradient
//! separately, and the input projection must be one matmul per step too, since the backward
//! of a slice of one sequence tensor writes a zeroed copy of the whole tensor. On one thread
//! those small matmuls were half the distance model's time. Here the input projection is one
//! matmul over all steps outside the operation (`[steps x batch, input]`, autodiff's own), the
//! recurrence runs inside it with [`lstm_cell`]'s step, and its backward runs back through
//! time, keeping each step's gate gradients in one `[steps x batch, 4 hidden]` buffer: the
//! input projection's gradient as it is, and the recurrent weight's as one matmul, as PyTorch
//! computes both.
//!
//! The arithmetic is the step-by-step path's in the same order (the gates are the input
//! projection plus the recurrent product), so values agree with it within float rounding.
//! Other backends, and shapes that do not pair, run the step-by-step path (`None` here).

use super::flex::{Tracked, record, tensor, values};
use super::lstm_cell;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::flex::ops::matmul::matmul;
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;

/// The hidden states `[steps, batch, hidden]` (in time order) from the input projections
/// `[steps, batch, 4 hidden]` (bias included; gates in PyTorch's order) and the recurrent
/// weight `[hidden, 4 hidden]`, from a zero state, run backwards in time when `reverse`.
/// `None` off flex or where the shapes do not pair.
pub fn run(projected: Tensor<3>, recurrent: Tensor<2>, reverse: bool) -> Option<Tensor<3>> {
    if let (Ok(x), Ok(w)) = (
        projected.clone().try_into_primitive::<Autodiff<Flex>>(),
        recurrent.clone().try_into_primitive::<Autodiff<Flex>>(),
    ) {
        return tracked(x, w, reverse).map(Tensor::from_primitive::<Autodiff<Flex>>);
    }
    let x = projected.try_into_primitive::<Flex>().ok()?;
    let w = recurrent.try_into_primitive::<Flex>().ok()?;
    let pass = Pass::of(&x, &w, reverse)?;
    let (hs, _) = forward(&values(&x)?, w, pass)?;
    Some(Tensor::from_primitive::<Flex>(tensor(hs, pass.shape())))
}

/// A sequence's sizes and direction.
#[derive(Debug, Clone, Copy)]
struct Pass {
    steps: usize,
    batch: usize,
    hidden: usize,
    reverse: bool,
}

impl Pass {
    /// `[steps, batch, 4 h]` and `[h, 4 h]`, at least one step; `None` otherwise.
    fn of(projected: &FlexTensor, recurrent: &FlexTensor, reverse: bool) -> Option<Self> {
        let x = projected.layout().shape();
        let w = recurrent.layout().shape();
        let (&[steps, batch, four], &[hidden, w_four]) = (&x[..], &w[..]) else {
            return None;
        };
        (steps > 0 && batch > 0 && hidden > 0 && four == 4 * hidden && w_four == four).then_some(
            Self {
                steps,
                batch,
                hidden,
                reverse,
            },
        )
    }

    /// The time index of the `k`-th step run.
    fn time(&self, k: usize) -> usize {
        if self.reverse { self.steps - 1 - k } else { k }
    }

    /// The output's shape, `[steps, batch, hidden]`.
    fn shape(&self) -> [usize; 3] {
        [self.steps, self.batch, self.hidden]
    }
}

/// What the backward needs: each step's saved activations (in the order run), the hidden
/// state each step read (`[steps x batch, hidden]`, time order), and the recurrent weight.
#[derive(Clone)]
struct Saved {
    pass: Pass,
    steps: Vec<lstm_cell::Saved>,
    h_prev: FlexTensor,
    recurrent: FlexTensor,
}

impl std::fmt::Debug for Saved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Saved[{:?}]", self.pass)
    }
}

/// The hidden states, `[steps, batch, hidden]` in time order, and what the backward keeps.
fn forward(projected: &[f32], recurrent: FlexTensor, pass: Pass) -> Option<(Vec<f32>, Saved)> {
    let Pass {
        steps,
        batch,
        hidden: hd,
        ..
    } = pass;
    let (rows, gate_rows) = (batch * hd, batch * 4 * hd);
    let mut state = vec![0.0f32; batch * 2 * hd];
    let mut hs = vec![0.0f32; steps * rows];
    let mut h_prev = vec![0.0f32; steps * rows];
    let mut saved = Vec::with_capacity(steps);
    for k in 0..steps {
        let t = pass.time(k);
        let h: Vec<f32> = state
            .chunks_exact(2 * hd)
            .flat_map(|row| &row[..hd])
            .copied()
            .collect();
        let mut gates = projected[t * gate_rows..(t + 1) * gate_rows].to_vec();
        // The first step's hidden state is zero, and so is its recurrent product.
        if k > 0 {
            let product = matmul(tensor(h.clone(), [batch, hd]), recurrent.clone());
            for (g, p) in gates.iter_mut().zip(values(&product)?.iter()) {
                *g += p;
            }
        }
        h_prev[t * rows..(t + 1) * rows].copy_from_slice(&h);
        let (next, step) = lstm_cell::forward(&gates, &state, batch, hd);
        for (out, row) in hs[t * rows..(t + 1) * rows]
            .chunks_exact_mut(hd)
            .zip(next.chunks_exact(2 * hd))
        {
            out.copy_from_slice(&row[..hd]);
        }
        state = next;
        saved.push(step);
    }
    let saved = Saved {
        pass,
        steps: saved,
        h_prev: tensor(h_prev, [steps * batch, hd]),
        recurrent,
    };
    Some((hs, saved))
}

/// The gradients of the input projections (`[steps x batch, 4 hidden]`, time order) and of
/// the recurrent weight `[hidden, 4 hidden]` from the hidden states'.
fn backward(saved: &Saved, grad: &[f32]) -> Option<(FlexTensor, FlexTensor)> {
    let Pass {
        steps,
        batch,
        hidden: hd,
        ..
    } = saved.pass;
    let (rows, gate_rows) = (batch * hd, batch * 4 * hd);
    let mut d_gates = vec![0.0f32; steps * gate_rows];
    // What reaches step k's hidden state and cell from the step run after it.
    let mut dh_next = vec![0.0f32; rows];
    let mut dc_next = vec![0.0f32; rows];
    // Copied out once: gemm would repack a transposed view on each of the steps' products (with
    // its AVX-512 kernels that repacking was a fifth of the distance model's time).
    let recurrent_t = saved.recurrent.transpose(0, 1).to_contiguous();
    for k in (0..steps).rev() {
        let t = saved.pass.time(k);
        let mut d_state = vec![0.0f32; batch * 2 * hd];
        let own = &grad[t * rows..(t + 1) * rows];
        for (((d, own), next_h), next_c) in d_state
            .chunks_exact_mut(2 * hd)
            .zip(own.chunks_exact(hd))
            .zip(dh_next.chunks_exact(hd))
            .zip(dc_next.chunks_exact(hd))
        {
            let (dh, dc) = d.split_at_mut(hd);
            for ((dh, own), next) in dh.iter_mut().zip(own).zip(next_h) {
                *dh = own + next;
            }
            dc.copy_from_slice(next_c);
        }
        let (dg, d_old) = lstm_cell::backward(&saved.steps[k], &d_state);
        for (next, row) in dc_next.chunks_exact_mut(hd).zip(d_old.chunks_exact(2 * hd)) {
            next.copy_from_slice(&row[hd..]);
        }
        if k > 0 {
            let back = matmul(tensor(dg.clone(), [batch, 4 * hd]), recurrent_t.clone());
            dh_next.copy_from_slice(&values(&back)?);
        }
        d_gates[t * gate_rows..(t + 1) * gate_rows].copy_from_slice(&dg);
    }
    let d_gates = tensor(d_gates, [steps * batch, 4 * hd]);
    let d_recurrent = matmul(saved.h_prev.transpose(0, 1), d_gates.clone());
    Some((d_gates, d_recurrent))
}

#[derive(Debug)]
struct SequenceBackward;

impl Backward<Flex, 2> for SequenceBackward {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let saved = ops.state;
        let grad = grads.consume::<Flex>(&ops.node);
        let Some((d_projected, d_recurrent)) = values(&grad).and_then(|g| backward(&saved, &g))
        else {
            return;
        };
        let Pass {
            steps,
            batch,
            hidden,
            ..
        } = saved.pass;
        let [projected, recurrent] = ops.parents;
        if let Some(node) = projected {
            let d = d_projected.reshape(Shape::new([steps, batch, 4 * hidden]));
            grads.register::<Flex>(node.id, d);
        }
        if let Some(node) = recurrent {
            grads.register::<Flex>(node.id, d_recurrent);
        }
    }
}

/// The sequence on flex with autodiff: computed on the inner tensors, registered as one node.
fn tracked(projected: Tracked, recurrent: Tracked, reverse: bool) -> Option<Tracked> {
    let nodes = [projected.node(), recurrent.node()];
    let pass = Pass::of(projected.primitive(), recurrent.primitive(), reverse)?;
    let (hs, saved) = forward(
        &values(projected.primitive())?,
        recurrent.primitive().clone(),
        pass,
    )?;
    Some(record(
        SequenceBackward,
        nodes,
        saved,
        tensor(hs, pass.shape()),
    ))
}
