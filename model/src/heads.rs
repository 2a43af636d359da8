//! The pose heads (notes §1.11): three per-point MLPs for rotation, translation offset and
//! confidence, with an output block per class; the block of the sample's class is used.

use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Int, Tensor};

use crate::mlp::Mlp;
use crate::quaternion::RotationRepr;

/// Per-point predictions of a batch.
#[derive(Debug, Clone)]
pub struct PoseOutput {
    /// Rotation matrices (CAD to camera), from the heads' quaternions or 6D vectors:
    /// `[batch, points, 3, 3]`.
    pub rotation: Tensor<4>,
    /// Translations, camera frame, metres: `[batch, points, 3]`.
    pub translation: Tensor<3>,
    /// Confidences in (0, 1): `[batch, points]`.
    pub confidence: Tensor<2>,
}

impl PoseOutput {
    /// The pose of the most confident point of each sample: rotation matrices `[batch, 3, 3]`,
    /// translations `[batch, 3]`, confidences `[batch]`.
    pub fn best(&self) -> (Tensor<3>, Tensor<2>, Tensor<1>) {
        let [b, p, _, _] = self.rotation.dims();
        let idx = self.confidence.clone().argmax(1); // [b, 1]
        let q = self
            .rotation
            .clone()
            .reshape([b, p, 9])
            .gather(1, idx.clone().reshape([b, 1, 1]).repeat_dim(2, 9))
            .reshape([b, 3, 3]);
        let t = self
            .translation
            .clone()
            .gather(1, idx.clone().reshape([b, 1, 1]).repeat_dim(2, 3))
            .reshape([b, 3]);
        let c = self.confidence.clone().gather(1, idx).reshape([b]);
        (q, t, c)
    }
}

#[derive(Module, Debug)]
pub struct PoseHeads {
    rot: Mlp,
    trans: Mlp,
    conf: Mlp,
    classes: usize,
    /// Rotation outputs per class: 4 (quaternion) or 6 (6D), see [`RotationRepr::dims`].
    rotation_dims: usize,
}

/// Picks block `class - 1` of `k` channels from `[b, p, classes * k]`.
fn select_class(x: Tensor<3>, class_ids: &Tensor<1, Int>, classes: usize, k: usize) -> Tensor<3> {
    let [b, p, _] = x.dims();
    let idx = class_ids
        .clone()
        .sub_scalar(1)
        .clamp(0, classes as i64 - 1)
        .reshape([b, 1, 1, 1])
        .expand([b, p, 1, k]);
    x.reshape([b, p, classes, k])
        .gather(2, idx)
        .reshape([b, p, k])
}

impl PoseHeads {
    /// `widths`: input then hidden widths, e.g. `[984, 640, 256, 128]`.
    pub fn new(widths: &[usize], classes: usize, rotation: RotationRepr, device: &Device) -> Self {
        let with = |out: usize| {
            let mut w = widths.to_vec();
            w.push(out * classes);
            Mlp::new(&w, false, device)
        };
        Self {
            rot: with(rotation.dims()),
            trans: with(3),
            conf: with(1),
            classes,
            rotation_dims: rotation.dims(),
        }
    }

    /// Per-point features `[b, p, c]` -> (rotation matrix, offset, confidence) of the sample's
    /// class: `[b, p, 3, 3]`, `[b, p, 3]`, `[b, p]`.
    pub fn forward(
        &self,
        feat: Tensor<3>,
        class_ids: &Tensor<1, Int>,
    ) -> (Tensor<4>, Tensor<3>, Tensor<2>) {
        let k = self.rotation_dims;
        let raw = select_class(self.rot.forward(feat.clone()), class_ids, self.classes, k);
        let [b, p, _] = raw.dims();
        let repr = RotationRepr::from_dims(k).expect("4 or 6 rotation outputs");
        let raw = if repr == RotationRepr::Quaternion {
            // The paper's normalised quaternion (the matrix ignores the scale; kept for the
            // gradients to match the reference).
            let norm = raw
                .clone()
                .powi_scalar(2)
                .sum_dim(2)
                .sqrt()
                .add_scalar(1e-5);
            raw / norm
        } else {
            raw
        };
        let q = repr
            .to_matrix(raw.reshape([b * p, k]))
            .reshape([b, p, 3, 3]);
        let t = select_class(self.trans.forward(feat.clone()), class_ids, self.classes, 3);
        let c = sigmoid(select_class(
            self.conf.forward(feat),
            class_ids,
            self.classes,
            1,
        ));
        (q, t, c.reshape([b, p]))
    }
}
