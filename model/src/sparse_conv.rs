//! A sparse path for the first 3D convolution: the voxelised point features occupy at most one
//! voxel per point (~1,000 of 32^3 = 32,768 per sample), so convolving them densely multiplies
//! mostly zeros. By linearity `conv(cat(voxels, occupancy)) = conv_v(voxels) + conv_o(occupancy)`
//! with the same weights split by input channel; the voxel part is computed only at occupied
//! voxels (one matrix product per kernel offset, scattered into the output), the dense occupancy
//! part has few channels. Same parameters and the same result as the dense layer, about 10x
//! fewer multiply-adds for the paper network.

use std::collections::HashMap;

use burn::tensor::{IndexingUpdateOp, Int, Tensor, TensorData};

/// Voxelised features stored only at occupied voxels.
#[derive(Debug, Clone)]
pub struct SparseVoxels {
    /// Mean feature of each occupied voxel: `[n, channels]`.
    pub values: Tensor<2>,
    /// `(batch, i, j, k)` of each row.
    pub coords: Vec<[usize; 4]>,
    /// Samples in the batch.
    pub batch: usize,
    /// Side of the dense grid, voxels.
    pub dim: usize,
}

/// Average voxelisation (see [`crate::voxelize`]) keeping only occupied voxels.
///
/// - `features`: `[batch, points, channels]`, `vox`: `[batch, points, 3]` voxel coordinates.
pub fn average_voxelize_sparse(features: Tensor<3>, vox: Tensor<3>, dim: usize) -> SparseVoxels {
    let [b, p, c] = features.dims();
    let device = features.device();
    let v = vox
        .detach()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 coordinates");
    let mut rows: HashMap<[usize; 4], usize> = HashMap::new();
    let mut coords = Vec::new();
    let mut point_rows = Vec::with_capacity(b * p);
    let mut counts: Vec<f32> = Vec::new();
    for bi in 0..b {
        for pi in 0..p {
            let o = (bi * p + pi) * 3;
            // round half up, as the dense path.
            let idx = [v[o], v[o + 1], v[o + 2]].map(|x| (x + 0.5).floor());
            if idx.iter().any(|&x| !(0.0..dim as f32).contains(&x)) {
                point_rows.push(i64::MAX); // placeholder, fixed below
                continue;
            }
            let key = [bi, idx[0] as usize, idx[1] as usize, idx[2] as usize];
            let row = *rows.entry(key).or_insert_with(|| {
                coords.push(key);
                counts.push(0.0);
                coords.len() - 1
            });
            counts[row] += 1.0;
            point_rows.push(row as i64);
        }
    }
    let n = coords.len();
    if n == 0 {
        // Every point outside the grid (a sample noised or cut that far): no voxel, no rows.
        return SparseVoxels {
            values: Tensor::<2>::zeros([0, c], &device),
            coords,
            batch: b,
            dim,
        };
    }
    for r in &mut point_rows {
        if *r == i64::MAX {
            *r = n as i64; // the dropped-points slot
        }
    }
    let idx = Tensor::<1, Int>::from_data(TensorData::new(point_rows, [b * p]), &device);
    let sums = Tensor::<2>::zeros([n + 1, c], &device).select_assign(
        0,
        idx,
        features.reshape([b * p, c]),
        IndexingUpdateOp::Add,
    );
    let counts = Tensor::<2>::from_data(TensorData::new(counts, [n, 1]), &device);
    SparseVoxels {
        values: sums.narrow(0, 0, n) / counts,
        coords,
        batch: b,
        dim,
    }
}

impl SparseVoxels {
    /// The dense grid `[batch, channels, dim, dim, dim]` (for checks).
    pub fn to_dense(&self) -> Tensor<5> {
        let [n, c] = self.values.dims();
        let d = self.dim;
        let device = self.values.device();
        if n == 0 {
            return Tensor::<5>::zeros([self.batch, c, d, d, d], &device);
        }
        let flat: Vec<i64> = self
            .coords
            .iter()
            .map(|&[b, i, j, k]| (((b * d + i) * d + j) * d + k) as i64)
            .collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(flat, [n]), &device);
        Tensor::<2>::zeros([self.batch * d * d * d, c], &device)
            .select_assign(0, idx, self.values.clone(), IndexingUpdateOp::Add)
            .reshape([self.batch, d, d, d, c])
            .permute([0, 4, 1, 2, 3])
    }
}

/// Convolution of sparse voxels with `weight` `[c_out, c_in, k, k, k]` (no bias), stride and
/// symmetric padding as a dense conv3d would, giving the dense `[batch, c_out, o, o, o]`.
pub fn sparse_conv3d(x: &SparseVoxels, weight: Tensor<5>, stride: usize, pad: usize) -> Tensor<5> {
    let [c_out, c_in, k, _, _] = weight.dims();
    let device = weight.device();
    let d = x.dim;
    let o = (d + 2 * pad - k) / stride + 1;
    if x.coords.is_empty() {
        // No occupied voxel: zeros, as the dense convolution of an empty grid; tied to the
        // weight (times 0) so that it gets the dense path's zero gradient, not none.
        let tie = weight.sum().mul_scalar(0.0).reshape([1, 1, 1, 1, 1]);
        return Tensor::<5>::zeros([x.batch, c_out, o, o, o], &device) + tie;
    }
    let mut out = Tensor::<2>::zeros([x.batch * o * o * o + 1, c_out], &device);
    let out_of = |v: usize, kk: usize| -> Option<usize> {
        let num = v as i64 + pad as i64 - kk as i64;
        (num >= 0 && num % stride as i64 == 0 && ((num / stride as i64) as usize) < o)
            .then(|| (num / stride as i64) as usize)
    };
    for kd in 0..k {
        for kh in 0..k {
            for kw in 0..k {
                let mut src = Vec::new();
                let mut dst = Vec::new();
                for (r, &[b, i, j, l]) in x.coords.iter().enumerate() {
                    if let (Some(a), Some(bb), Some(cc)) =
                        (out_of(i, kd), out_of(j, kh), out_of(l, kw))
                    {
                        src.push(r as i64);
                        dst.push((((b * o + a) * o + bb) * o + cc) as i64);
                    }
                }
                if src.is_empty() {
                    continue;
                }
                let m = src.len();
                let w = weight
                    .clone()
                    .narrow(2, kd, 1)
                    .narrow(3, kh, 1)
                    .narrow(4, kw, 1)
                    .reshape([c_out, c_in])
                    .transpose();
                let rows = x.values.clone().select(
                    0,
                    Tensor::<1, Int>::from_data(TensorData::new(src, [m]), &device),
                );
                let contrib = rows.matmul(w); // [m, c_out]
                out = out.select_assign(
                    0,
                    Tensor::<1, Int>::from_data(TensorData::new(dst, [m]), &device),
                    contrib,
                    IndexingUpdateOp::Add,
                );
            }
        }
    }
    out.narrow(0, 0, x.batch * o * o * o)
        .reshape([x.batch, o, o, o, c_out])
        .permute([0, 4, 1, 2, 3])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use burn::tensor::module::conv3d;
    use burn::tensor::ops::ConvOptions;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn sparse_equals_dense_voxelisation_and_convolution_with_gradients() {
        sparse_equals_dense(-1.0..8.5);
    }

    /// The third probe: `point_noise = 1.0` put every point of a batch outside its grid and the
    /// sparse path panicked narrowing zero voxels. Now no voxel gives the dense path's zeros.
    #[test]
    fn a_batch_with_every_point_outside_the_grid_gives_the_dense_result() {
        sparse_equals_dense(20.0..30.0);
    }

    fn sparse_equals_dense(range: std::ops::Range<f32>) {
        let device = Device::flex().autodiff();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let (b, p, c, d) = (2, 60, 5, 8);
        let vox: Vec<f32> = (0..b * p * 3)
            .map(|_| rng.random_range(range.clone()))
            .collect();
        let feats: Vec<f32> = (0..b * p * c)
            .map(|_| rng.random_range(-1.0..1.0f32))
            .collect();
        let w: Vec<f32> = (0..3 * c * 64)
            .map(|_| rng.random_range(-1.0..1.0f32))
            .collect();
        let run = |sparse: bool| {
            let f = Tensor::<3>::from_data(TensorData::new(feats.clone(), [b, p, c]), &device)
                .require_grad();
            let wt = Tensor::<5>::from_data(TensorData::new(w.clone(), [3, c, 4, 4, 4]), &device)
                .require_grad();
            let v = Tensor::<3>::from_data(TensorData::new(vox.clone(), [b, p, 3]), &device);
            let out = if sparse {
                let s = average_voxelize_sparse(f.clone(), v, d);
                let dense = crate::voxelize::average_voxelize(
                    f.clone(),
                    Tensor::<3>::from_data(TensorData::new(vox.clone(), [b, p, 3]), &device),
                    d,
                );
                let diff: f32 = (s.to_dense() - dense).abs().max().into_scalar();
                assert!(diff < 1e-6, "voxelisation differs by {diff}");
                sparse_conv3d(&s, wt.clone(), 2, 1)
            } else {
                let g = crate::voxelize::average_voxelize(f.clone(), v, d);
                conv3d(
                    g,
                    wt.clone(),
                    None,
                    ConvOptions::new([2; 3], [1; 3], [1; 3], 1),
                )
            };
            let weights = Tensor::<5>::from_data(
                TensorData::new(
                    (0..b * 3 * 64)
                        .map(|i| (i % 7) as f32 - 3.0)
                        .collect::<Vec<f32>>(),
                    [b, 3, 4, 4, 4],
                ),
                &device,
            );
            let loss = (out.clone() * weights).sum();
            let grads = loss.backward();
            (
                out.into_data().try_to_vec::<f32>().unwrap(),
                // No voxel: the sparse output does not depend on the features at all.
                f.grad(&grads)
                    .map(|g| g.into_data().try_to_vec::<f32>().unwrap())
                    .unwrap_or_else(|| vec![0.0; b * p * c]),
                wt.grad(&grads)
                    .map(|g| g.into_data().try_to_vec::<f32>().unwrap())
                    .unwrap_or_else(|| vec![0.0; 3 * c * 64]),
            )
        };
        let (so, sf, sw) = run(true);
        let (do_, df, dw) = run(false);
        for (name, a, bb) in [
            ("output", so, do_),
            ("feature grad", sf, df),
            ("weight grad", sw, dw),
        ] {
            let err = a
                .iter()
                .zip(&bb)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(err < 1e-4, "{name} differs by {err}");
        }
    }
}
