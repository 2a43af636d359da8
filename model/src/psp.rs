//! PSPNet decoder (Zhao et al., "Pyramid Scene Parsing Network", CVPR 2017) as DenseFusion and
//! MoreFusion use it (notes §1.4): pyramid pooling at 1, 2, 3, 6 bins, a bottleneck, and three
//! x2 bilinear upsampling stages with PReLU, to per-pixel log-probabilities over 32 channels.
//! Pooling is adaptive (any crop size); the authors' fixed kernels drop two border rows at 32.

use crate::conv::forward2d;
use crate::resize::{align_corners_source, resize_bilinear};
use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Dropout, DropoutConfig, PRelu, PReluConfig, PaddingConfig2d};
use burn::tensor::activation::{log_softmax, relu};
use burn::tensor::module::adaptive_avg_pool2d;
use burn::tensor::{Device, Tensor};

use crate::resnet::lecun;

/// Sizes of the pyramid scene parsing decoder (Zhao et al. 2017, as in DenseFusion).
#[derive(Config, Debug)]
pub struct PspConfig {
    /// Channels of the trunk's output.
    pub in_channels: usize,
    /// Side of each pyramid level's pooled grid.
    #[config(default = "[1, 2, 3, 6]")]
    pub bins: [usize; 4],
    /// Channels after fusing the pyramid levels.
    #[config(default = 1024)]
    pub bottleneck: usize,
    /// Output channels of the three upsampling stages.
    #[config(default = "[256, 64, 64]")]
    pub up: [usize; 3],
    /// Channels per pixel of the output.
    #[config(default = 32)]
    pub out_channels: usize,
    /// Upsampling stages applied (3 = full crop resolution; 2 or 1 stop at 1/2 or 1/4, and the
    /// points read their features there).
    #[config(default = 3)]
    pub stages: usize,
    /// Dropout after the bottleneck.
    #[config(default = 0.3)]
    pub dropout: f64,
    /// Dropout after each upsampling stage but the last.
    #[config(default = 0.15)]
    pub up_dropout: f64,
}

/// Bilinear corners per upsampled sample.
const CORNERS: usize = 4;

/// Where the last stage's 3x3 convolution reads the upsampled map, for every point.
struct TapInterpolation {
    /// Row of the previous stage's `[b * hh * ww]` pixel table, per (point, tap, corner).
    rows: Vec<i64>,
    /// Bilinear weight of that corner (0 for taps outside the grid: zero padding).
    weights: Vec<f32>,
}

/// The align-corners bilinear sources of the 3x3 neighbourhood of each point `idx[b, p]`
/// (`y * ow + x` in the `[oh, ow]` output grid) in the `[hh, ww]` input grid.
fn tap_interpolation(
    idx: &[i64],
    b: usize,
    input: [usize; 2],
    output: [usize; 2],
) -> TapInterpolation {
    let [hh, ww] = input;
    let [oh, ow] = output;
    let p = idx.len() / b.max(1);
    let n = idx.len() * 9 * CORNERS;
    let (mut rows, mut weights) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (k, &pixel) in idx.iter().enumerate() {
        let base = (k / p.max(1) * hh * ww) as i64;
        let (py, px) = (pixel / ow as i64, pixel % ow as i64);
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                let (y, x) = (py + dy, px + dx);
                if y < 0 || x < 0 || y >= oh as i64 || x >= ow as i64 {
                    rows.extend([base; CORNERS]);
                    weights.extend([0.0; CORNERS]);
                    continue;
                }
                let (y0, y1, wy) = align_corners_source(y as usize, hh, oh);
                let (x0, x1, wx) = align_corners_source(x as usize, ww, ow);
                for (r, c, w) in [
                    (y0, x0, (1.0 - wy) * (1.0 - wx)),
                    (y0, x1, (1.0 - wy) * wx),
                    (y1, x0, wy * (1.0 - wx)),
                    (y1, x1, wy * wx),
                ] {
                    rows.push(base + (r * ww + c) as i64);
                    weights.push(w);
                }
            }
        }
    }
    TapInterpolation { rows, weights }
}

/// The PSP decoder.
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
    /// A decoder with freshly initialised weights on `device`.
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
        let y = self.forward_to_last_stage(x);
        let (conv, act) = (
            self.up_convs.last().expect("at least one stage"),
            self.up_acts.last().expect("at least one stage"),
        );
        let [_, _, hh, ww] = y.dims();
        let y = act.forward(forward2d(conv, resize_bilinear(y, [2 * hh, 2 * ww])));
        log_softmax(forward2d(&self.last, y), 1)
    }

    /// The output of [`Self::forward`] at `idx` only: `x` `[b, in, h, w]`, `idx` `[b, p]`
    /// indices `y * W + x` into the output grid (`H, W = h, w * 2^stages`) -> `[b, p, out]`.
    ///
    /// Everything after the last upsampling is per pixel except its 3x3 convolution, so the last
    /// stage is evaluated only where it is read: for each point and kernel tap the upsampled
    /// input is interpolated from the previous stage's map (zero outside the grid, as the
    /// convolution's padding), the convolution is one `[b p, 9 c] x [9 c, c']` product, then
    /// PReLU, the 1x1 convolution and the log-softmax over channels. Equal to gathering
    /// [`Self::forward`]'s map (tested with gradients); at crop 256 and 1000 points it skips the
    /// full-resolution stage's 77 GFLOP convolution and its 4M-pixel element-wise layers.
    pub fn forward_at(&self, x: Tensor<4>, idx: &[i64]) -> Tensor<3> {
        let y = self.forward_to_last_stage(x);
        let [b, cin, hh, ww] = y.dims();
        let (oh, ow) = (2 * hh, 2 * ww);
        let p = idx.len() / b.max(1);
        let device = y.device();
        let taps = tap_interpolation(idx, b, [hh, ww], [oh, ow]);
        let rows = Tensor::<1, burn::tensor::Int>::from_data(
            burn::tensor::TensorData::new(taps.rows, [taps.weights.len()]),
            &device,
        );
        let weights = Tensor::<1>::from_data(
            burn::tensor::TensorData::new(taps.weights, [rows.dims()[0]]),
            &device,
        );
        // Previous stage as rows of pixels: [b * hh * ww, cin]
        let table = y.permute([0, 2, 3, 1]).reshape([b * hh * ww, cin]);
        // Upsampled input at every tap of every point: [b * p, 9 * cin]
        let patches = (table.select(0, rows) * weights.unsqueeze_dim::<2>(1))
            .reshape([b * p, 9, CORNERS, cin])
            .sum_dim(2)
            .reshape([b * p, 9 * cin]);
        let conv = self.up_convs.last().expect("at least one stage");
        let act = self.up_acts.last().expect("at least one stage");
        let [cout, _, _, _] = conv.weight.dims();
        let w = conv
            .weight
            .val()
            .permute([2, 3, 1, 0])
            .reshape([9 * cin, cout]);
        let mut z = patches.matmul(w);
        if let Some(bias) = &conv.bias {
            z = z + bias.val().unsqueeze::<2>();
        }
        let z = act.forward(z);
        let [out, _, _, _] = self.last.weight.dims();
        let mut logits = z.matmul(self.last.weight.val().reshape([out, cout]).transpose());
        if let Some(bias) = &self.last.bias {
            logits = logits + bias.val().unsqueeze::<2>();
        }
        log_softmax(logits, 1).reshape([b, p, out])
    }

    /// Pyramid pooling, bottleneck and every upsampling stage but the last:
    /// `[b, in, h, w]` -> `[b, c, h * 2^(stages-1), w * 2^(stages-1)]`.
    fn forward_to_last_stage(&self, x: Tensor<4>) -> Tensor<4> {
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
        for (conv, act) in self.up_convs.iter().zip(&self.up_acts).take(n - 1) {
            let [_, _, hh, ww] = y.dims();
            y = act.forward(forward2d(conv, resize_bilinear(y, [2 * hh, 2 * ww])));
            y = self.up_drop.forward(y);
        }
        y
    }

    /// Downsampling factor of the output relative to the crop (8 / 2^stages).
    pub fn output_stride(&self) -> usize {
        8 >> self.up_convs.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, Int, TensorData, Tolerance};

    #[test]
    fn output_at_points_equals_the_gathered_map_with_gradients() {
        let device = Device::flex().autodiff();
        for stages in [3, 2, 1] {
            device.seed(stages as u64);
            let psp = PspConfig::new(6)
                .with_bottleneck(10)
                .with_up([8, 6, 5])
                .with_out_channels(4)
                .with_stages(stages)
                .init(&device)
                .without_dropout();
            let (b, h) = (2, 4);
            let side = h << stages;
            let x = Tensor::<4>::random([b, 6, h, h], Distribution::Normal(0., 1.), &device);
            // Corners, borders and interior points of the output grid.
            let n = side * side;
            let idx: Vec<i64> = [0, side - 1, n - side, n - 1, side + 1, n / 2 + 3, 7, n - 2]
                .iter()
                .flat_map(|&i| [i as i64, ((i * 7 + 3) % n) as i64])
                .collect();
            let p = idx.len() / b;
            let r = Tensor::<3>::random([b, p, 4], Distribution::Normal(0., 1.), &device);
            let run = |at_points: bool| {
                let xt = x.clone().require_grad();
                let y = if at_points {
                    psp.forward_at(xt.clone(), &idx)
                } else {
                    let map = psp.forward(xt.clone()).reshape([b, 4, n]).swap_dims(1, 2);
                    let i =
                        Tensor::<2, Int>::from_data(TensorData::new(idx.clone(), [b, p]), &device);
                    map.gather(1, i.reshape([b, p, 1]).expand([b, p, 4]))
                };
                let g = (y.clone() * r.clone()).sum().backward();
                (y.into_data(), xt.grad(&g).unwrap().into_data())
            };
            let (ya, ga) = run(true);
            let (yb, gb) = run(false);
            ya.assert_approx_eq::<f32>(&yb, Tolerance::absolute(1e-4));
            ga.assert_approx_eq::<f32>(&gb, Tolerance::absolute(1e-4));
        }
    }
}
