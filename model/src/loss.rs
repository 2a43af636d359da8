//! Pose losses (paper eqs. 1-3; notes §2.4-2.5): per-point ADD or ADD-S on model points,
//! weighted by confidence, `L = mean_i (D_i c_i - lambda log c_i)` with lambda = 0.015, and the
//! warm-up that uses plain ADD for every class before switching symmetric classes to ADD-S.

use burn::tensor::{Int, Tensor, TensorData};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::quaternion::quaternion_to_matrix;

/// Confidence regulariser lambda of paper eq. 3.
pub const CONFIDENCE_LAMBDA: f64 = 0.015;

/// When symmetric classes switch from ADD to ADD-S.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Warmup {
    /// Iterations of plain ADD for all classes (the authors: one epoch).
    pub iterations: usize,
}

impl Warmup {
    /// Whether ADD-S is used for symmetric classes at `iteration`.
    pub fn symmetric_active(&self, iteration: usize) -> bool {
        iteration >= self.iterations
    }
}

/// Transforms model points `[b, m, 3]` by per-point poses: rotations `[b, p, 3, 3]`,
/// translations `[b, p, 3]`, giving `[b, p, m, 3]` (`R x + t`).
pub fn transform_points(points: Tensor<3>, rot: Tensor<4>, trans: Tensor<3>) -> Tensor<4> {
    let [b, m, _] = points.dims();
    let [_, p, _, _] = rot.dims();
    // (R x)^T = x^T R^T: [b, 1, m, 3] x [b, p, 3, 3]^T
    let x = points.reshape([b, 1, m, 3]).expand([b, p, m, 3]);
    x.matmul(rot.swap_dims(2, 3)) + trans.reshape([b, p, 1, 3])
}

/// Per-point pose distance `[b, p]`: ADD (corresponding points) for rows with `symmetric = 0`,
/// ADD-S (each predicted point to its nearest ground-truth point, the index found without
/// gradient by a k-d tree) for rows with `symmetric = 1`.
///
/// - `rot`: predicted rotation matrices `[b, p, 3, 3]`, `t`: translations `[b, p, 3]`
/// - `q_true` `[b, 4]`, `t_true` `[b, 3]`, `model_points` `[b, m, 3]`, `symmetric` per row.
///
/// ADD rows go through [`add_distance`] (one matrix product per sample, nothing gathered);
/// only the symmetric rows take the nearest-neighbour path.
pub fn pose_distance(
    rot: Tensor<4>,
    t: Tensor<3>,
    q_true: Tensor<2>,
    t_true: Tensor<2>,
    model_points: Tensor<3>,
    symmetric: &[bool],
) -> Tensor<2> {
    let [b, _, _, _] = rot.dims();
    if !symmetric.iter().any(|&s| s) {
        return add_distance(rot, t, q_true, t_true, model_points);
    }
    if symmetric.iter().all(|&s| s) {
        return pose_distance_gathered(rot, t, q_true, t_true, model_points, symmetric);
    }
    let add = add_distance(
        rot.clone(),
        t.clone(),
        q_true.clone(),
        t_true.clone(),
        model_points.clone(),
    );
    let sym_rows: Vec<i64> = (0..b as i64).filter(|&i| symmetric[i as usize]).collect();
    let idx = Tensor::<1, Int>::from_data(
        TensorData::new(sym_rows.clone(), [sym_rows.len()]),
        &rot.device(),
    );
    let add_s = pose_distance_gathered(
        rot.select(0, idx.clone()),
        t.select(0, idx.clone()),
        q_true.select(0, idx.clone()),
        t_true.select(0, idx.clone()),
        model_points.select(0, idx),
        &vec![true; sym_rows.len()],
    );
    // Rows back in batch order: ADD rows from `add`, symmetric rows from `add_s`.
    let mut k = 0;
    let rows: Vec<Tensor<2>> = (0..b)
        .map(|i| {
            if symmetric[i] {
                k += 1;
                add_s.clone().narrow(0, k - 1, 1)
            } else {
                add.clone().narrow(0, i, 1)
            }
        })
        .collect();
    Tensor::cat(rows, 0)
}

/// ADD per point `[b, p]` without materialising the transformed point sets: with
/// `A_p = R_p - R*` and `d_p = t_p - t*`, the error of model point `x` is `A_p x + d_p`, so all
/// errors are one product `[b, 3p, 4] x [b, 4, m]` of the stacked `[A_p | d_p]` with the
/// homogeneous model points. Equal to the gathered form (tested, with gradients).
pub fn add_distance(
    rot: Tensor<4>,
    t: Tensor<3>,
    q_true: Tensor<2>,
    t_true: Tensor<2>,
    model_points: Tensor<3>,
) -> Tensor<2> {
    let [b, p, _, _] = rot.dims();
    let [_, m, _] = model_points.dims();
    let device = rot.device();
    let rot_true = quaternion_to_matrix(q_true).reshape([b, 1, 3, 3]);
    let a = rot - rot_true; // [b, p, 3, 3]
    let d = (t - t_true.reshape([b, 1, 3])).reshape([b, p, 3, 1]);
    let ad = Tensor::cat(vec![a, d], 3).reshape([b, p * 3, 4]);
    let x =
        Tensor::cat(vec![model_points, Tensor::<3>::ones([b, m, 1], &device)], 2).swap_dims(1, 2); // [b, 4, m]
    let e = ad.matmul(x).reshape([b, p, 3, m]);
    e.powi_scalar(2)
        .sum_dim(2)
        .add_scalar(1e-12)
        .sqrt() // [b, p, 1, m]
        .mean_dim(3)
        .reshape([b, p])
}

/// The gathered form of [`pose_distance`]: both point sets transformed (`[b, p, m, 3]`), the
/// correspondence of every predicted point gathered (itself for ADD rows, its nearest
/// ground-truth point for ADD-S rows).
fn pose_distance_gathered(
    rot: Tensor<4>,
    t: Tensor<3>,
    q_true: Tensor<2>,
    t_true: Tensor<2>,
    model_points: Tensor<3>,
    symmetric: &[bool],
) -> Tensor<2> {
    let [b, p, _, _] = rot.dims();
    let [_, m, _] = model_points.dims();
    let device = rot.device();
    let pred = transform_points(model_points.clone(), rot, t); // [b, p, m, 3]
    let rot_true = quaternion_to_matrix(q_true).reshape([b, 1, 3, 3]);
    let gt = transform_points(model_points, rot_true, t_true.reshape([b, 1, 3])).reshape([b, m, 3]); // [b, m, 3]
    // Correspondence index into gt per predicted point.
    let idx: Vec<i64> = if symmetric.iter().any(|&s| s) {
        let to_host = |t: &Tensor<3>| {
            t.clone()
                .detach()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32 points")
        };
        let (pred_host, gt_host) = (to_host(&pred.clone().reshape([b, p * m, 3])), to_host(&gt));
        (0..b)
            .into_par_iter()
            .flat_map_iter(|bi| {
                let base = (bi * m) as i64;
                if !symmetric[bi] {
                    return (0..p * m)
                        .map(|k| base + (k % m) as i64)
                        .collect::<Vec<_>>()
                        .into_iter();
                }
                let pts: Vec<[f32; 3]> = (0..m)
                    .map(|k| {
                        let o = (bi * m + k) * 3;
                        [gt_host[o], gt_host[o + 1], gt_host[o + 2]]
                    })
                    .collect();
                let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&pts).expect("model points");
                let out: Vec<i64> = (0..p * m)
                    .map(|k| {
                        let o = (bi * p * m + k) * 3;
                        let qp = [pred_host[o], pred_host[o + 1], pred_host[o + 2]];
                        base + tree
                            .query(&qp)
                            .nearest_one::<SquaredEuclidean<f32>>()
                            .execute()
                            .item as i64
                    })
                    .collect();
                out.into_iter()
            })
            .collect()
    } else {
        (0..b)
            .flat_map(|bi| (0..p * m).map(move |k| (bi * m + k % m) as i64))
            .collect()
    };
    let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [b * p * m]), &device);
    let target = gt.reshape([b * m, 3]).select(0, idx).reshape([b, p, m, 3]);
    let d = (pred - target)
        .powi_scalar(2)
        .sum_dim(3)
        .add_scalar(1e-12)
        .sqrt(); // [b, p, m, 1]
    d.mean_dim(2).reshape([b, p])
}

/// Confidence-weighted loss of paper eq. 3: `mean(D c - lambda log c)` over points and batch.
/// `distance` and `confidence` are `[b, p]`, confidence in (0, 1).
pub fn confidence_loss(distance: Tensor<2>, confidence: Tensor<2>, lambda: f64) -> Tensor<1> {
    let c = confidence.clamp(1e-6, 1.0);
    (distance * c.clone() - c.log().mul_scalar(lambda)).mean()
}

/// The training loss of a batch (eq. 3 over eq. 1 / 2): ADD-S for symmetric samples when
/// `symmetric_active` (after the warm-up), ADD otherwise.
pub fn pose_loss(
    out: &crate::heads::PoseOutput,
    batch: &crate::input::PoseBatch,
    symmetric_active: bool,
    lambda: f64,
) -> Tensor<1> {
    let symmetric: Vec<bool> = if symmetric_active {
        batch
            .symmetric
            .clone()
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32 flags")
            .iter()
            .map(|&s| s > 0.5)
            .collect()
    } else {
        vec![false; batch.symmetric.dims()[0]]
    };
    let d = pose_distance(
        out.rotation.clone(),
        out.translation.clone(),
        batch.quaternion.clone(),
        batch.translation.clone(),
        batch.model_points.clone(),
        &symmetric,
    );
    let loss = confidence_loss(d, out.confidence.clone(), lambda);
    match &out.coordinates {
        Some(coordinates) => {
            let asymmetric = batch.symmetric.clone().neg().add_scalar(1.0);
            loss + coordinate_loss(
                coordinates.clone(),
                batch.points.clone(),
                batch.quaternion.clone(),
                batch.translation.clone(),
                asymmetric,
            )
            .mul_scalar(COORDINATE_WEIGHT)
        }
        None => loss,
    }
}

/// Weight of [`coordinate_loss`] beside eq. 3's pose loss (both are distances in metres).
pub const COORDINATE_WEIGHT: f64 = 1.0;

/// The coordinate head's loss: the mean distance between each point's predicted object-frame
/// coordinates and its true ones, `R*^T (p - t*)` (metres), with each sample weighted by
/// `weight` `[b]` (1 for asymmetric samples, 0 for symmetric ones, whose points have no unique
/// coordinates: their pose comes from the rotation head). `coordinates`, `points`: `[b, p, 3]`;
/// `q_true` `[b, 4]`; `t_true` `[b, 3]`. Averaged over all `b * p` points, as eq. 3.
pub fn coordinate_loss(
    coordinates: Tensor<3>,
    points: Tensor<3>,
    q_true: Tensor<2>,
    t_true: Tensor<2>,
    weight: Tensor<1>,
) -> Tensor<1> {
    let [b, p, _] = points.dims();
    let rot_true = quaternion_to_matrix(q_true); // [b, 3, 3]
    // Row vectors: (R^T (p - t))^T = (p - t)^T R.
    let target = (points - t_true.reshape([b, 1, 3])).matmul(rot_true);
    let d = (coordinates - target.detach())
        .powi_scalar(2)
        .sum_dim(2)
        .add_scalar(1e-12)
        .sqrt()
        .reshape([b, p]);
    (d * weight.reshape([b, 1])).mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    fn setup(device: &Device) -> (Tensor<2>, Tensor<2>, Tensor<3>) {
        let q = Tensor::<2>::from_data(
            TensorData::new(vec![0.9f32, 0.1, -0.3, 0.2, 1.0, 0.0, 0.0, 0.0], [2, 4]),
            device,
        );
        let t = Tensor::<2>::from_data(
            TensorData::new(vec![0.1f32, -0.05, 0.7, 0.0, 0.02, 0.6], [2, 3]),
            device,
        );
        // A rod-like point set, symmetric under a half turn about z.
        let pts: Vec<f32> = (0..2)
            .flat_map(|_| {
                (0..40).flat_map(|i| {
                    let a = i as f32 / 40.0 * std::f32::consts::TAU;
                    [
                        0.03 * a.cos(),
                        0.03 * a.sin(),
                        if i % 2 == 0 { 0.05 } else { -0.05 },
                    ]
                })
            })
            .collect();
        let pts = Tensor::<3>::from_data(TensorData::new(pts, [2, 40, 3]), device);
        (q, t, pts)
    }

    /// Quaternions `[b, p, 4]` to the matrices `[b, p, 3, 3]` the heads output.
    fn to_rot(q: Tensor<3>) -> Tensor<4> {
        let [b, p, _] = q.dims();
        quaternion_to_matrix(q.reshape([b * p, 4])).reshape([b, p, 3, 3])
    }

    /// `R x + t` by hand: a quarter turn about z (x -> y) and t = (1, 2, 3) take x = (0.1, 0.2,
    /// 0.3) to (-0.2, 0.1, 0.3) + t; a second pose (identity, t = (0, 0, -1)) to x + t.
    #[test]
    fn transform_points_is_r_x_plus_t() {
        let device = Device::flex();
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let x = Tensor::<3>::from_data(TensorData::new(vec![0.1f32, 0.2, 0.3], [1, 1, 3]), &device);
        let q = Tensor::<3>::from_data(
            TensorData::new(vec![h, 0.0, 0.0, h, 1.0, 0.0, 0.0, 0.0], [1, 2, 4]),
            &device,
        );
        let t = Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 2.0, 3.0, 0.0, 0.0, -1.0], [1, 2, 3]),
            &device,
        );
        let y = transform_points(x, to_rot(q), t)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let want = [0.8f32, 2.1, 3.3, 0.1, 0.2, -0.7];
        for (a, b) in y.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{y:?} vs {want:?}");
        }
    }

    #[test]
    fn zero_at_the_true_pose_and_add_s_not_above_add() {
        let device = Device::flex();
        let (q, t, pts) = setup(&device);
        let qp = q.clone().reshape([2, 1, 4]).repeat_dim(1, 3);
        let tp = t.clone().reshape([2, 1, 3]).repeat_dim(1, 3);
        let d = pose_distance(
            to_rot(qp),
            tp,
            q.clone(),
            t.clone(),
            pts.clone(),
            &[false, true],
        );
        assert!(
            d.into_data()
                .try_to_vec::<f32>()
                .unwrap()
                .iter()
                .all(|&v| v < 1e-4)
        );
        // A perturbed prediction: ADD-S <= ADD for every point.
        let noise = Tensor::<3>::from_data(
            TensorData::new(
                (0..24)
                    .map(|i| ((i * 7 % 5) as f32 - 2.0) * 0.05)
                    .collect::<Vec<f32>>(),
                [2, 3, 4],
            ),
            &device,
        );
        let qp = q.clone().reshape([2, 1, 4]).repeat_dim(1, 3) + noise;
        let tp = t
            .clone()
            .reshape([2, 1, 3])
            .repeat_dim(1, 3)
            .add_scalar(0.01);
        let add = pose_distance(
            to_rot(qp.clone()),
            tp.clone(),
            q.clone(),
            t.clone(),
            pts.clone(),
            &[false, false],
        )
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
        let adds = pose_distance(to_rot(qp), tp, q, t, pts, &[true, true])
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (a, s) in add.iter().zip(&adds) {
            assert!(*s <= *a + 1e-6 && *a > 0.005, "ADD {a} ADD-S {s}");
        }
        let w = Warmup { iterations: 10 };
        assert!(!w.symmetric_active(9) && w.symmetric_active(10));
    }

    /// `pose_loss` takes each sample's ADD-S flag from `batch.symmetric` (after the warm-up)
    /// and ADD before it: a symmetric and an asymmetric ring, both predicted half a turn about
    /// z, the asymmetric one also 1 cm too far along z; confidence 0.5 everywhere. By hand
    /// (eqs. 1-3, r = 3 cm): ADD of the half turn moves every point to its antipode, D = 2r =
    /// 0.06 m, and with the shift D = sqrt(0.06^2 + 0.01^2); ADD-S finds every turned point on
    /// the set, D = 1e-6 (the 1e-12 under the root), or 1 cm above it with the shift. Loss =
    /// mean(D c) - lambda ln c. The two samples differ, so flags read the wrong way round
    /// (ADD-S for the asymmetric sample: (0.06 + 0.01) / 2 x 0.5) give another value. With the
    /// coordinate head, the asymmetric sample's coordinates 2 cm off add 2 cm x its half of
    /// the points (the symmetric one weighs 0) to the loss.
    #[test]
    fn pose_loss_uses_add_s_for_the_symmetric_sample_only_after_the_warm_up() {
        let device = Device::flex();
        let ring: Vec<f32> = (0..2)
            .flat_map(|_| {
                (0..40).flat_map(|i| {
                    let a = i as f32 * std::f32::consts::TAU / 40.0;
                    [0.03 * a.cos(), 0.03 * a.sin(), 0.0]
                })
            })
            .collect();
        let mut batch = crate::input::synthetic_batch(2, 16, 40, 32, 40, 0, &device);
        batch.model_points = Tensor::<3>::from_data(TensorData::new(ring, [2, 40, 3]), &device);
        batch.quaternion = Tensor::<2>::from_data(
            TensorData::new(vec![1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [2, 4]),
            &device,
        );
        batch.translation = Tensor::<2>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 0.6, 0.1, 0.0, 0.7], [2, 3]),
            &device,
        );
        // Sample 0 symmetric, sample 1 not.
        batch.symmetric = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 0.0], [2]), &device);
        let p = 40;
        let half: Vec<f32> = (0..2 * p).flat_map(|_| [0.0f32, 0.0, 0.0, 1.0]).collect();
        let shift = Tensor::<2>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 0.0, 0.0, 0.0, 0.01], [2, 3]),
            &device,
        );
        let mut out = crate::heads::PoseOutput {
            rotation: to_rot(Tensor::<3>::from_data(
                TensorData::new(half, [2, p, 4]),
                &device,
            )),
            translation: (batch.translation.clone() + shift)
                .reshape([2, 1, 3])
                .repeat_dim(1, p),
            confidence: Tensor::<2>::full([2, p], 0.5, &device),
            coordinates: None,
            fit_translation: crate::heads::FitTranslation::BestPoint,
        };
        let lambda = CONFIDENCE_LAMBDA;
        let ln2 = std::f64::consts::LN_2;
        let value = |out: &crate::heads::PoseOutput, sym: bool| {
            pose_loss(out, &batch, sym, lambda).into_scalar::<f32>() as f64
        };
        let shifted_add = (0.06f64 * 0.06 + 0.01 * 0.01).sqrt();
        let after = 0.5 * (1e-6 + shifted_add) / 2.0 + lambda * ln2;
        let during = 0.5 * (0.06 + shifted_add) / 2.0 + lambda * ln2;
        assert!(
            (value(&out, true) - after).abs() < 2e-6,
            "after the warm-up {} vs {after}",
            value(&out, true)
        );
        assert!(
            (value(&out, false) - during).abs() < 2e-6,
            "during it {} vs {during}",
            value(&out, false)
        );
        // The true object-frame coordinates R*^T (p - t*) = p - t* (identity rotations), the
        // asymmetric sample's 2 cm off along x: + 0.02 x 40 / 80 = 0.01 m.
        let truth = batch.points.clone() - batch.translation.clone().reshape([2, 1, 3]);
        let off = Tensor::<3>::from_data(
            TensorData::new(
                (0..2 * p)
                    .flat_map(|k| [if k >= p { 0.02f32 } else { 0.0 }, 0.0, 0.0])
                    .collect::<Vec<_>>(),
                [2, p, 3],
            ),
            &device,
        );
        out.coordinates = Some(truth + off);
        let with_coordinates = after + 0.01 * COORDINATE_WEIGHT;
        assert!(
            (value(&out, true) - with_coordinates).abs() < 2e-6,
            "with the coordinate head {} vs {with_coordinates}",
            value(&out, true)
        );
    }

    #[test]
    fn a_half_turn_of_a_symmetric_object_costs_add_but_not_add_s() {
        let device = Device::flex();
        // Points on a ring of radius 3 cm: a half turn about z maps the set onto itself.
        let pts: Vec<f32> = (0..2)
            .flat_map(|_| {
                (0..40).flat_map(|i| {
                    let a = i as f32 * std::f32::consts::TAU / 40.0;
                    [0.03 * a.cos(), 0.03 * a.sin(), 0.0]
                })
            })
            .collect();
        let pts = Tensor::<3>::from_data(TensorData::new(pts, [2, 40, 3]), &device);
        let q_true = Tensor::<2>::from_data(
            TensorData::new(vec![1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [2, 4]),
            &device,
        );
        let t_true = Tensor::<2>::zeros([2, 3], &device);
        // Predicted: the half turn about z (w, x, y, z) = (0, 0, 0, 1), at the true position.
        let q_half = Tensor::<3>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [2, 1, 4]),
            &device,
        );
        let d = pose_distance(
            to_rot(q_half),
            Tensor::<3>::zeros([2, 1, 3], &device),
            q_true,
            t_true,
            pts,
            &[false, true],
        )
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
        // ADD: every point moves to its antipode, 2 x 3 cm; ADD-S: each lands on a point.
        assert!((d[0] - 0.06).abs() < 1e-5, "ADD {}", d[0]);
        assert!(d[1] < 1e-5, "ADD-S {}", d[1]);
    }

    #[test]
    fn the_matrix_product_add_equals_the_gathered_form_with_gradients() {
        let device = Device::flex().autodiff();
        let (q, t, pts) = setup(&device);
        let noise = |k: usize, n: usize, scale: f32| -> Vec<f32> {
            (0..n)
                .map(|i| (((i * 7 + k * 13) % 11) as f32 - 5.0) * scale)
                .collect()
        };
        let qp = q.clone().reshape([2, 1, 4]).repeat_dim(1, 3)
            + Tensor::<3>::from_data(TensorData::new(noise(1, 24, 0.04), [2, 3, 4]), &device);
        let tp = t.clone().reshape([2, 1, 3]).repeat_dim(1, 3)
            + Tensor::<3>::from_data(TensorData::new(noise(2, 18, 0.003), [2, 3, 3]), &device);
        let host = |x: Tensor<2>| {
            x.into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap()
        };
        for symmetric in [[false, false], [false, true], [true, false], [true, true]] {
            let grads_of = |fast: bool| {
                let r = to_rot(qp.clone()).require_grad();
                let tt = tp.clone().require_grad();
                let d = if fast {
                    pose_distance(
                        r.clone(),
                        tt.clone(),
                        q.clone(),
                        t.clone(),
                        pts.clone(),
                        &symmetric,
                    )
                } else {
                    pose_distance_gathered(
                        r.clone(),
                        tt.clone(),
                        q.clone(),
                        t.clone(),
                        pts.clone(),
                        &symmetric,
                    )
                };
                let w = Tensor::<2>::from_data(
                    TensorData::new(vec![0.3f32, 1.0, -0.7, 0.2, 0.9, 1.4], [2, 3]),
                    &device,
                );
                let grads = (d.clone() * w).sum().backward();
                let gr = r
                    .grad(&grads)
                    .unwrap()
                    .into_data()
                    .convert::<f32>()
                    .try_into_vec::<f32>()
                    .unwrap();
                let gt = tt
                    .grad(&grads)
                    .unwrap()
                    .into_data()
                    .convert::<f32>()
                    .try_into_vec::<f32>()
                    .unwrap();
                (host(d), gr, gt)
            };
            let (d1, gr1, gt1) = grads_of(true);
            let (d0, gr0, gt0) = grads_of(false);
            for (a, b) in d1.iter().zip(&d0) {
                assert!((a - b).abs() < 1e-6, "{symmetric:?}: distance {a} vs {b}");
            }
            for (a, b) in gr1.iter().zip(&gr0).chain(gt1.iter().zip(&gt0)) {
                assert!((a - b).abs() < 1e-4, "{symmetric:?}: gradient {a} vs {b}");
            }
        }
    }

    #[test]
    fn confidence_loss_follows_eq_3() {
        let device = Device::flex();
        let d = Tensor::<2>::from_data(TensorData::new(vec![0.1f32, 0.2], [1, 2]), &device);
        let c = Tensor::<2>::from_data(TensorData::new(vec![0.5f32, 0.25], [1, 2]), &device);
        let l: f32 = confidence_loss(d, c, CONFIDENCE_LAMBDA).into_scalar();
        let want = ((0.1 * 0.5 - 0.015 * 0.5f32.ln()) + (0.2 * 0.25 - 0.015 * 0.25f32.ln())) / 2.0;
        assert!((l - want).abs() < 1e-6);
    }

    #[test]
    fn coordinate_loss_has_the_hand_computed_value_and_gradient() {
        let device = Device::flex().autodiff();
        let h = std::f32::consts::FRAC_1_SQRT_2;
        // Sample 0: a quarter turn about z (x -> y, y -> -x), t = (0, 0, 1); its points
        // (0, 0.1, 1) and (-0.2, 0, 1) lie at (0.1, 0, 0) and (0, 0.2, 0) on the model.
        // Sample 1 is symmetric (weight 0): its coordinates are anything.
        let q = Tensor::<2>::from_data(
            TensorData::new(vec![h, 0.0, 0.0, h, 1.0, 0.0, 0.0, 0.0], [2, 4]),
            &device,
        );
        let t = Tensor::<2>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 1.0, 0.0, 0.0, 0.5], [2, 3]),
            &device,
        );
        let points = Tensor::<3>::from_data(
            TensorData::new(
                vec![
                    0.0f32, 0.1, 1.0, -0.2, 0.0, 1.0, 0.0, 0.0, 0.5, 0.1, 0.0, 0.5,
                ],
                [2, 2, 3],
            ),
            &device,
        );
        // Predicted: exact for the first point, 0.3 m off along z for the second.
        let coords = Tensor::<3>::from_data(
            TensorData::new(
                vec![
                    0.1f32, 0.0, 0.0, 0.0, 0.2, 0.3, 5.0, 5.0, 5.0, -1.0, 2.0, 0.0,
                ],
                [2, 2, 3],
            ),
            &device,
        )
        .require_grad();
        let weight = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 0.0], [2]), &device);
        let loss = coordinate_loss(coords.clone(), points, q, t, weight);
        let l: f32 = loss.clone().into_scalar();
        assert!((l - 0.3 / 4.0).abs() < 1e-6, "{l}");
        let g = coords
            .grad(&loss.backward())
            .unwrap()
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .unwrap();
        // d/dc |c - c*| / 4 = unit(c - c*) / 4 = (0, 0, 0.25) on the second point, 0 elsewhere
        // (the exact point's gradient is 0 up to the 1e-12 guard).
        let want = [0.0, 0.0, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        for (a, b) in g.iter().zip(want) {
            assert!((a - b).abs() < 1e-4, "{g:?}");
        }
    }
}
