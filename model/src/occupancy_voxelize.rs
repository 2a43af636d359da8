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
    let nearest = nearest_points(&host_coordinates(&vox), g, p, dim, threshold);
    let voxels: Vec<usize> = (0..nearest.len())
        .filter(|&v| nearest[v] != NO_POINT)
        .collect();
    if voxels.is_empty() {
        return (Tensor::<4>::zeros([g, dim, dim, dim], &device), nearest);
    }
    let m = voxels.len();
    let occ = occupancy_at(vox, dim, threshold, &nearest, &voxels).reshape([m, 1]);
    let target: Vec<i64> = voxels.iter().map(|&v| v as i64).collect();
    let grid = Tensor::<2>::zeros([nearest.len(), 1], &device)
        .select_assign(
            0,
            Tensor::<1, Int>::from_data(TensorData::new(target, [m]), &device),
            occ,
            IndexingUpdateOp::Add,
        )
        .reshape([g, dim, dim, dim]);
    (grid, nearest)
}

/// The coordinates of `vox` on the host, detached, flat `[grids * points * 3]`.
pub fn host_coordinates(vox: &Tensor<3>) -> Vec<f32> {
    vox.clone()
        .detach()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 coordinates")
}

/// The search half of [`occupancy_voxelize_nearest`], without gradient: for every voxel (flat
/// over `[grids, dim, dim, dim]`) the nearest of its grid's points within `delta_t` among those
/// whose 3x3x3 neighbourhood holds it, or [`NO_POINT`]. `coords` holds `[grids, points, 3]`
/// continuous voxel coordinates; non-finite points are skipped. Grids are searched in parallel
/// (each alone, so the result does not depend on the thread count).
pub fn nearest_points(
    coords: &[f32],
    grids: usize,
    points: usize,
    dim: usize,
    threshold: f64,
) -> Vec<u32> {
    let lists: Vec<&[f32]> = (0..grids)
        .map(|g| &coords[g * points * 3..(g + 1) * points * 3])
        .collect();
    nearest_points_of_lists(&lists, dim, threshold)
}

/// [`nearest_points`] with a point list of its own length per grid (`lists[g]`: `[points, 3]`
/// flat, continuous voxel coordinates of grid `g`); the indices are into each grid's list.
pub fn nearest_points_of_lists(lists: &[&[f32]], dim: usize, threshold: f64) -> Vec<u32> {
    use rayon::prelude::*;
    let cells = dim * dim * dim;
    let mut nearest = vec![NO_POINT; lists.len() * cells];
    if cells == 0 {
        return nearest;
    }
    nearest
        .par_chunks_mut(cells)
        .zip(lists.par_iter())
        .for_each(|(out, grid)| search_grid(grid, dim, threshold as f32, out));
    nearest
}

/// Whether a point at continuous voxel coordinates `q` can reach a voxel of a `dim`^3 grid
/// (it lies less than a voxel and a half outside; NaN cannot).
pub fn reaches_grid(q: &[f32], dim: usize) -> bool {
    let hi = dim as f32 - 0.5 + 1.0;
    q.iter().all(|&c| c >= -1.5 && c < hi)
}

/// [`nearest_points`] of one grid's points `coords` (`[points, 3]`) into `nearest` (`dim^3`).
fn search_grid(coords: &[f32], dim: usize, th: f32, nearest: &mut [u32]) {
    // Per voxel the squared distance of the nearest candidate. Squared distances (no root per
    // candidate) pick the same nearest point and the same voxels within `delta_t` as distances
    // do (the root is monotonic).
    let mut dist2 = vec![f32::INFINITY; nearest.len()];
    let th2 = th * th;
    let dim_i = dim as i64;
    for (pi, q) in coords.chunks_exact(3).enumerate() {
        if !reaches_grid(q, dim) {
            continue;
        }
        // Per axis, the three neighbouring voxel centres and the squared offset to each (the
        // sum below adds them in the order x, y, z).
        let axis = |a: usize| -> [(i64, f32); 3] {
            let base = (q[a] + 0.5).floor() as i64;
            std::array::from_fn(|k| {
                let c = base + k as i64 - 1;
                (c, (q[a] - c as f32).powi(2))
            })
        };
        let (ax, ay, az) = (axis(0), axis(1), axis(2));
        for &(x, dx2) in &ax {
            if x < 0 || x >= dim_i || dx2 >= th2 {
                continue;
            }
            for &(y, dy2) in &ay {
                let dxy2 = dx2 + dy2;
                if y < 0 || y >= dim_i || dxy2 >= th2 {
                    continue;
                }
                let row = ((x as usize) * dim + y as usize) * dim;
                for &(z, dz2) in &az {
                    let d2 = dxy2 + dz2;
                    if z < 0 || z >= dim_i || d2 >= th2 {
                        continue;
                    }
                    let flat = row + z as usize;
                    if d2 < dist2[flat] {
                        dist2[flat] = d2;
                        nearest[flat] = pi as u32;
                    }
                }
            }
        }
    }
}

/// The differentiable half of [`occupancy_voxelize_nearest`] at chosen voxels only: the
/// occupancy `1 - d / delta_t` (eqs. 5-6, `d` the distance to the voxel's nearest point
/// `nearest[v]`) of each of `voxels` (flat indices over `[grids, dim, dim, dim]`, each with a
/// nearest point), `[voxels.len()]`, the gradient flowing to those points of `vox`
/// (`[grids, points, 3]`).
pub fn occupancy_at(
    vox: Tensor<3>,
    dim: usize,
    threshold: f64,
    nearest: &[u32],
    voxels: &[usize],
) -> Tensor<1> {
    let [g, p, _] = vox.dims();
    let device = vox.device();
    let cells = dim * dim * dim;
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
    let pts = vox.reshape([g * p, 3]).select(
        0,
        Tensor::<1, Int>::from_data(TensorData::new(point_idx, [m]), &device),
    );
    let centres = Tensor::<2>::from_data(TensorData::new(centres, [m, 3]), &device);
    occupancy_of_offsets(pts - centres, threshold)
}

/// Eqs. 5-6 for point-to-voxel-centre offsets `[m, 3]` (voxels): `delta` the distance,
/// occupancy `1 - delta / delta_t` clamped at 0, `[m]`.
pub fn occupancy_of_offsets(offsets: Tensor<2>, threshold: f64) -> Tensor<1> {
    let [m, _] = offsets.dims();
    let d = offsets.powi_scalar(2).sum_dim(1).add_scalar(1e-12).sqrt(); // [m, 1]
    d.div_scalar(threshold)
        .neg()
        .add_scalar(1.0)
        .clamp_min(0.0)
        .reshape([m])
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

    /// The pruned search (per-axis squared offsets, three planes) against a brute force over
    /// every voxel of every grid: each voxel's nearest point among those whose 3x3x3
    /// neighbourhood holds it, within `delta_t`, and the occupancy `1 - d / delta_t` there.
    #[test]
    fn the_neighbourhood_search_finds_the_brute_force_nearest_points() {
        let (g, p, dim, th) = (2usize, 60usize, 6usize, 2.0f32);
        // Points spread over and around the grid (a few outside it), deterministic.
        let coords: Vec<f32> = (0..g * p * 3)
            .map(|i| ((i * 7919 % 1009) as f32 / 1009.0) * (dim as f32 + 2.0) - 1.4)
            .collect();
        let vox =
            Tensor::<3>::from_data(TensorData::new(coords.clone(), [g, p, 3]), &Device::flex());
        let (grid, nearest) = occupancy_voxelize_nearest(vox, dim, th as f64);
        let grid = grid.into_data().try_to_vec::<f32>().unwrap();
        let cells = dim * dim * dim;
        let mut reached = 0;
        for gi in 0..g {
            for v in 0..cells {
                let c = [v / (dim * dim), (v / dim) % dim, v % dim].map(|x| x as f32);
                let best = (0..p)
                    .filter_map(|pi| {
                        let q = &coords[(gi * p + pi) * 3..(gi * p + pi) * 3 + 3];
                        let near = (0..3).all(|a| ((q[a] + 0.5).floor() - c[a]).abs() <= 1.0);
                        let d = (0..3).map(|a| (q[a] - c[a]).powi(2)).sum::<f32>().sqrt();
                        (near && d < th).then_some((d, pi))
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                let flat = gi * cells + v;
                match best {
                    None => {
                        assert_eq!(nearest[flat], NO_POINT, "grid {gi} voxel {v}");
                        assert_eq!(grid[flat], 0.0);
                    }
                    Some((d, pi)) => {
                        reached += 1;
                        assert_eq!(nearest[flat], pi as u32, "grid {gi} voxel {v}");
                        assert!((grid[flat] - (1.0 - d / th)).abs() < 1e-5, "voxel {v}");
                    }
                }
            }
        }
        assert!(reached > cells / 2, "the points reach {reached} voxels");
    }

    /// `occupancy_at` at every other reached voxel gives the dense grid's values there, and
    /// its gradient through the points is the dense one's with the other voxels masked out.
    #[test]
    fn occupancy_at_chosen_voxels_is_the_dense_grid_there() {
        let device = Device::flex().autodiff();
        let (g, p, dim) = (2usize, 20usize, 6usize);
        let coords: Vec<f32> = (0..g * p * 3)
            .map(|i| ((i * 4271 % 997) as f32 / 997.0) * dim as f32 - 0.3)
            .collect();
        let leaf = || {
            Tensor::<3>::from_data(TensorData::new(coords.clone(), [g, p, 3]), &device)
                .require_grad()
        };
        let nearest = nearest_points(&coords, g, p, dim, 2.0);
        let chosen: Vec<usize> = (0..nearest.len())
            .filter(|&v| nearest[v] != NO_POINT)
            .step_by(2)
            .collect();
        let mut mask = vec![0f32; nearest.len()];
        chosen.iter().for_each(|&v| mask[v] = 1.0);
        let (a, b) = (leaf(), leaf());
        let sparse = occupancy_at(a.clone(), dim, 2.0, &nearest, &chosen);
        let dense = occupancy_voxelize(b.clone(), dim, 2.0).reshape([g * dim * dim * dim]);
        let values = sparse.clone().into_data().try_to_vec::<f32>().unwrap();
        let grid = dense.clone().into_data().try_to_vec::<f32>().unwrap();
        for (k, &v) in chosen.iter().enumerate() {
            assert_eq!(values[k], grid[v], "voxel {v}");
        }
        let mask = Tensor::<1>::from_data(TensorData::new(mask, [nearest.len()]), &device);
        let ga = a.grad(&sparse.sum().backward()).unwrap();
        let gb = b.grad(&(dense * mask).sum().backward()).unwrap();
        let (ga, gb) = (
            ga.into_data().try_to_vec::<f32>().unwrap(),
            gb.into_data().try_to_vec::<f32>().unwrap(),
        );
        assert!(ga.iter().any(|v| v.abs() > 0.1), "{ga:?}");
        for (x, y) in ga.iter().zip(&gb) {
            assert!((x - y).abs() < 1e-6, "{x} vs {y}");
        }
    }
}
