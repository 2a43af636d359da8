//! The pose heads (notes §1.11): three per-point MLPs for rotation, translation offset and
//! confidence, with an output block per class; the block of the sample's class is used.

use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Int, Tensor};

use crate::mlp::Mlp;

/// Per-point predictions of a batch.
#[derive(Debug, Clone)]
pub struct PoseOutput {
    /// Unit quaternions (w, x, y, z): `[batch, points, 4]`.
    pub quaternion: Tensor<3>,
    /// Translations, camera frame, metres: `[batch, points, 3]`.
    pub translation: Tensor<3>,
    /// Confidences in (0, 1): `[batch, points]`.
    pub confidence: Tensor<2>,
}

impl PoseOutput {
    /// The pose of the most confident point of each sample: quaternions `[batch, 4]`,
    /// translations `[batch, 3]`, confidences `[batch]`.
    pub fn best(&self) -> (Tensor<2>, Tensor<2>, Tensor<1>) {
        let [b, _, _] = self.quaternion.dims();
        let idx = self.confidence.clone().argmax(1); // [b, 1]
        let q = self
            .quaternion
            .clone()
            .gather(1, idx.clone().reshape([b, 1, 1]).repeat_dim(2, 4))
            .reshape([b, 4]);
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
    pub fn new(widths: &[usize], classes: usize, device: &Device) -> Self {
        let with = |out: usize| {
            let mut w = widths.to_vec();
            w.push(out * classes);
            Mlp::new(&w, false, device)
        };
        Self {
            rot: with(4),
            trans: with(3),
            conf: with(1),
            classes,
        }
    }

    /// Per-point features `[b, p, c]` -> (normalised quaternion, offset, confidence) of the
    /// sample's class: `[b, p, 4]`, `[b, p, 3]`, `[b, p]`.
    pub fn forward(
        &self,
        feat: Tensor<3>,
        class_ids: &Tensor<1, Int>,
    ) -> (Tensor<3>, Tensor<3>, Tensor<2>) {
        let q = select_class(self.rot.forward(feat.clone()), class_ids, self.classes, 4);
        let norm = q.clone().powi_scalar(2).sum_dim(2).sqrt().add_scalar(1e-5);
        let q = q / norm;
        let t = select_class(self.trans.forward(feat.clone()), class_ids, self.classes, 3);
        let c = sigmoid(select_class(
            self.conf.forward(feat),
            class_ids,
            self.classes,
            1,
        ));
        let [b, p, _] = c.dims();
        (q, t, c.reshape([b, p]))
    }
}
