//! The 2D branch shared by MoreFusion and DenseFusion*: dilated ResNet-18 + PSP on the masked
//! crop, and the per-pixel features read at the sampled points' pixels.

use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor};

use crate::psp::{Psp, PspConfig};
use crate::resnet::{ResNet, ResNetConfig};

/// Sizes of the 2D branch: a dilated ResNet-18 and a PSP decoder (notes §1.2).
#[derive(Config, Debug)]
pub struct PixelFeaturesConfig {
    /// The ResNet trunk.
    #[config(default = "ResNetConfig::new()")]
    pub resnet: ResNetConfig,
    /// Bottleneck width of the PSP module.
    #[config(default = 1024)]
    pub bottleneck: usize,
    /// Output channels of the PSP's three upsampling stages.
    #[config(default = "[256, 64, 64]")]
    pub up: [usize; 3],
    /// Channels per pixel (notes: 32).
    #[config(default = 32)]
    pub channels: usize,
    /// PSP upsampling stages: 3 = features at full crop resolution; 2 or 1 read each point's
    /// feature (nearest) from the 1/2 or 1/4 resolution decoder output instead (faster).
    #[config(default = 3)]
    pub stages: usize,
    /// Cut the gradient after the stem and stage 1 (the authors freeze them).
    #[config(default = false)]
    pub freeze_stem: bool,
    /// Dropout probability of the PSP decoder after its bottleneck (unset: the authors'
    /// [`DROPOUT`]) ...
    pub dropout: Option<f64>,
    /// ... and after each upsampling stage but the last (unset: [`UP_DROPOUT`]). Both 0: no
    /// random masks, a training step is a function of the weights and the batch alone. (Unset
    /// rather than defaulted: network files and configs written before the keys existed leave
    /// them out.)
    pub up_dropout: Option<f64>,
}

/// The authors' PSP dropout after the bottleneck.
pub const DROPOUT: f64 = 0.3;
/// The authors' PSP dropout after the upsampling stages.
pub const UP_DROPOUT: f64 = 0.15;

/// The 2D branch: a feature per pixel of the crop.
#[derive(Module, Debug)]
pub struct PixelFeatures {
    resnet: ResNet,
    psp: Psp,
    freeze_stem: bool,
}

impl PixelFeaturesConfig {
    /// A branch with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> PixelFeatures {
        let psp = PspConfig::new(self.resnet.widths[3])
            .with_bottleneck(self.bottleneck)
            .with_up(self.up)
            .with_out_channels(self.channels)
            .with_stages(self.stages)
            .with_dropout(self.dropout.unwrap_or(DROPOUT))
            .with_up_dropout(self.up_dropout.unwrap_or(UP_DROPOUT))
            .init(device);
        PixelFeatures {
            resnet: self.resnet.init(device),
            psp,
            freeze_stem: self.freeze_stem,
        }
    }
}

impl PixelFeatures {
    /// Loads torchvision ResNet-18 ImageNet weights into the trunk (see [`ResNet::load_torchvision`]).
    pub fn load_imagenet(self, path: &std::path::Path) -> Result<Self, crate::ModelError> {
        Ok(Self {
            resnet: self.resnet.load_torchvision(path)?,
            ..self
        })
    }

    /// The authors' fine-tuning: stem and stage 1 frozen (and the gradient cut after them), every
    /// batch norm frozen.
    pub fn freeze_pretrained(self, stem: bool, batch_norm: bool) -> Self {
        let mut resnet = self.resnet;
        if batch_norm {
            resnet = resnet.freeze_batch_norm();
        }
        if stem {
            resnet = resnet.freeze_stem();
        }
        Self {
            resnet,
            freeze_stem: self.freeze_stem || stem,
            psp: self.psp,
        }
    }

    /// The same features with the PSP decoder's dropout off.
    pub fn without_dropout(self) -> Self {
        Self {
            psp: self.psp.without_dropout(),
            ..self
        }
    }

    /// Features at the sampled pixels.
    ///
    /// - `rgb`: `[b, 3, s, s]`; `pixels`: `[b, p]` indices `y * s + x` into the crop
    /// - returns `[b, p, channels]`
    pub fn forward(&self, rgb: Tensor<4>, pixels: Tensor<2, Int>) -> Tensor<3> {
        let [_, _, s, _] = rgb.dims();
        let x = self.resnet.forward(rgb, self.freeze_stem); // [b, c, s/8, s/8]
        let [_, _, h8, w8] = x.dims();
        // The decoder's output grid: s/r (r = 8 / 2^stages)
        let up = 8 / self.psp.output_stride();
        let (h, w) = (h8 * up, w8 * up);
        let (r, s, w) = ((s / h.max(1)) as i64, s as i64, w as i64);
        let pixels: Vec<i64> = pixels
            .into_data()
            .convert::<i64>()
            .try_into_vec::<i64>()
            .expect("pixel indices are integers");
        // Each crop pixel's cell of the decoder's output grid (itself at r = 1).
        let idx: Vec<i64> = pixels
            .iter()
            .map(|&q| (q / s / r) * w + (q % s) / r)
            .collect();
        self.psp.forward_at(x, &idx) // [b, p, c]
    }
}
