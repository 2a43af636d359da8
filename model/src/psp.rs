//! PSPNet decoder (Zhao et al., "Pyramid Scene Parsing Network", CVPR 2017) as DenseFusion and
//! MoreFusion use it (notes §1.4): pyramid pooling at 1, 2, 3, 6 bins, a bottleneck, and three
//! x2 bilinear upsampling stages with PReLU, to per-pixel log-probabilities over 32 channels.
//! Pooling is adaptive (any crop size); the authors' fixed kernels drop two border rows at 32.

use crate::conv::forward2d;
use crate::resize::resize_bilinear;
use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Dropout, DropoutConfig, PRelu, PReluConfig, PaddingConfig2d};
use burn::tensor::activation::{log_softmax, relu};
use burn::tensor::module::adaptive_avg_pool2d;
use burn::tensor::{Device, Tensor};

use crate::resnet::lecun;

#[derive(Config, Debug)]
pub struct PspConfig {
    pub in_channels: usize,
    #[config(default = "[1, 2, 3, 6]")]
    pub bins: [usize; 4],
    #[config(default = 1024)]
    pub bottleneck: usize,
    /// Output channels of the three upsampling stages.
    #[config(default = "[256, 64, 64]")]
    pub up: [usize; 3],
    #[config(default = 32)]
    pub out_channels: usize,
    /// Upsampling stages applied (3 = full crop resolution; 2 or 1 stop at 1/2 or 1/4, and the
    /// points read their features there).
    #[config(default = 3)]
    pub stages: usize,
    #[config(default = 0.3)]
    pub dropout: f64,
    #[config(default = 0.15)]
    pub up_dropout: f64,
}

#[derive(Module, Debug)]
pub struct Psp {
    levels: Vec<Conv2d>,
    bins: [usize; 4],
    bottleneck: Conv2d,
    drop: Dropout,
    up_convs: Vec<Conv2d>,
    up_acts: Vec<PRelu>,
    up_drop: Dropout,
    last: Conv2d,
}

fn conv(cin: usize, cout: usize, k: usize, bias: bool, device: &Device) -> Conv2d {
    let p = k / 2;
    Conv2dConfig::new([cin, cout], [k, k])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(bias)
        .with_initializer(lecun())
        .init(device)
}

impl PspConfig {
    pub fn init(&self, device: &Device) -> Psp {
        let c = self.in_channels;
        let mut cin = self.bottleneck;
        let mut up_convs = Vec::new();
        for &cout in self.up.iter().take(self.stages.clamp(1, 3)) {
            up_convs.push(conv(cin, cout, 3, true, device));
            cin = cout;
        }
        Psp {
            levels: (0..4).map(|_| conv(c, c, 1, false, device)).collect(),
            bins: self.bins,
            bottleneck: conv(5 * c, self.bottleneck, 1, true, device),
            drop: DropoutConfig::new(self.dropout).init(),
            up_acts: (0..up_convs.len())
                .map(|_| PReluConfig::new().init(device))
                .collect(),
            up_convs,
            up_drop: DropoutConfig::new(self.up_dropout).init(),
            last: conv(cin, self.out_channels, 1, true, device),
        }
    }
}

impl Psp {
    /// The same decoder with both dropout layers at probability 0.
    pub fn without_dropout(self) -> Self {
        Self {
            drop: DropoutConfig::new(0.0).init(),
            up_drop: DropoutConfig::new(0.0).init(),
            ..self
        }
    }

    /// `[b, in, h, w]` -> `[b, out, h * 2^stages, w * 2^stages]` (log-probabilities over channels).
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = x.dims();
        let mut parts = vec![x.clone()];
        for (conv, &bins) in self.levels.iter().zip(&self.bins) {
            parts.push(resize_bilinear(
                forward2d(conv, adaptive_avg_pool2d(x.clone(), [bins, bins])),
                [h, w],
            ));
        }
        let mut y = self
            .drop
            .forward(relu(forward2d(&self.bottleneck, Tensor::cat(parts, 1))));
        let n = self.up_convs.len();
        for (i, (conv, act)) in self.up_convs.iter().zip(&self.up_acts).enumerate() {
            let [_, _, hh, ww] = y.dims();
            y = act.forward(forward2d(conv, resize_bilinear(y, [2 * hh, 2 * ww])));
            if i + 1 < n {
                y = self.up_drop.forward(y);
            }
        }
        log_softmax(forward2d(&self.last, y), 1)
    }

    /// Downsampling factor of the output relative to the crop (8 / 2^stages).
    pub fn output_stride(&self) -> usize {
        8 >> self.up_convs.len()
    }
}
