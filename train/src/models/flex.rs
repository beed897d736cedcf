//! What the fused operations (`lstm_sequence`, `conv`'s taps, `batch_norm`) share on burn's
//! CPU backend, flex: a tensor's values as a slice and back, and the autodiff tensor's type.
//! Each fused operation takes the tensors' primitives through burn's backend-extension API
//! (`Tensor::try_into_primitive`), computes on the slices, and registers its own backward;
//! on any other backend it runs as tensor ops.

use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::ops::{Backward, NodeGuard, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;
use std::borrow::Cow;

/// A float tensor on flex with autodiff, as the fused operations receive it.
pub type Tracked = burn::backend::tensor::FloatTensor<Autodiff<Flex>>;

/// A tensor's f32 values in row-major order, borrowed when its layout is that already.
pub fn values(t: &FlexTensor) -> Option<Cow<'_, [f32]>> {
    match t.as_slice::<f32>() {
        Some(v) => Some(Cow::Borrowed(v)),
        None => t
            .to_contiguous()
            .as_slice::<f32>()
            .map(|v| Cow::Owned(v.to_vec())),
    }
}

/// A flex tensor of `values` in row-major order.
pub fn tensor<const D: usize>(values: Vec<f32>, shape: [usize; D]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// `out` as one autodiff node of `op` over the inputs' `nodes`, keeping `state` for its
/// backward when any input is tracked.
pub fn record<const N: usize, O: Backward<Flex, N>>(
    op: O,
    nodes: [NodeGuard; N],
    state: O::State,
    out: FlexTensor,
) -> Tracked {
    match op
        .prepare::<NoCheckpointing>(nodes)
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => prep.finish(state, out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    }
}
