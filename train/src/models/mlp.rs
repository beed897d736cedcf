//! The static-feature MLP baseline: per-channel mean, std and max (`features`, 27 values) through
//! two hidden layers. The paper gives no sizes for it; these are ours, chosen to match the
//! species head: 64 units, ReLU, dropout 0.3. Built with one output it is also the distance
//! baseline ([`Regressor`]: the single output, trained with MSE).

use super::dropout::Dropout;
use super::{Classifier, Regressor, kaiming_relu};
use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;

/// [`Mlp`] settings.
#[derive(Config, Debug)]
pub struct MlpConfig {
    /// Input features.
    pub input: usize,
    /// Classes.
    pub classes: usize,
    /// Hidden units.
    #[config(default = 64)]
    pub hidden: usize,
    /// Dropout after each hidden layer.
    #[config(default = 0.3)]
    pub dropout: f64,
}

/// Two hidden layers and a linear output.
#[derive(Module, Debug)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
    out: Linear,
    relu: Relu,
    dropout: Dropout,
    input: usize,
}

impl MlpConfig {
    /// The model on `device`, freshly initialised.
    pub fn init(&self, device: &Device) -> Mlp {
        let linear = |i, o| {
            LinearConfig::new(i, o)
                .with_initializer(kaiming_relu())
                .init(device)
        };
        Mlp {
            fc1: linear(self.input, self.hidden),
            fc2: linear(self.hidden, self.hidden),
            out: LinearConfig::new(self.hidden, self.classes).init(device),
            relu: Relu::new(),
            dropout: Dropout::new(self.dropout),
            input: self.input,
        }
    }
}

impl Classifier for Mlp {
    fn input_dim(&self) -> usize {
        self.input
    }

    fn logits(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.dropout.forward(self.relu.forward(self.fc1.forward(x)));
        let x = self.dropout.forward(self.relu.forward(self.fc2.forward(x)));
        self.out.forward(x)
    }
}

impl Regressor for Mlp {
    /// The first output of each row (build the MLP with `classes = 1`).
    fn predict(&self, x: Tensor<2>) -> Tensor<1> {
        let y = self.logits(x);
        let [batch, _] = y.dims();
        y.slice(s![.., 0..1]).reshape([batch])
    }
}
