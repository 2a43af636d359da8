//! Per-point MLPs (the papers' 1x1 Conv1D layers) on `[batch, points, channels]`.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

use crate::resnet::lecun;

/// Linear layers with ReLU between (and after, when `relu_last`).
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    relu_last: bool,
}

impl Mlp {
    /// Widths `[in, h1, ..., out]`.
    pub fn new(widths: &[usize], relu_last: bool, device: &Device) -> Self {
        let layers = widths
            .windows(2)
            .map(|w| {
                LinearConfig::new(w[0], w[1])
                    .with_initializer(lecun())
                    .init(device)
            })
            .collect();
        Self { layers, relu_last }
    }

    /// `[b, p, in]` -> `[b, p, out]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let n = self.layers.len();
        let mut x = x;
        for (i, l) in self.layers.iter().enumerate() {
            x = l.forward(x);
            if i + 1 < n || self.relu_last {
                x = relu(x);
            }
        }
        x
    }

    /// Outputs of every layer (after its ReLU).
    pub fn forward_all(&self, x: Tensor<3>) -> Vec<Tensor<3>> {
        let mut out = Vec::new();
        let mut x = x;
        for l in &self.layers {
            x = relu(l.forward(x));
            out.push(x.clone());
        }
        out
    }
}
