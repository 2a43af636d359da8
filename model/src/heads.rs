//! The pose heads (notes §1.11): three per-point MLPs for rotation, translation offset and
//! confidence, with an output block per class; the block of the sample's class is used.

use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Int, Tensor};

use crate::mlp::Mlp;
use crate::quaternion::RotationRepr;
use nalgebra::{Matrix3, Vector3};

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
    /// With the coordinate head only: each point's predicted position on the CAD model
    /// (object frame, metres), for the rigid fit of [`crate::rigid_fit`]: `[batch, points, 3]`.
    pub coordinates: Option<Tensor<3>>,
    /// With the coordinate head: where an asymmetric sample's translation comes from, the
    /// rigid fit (DenseFusion\*) or the most confident point (MoreFusion); each network sets
    /// the one that measured better for it (see [`PoseOutput::estimates`]).
    pub fit_translation: FitTranslation,
}

/// Where the translation of a pose whose rotation is the coordinate fit's comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FitTranslation {
    /// The most confident point's translation (paper §3.2.3).
    BestPoint,
    /// The rigid fit's translation.
    Fit,
    /// The fit's where its median residual is below this many metres (the predicted
    /// coordinates agree with one rigid pose, so its rotation, which the fit's translation
    /// follows, is likely right), else the most confident point's.
    FitWithin(f64),
}

impl FitTranslation {
    /// Whether a fit with `median_residual` (metres) gives the translation.
    pub fn takes_fit(self, median_residual: f64) -> bool {
        match self {
            Self::BestPoint => false,
            Self::Fit => true,
            Self::FitWithin(max) => median_residual < max,
        }
    }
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

/// What [`PoseHeads::forward`] gives, before the network scales it.
#[derive(Debug, Clone)]
pub struct HeadOutput {
    /// `[b, p, 3, 3]`.
    pub rotation: Tensor<4>,
    /// Translation offsets from the points (network units): `[b, p, 3]`.
    pub offset: Tensor<3>,
    /// `[b, p]`.
    pub confidence: Tensor<2>,
    /// Object-frame coordinates in network units (the network scales them to metres):
    /// `[b, p, 3]`, with the coordinate head only.
    pub coordinates: Option<Tensor<3>>,
}

/// One sample's pose estimate, on the host.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    /// CAD to camera.
    pub rotation: Matrix3<f64>,
    /// Camera frame, metres.
    pub translation: Vector3<f64>,
    /// The most confident point's confidence.
    pub confidence: f32,
    /// Whether the rotation is the rigid fit's of the coordinates (else the best point's).
    pub fitted: bool,
}

impl PoseOutput {
    /// Each sample's pose: with the coordinate head, for a sample with `symmetric = 0`, the
    /// rotation of the robust rigid fit of its `points` `[b, p, 3]` to their predicted
    /// coordinates ([`crate::rigid_fit::robust_rigid_fit`]) and the most confident point's
    /// translation, or the fit's as [`Self::fit_translation`] says; otherwise (and where the
    /// fit is degenerate) the most confident point's rotation and translation (paper §3.2.3).
    /// `symmetric`: `[b]`.
    pub fn estimates(&self, points: &Tensor<3>, symmetric: &Tensor<1>) -> Vec<PoseEstimate> {
        let host = |x: Tensor<3>| host_f32(x.detach().into_data());
        let (r, t, c) = self.best();
        let [b] = c.dims();
        let (r, t, c) = (
            host(r),
            host_f32(t.detach().into_data()),
            host_f32(c.detach().into_data()),
        );
        let [_, n, _] = points.dims();
        // Host copies for the fit: coordinates, points, symmetry flags.
        let fit_input = self.coordinates.as_ref().map(|q| {
            (
                host(q.clone()),
                host(points.clone()),
                host_f32(symmetric.clone().detach().into_data()),
            )
        });
        (0..b)
            .map(|i| {
                let fit = fit_input
                    .as_ref()
                    .filter(|(_, _, sym)| !sym.get(i).is_none_or(|&s| s > 0.5))
                    .and_then(|(q, p, _)| {
                        let rows = |x: &[f32]| -> Vec<Vector3<f64>> {
                            (i * n..(i + 1) * n).map(|k| vec3(x, k)).collect()
                        };
                        crate::rigid_fit::robust_rigid_fit(&rows(q), &rows(p))
                    });
                match fit {
                    // The fit's rotation; the translation of the most confident point or of
                    // the fit, as the network chose (docs/experiments.md, "Training within a
                    // CPU budget").
                    Some(fit) => PoseEstimate {
                        rotation: fit.rotation,
                        translation: if self.fit_translation.takes_fit(fit.median_residual) {
                            fit.translation
                        } else {
                            vec3(&t, i)
                        },
                        confidence: c[i],
                        fitted: true,
                    },
                    None => PoseEstimate {
                        rotation: Matrix3::from_row_slice(&r[9 * i..9 * i + 9]).cast(),
                        translation: vec3(&t, i),
                        confidence: c[i],
                        fitted: false,
                    },
                }
            })
            .collect()
    }
}

/// Row `i` of a flat `[.., 3]` array.
fn vec3(x: &[f32], i: usize) -> Vector3<f64> {
    Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]).cast()
}

fn host_f32(x: burn::tensor::TensorData) -> Vec<f32> {
    x.convert::<f32>().try_into_vec::<f32>().unwrap_or_default()
}

/// The per-point rotation, translation and confidence heads (one output set per class).
#[derive(Module, Debug)]
pub struct PoseHeads {
    rot: Mlp,
    trans: Mlp,
    conf: Mlp,
    /// The coordinate head: each point's object-frame coordinates (see [`PoseOutput`]).
    coord: Option<Mlp>,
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
    /// `widths`: input then hidden widths, e.g. `[984, 640, 256, 128]`; `coordinates` adds the
    /// coordinate head.
    pub fn new(
        widths: &[usize],
        classes: usize,
        rotation: RotationRepr,
        coordinates: bool,
        device: &Device,
    ) -> Self {
        let with = |out: usize| {
            let mut w = widths.to_vec();
            w.push(out * classes);
            Mlp::new(&w, false, device)
        };
        Self {
            rot: with(rotation.dims()),
            trans: with(3),
            conf: with(1),
            coord: coordinates.then(|| with(3)),
            classes,
            rotation_dims: rotation.dims(),
        }
    }

    /// Per-point features `[b, p, c]` -> the sample's class's outputs.
    pub fn forward(&self, feat: Tensor<3>, class_ids: &Tensor<1, Int>) -> HeadOutput {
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
        let coordinates = self
            .coord
            .as_ref()
            .map(|m| select_class(m.forward(feat.clone()), class_ids, self.classes, 3));
        let c = sigmoid(select_class(
            self.conf.forward(feat),
            class_ids,
            self.classes,
            1,
        ));
        HeadOutput {
            rotation: q,
            offset: t,
            confidence: c.reshape([b, p]),
            coordinates,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;
    use nalgebra::{Rotation3, Unit};

    /// Two samples of 12 points: sample 0 asymmetric with exact coordinates of a hand-made
    /// pose, sample 1 symmetric. Every point's own rotation is the identity, its translation
    /// its own (a function of its index), its confidence unique.
    #[test]
    fn estimates_fit_the_coordinates_of_asymmetric_samples_only() {
        let device = Device::flex();
        let (b, p) = (2, 12);
        let r =
            *Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -1.0, 0.5)), 2.0)
                .matrix();
        let t = Vector3::new(0.05, -0.1, 0.9);
        let model: Vec<Vector3<f64>> = (0..p)
            .map(|i| {
                let a = i as f64;
                Vector3::new(
                    0.04 * (a * 0.7).cos(),
                    0.03 * (a * 1.3).sin(),
                    0.01 * a - 0.05,
                )
            })
            .collect();
        let mut coords = Vec::new();
        let mut points = Vec::new();
        for _ in 0..b {
            for m in &model {
                let c = r * m + t;
                coords.extend([m.x, m.y, m.z].map(|v| v as f32));
                points.extend([c.x, c.y, c.z].map(|v| v as f32));
            }
        }
        let eye: Vec<f32> = (0..b * p)
            .flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
            .collect();
        // The most confident points: 9 in sample 0 (0.509), 19 in sample 1 (0.519).
        let conf: Vec<f32> = (0..b * p)
            .map(|i| (i % 5) as f32 / 10.0 + 0.1 + i as f32 * 1e-3)
            .collect();
        let own_t = |i: usize| Vector3::new(0.001 * i as f64, -0.002 * i as f64, 0.7);
        let trans: Vec<f32> = (0..b * p)
            .flat_map(|i| own_t(i).iter().map(|&v| v as f32).collect::<Vec<_>>())
            .collect();
        let out = PoseOutput {
            rotation: Tensor::<4>::from_data(TensorData::new(eye, [b, p, 3, 3]), &device),
            translation: Tensor::<3>::from_data(TensorData::new(trans, [b, p, 3]), &device),
            confidence: Tensor::<2>::from_data(TensorData::new(conf, [b, p]), &device),
            coordinates: Some(Tensor::<3>::from_data(
                TensorData::new(coords, [b, p, 3]),
                &device,
            )),
            fit_translation: FitTranslation::BestPoint,
        };
        let points = Tensor::<3>::from_data(TensorData::new(points, [b, p, 3]), &device);
        let symmetric = Tensor::<1>::from_data(TensorData::new(vec![0.0f32, 1.0], [2]), &device);
        let est = out.estimates(&points, &symmetric);
        assert!(est[0].fitted && !est[1].fitted);
        assert!(
            (est[0].rotation - r).abs().max() < 1e-5,
            "{}",
            est[0].rotation
        );
        // The translation is the most confident point's, not the fit's (`t`).
        assert!((est[0].translation - own_t(9)).norm() < 1e-6);
        assert!((est[0].translation - t).norm() > 0.1);
        assert_eq!(est[1].rotation, Matrix3::identity());
        assert!((est[1].translation - own_t(19)).norm() < 1e-6);
        // The best point's confidence is reported.
        assert!((est[0].confidence - 0.509).abs() < 1e-6);
        // With `Fit` the asymmetric sample takes the fit's translation, and with `FitWithin`
        // where the fit's residual (here 0: exact coordinates) is below the bound.
        for (choice, from_fit) in [
            (FitTranslation::Fit, true),
            (FitTranslation::FitWithin(0.005), true),
            (FitTranslation::FitWithin(0.0), false),
        ] {
            let fit_t = PoseOutput {
                fit_translation: choice,
                ..out.clone()
            }
            .estimates(&points, &symmetric);
            let want = if from_fit { t } else { own_t(9) };
            assert!((fit_t[0].translation - want).norm() < 1e-5, "{choice:?}");
            assert_eq!(fit_t[0].rotation, est[0].rotation);
            assert!((fit_t[1].translation - own_t(19)).norm() < 1e-6);
        }
        // Without the coordinate head every sample takes the best point's pose.
        let plain = PoseOutput {
            coordinates: None,
            ..out
        };
        assert!(
            plain
                .estimates(&points, &symmetric)
                .iter()
                .all(|e| !e.fitted)
        );
    }
}
