//! The MoreFusion pose network (paper §3.2.2, Figure 4; notes §1.7-1.11): pixel features and
//! point-wise encoding of the sampled points, average voxelisation into the target's 32^3 grid
//! with the encoded occupancy of its surroundings, a 3D CNN (32 -> 16 -> 8) sampled back at the
//! points trilinearly, and per-point pose heads.

use crate::conv::forward3d;
use burn::config::Config;
use burn::module::Module;
use burn::nn::PaddingConfig3d;
use burn::nn::conv::{Conv3d, Conv3dConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

use crate::heads::{FitTranslation, PoseHeads, PoseOutput};
use crate::input::PoseBatch;
use crate::mlp::Mlp;
use crate::pixel_features::{PixelFeatures, PixelFeaturesConfig};
use crate::quaternion::RotationRepr;
use crate::resnet::lecun;
use crate::sparse_conv::{average_voxelize_sparse, sparse_conv3d};
use crate::trilinear::trilinear_sample;
use crate::voxelize::average_voxelize;
use burn::tensor::ops::ConvOptions;

/// Median residual of the coordinate fit below which MoreFusion takes the fit's translation,
/// metres. Chosen on the training split (every 10th frame, the one-schedule 2,400-iteration
/// checkpoint at 2,000 iterations: 3, 5, 10 and 20 mm tried, 10 best) and then measured on all
/// 1,176 val instances: ADD(-S) AUC 50.4 -> 51.1 (class mean), 45.0 -> 48.2 below 0.3
/// visibility (pooled), ADD-S unchanged (docs/experiments.md, "Training within a CPU budget").
pub const FIT_RESIDUAL_BOUND_M: f64 = 0.010;

/// With the coordinate head, MoreFusion's asymmetric poses take the rigid fit's translation
/// where the fit's median residual is below [`FIT_RESIDUAL_BOUND_M`], else the most confident
/// point's. The best point's alone measured better than the fit's alone (1,200 iterations:
/// 40.1 against 36.7; 2,000: 50.4 against 48.7): the fit's translation follows its rotation's
/// errors, so it is worse for the classes whose rotations are not learnt yet (can, cracker box,
/// mustard bottle) and better for those whose are (banana, drill); a small residual says which.
pub const FIT_TRANSLATION: FitTranslation = FitTranslation::FitWithin(FIT_RESIDUAL_BOUND_M);

/// What the network sees of the target's surroundings.
#[derive(Config, Debug, Copy, PartialEq)]
pub enum OccupancyMode {
    /// No occupancy input (paper "-occ").
    None,
    /// One channel, other or free: what the authors' code feeds (notes §1.9).
    Impenetrable,
    /// Self, other, free and unknown channels, as the paper's text describes.
    FourState,
}

/// Sizes of MoreFusion (paper §3.2, Fig. 3).
#[derive(Config, Debug)]
pub struct MoreFusionConfig {
    /// The 2D branch (ResNet-18 + PSP).
    #[config(default = "PixelFeaturesConfig::new()")]
    pub pixel: PixelFeaturesConfig,
    /// Widths of the two RGB-feature encoder layers.
    #[config(default = "[64, 128]")]
    pub rgb_encoder: [usize; 2],
    /// Widths of the two geometry encoder layers.
    #[config(default = "[8, 16]")]
    pub pcd_encoder: [usize; 2],
    /// What the network is told of the surroundings (paper Table 3).
    #[config(default = "OccupancyMode::Impenetrable")]
    pub occupancy: OccupancyMode,
    /// Channels of the two occupancy convolutions.
    #[config(default = "[8, 16]")]
    pub occupancy_encoder: [usize; 2],
    /// Channels of the stride-2 3D convolutions (32^3 -> 16^3 -> 8^3).
    #[config(default = "[256, 512]")]
    pub conv3d: [usize; 2],
    /// Hidden widths of the heads.
    #[config(default = "[640, 256, 128]")]
    pub heads: [usize; 3],
    /// Object classes (one output set per class; YCB-Video: 21).
    #[config(default = 21)]
    pub classes: usize,
    /// Side of the voxel grid, voxels (paper: 32).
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
    /// Convolve the voxelised point features only where points are (same weights and result
    /// as the dense layer, far fewer operations; see `sparse_conv`).
    #[config(default = true)]
    pub sparse_voxels: bool,
}

/// MoreFusion: point features averaged into a voxel grid with the occupancy of the
/// surroundings, a 3D CNN, features sampled back at the points, per-point poses.
#[derive(Module, Debug)]
pub struct MoreFusion {
    pixel: PixelFeatures,
    rgb_encoder: Mlp,
    pcd_encoder: Mlp,
    occ1: Option<Conv3d>,
    occ2: Option<Conv3d>,
    conv3: Conv3d,
    conv4: Conv3d,
    heads: PoseHeads,
    grid: usize,
    occupancy_channels: usize,
    voxel_channels: usize,
    sparse_voxels: bool,
}

impl MoreFusionConfig {
    /// A network with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> MoreFusion {
        let c3 = |cin: usize, cout: usize, k: usize, stride: usize, pad: usize, dil: usize| {
            Conv3dConfig::new([cin, cout], [k, k, k])
                .with_stride([stride; 3])
                .with_dilation([dil; 3])
                .with_padding(PaddingConfig3d::Explicit(pad, pad, pad))
                .with_initializer(lecun())
                .init(device)
        };
        let occ_in = match self.occupancy {
            OccupancyMode::None => 0,
            OccupancyMode::Impenetrable => 1,
            OccupancyMode::FourState => 4,
        };
        let [r1, r2] = self.rgb_encoder;
        let [g1, g2] = self.pcd_encoder;
        let [o1, o2] = self.occupancy_encoder;
        let voxel_channels = r2 + g2 + if occ_in > 0 { o2 } else { 0 };
        let [v3, v4] = self.conv3d;
        let feat = r1 + g1 + r2 + g2 + v3 + v4;
        MoreFusion {
            pixel: self.pixel.init(device),
            rgb_encoder: Mlp::new(&[self.pixel.channels, r1, r2], true, device),
            pcd_encoder: Mlp::new(&[3, g1, g2], true, device),
            occ1: (occ_in > 0).then(|| c3(occ_in, o1, 3, 1, 1, 1)),
            occ2: (occ_in > 0).then(|| c3(o1, o2, 3, 1, 2, 2)),
            conv3: c3(voxel_channels, v3, 4, 2, 1, 1),
            conv4: c3(v3, v4, 4, 2, 1, 1),
            heads: PoseHeads::new(
                &[feat, self.heads[0], self.heads[1], self.heads[2]],
                self.classes,
                self.rotation.unwrap_or(RotationRepr::Quaternion),
                self.coordinates.unwrap_or(false),
                device,
            ),
            grid: self.grid,
            occupancy_channels: occ_in,
            voxel_channels: r2 + g2,
            sparse_voxels: self.sparse_voxels,
        }
    }
}

impl MoreFusion {
    /// Switches between the sparse and dense path of the first 3D convolution.
    pub fn with_sparse_voxels(mut self, sparse: bool) -> Self {
        self.sparse_voxels = sparse;
        self
    }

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

    /// Per-point poses for a batch.
    pub fn forward(&self, batch: &PoseBatch) -> PoseOutput {
        let [b, _, _] = batch.points.dims();
        let d = self.grid;
        let pix = self.pixel.forward(batch.rgb.clone(), batch.pixels.clone()); // [b, p, 32]
        // Continuous voxel coordinates (p - origin) / pitch, and the vector to the grid centre.
        let vox = (batch.points.clone() - batch.origin.clone().reshape([b, 1, 3]))
            / batch.pitch.clone().reshape([b, 1, 1]);
        let to_centre = vox.clone().neg().add_scalar(d as f64 / 2.0 - 0.5);
        let rgb = self.rgb_encoder.forward_all(pix);
        let pcd = self.pcd_encoder.forward_all(to_centre);
        let feat1 = Tensor::cat(vec![rgb[0].clone(), pcd[0].clone()], 2);
        let feat2 = Tensor::cat(vec![rgb[1].clone(), pcd[1].clone()], 2);
        let occ = match (&self.occ1, &self.occ2) {
            (Some(o1), Some(o2)) => {
                let occ = match self.occupancy_channels {
                    1 => (batch.occupancy.clone().narrow(1, 1, 1)
                        + batch.occupancy.clone().narrow(1, 2, 1))
                    .clamp_max(1.0),
                    _ => batch.occupancy.clone(),
                };
                Some(relu(forward3d(o2, relu(forward3d(o1, occ)))))
            }
            _ => None,
        };
        let h3 = if self.sparse_voxels {
            // conv3(cat(voxels, occ)) = conv3_v(voxels) + conv3_o(occ) + bias, voxels sparse.
            let w = self.conv3.weight.val();
            let cv = self.voxel_channels;
            let sparse = average_voxelize_sparse(feat2.clone(), vox.clone(), d);
            let mut h = sparse_conv3d(&sparse, w.clone().narrow(1, 0, cv), 2, 1);
            if let Some(occ) = occ {
                let [_, c_all, _, _, _] = w.dims();
                h = h + crate::conv::conv3d(
                    occ,
                    w.narrow(1, cv, c_all - cv),
                    None,
                    ConvOptions::new([2; 3], [1; 3], [1; 3], 1),
                );
            }
            if let Some(bias) = &self.conv3.bias {
                let [c_out] = bias.dims();
                h = h + bias.val().reshape([1, c_out, 1, 1, 1]);
            }
            relu(h)
        } else {
            let mut grid = average_voxelize(feat2.clone(), vox.clone(), d); // [b, c, d, d, d]
            if let Some(occ) = occ {
                grid = Tensor::cat(vec![grid, occ], 1);
            }
            relu(forward3d(&self.conv3, grid))
        };
        let feat3 = trilinear_sample(h3.clone(), vox.clone().div_scalar(2.0));
        let h4 = relu(forward3d(&self.conv4, h3));
        let feat4 = trilinear_sample(h4, vox.div_scalar(4.0));
        let feat = Tensor::cat(vec![feat1, feat2, feat3, feat4], 2);
        let out = self.heads.forward(feat, &batch.class_ids);
        let pitch = batch.pitch.clone().reshape([b, 1, 1]);
        // Translation = point + pitch * offset (notes §1.11).
        let translation = batch.points.clone() + out.offset * pitch.clone();
        PoseOutput {
            rotation: out.rotation,
            translation,
            confidence: out.confidence,
            fit_translation: FIT_TRANSLATION,
            // In units of the grid's half extent (pitch * D / 2, about the object's radius).
            coordinates: out
                .coordinates
                .map(|c| c * pitch.mul_scalar(d as f64 / 2.0)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::synthetic_batch;

    #[test]
    fn sparse_and_dense_paths_agree() {
        let device = Device::flex();
        for occupancy in [
            OccupancyMode::None,
            OccupancyMode::Impenetrable,
            OccupancyMode::FourState,
        ] {
            let crate::network::NetworkConfig::MoreFusion(cfg) =
                crate::network::NetworkConfig::tiny()
            else {
                unreachable!()
            };
            let net = cfg.with_occupancy(occupancy).init(&device);
            let batch = synthetic_batch(2, 32, 64, 32, 20, 5, &device);
            let a = net
                .forward(&batch)
                .translation
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            let b = net
                .with_sparse_voxels(false)
                .forward(&batch)
                .translation
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            let err = a
                .iter()
                .zip(&b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(err < 1e-5, "{occupancy:?}: {err}");
        }
    }
}
