//! The DenseFusion* baseline (paper Table 1; notes §1.14): the same 2D branch and heads, with
//! DenseFusion's point-feature fusion (Wang et al., "DenseFusion", CVPR 2019) and a global
//! feature averaged over the points; the point cloud is centred on its median.

use burn::config::Config;
use burn::module::Module;
use burn::tensor::Device;
use burn::tensor::Tensor;

use crate::heads::{FitTranslation, PoseHeads, PoseOutput};
use crate::input::PoseBatch;
use crate::mlp::Mlp;
use crate::pixel_features::{PixelFeatures, PixelFeaturesConfig};
use crate::quaternion::RotationRepr;

/// With the coordinate head, DenseFusion\*'s asymmetric poses take the rigid fit's
/// translation: measured on all 1,176 val instances of the cpu_small runs, ADD(-S) AUC 35.1
/// against 33.2 with the best point's translation at 1,200 iterations and 44.7 against 42.3 at
/// 2,400 (its per-point offsets, from a median-centred cloud without the 3D CNN, locate the
/// centre less well than MoreFusion's).
pub const FIT_TRANSLATION: FitTranslation = FitTranslation::Fit;

/// Sizes of DenseFusion* (the baseline of paper Table 1: per-pixel fusion of RGB and point
/// features, a global feature, no 3D CNN).
#[derive(Config, Debug)]
pub struct DenseFusionConfig {
    /// The 2D branch (ResNet-18 + PSP), shared with MoreFusion.
    #[config(default = "PixelFeaturesConfig::new()")]
    pub pixel: PixelFeaturesConfig,
    /// Per-branch widths of the two fused layers (rgb and points each).
    #[config(default = "[64, 128]")]
    pub fused: [usize; 2],
    /// Widths of the layers before the global average.
    #[config(default = "[512, 1024]")]
    pub global: [usize; 2],
    /// Hidden widths of the rotation, translation and confidence heads.
    #[config(default = "[640, 256, 128]")]
    pub heads: [usize; 3],
    /// Object classes (one output set per class; YCB-Video: 21).
    #[config(default = 21)]
    pub classes: usize,
    /// Side of the batch's voxel grid, voxels: the grid's centre is the point the cloud is
    /// centred on (DenseFusion* reads no occupancy).
    #[config(default = 32)]
    pub grid: usize,
    /// Rotation output of the heads: the paper's quaternion (absent / `None`) or the 6D
    /// representation (`"SixD"`). An `Option` so that configs and checkpoints written before
    /// the key existed still parse.
    #[config(default = "None")]
    pub rotation: Option<RotationRepr>,
    /// Adds the coordinate head: each point also regresses its position on the CAD model, and
    /// the rotation of an asymmetric object is the robust rigid fit's of the points to those
    /// coordinates (`rigid_fit`; dense correspondences as in NOCS / PVN3D / GDR-Net, not in
    /// the paper), its translation the most confident point's. Absent / `None` = off (the paper), so older configs and checkpoints parse.
    #[config(default = "None")]
    pub coordinates: Option<bool>,
}

/// DenseFusion*: the baseline network.
#[derive(Module, Debug)]
pub struct DenseFusion {
    pixel: PixelFeatures,
    rgb: Mlp,
    pcd: Mlp,
    global: Mlp,
    heads: PoseHeads,
    grid: usize,
}

impl DenseFusionConfig {
    /// A network with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> DenseFusion {
        let [f1, f2] = self.fused;
        let [g1, g2] = self.global;
        DenseFusion {
            pixel: self.pixel.init(device),
            rgb: Mlp::new(&[self.pixel.channels, f1, f2], true, device),
            pcd: Mlp::new(&[3, f1, f2], true, device),
            global: Mlp::new(&[2 * f2, g1, g2], true, device),
            heads: PoseHeads::new(
                &[
                    2 * f1 + 2 * f2 + g2,
                    self.heads[0],
                    self.heads[1],
                    self.heads[2],
                ],
                self.classes,
                self.rotation.unwrap_or(RotationRepr::Quaternion),
                self.coordinates.unwrap_or(false),
                device,
            ),
            grid: self.grid,
        }
    }
}

impl DenseFusion {
    /// The network with its 2D branch replaced by `f`'s result (loading ImageNet weights).
    pub fn map_pixel(
        self,
        f: impl FnOnce(PixelFeatures) -> Result<PixelFeatures, crate::ModelError>,
    ) -> Result<Self, crate::ModelError> {
        Ok(Self {
            pixel: f(self.pixel)?,
            ..self
        })
    }

    /// Per-point poses and confidences of `batch`.
    pub fn forward(&self, batch: &PoseBatch) -> PoseOutput {
        let [b, p, _] = batch.points.dims();
        let pix = self.pixel.forward(batch.rgb.clone(), batch.pixels.clone());
        // The grid centre is the per-axis median of the crop's valid points (the centerize-pcd trick).
        let centre = batch.origin.clone()
            + batch
                .pitch
                .clone()
                .reshape([b, 1])
                .mul_scalar(self.grid as f64 / 2.0 - 0.5);
        let centred = batch.points.clone() - centre.reshape([b, 1, 3]);
        let rgb = self.rgb.forward_all(pix);
        let pcd = self.pcd.forward_all(centred);
        let feat1 = Tensor::cat(vec![rgb[0].clone(), pcd[0].clone()], 2);
        let feat2 = Tensor::cat(vec![rgb[1].clone(), pcd[1].clone()], 2);
        let g = self.global.forward(feat2.clone()).mean_dim(1); // [b, 1, g2]
        let [_, _, gc] = g.dims();
        let feat3 = g.expand([b, p, gc]);
        let feat = Tensor::cat(vec![feat1, feat2, feat3], 2);
        let out = self.heads.forward(feat, &batch.class_ids);
        // Offsets in metres (no pitch scaling) from the uncentred point.
        let translation = batch.points.clone() + out.offset;
        PoseOutput {
            rotation: out.rotation,
            translation,
            confidence: out.confidence,
            fit_translation: FIT_TRANSLATION,
            // In units of the grid's half extent (pitch * D / 2, about the object's radius),
            // as MoreFusion's.
            coordinates: out.coordinates.map(|c| {
                c * batch
                    .pitch
                    .clone()
                    .reshape([b, 1, 1])
                    .mul_scalar(self.grid as f64 / 2.0)
            }),
        }
    }
}
