//! Differentiable occupancy voxelisation for collision checking (paper §3.3, eqs. 4-6; notes
//! §3.3): each voxel's distance to the nearest point, truncated at `delta_t` voxels, gives
//! occupancy `1 - d / delta_t`. Only a 3x3x3 neighbourhood of each point's voxel is visited
//! (enough for `delta_t <= 2`). The nearest point per voxel is found without gradient; the
//! distance to it carries the gradient back to the point (and so to the pose that moved it).

use burn::tensor::{IndexingUpdateOp, Int, Tensor, TensorData};

/// Default truncation `delta_t`, voxels (the authors' `voxel_threshold`).
pub const DEFAULT_THRESHOLD_VOXELS: f64 = 2.0;

/// Occupancy grids of point sets.
///
/// - `vox`: points in each grid's continuous voxel coordinates, `[grids, points, 3]`
/// - `threshold`: `delta_t` in voxels (at most 2 with the 3x3x3 neighbourhood)
///
/// Returns `[grids, dim, dim, dim]` with values in [0, 1].
pub fn occupancy_voxelize(vox: Tensor<3>, dim: usize, threshold: f64) -> Tensor<4> {
    occupancy_voxelize_nearest(vox, dim, threshold).0
}

/// No point within the threshold of a voxel (see [`occupancy_voxelize_nearest`]).
pub const NO_POINT: u32 = u32::MAX;

/// [`occupancy_voxelize`], also returning for every voxel (flat index over
/// `[grids, dim, dim, dim]`) the index of its nearest point within the grid's point list
/// (`points` axis), or [`NO_POINT`]. Non-finite points are ignored (a way to mask points out).
pub fn occupancy_voxelize_nearest(
    vox: Tensor<3>,
    dim: usize,
    threshold: f64,
) -> (Tensor<4>, Vec<u32>) {
    let [g, p, _] = vox.dims();
    let device = vox.device();
    let host = vox
        .clone()
        .detach()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 coordinates");
    let cells = dim * dim * dim;
    let n = g * cells;
    // Per voxel the nearest candidate: (distance, point). Dense arrays: grids are small.
    let mut dist = vec![f32::INFINITY; n];
    let mut nearest = vec![NO_POINT; n];
    let th = threshold as f32;
    let hi = dim as f32 - 0.5 + 1.0;
    for gi in 0..g {
        for pi in 0..p {
            let o = (gi * p + pi) * 3;
            let q = [host[o], host[o + 1], host[o + 2]];
            // Points more than one voxel outside the grid reach no voxel (NaN fails too).
            if !q.iter().all(|&c| c >= -1.5 && c < hi) {
                continue;
            }
            let base = q.map(|c| (c + 0.5).floor() as i64);
            for dx in -1..=1 {
                let x = base[0] + dx;
                if x < 0 || x >= dim as i64 {
                    continue;
                }
                for dy in -1..=1 {
                    let y = base[1] + dy;
                    if y < 0 || y >= dim as i64 {
                        continue;
                    }
                    for dz in -1..=1 {
                        let z = base[2] + dz;
                        if z < 0 || z >= dim as i64 {
                            continue;
                        }
                        let d = ((q[0] - x as f32).powi(2)
                            + (q[1] - y as f32).powi(2)
                            + (q[2] - z as f32).powi(2))
                        .sqrt();
                        if d >= th {
                            continue;
                        }
                        let flat =
                            gi * cells + ((x as usize) * dim + y as usize) * dim + z as usize;
                        if d < dist[flat] {
                            dist[flat] = d;
                            nearest[flat] = pi as u32;
                        }
                    }
                }
            }
        }
    }
    let voxels: Vec<usize> = (0..n).filter(|&v| nearest[v] != NO_POINT).collect();
    if voxels.is_empty() {
        return (Tensor::<4>::zeros([g, dim, dim, dim], &device), nearest);
    }
    let m = voxels.len();
    let point_idx: Vec<i64> = voxels
        .iter()
        .map(|&v| ((v / cells) * p + nearest[v] as usize) as i64)
        .collect();
    let centres: Vec<f32> = voxels
        .iter()
        .flat_map(|&v| {
            let c = v % cells;
            [
                (c / (dim * dim)) as f32,
                ((c / dim) % dim) as f32,
                (c % dim) as f32,
            ]
        })
        .collect();
    let target: Vec<i64> = voxels.iter().map(|&v| v as i64).collect();
    let pts = vox.reshape([g * p, 3]).select(
        0,
        Tensor::<1, Int>::from_data(TensorData::new(point_idx, [m]), &device),
    );
    let centres = Tensor::<2>::from_data(TensorData::new(centres, [m, 3]), &device);
    // Eq. 5-6: delta = distance to the nearest point, occupancy = 1 - delta / delta_t.
    let d = (pts - centres)
        .powi_scalar(2)
        .sum_dim(1)
        .add_scalar(1e-12)
        .sqrt(); // [m, 1]
    let occ = d.div_scalar(threshold).neg().add_scalar(1.0).clamp_min(0.0);
    let grid = Tensor::<2>::zeros([n, 1], &device)
        .select_assign(
            0,
            Tensor::<1, Int>::from_data(TensorData::new(target, [m]), &device),
            occ,
            IndexingUpdateOp::Add,
        )
        .reshape([g, dim, dim, dim]);
    (grid, nearest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    #[test]
    fn occupancy_is_one_at_points_and_falls_to_zero_at_the_threshold() {
        let device = Device::flex();
        let vox =
            Tensor::<3>::from_data(TensorData::new(vec![3.0f32, 3.0, 3.0], [1, 1, 3]), &device);
        let g = occupancy_voxelize(vox, 8, 2.0)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let at = |i: usize, j: usize, k: usize| g[(i * 8 + j) * 8 + k];
        assert!((at(3, 3, 3) - 1.0).abs() < 1e-5);
        assert!((at(4, 3, 3) - 0.5).abs() < 1e-5); // distance 1 of 2
        assert!((at(4, 4, 4) - (1.0 - 3f32.sqrt() / 2.0)).abs() < 1e-5);
        assert_eq!(at(5, 3, 3), 0.0, "outside the 3x3x3 neighbourhood");
        assert_eq!(g.iter().filter(|&&v| v > 0.0).count(), 27);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let device = Device::flex().autodiff();
        let p0 = vec![2.3f32, 3.1, 2.7, 3.6, 2.2, 3.4, 1.1, 1.4, 4.6];
        let w: Vec<f32> = (0..2 * 216)
            .map(|i| ((i * 29 % 13) as f32 - 6.0) / 6.0)
            .collect();
        let weights = Tensor::<4>::from_data(TensorData::new(w, [2, 6, 6, 6]), &device);
        let f = |p: Vec<f32>, grad: bool| {
            let mut t = Tensor::<3>::from_data(TensorData::new(p, [1, 3, 3]), &device);
            if grad {
                t = t.require_grad();
            }
            // Two grids: the second sees the points shifted by (0.5, 0, 0).
            let both = Tensor::cat(
                vec![
                    t.clone(),
                    t.clone()
                        + Tensor::<3>::from_data(
                            TensorData::new([0.5f32, 0.0, 0.0].repeat(3), [1, 3, 3]),
                            &device,
                        ),
                ],
                0,
            );
            (
                (occupancy_voxelize(both, 6, 2.0) * weights.clone()).sum(),
                t,
            )
        };
        let (l, t) = f(p0.clone(), true);
        let grads = l.backward();
        let g = t
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(
            g.iter().filter(|v| v.abs() > 0.05).count() >= 6,
            "gradients vanish: {g:?}"
        );
        let eps = 1e-3;
        for i in 0..p0.len() {
            let (mut a, mut b) = (p0.clone(), p0.clone());
            a[i] += eps;
            b[i] -= eps;
            let fd = (f(a, false).0.into_scalar::<f32>() - f(b, false).0.into_scalar::<f32>())
                / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < 2e-2 * (1.0 + fd.abs()),
                "coordinate {i}: analytic {} vs numeric {fd}",
                g[i]
            );
        }
    }
}
