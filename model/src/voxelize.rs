//! Average voxelisation of point features (paper §3.2.2, notes §1.8): each point's feature is
//! added to the voxel `round(p_vox)` and every voxel holds the mean of what it received; points
//! outside the grid are dropped. Gradient flows to the features (each point receives its
//! voxel's gradient divided by the voxel's count); there is none with respect to positions.

use burn::tensor::{IndexingUpdateOp, Int, Tensor};

/// Flat voxel index of each point (`b * D^3 + (i * D + j) * D + k`), with points outside the
/// grid sent to the extra slot `B * D^3`.
///
/// `vox`: continuous voxel coordinates `[batch, points, 3]`. Returns `[batch * points]`.
pub fn voxel_indices(vox: Tensor<3>, dim: usize) -> Tensor<1, Int> {
    let [b, p, _] = vox.dims();
    let device = vox.device();
    let d = dim as i64;
    // round half up (= half away from zero for the positive coordinates that stay inside).
    let idx = vox.detach().add_scalar(0.5).floor().int(); // [B, P, 3]
    let inside = idx
        .clone()
        .greater_equal_elem(0)
        .int()
        .sum_dim(2)
        .equal_elem(3)
        .bool_and(idx.clone().lower_elem(d).int().sum_dim(2).equal_elem(3));
    let idx = idx.clamp(0, d - 1);
    let i = idx.clone().narrow(2, 0, 1);
    let j = idx.clone().narrow(2, 1, 1);
    let k = idx.narrow(2, 2, 1);
    let batch = Tensor::<1, Int>::arange(0..b as i64, &device)
        .reshape([b, 1, 1])
        .mul_scalar(d * d * d);
    let flat = batch + (i * d + j) * d + k; // [B, P, 1]
    let dropped = Tensor::<3, Int>::full([b, p, 1], (b as i64) * d * d * d, &device);
    flat.mask_where(inside.bool_not(), dropped).reshape([b * p])
}

/// Mean of point features per voxel.
///
/// - `features`: `[batch, points, channels]`
/// - `vox`: continuous voxel coordinates `[batch, points, 3]` (`(p - origin) / pitch`)
///
/// Returns `[batch, channels, dim, dim, dim]`, layout [x][y][z].
pub fn average_voxelize(features: Tensor<3>, vox: Tensor<3>, dim: usize) -> Tensor<5> {
    let [b, p, c] = features.dims();
    let device = features.device();
    let n = b * dim * dim * dim;
    let idx = voxel_indices(vox, dim);
    let sums = Tensor::<2>::zeros([n + 1, c], &device).select_assign(
        0,
        idx.clone(),
        features.reshape([b * p, c]),
        IndexingUpdateOp::Add,
    );
    let counts = Tensor::<2>::zeros([n + 1, 1], &device).select_assign(
        0,
        idx,
        Tensor::<2>::ones([b * p, 1], &device),
        IndexingUpdateOp::Add,
    );
    let mean = sums / counts.clamp_min(1.0);
    mean.narrow(0, 0, n)
        .reshape([b, dim, dim, dim, c])
        .permute([0, 4, 1, 2, 3])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    #[test]
    fn averages_and_drops_outside_points() {
        let device = Device::flex();
        // Two points in voxel (1, 2, 3), one in (0, 0, 0), one outside.
        let vox = Tensor::<3>::from_data(
            TensorData::new(
                vec![
                    1.2f32, 2.4, 2.6, 0.8, 1.6, 3.4, 0.1, -0.2, 0.3, 4.7, 0.0, 0.0,
                ],
                [1, 4, 3],
            ),
            &device,
        );
        let feats = Tensor::<3>::from_data(
            TensorData::new(
                vec![1.0f32, 10.0, 3.0, 30.0, 5.0, 50.0, 7.0, 70.0],
                [1, 4, 2],
            ),
            &device,
        );
        let g = average_voxelize(feats, vox, 4);
        assert_eq!(g.dims(), [1, 2, 4, 4, 4]);
        let v = g.into_data().try_to_vec::<f32>().unwrap();
        let at = |c: usize, i: usize, j: usize, k: usize| v[((c * 4 + i) * 4 + j) * 4 + k];
        assert_eq!((at(0, 1, 2, 3), at(1, 1, 2, 3)), (2.0, 20.0));
        assert_eq!((at(0, 0, 0, 0), at(1, 0, 0, 0)), (5.0, 50.0));
        let total: f32 = v.iter().sum();
        assert_eq!(
            total,
            2.0 + 20.0 + 5.0 + 50.0,
            "the outside point is dropped"
        );
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let device = Device::flex().autodiff();
        let vox_data = TensorData::new(
            vec![1.2f32, 2.4, 2.6, 0.8, 1.6, 3.4, 0.1, -0.2, 0.3],
            [1, 3, 3],
        );
        let f0 = vec![0.3f32, -1.0, 0.7, 0.2, 0.5, 0.9];
        let w: Vec<f32> = (0..2 * 64)
            .map(|i| ((i * 37 % 17) as f32 - 8.0) / 8.0)
            .collect();
        let weights = Tensor::<5>::from_data(TensorData::new(w, [1, 2, 4, 4, 4]), &device);
        let loss = |f: Vec<f32>, grad: bool| {
            let mut feats = Tensor::<3>::from_data(TensorData::new(f, [1, 3, 2]), &device);
            if grad {
                feats = feats.require_grad();
            }
            let vox = Tensor::<3>::from_data(vox_data.clone(), &device);
            let out = (average_voxelize(feats.clone(), vox, 4) * weights.clone()).sum();
            (out, feats)
        };
        let (l, feats) = loss(f0.clone(), true);
        let grads = l.backward();
        let g = feats
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let eps = 1e-2;
        for i in 0..f0.len() {
            let (mut a, mut b) = (f0.clone(), f0.clone());
            a[i] += eps;
            b[i] -= eps;
            let fd = (loss(a, false).0.into_scalar::<f32>()
                - loss(b, false).0.into_scalar::<f32>())
                / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < 1e-3,
                "feature {i}: analytic {} vs numeric {fd}",
                g[i]
            );
        }
    }
}
