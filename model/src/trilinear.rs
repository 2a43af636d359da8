//! Trilinear sampling of a voxel grid at continuous voxel coordinates (paper §3.2.2, notes
//! §1.10): the 8 corners floor(x) and floor(x) + 1 per axis with the usual weights; corners
//! outside the grid contribute 0. Built from `select` (Burn has no 3D grid_sample);
//! differentiable with respect to the grid and to the coordinates.

use burn::tensor::{Int, Tensor};

/// Samples `grid` `[batch, channels, D, D, D]` at `coords` `[batch, points, 3]` (voxel units of
/// this grid; voxel centres at integers). Returns `[batch, points, channels]`.
pub fn trilinear_sample(grid: Tensor<5>, coords: Tensor<3>) -> Tensor<3> {
    let [b, c, d0, d1, d2] = grid.dims();
    let [_, p, _] = coords.dims();
    let device = grid.device();
    let dims = [d0 as i64, d1 as i64, d2 as i64];
    let flat = grid.permute([0, 2, 3, 4, 1]).reshape([b * d0 * d1 * d2, c]);
    let base = coords.clone().detach().floor(); // [B, P, 3]
    let frac = coords - base.clone(); // gradient to the coordinates flows through here
    let base = base.int();
    let batch = Tensor::<1, Int>::arange(0..b as i64, &device)
        .reshape([b, 1, 1])
        .mul_scalar(dims[0] * dims[1] * dims[2]);
    let mut out = Tensor::<2>::zeros([b * p, c], &device);
    for corner in 0..8 {
        let offs = [
            (corner & 1) as i64,
            ((corner >> 1) & 1) as i64,
            ((corner >> 2) & 1) as i64,
        ];
        let mut weight: Option<Tensor<3>> = None;
        let mut valid: Option<Tensor<3, burn::tensor::Bool>> = None;
        let mut flat_idx = batch.clone();
        for axis in 0..3 {
            let f = frac.clone().narrow(2, axis, 1); // [B, P, 1]
            let w = if offs[axis] == 1 {
                f
            } else {
                f.neg().add_scalar(1.0)
            };
            weight = Some(match weight {
                Some(acc) => acc * w,
                None => w,
            });
            let i = base.clone().narrow(2, axis, 1).add_scalar(offs[axis]);
            let ok = i
                .clone()
                .greater_equal_elem(0)
                .bool_and(i.clone().lower_elem(dims[axis]));
            valid = Some(match valid {
                Some(acc) => acc.bool_and(ok),
                None => ok,
            });
            let stride = dims[axis + 1..].iter().product::<i64>();
            flat_idx = flat_idx + i.clamp(0, dims[axis] - 1).mul_scalar(stride);
        }
        let weight = weight
            .expect("three axes")
            .mask_fill(valid.expect("three axes").bool_not(), 0.0);
        let values = flat.clone().select(0, flat_idx.reshape([b * p]));
        out = out + values * weight.reshape([b * p, 1]);
    }
    out.reshape([b, p, c])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn grid_data() -> Vec<f32> {
        (0..2 * 27)
            .map(|i| ((i * 13 % 11) as f32 - 5.0) / 3.0)
            .collect()
    }

    /// Against trilinear interpolation written out on the host, on a 5 x 4 x 6 grid of
    /// unrelated values (nothing linear for the weights to hide behind), at points inside,
    /// near every face and beyond the far corner of the last sample (where the clamped corner
    /// indices must stay in the grid).
    #[test]
    fn matches_a_host_reference_on_a_random_grid() {
        let device = Device::flex();
        let (b, c, d) = (2usize, 2usize, [5usize, 4, 6]);
        let cells = d[0] * d[1] * d[2];
        let values: Vec<f32> = (0..b * c * cells)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 7.0)
            .collect();
        let mut coords: Vec<f32> = (0..b * 40 * 3)
            .map(|i| ((i * 29 % 83) as f32 / 83.0) * 7.0 - 1.0)
            .collect();
        // The last point of the last sample beyond the far corner: only corner floor(x) is in.
        coords.splice(coords.len() - 3.., [4.4f32, 3.3, 5.6]);
        let reference = |bi: usize, ch: usize, x: [f32; 3]| -> f32 {
            let mut sum = 0.0;
            for corner in 0..8 {
                let mut w = 1.0;
                let mut idx = [0i64; 3];
                for a in 0..3 {
                    let lo = x[a].floor();
                    let up = (corner >> a) & 1 == 1;
                    let f = x[a] - lo;
                    w *= if up { f } else { 1.0 - f };
                    idx[a] = lo as i64 + up as i64;
                }
                if (0..3).all(|a| idx[a] >= 0 && idx[a] < d[a] as i64) {
                    let (i, j, k) = (idx[0] as usize, idx[1] as usize, idx[2] as usize);
                    sum += w * values[(bi * c + ch) * cells + (i * d[1] + j) * d[2] + k];
                }
            }
            sum
        };
        let grid = Tensor::<5>::from_data(
            TensorData::new(values.clone(), [b, c, d[0], d[1], d[2]]),
            &device,
        );
        let points = Tensor::<3>::from_data(TensorData::new(coords.clone(), [b, 40, 3]), &device);
        let out = trilinear_sample(grid, points)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for bi in 0..b {
            for k in 0..40 {
                let o = (bi * 40 + k) * 3;
                let x = [coords[o], coords[o + 1], coords[o + 2]];
                for ch in 0..c {
                    let (got, want) = (out[(bi * 40 + k) * c + ch], reference(bi, ch, x));
                    assert!(
                        (got - want).abs() < 1e-4,
                        "sample {bi} point {k} {x:?} channel {ch}: {got} vs {want}"
                    );
                }
            }
        }
    }

    /// Each sample reads its own grid: two samples, grids of 1 and 5 (3^3 voxels, two
    /// channels, the second doubled), every point of each anywhere inside.
    #[test]
    fn each_sample_reads_its_own_grid() {
        let device = Device::flex();
        let values: Vec<f32> = [1.0f32, 5.0]
            .iter()
            .flat_map(|&v| std::iter::repeat_n(v, 27).chain(std::iter::repeat_n(2.0 * v, 27)))
            .collect();
        let grid = Tensor::<5>::from_data(TensorData::new(values, [2, 2, 3, 3, 3]), &device);
        let coords = Tensor::<3>::from_data(
            TensorData::new(
                vec![
                    1.0f32, 1.0, 1.0, 0.3, 1.7, 0.5, 2.0, 2.0, 2.0, 1.2, 0.4, 1.9,
                ],
                [2, 2, 3],
            ),
            &device,
        );
        let out = trilinear_sample(grid, coords)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let want = [1.0f32, 2.0, 1.0, 2.0, 5.0, 10.0, 5.0, 10.0];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{out:?} vs {want:?}");
        }
    }

    #[test]
    fn exact_at_centres_linear_between_and_zero_outside() {
        let device = Device::flex();
        // A linear field f = x + 2y + 3z is reproduced exactly inside the grid.
        let mut v = vec![0f32; 27];
        for i in 0..3 {
            for j in 0..3 {
                for k in 0..3 {
                    v[(i * 3 + j) * 3 + k] = i as f32 + 2.0 * j as f32 + 3.0 * k as f32;
                }
            }
        }
        let grid = Tensor::<5>::from_data(TensorData::new(v, [1, 1, 3, 3, 3]), &device);
        let pts = Tensor::<3>::from_data(
            TensorData::new(
                vec![
                    1.0f32, 1.0, 1.0, 0.25, 1.5, 0.75, 1.9, 0.1, 1.3, -1.5, 0.0, 0.0,
                ],
                [1, 4, 3],
            ),
            &device,
        );
        let s = trilinear_sample(grid, pts)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!((s[0] - 6.0).abs() < 1e-5);
        assert!((s[1] - (0.25 + 3.0 + 2.25)).abs() < 1e-5);
        assert!((s[2] - (1.9 + 0.2 + 3.9)).abs() < 1e-5);
        assert_eq!(s[3], 0.0, "both corners outside");
    }

    #[test]
    fn gradients_match_finite_differences() {
        let device = Device::flex().autodiff();
        let g0 = grid_data();
        let c0 = vec![0.3f32, 1.6, 0.9, 1.2, 0.4, 1.7, -0.4, 0.5, 1.1];
        let run = |g: Vec<f32>, c: Vec<f32>, grad: bool| {
            let mut grid = Tensor::<5>::from_data(TensorData::new(g, [1, 2, 3, 3, 3]), &device);
            let mut coords = Tensor::<3>::from_data(TensorData::new(c, [1, 3, 3]), &device);
            if grad {
                grid = grid.require_grad();
                coords = coords.require_grad();
            }
            let w = Tensor::<3>::from_data(
                TensorData::new(vec![0.5f32, -1.0, 2.0, 0.3, -0.7, 1.1], [1, 3, 2]),
                &device,
            );
            (
                (trilinear_sample(grid.clone(), coords.clone()) * w).sum(),
                grid,
                coords,
            )
        };
        let (l, grid, coords) = run(g0.clone(), c0.clone(), true);
        let grads = l.backward();
        let gg = grid
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let gc = coords
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let eps = 1e-2;
        let f = |g: Vec<f32>, c: Vec<f32>| run(g, c, false).0.into_scalar::<f32>();
        for i in (0..g0.len()).step_by(5) {
            let (mut a, mut b) = (g0.clone(), g0.clone());
            a[i] += eps;
            b[i] -= eps;
            let fd = (f(a, c0.clone()) - f(b, c0.clone())) / (2.0 * eps);
            assert!((fd - gg[i]).abs() < 1e-3, "grid {i}: {} vs {fd}", gg[i]);
        }
        for i in 0..c0.len() {
            let (mut a, mut b) = (c0.clone(), c0.clone());
            a[i] += eps;
            b[i] -= eps;
            let fd = (f(g0.clone(), a) - f(g0.clone(), b)) / (2.0 * eps);
            assert!((fd - gc[i]).abs() < 2e-3, "coord {i}: {} vs {fd}", gc[i]);
        }
    }
}
