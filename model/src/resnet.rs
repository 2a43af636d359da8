//! ResNet-18 with output stride 8 (He et al., "Deep Residual Learning for Image Recognition",
//! CVPR 2016; dilated as in Yu & Koltun / PSPNet): stages 3 and 4 keep stride 1, the second
//! block of each uses dilation 2 and 4 (notes §1.2). Layout follows torchvision's resnet18, so
//! its ImageNet weights load by name.

use crate::conv::forward2d;
use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Initializer, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

/// LeCun normal (std = sqrt(1 / fan_in)), Chainer's default the authors trained with (notes §1.13).
pub fn lecun() -> Initializer {
    Initializer::KaimingNormal {
        gain: 1.0,
        fan_out_only: false,
    }
}

fn conv(
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    dilation: usize,
    device: &Device,
) -> Conv2d {
    let pad = dilation * (k / 2);
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_dilation([dilation, dilation])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(false)
        .with_initializer(lecun())
        .init(device)
}

/// Two 3x3 conv-BN layers with a residual connection (1x1 conv-BN projection when the shape
/// changes).
#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    downsample: Option<(Conv2d, BatchNorm)>,
}

impl BasicBlock {
    /// A block from `cin` to `cout` channels (a 1x1 projection where they or the stride differ).
    pub fn new(cin: usize, cout: usize, stride: usize, dilation: usize, device: &Device) -> Self {
        let downsample = (cin != cout || stride != 1).then(|| {
            (
                conv(cin, cout, 1, stride, 1, device),
                BatchNormConfig::new(cout).init(device),
            )
        });
        Self {
            conv1: conv(cin, cout, 3, stride, dilation, device),
            bn1: BatchNormConfig::new(cout).init(device),
            conv2: conv(cout, cout, 3, 1, dilation, device),
            bn2: BatchNormConfig::new(cout).init(device),
            downsample,
        }
    }

    /// `[b, cin, h, w]` -> `[b, cout, h / stride, w / stride]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some((c, bn)) => bn.forward(forward2d(c, x.clone())),
            None => x.clone(),
        };
        let y = relu(self.bn1.forward(forward2d(&self.conv1, x)));
        relu(self.bn2.forward(forward2d(&self.conv2, y)) + identity)
    }
}

/// Channel widths of the four stages.
#[derive(Config, Debug)]
pub struct ResNetConfig {
    /// Output channels of stages 1-4 (ResNet-18: 64, 128, 256, 512).
    #[config(default = "[64, 128, 256, 512]")]
    pub widths: [usize; 4],
}

/// The dilated ResNet-18 trunk.
#[derive(Module, Debug)]
pub struct ResNet {
    conv1: Conv2d,
    bn1: BatchNorm,
    maxpool: MaxPool2d,
    layer1: Vec<BasicBlock>,
    layer2: Vec<BasicBlock>,
    layer3: Vec<BasicBlock>,
    layer4: Vec<BasicBlock>,
}

impl ResNetConfig {
    /// A trunk with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> ResNet {
        let [w1, w2, w3, w4] = self.widths;
        ResNet {
            conv1: Conv2dConfig::new([3, w1], [7, 7])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(3, 3, 3, 3))
                .with_bias(false)
                .with_initializer(lecun())
                .init(device),
            bn1: BatchNormConfig::new(w1).init(device),
            maxpool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            layer1: vec![
                BasicBlock::new(w1, w1, 1, 1, device),
                BasicBlock::new(w1, w1, 1, 1, device),
            ],
            layer2: vec![
                BasicBlock::new(w1, w2, 2, 1, device),
                BasicBlock::new(w2, w2, 1, 1, device),
            ],
            layer3: vec![
                BasicBlock::new(w2, w3, 1, 1, device),
                BasicBlock::new(w3, w3, 1, 2, device),
            ],
            layer4: vec![
                BasicBlock::new(w3, w4, 1, 1, device),
                BasicBlock::new(w4, w4, 1, 4, device),
            ],
        }
    }
}

impl BasicBlock {
    fn freeze_batch_norm(self) -> Self {
        Self {
            bn1: self.bn1.freeze(),
            bn2: self.bn2.freeze(),
            downsample: self.downsample.map(|(c, bn)| (c, bn.freeze())),
            ..self
        }
    }
}

impl ResNet {
    /// Freezes every batch norm (scale, shift and running statistics), as the authors train
    /// with ImageNet weights (notes §1.2).
    pub fn freeze_batch_norm(self) -> Self {
        let all = |v: Vec<BasicBlock>| v.into_iter().map(BasicBlock::freeze_batch_norm).collect();
        Self {
            bn1: self.bn1.freeze(),
            layer1: all(self.layer1),
            layer2: all(self.layer2),
            layer3: all(self.layer3),
            layer4: all(self.layer4),
            ..self
        }
    }

    /// Freezes the stem and stage 1 (their weights are not trained).
    pub fn freeze_stem(self) -> Self {
        Self {
            conv1: self.conv1.freeze(),
            bn1: self.bn1.freeze(),
            layer1: self.layer1.into_iter().map(|b| b.freeze()).collect(),
            ..self
        }
    }

    /// Loads torchvision `resnet18` ImageNet weights (the user's file: PyTorch `.pth` / `.pt` state
    /// dict or `.safetensors`); `fc.*` is ignored. Names match torchvision's, so no remapping is
    /// needed beyond batch norm's weight/bias -> gamma/beta, which the PyTorch adapter does.
    pub fn load_torchvision(mut self, path: &std::path::Path) -> Result<Self, crate::ModelError> {
        use crate::ModelError;
        use burn::store::{ModuleSnapshot, PytorchStore, SafetensorsStore};
        if !path.exists() {
            return Err(ModelError::WeightsNotFound {
                path: path.to_path_buf(),
            });
        }
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let result = match ext {
            "pth" | "pt" => {
                let mut store = PytorchStore::from_file(path).allow_partial(true);
                self.load_from(&mut store).map_err(|e| e.to_string())
            }
            "safetensors" => {
                let mut store = SafetensorsStore::from_file(path)
                    .with_from_adapter(burn::store::PyTorchToBurnAdapter)
                    .allow_partial(true);
                self.load_from(&mut store).map_err(|e| e.to_string())
            }
            _ => {
                return Err(ModelError::WeightsFormat {
                    path: path.to_path_buf(),
                });
            }
        }
        .map_err(|message| ModelError::WeightsLoad {
            path: path.to_path_buf(),
            message,
        })?;
        if !result.errors.is_empty() || result.applied.is_empty() {
            return Err(ModelError::WeightsMismatch {
                path: path.to_path_buf(),
                applied: result.applied.len(),
                errors: format!("{:?}", result.errors),
            });
        }
        Ok(self)
    }
}

impl ResNet {
    /// `[b, 3, h, w]` -> `[b, widths[3], h / 8, w / 8]`. With `freeze_stem`, the gradient is cut
    /// after stage 1 (the authors' `unchain`).
    pub fn forward(&self, x: Tensor<4>, freeze_stem: bool) -> Tensor<4> {
        let mut x = self
            .maxpool
            .forward(relu(self.bn1.forward(forward2d(&self.conv1, x))));
        for b in &self.layer1 {
            x = b.forward(x);
        }
        if freeze_stem {
            x = x.detach();
        }
        for b in self.layer2.iter().chain(&self.layer3).chain(&self.layer4) {
            x = b.forward(x);
        }
        x
    }
}
