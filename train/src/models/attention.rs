//! Multi-head self-attention as PyTorch's `nn.MultiheadAttention` computes it without masks
//! (and as burn's `MultiHeadAttention` does): query, key and value projections, softmax of the
//! scaled scores, dropout on the weights, the output projection.
//!
//! Why not burn's module: its weight dropout is burn's (see [`super::dropout`]). The parameter
//! names (`query`, `key`, `value`, `output`, each a `Linear`) are burn's, so weights saved with
//! either load into the other.

use super::attention_core::attend;
use super::dropout::Dropout;
use super::linear_rows;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;

/// [`SelfAttention`] settings.
#[derive(Config, Debug)]
pub struct SelfAttentionConfig {
    /// Model width (a multiple of `heads`).
    pub width: usize,
    /// Attention heads.
    pub heads: usize,
    /// Dropout on the attention weights.
    #[config(default = 0.0)]
    pub dropout: f64,
    /// Initialiser of the four projections.
    #[config(default = "Initializer::XavierNormal { gain: 1.0 }")]
    pub initializer: Initializer,
}

/// Multi-head self-attention over `[batch, steps, width]`.
#[derive(Module, Debug)]
pub struct SelfAttention {
    query: Linear,
    key: Linear,
    value: Linear,
    output: Linear,
    dropout: Dropout,
    heads: usize,
}

impl SelfAttentionConfig {
    /// The layer on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> SelfAttention {
        let linear = || {
            LinearConfig::new(self.width, self.width)
                .with_initializer(self.initializer.clone())
                .init(device)
        };
        SelfAttention {
            query: linear(),
            key: linear(),
            value: linear(),
            output: linear(),
            dropout: Dropout::new(self.dropout),
            heads: self.heads.max(1),
        }
    }
}

impl SelfAttention {
    /// `[batch, steps, width]` -> `[batch, steps, width]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [batch, steps, _] = x.dims();
        let project = |linear: &Linear| linear_rows(linear, x.clone());
        let (q, k, v) = (
            project(&self.query),
            project(&self.key),
            project(&self.value),
        );
        let mask = self
            .dropout
            .draw(batch * self.heads * steps * steps, &x.device());
        linear_rows(&self.output, attend(q, k, v, self.heads, mask))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::attention::{MhaInput, MultiHeadAttentionConfig};
    use burn::tensor::Distribution;

    #[test]
    fn matches_burns_attention_with_the_same_weights() {
        let _rng = crate::fit::backend_rng();
        let device = Device::flex();
        let theirs = MultiHeadAttentionConfig::new(16, 4)
            .with_dropout(0.0)
            .init(&device);
        let ours = SelfAttention {
            query: theirs.query.clone(),
            key: theirs.key.clone(),
            value: theirs.value.clone(),
            output: theirs.output.clone(),
            dropout: Dropout::new(0.0),
            heads: 4,
        };
        let x = Tensor::<3>::random([3, 7, 16], Distribution::Normal(0.0, 1.0), &device);
        let a = ours
            .forward(x.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        let b = theirs
            .forward(MhaInput::self_attn(x))
            .context
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        assert_eq!((a.len(), b.len()), (3 * 7 * 16, 3 * 7 * 16));
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-5, "{p} vs {q}");
        }
    }

    #[test]
    fn one_head_over_two_steps_by_hand() {
        let _rng = crate::fit::backend_rng();
        // Width 1, identity projections without bias: q = k = v = x = [0, 1], so the scores of
        // step t are [0, x_t]. Step 0: softmax([0, 0]) = [1/2, 1/2] -> 0.5. Step 1:
        // softmax([0, 1]) = [1, e] / (1 + e) -> e / (1 + e) = 0.731059.
        let device = Device::flex();
        let identity = || {
            let mut l = LinearConfig::new(1, 1).with_bias(false).init(&device);
            l.weight = burn::module::Param::from_tensor(Tensor::<2>::ones([1, 1], &device));
            l
        };
        let layer = SelfAttention {
            query: identity(),
            key: identity(),
            value: identity(),
            output: identity(),
            dropout: Dropout::new(0.0),
            heads: 1,
        };
        let x = Tensor::<3>::from_data(TensorData::new(vec![0.0f32, 1.0], [1, 2, 1]), &device);
        let y = layer
            .forward(x)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        assert!((y[0] - 0.5).abs() < 1e-6, "{y:?}");
        assert!((y[1] - 0.731_059).abs() < 1e-5, "{y:?}");
    }
}
