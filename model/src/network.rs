//! The pose network of a run, MoreFusion or DenseFusion*, its configuration (TOML) with the
//! paper, CPU-small and test-tiny presets, and checked saving / loading through `burn::store`.

use crate::error::ModelError;
use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::densefusion::{DenseFusion, DenseFusionConfig};
use crate::heads::PoseOutput;
use crate::input::PoseBatch;
use crate::morefusion::{MoreFusion, MoreFusionConfig, OccupancyMode};
use crate::pixel_features::PixelFeaturesConfig;
use crate::resnet::ResNetConfig;

/// The voxel grid's side the network inputs are made for (`morefusion_data::models::GRID_DIM`;
/// paper: 32), voxels.
pub const GRID: usize = 32;
pub use crate::input::MAX_CLASSES;
/// The widest layer a network table may ask for (the paper's widest is 1,024).
pub const MAX_WIDTH: usize = 8192;

/// Every entry of `values` (the sizes under `key`) in `1..=MAX_WIDTH`.
fn widths(key: &str, values: &[usize]) -> Result<(), ModelError> {
    match values.iter().find(|&&w| !(1..=MAX_WIDTH).contains(&w)) {
        Some(w) => Err(ModelError::NetworkValue {
            key: key.into(),
            value: format!("{values:?} (entry {w})"),
            expected: format!("every entry in 1..={MAX_WIDTH}"),
        }),
        None => Ok(()),
    }
}

/// Which network, with its sizes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum NetworkConfig {
    /// MoreFusion (`kind = "more_fusion"`).
    MoreFusion(MoreFusionConfig),
    /// DenseFusion*, the baseline (`kind = "dense_fusion"`).
    DenseFusion(DenseFusionConfig),
}

impl NetworkConfig {
    /// The paper's MoreFusion (notes §1).
    pub fn paper() -> Self {
        Self::MoreFusion(MoreFusionConfig::new())
    }

    /// The paper's DenseFusion*.
    pub fn paper_densefusion() -> Self {
        Self::DenseFusion(DenseFusionConfig::new())
    }

    fn small_pixel() -> PixelFeaturesConfig {
        PixelFeaturesConfig::new()
            .with_resnet(ResNetConfig::new().with_widths([32, 64, 128, 256]))
            .with_bottleneck(256)
            .with_up([64, 32, 32])
            .with_stages(2)
    }

    /// A reduced MoreFusion for CPU experiments: half-width ResNet, 256-wide PSP bottleneck,
    /// features read at 1/2 resolution, 3D CNN 64/128, heads 256/128/64.
    pub fn small() -> Self {
        Self::MoreFusion(
            MoreFusionConfig::new()
                .with_pixel(Self::small_pixel())
                .with_conv3d([64, 128])
                .with_heads([256, 128, 64]),
        )
    }

    /// DenseFusion* reduced like [`Self::small`].
    pub fn small_densefusion() -> Self {
        Self::DenseFusion(
            DenseFusionConfig::new()
                .with_pixel(Self::small_pixel())
                .with_global([128, 256])
                .with_heads([256, 128, 64]),
        )
    }

    /// The 2D branch of the tiny networks.
    fn tiny_pixel() -> PixelFeaturesConfig {
        PixelFeaturesConfig::new()
            .with_resnet(ResNetConfig::new().with_widths([8, 8, 16, 16]))
            .with_bottleneck(16)
            .with_up([16, 8, 8])
            .with_channels(8)
            .with_stages(1)
    }

    /// DenseFusion* as small as [`Self::tiny`], for tests.
    pub fn tiny_densefusion() -> Self {
        Self::DenseFusion(
            DenseFusionConfig::new()
                .with_pixel(Self::tiny_pixel())
                .with_fused([16, 16])
                .with_global([16, 32])
                .with_heads([32, 32, 16]),
        )
    }

    /// A very small network for tests (seconds per step).
    pub fn tiny() -> Self {
        Self::MoreFusion(
            MoreFusionConfig::new()
                .with_pixel(Self::tiny_pixel())
                .with_rgb_encoder([16, 16])
                .with_occupancy_encoder([4, 4])
                .with_conv3d([16, 16])
                .with_heads([32, 32, 16])
                .with_occupancy(OccupancyMode::Impenetrable),
        )
    }

    /// The same network with the heads' rotation output `repr` (quaternion or 6D).
    pub fn with_rotation(self, repr: crate::quaternion::RotationRepr) -> Self {
        match self {
            Self::MoreFusion(c) => Self::MoreFusion(c.with_rotation(Some(repr))),
            Self::DenseFusion(c) => Self::DenseFusion(c.with_rotation(Some(repr))),
        }
    }

    /// The same network with (`true`) or without the coordinate head (see
    /// [`MoreFusionConfig::coordinates`]).
    pub fn with_coordinates(self, on: bool) -> Self {
        match self {
            Self::MoreFusion(c) => Self::MoreFusion(c.with_coordinates(Some(on))),
            Self::DenseFusion(c) => Self::DenseFusion(c.with_coordinates(Some(on))),
        }
    }

    /// Object classes: one output set per class, for class ids `1..=classes`.
    pub fn classes(&self) -> usize {
        match self {
            Self::MoreFusion(c) => c.classes,
            Self::DenseFusion(c) => c.classes,
        }
    }

    /// Whether the network has the coordinate head.
    pub fn has_coordinates(&self) -> bool {
        match self {
            Self::MoreFusion(c) => c.coordinates == Some(true),
            Self::DenseFusion(c) => c.coordinates == Some(true),
        }
    }

    /// A network of this configuration with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> PoseNet {
        let net = match self {
            Self::MoreFusion(c) => PoseNet::MoreFusion(c.init(device)),
            Self::DenseFusion(c) => PoseNet::DenseFusion(c.init(device)),
        };
        // Burn draws a parameter at its first use, on the device it was moved to by then and
        // from that device's generator as it is then: drawn here, the weights are those of the
        // generator's state now (a seed gives the same weights whatever happens next, e.g.
        // the move to a training device and the dropout seeding of its shards' threads).
        crate::params::materialize(&net);
        net
    }

    /// Parses a TOML table (`kind = "more_fusion" | "dense_fusion"` and the sizes) and checks
    /// the sizes ([`Self::validate`]).
    pub fn from_toml(text: &str) -> Result<Self, ModelError> {
        let cfg: Self = toml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the sizes a type cannot express, so that no layer is built with zero channels
    /// and no allocation is sized by an absurd value: every width and channel count in
    /// `1..=MAX_WIDTH`, classes in `1..=MAX_CLASSES`, the grid the inputs are made for
    /// (`GRID`), the PSP's 1-3 upsampling stages.
    pub fn validate(&self) -> Result<(), ModelError> {
        let (pixel, classes, grid) = match self {
            Self::MoreFusion(c) => {
                widths("rgb_encoder", &c.rgb_encoder)?;
                widths("pcd_encoder", &c.pcd_encoder)?;
                widths("occupancy_encoder", &c.occupancy_encoder)?;
                widths("conv3d", &c.conv3d)?;
                widths("heads", &c.heads)?;
                (&c.pixel, c.classes, c.grid)
            }
            Self::DenseFusion(c) => {
                widths("fused", &c.fused)?;
                widths("global", &c.global)?;
                widths("heads", &c.heads)?;
                (&c.pixel, c.classes, c.grid)
            }
        };
        widths("pixel.resnet.widths", &pixel.resnet.widths)?;
        widths("pixel.up", &pixel.up)?;
        widths("pixel.bottleneck", &[pixel.bottleneck])?;
        widths("pixel.channels", &[pixel.channels])?;
        let bad = |key: &str, value: usize, expected: String| ModelError::NetworkValue {
            key: key.into(),
            value: value.to_string(),
            expected,
        };
        if !(1..=3).contains(&pixel.stages) {
            return Err(bad("pixel.stages", pixel.stages, "1, 2 or 3".into()));
        }
        for (key, p) in [
            ("pixel.dropout", pixel.dropout),
            ("pixel.up_dropout", pixel.up_dropout),
        ] {
            if let Some(p) = p
                && !(0.0..1.0).contains(&p)
            {
                return Err(ModelError::NetworkValue {
                    key: key.into(),
                    value: p.to_string(),
                    expected: "a probability in [0, 1)".into(),
                });
            }
        }
        if !(1..=MAX_CLASSES).contains(&classes) {
            return Err(bad("classes", classes, format!("1..={MAX_CLASSES}")));
        }
        if grid != GRID {
            return Err(bad(
                "grid",
                grid,
                format!("{GRID} (the side of the inputs' voxel grids)"),
            ));
        }
        Ok(())
    }
}

/// MoreFusion or DenseFusion*. (Both variants are small handles to tensors; boxing one would
/// only add an indirection.)
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum PoseNet {
    /// MoreFusion.
    MoreFusion(MoreFusion),
    /// DenseFusion*.
    DenseFusion(DenseFusion),
}

impl PoseNet {
    /// Per-point poses and confidences of `batch`.
    pub fn forward(&self, batch: &PoseBatch) -> PoseOutput {
        match self {
            Self::MoreFusion(m) => m.forward(batch),
            Self::DenseFusion(m) => m.forward(batch),
        }
    }

    /// Folds the latest training updates into the batch-norm running statistics (from every
    /// thread that ran a forward pass: with several devices, the average of their updates);
    /// call before saving, exporting or validating.
    pub fn sync_running_stats(&self) {
        // `valid()` folds each `RunningState`'s per-thread updates into its shared value, the
        // one the training module holds too.
        let _ = self.valid();
    }

    fn map_pixel(
        self,
        f: impl FnOnce(
            crate::pixel_features::PixelFeatures,
        ) -> Result<crate::pixel_features::PixelFeatures, ModelError>,
    ) -> Result<Self, ModelError> {
        Ok(match self {
            Self::MoreFusion(m) => Self::MoreFusion(m.map_pixel(f)?),
            Self::DenseFusion(m) => Self::DenseFusion(m.map_pixel(f)?),
        })
    }

    /// Loads torchvision ResNet-18 ImageNet weights (a `.pth` or `.safetensors` file the user
    /// supplies; nothing is downloaded) into the 2D branch.
    pub fn load_imagenet(self, path: &Path) -> Result<Self, ModelError> {
        self.map_pixel(|p| p.load_imagenet(path))
    }

    /// The same network with the PSP decoder's dropout off (deterministic training steps).
    pub fn without_dropout(self) -> Self {
        self.map_pixel(|p| Ok(p.without_dropout()))
            .expect("turning dropout off cannot fail")
    }

    /// Freezes the stem and stage 1 and / or every batch norm of the 2D branch, as the authors.
    pub fn freeze_pretrained(self, stem: bool, batch_norm: bool) -> Self {
        self.map_pixel(|p| Ok(p.freeze_pretrained(stem, batch_norm)))
            .expect("freezing cannot fail")
    }

    /// Saves the weights (burnpack) to `path` atomically.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let tmp = path.with_extension("tmp.bpk");
        self.clone().save_file(&tmp).map_err(|e| ModelError::Save {
            path: tmp.clone(),
            message: e.to_string(),
        })?;
        // burn may add its extension; find what it wrote.
        let written = if tmp.exists() {
            tmp.clone()
        } else {
            tmp.with_extension("bpk")
        };
        std::fs::rename(&written, path).map_err(|error| ModelError::Io {
            path: path.to_path_buf(),
            error,
        })
    }

    /// Loads weights saved by [`Self::save`] into a network of the same configuration; a file of
    /// another configuration or a damaged file is an error, not a panic.
    pub fn load(self, path: &Path) -> Result<Self, ModelError> {
        if !path.exists() {
            return Err(ModelError::CheckpointNotFound {
                path: path.to_path_buf(),
            });
        }
        self.try_load_file(path)
            .map_err(|e| ModelError::CheckpointMismatch {
                path: path.to_path_buf(),
                message: e.to_string(),
            })
    }
}
