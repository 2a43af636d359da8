//! Differentiable occupancy voxelisation for collision checking (paper §3.3, eqs. 4-6; notes
//! §3.3): each voxel's distance to the nearest point, truncated at `delta_t` voxels, gives
//! occupancy `1 - d / delta_t`. Only a 3x3x3 neighbourhood of each point's voxel is visited
//! (enough for `delta_t <= 2`). The nearest point per voxel is found without gradient; the
//! distance to it carries the gradient back to the point (and so to the pose that moved it).

use std::collections::HashMap;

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
    let [g, p, _] = vox.dims();
    let device = vox.device();
    let host = vox
        .clone()
        .detach()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 coordinates");
    // Candidate (point, offset) pairs inside the grid and within the threshold; per voxel keep
    // the nearest.
    let mut best: HashMap<usize, (f32, usize)> = HashMap::new(); // voxel -> (distance, candidate)
    let mut cand_point = Vec::new();
    let mut cand_voxel = Vec::new();
    for gi in 0..g {
        for pi in 0..p {
            let o = (gi * p + pi) * 3;
            let q = [host[o], host[o + 1], host[o + 2]];
            if q.iter().any(|c| !c.is_finite()) {
                continue;
            }
            let base = q.map(|c| (c + 0.5).floor() as i64);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let v = [base[0] + dx, base[1] + dy, base[2] + dz];
                        if v.iter().any(|&c| c < 0 || c >= dim as i64) {
                            continue;
                        }
                        let d = ((q[0] - v[0] as f32).powi(2)
                            + (q[1] - v[1] as f32).powi(2)
                            + (q[2] - v[2] as f32).powi(2))
                        .sqrt();
                        if (d as f64) >= threshold {
                            continue;
                        }
                        let flat = ((gi * dim + v[0] as usize) * dim + v[1] as usize) * dim
                            + v[2] as usize;
                        let id = cand_point.len();
                        cand_point.push((gi * p + pi) as i64);
                        cand_voxel.push(v.map(|c| c as f32));
                        match best.get(&flat) {
                            Some(&(bd, _)) if bd <= d => {}
                            _ => {
                                best.insert(flat, (d, id));
                            }
                        }
                    }
                }
            }
        }
    }
    let n = g * dim * dim * dim;
    if best.is_empty() {
        return Tensor::<4>::zeros([g, dim, dim, dim], &device);
    }
    let mut voxels: Vec<(usize, usize)> = best.into_iter().map(|(v, (_, c))| (v, c)).collect();
    voxels.sort_unstable();
    let m = voxels.len();
    let point_idx: Vec<i64> = voxels.iter().map(|&(_, c)| cand_point[c]).collect();
    let centres: Vec<f32> = voxels.iter().flat_map(|&(_, c)| cand_voxel[c]).collect();
    let target: Vec<i64> = voxels.iter().map(|&(v, _)| v as i64).collect();
    let pts = vox.reshape([g * p, 3]).select(
        0,
        Tensor::<1, Int>::from_data(TensorData::new(point_idx, [m]), &device),
    );
    let centres = Tensor::<2>::from_data(TensorData::new(centres, [m, 3]), &device);
    let d = (pts - centres)
        .powi_scalar(2)
        .sum_dim(1)
        .add_scalar(1e-12)
        .sqrt(); // [m, 1]
    let occ = d.div_scalar(threshold).neg().add_scalar(1.0).clamp_min(0.0);
    Tensor::<2>::zeros([n, 1], &device)
        .select_assign(
            0,
            Tensor::<1, Int>::from_data(TensorData::new(target, [m]), &device),
            occ,
            IndexingUpdateOp::Add,
        )
        .reshape([g, dim, dim, dim])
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
