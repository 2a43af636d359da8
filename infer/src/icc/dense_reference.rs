//! The tests' reference for [`super::loss`]: the ICC objective over every voxel of every grid
//! (`[objects, dim^3]` tensors), eqs. 7-9 as written, every other object's points in every grid
//! (no culling by reach): the implementation before the objective was evaluated only where its
//! terms can be non-zero. Same loss and gradient up to the order of
//! the float sums.

use super::IccConfig;
use super::loss::{Problem, gradient};
use burn::tensor::{Device, Int, Tensor, TensorData};
use morefusion_model::occupancy_voxelize::{
    NO_POINT, occupancy_voxelize, occupancy_voxelize_nearest,
};

/// Camera-frame points `[n, m, 3]` in each object's own grid coordinates.
fn in_own_grids(problem: &Problem, world: Tensor<3>, device: &Device) -> Tensor<3> {
    let n = problem.n;
    let origins: Vec<f32> = problem
        .origins
        .iter()
        .flatten()
        .map(|&v| v as f32)
        .collect();
    let inv_pitch: Vec<f32> = problem.pitches.iter().map(|&v| 1.0 / v as f32).collect();
    (world - Tensor::<3>::from_data(TensorData::new(origins, [n, 1, 3]), device))
        * Tensor::<3>::from_data(TensorData::new(inv_pitch, [n, 1, 1]), device)
}

/// Dense interior and surface weights (notes §3.3), `[grids * dim^3]` each.
fn weights(
    problem: &Problem,
    nearest: &[u32],
    offset: f32,
    point_sdf: impl Fn(usize, usize) -> f32,
) -> (Vec<f32>, Vec<f32>) {
    let cells = problem.dim.pow(3);
    let mut w_in = vec![0f32; nearest.len()];
    let mut w_surf = vec![0f32; nearest.len()];
    for g in 0..problem.n {
        let range = g * cells..(g + 1) * cells;
        let mut max = 0f32;
        for v in range.clone() {
            if nearest[v] != NO_POINT {
                w_in[v] = (point_sdf(g, nearest[v] as usize) + offset).max(0.0);
                max = max.max(w_in[v]);
            }
        }
        for v in range {
            if nearest[v] != NO_POINT {
                if max > 0.0 {
                    w_in[v] /= max;
                }
                w_surf[v] = 1.0 - w_in[v];
            }
        }
    }
    (w_in, w_surf)
}

/// The other objects' occupancy of each grid `[n, cells]` and each voxel's nearest point.
fn others_occupancy(
    problem: &Problem,
    world: Tensor<3>,
    lists: &[Vec<usize>],
    cfg: &IccConfig,
    device: &Device,
) -> (Tensor<2>, Vec<u32>) {
    let (n, p, dim) = (problem.n, problem.p, problem.dim);
    let cells = dim.pow(3);
    let m = lists.iter().map(Vec::len).max().unwrap_or(0);
    if m == 0 {
        return (Tensor::zeros([n, cells], device), vec![NO_POINT; n * cells]);
    }
    let pad = n * p;
    let idx: Vec<i64> = lists
        .iter()
        .flat_map(|l| (0..m).map(move |k| l.get(k).copied().unwrap_or(pad) as i64))
        .collect();
    let nan = Tensor::<2>::from_data(TensorData::new(vec![f32::NAN; 3], [1, 3]), device);
    let ext = Tensor::cat(vec![world.reshape([n * p, 3]), nan], 0);
    let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [n * m]), device);
    let others = in_own_grids(problem, ext.select(0, idx).reshape([n, m, 3]), device);
    let (o, near) = occupancy_voxelize_nearest(others, dim, cfg.threshold_voxels);
    (o.reshape([n, cells]), near)
}

/// Loss and gradient at `params`, dense.
pub(super) fn evaluate_dense(
    problem: &Problem,
    params: &[f64],
    cfg: &IccConfig,
    device: &Device,
) -> (f64, Vec<f64>) {
    let (n, p, dim) = (problem.n, problem.p, problem.dim);
    let cells = dim.pow(3);
    let posed = problem.posed(params, device);
    let own = in_own_grids(problem, posed.world.clone(), device);
    let (occ, nearest) = occupancy_voxelize_nearest(own, dim, cfg.threshold_voxels);
    let occ = occ.reshape([n, cells]);
    // Every other object in every grid: no culling by reach (`Problem::others_in_reach`).
    let lists: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| j != i)
                .flat_map(|j| j * p..(j + 1) * p)
                .collect()
        })
        .collect();
    let (occ_o, nearest_o) = others_occupancy(problem, posed.world.clone(), &lists, cfg, device);
    let constant = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [n, cells]), device);
    let mask = |v: &[bool]| constant(v.iter().map(|&b| b as u8 as f32).collect());
    let (interior, surface, other_interior) = if cfg.sdf_weighting {
        let (w_in, w_surf) = weights(problem, &nearest, cfg.sdf_offset as f32, |g, k| {
            problem.sdf[g * p + k]
        });
        let (w_in_o, _) = weights(problem, &nearest_o, 0.0, |g, k| problem.sdf[lists[g][k]]);
        (
            occ.clone() * constant(w_in),
            occ * constant(w_surf),
            occ_o * constant(w_in_o),
        )
    } else {
        (occ.clone(), occ, occ_o)
    };
    let surface = if cfg.surface_points && problem.ps > 0 {
        let sp = Tensor::<3>::from_data(
            TensorData::new(problem.surface.clone(), [n, problem.ps, 3]),
            device,
        );
        let sw = sp.matmul(posed.rot_t.clone()) + posed.t.clone().reshape([n, 1, 3]);
        let sv = in_own_grids(problem, sw, device);
        occupancy_voxelize(sv, dim, cfg.threshold_voxels).reshape([n, cells])
    } else {
        surface
    };
    let impenetrable = other_interior.max_pair(mask(&problem.noentry));
    let interior_total = interior.clone().sum().add_scalar(1e-9);
    let penalty = (interior * impenetrable).sum() / interior_total;
    let loss = if problem.target_total > 0.0 {
        penalty
            - (surface * mask(&problem.target))
                .sum()
                .div_scalar(problem.target_total)
    } else {
        penalty
    };
    let value: f32 = loss.clone().into_scalar();
    if !loss.is_tracked() {
        return (value as f64, vec![0.0; n * 7]);
    }
    (value as f64, gradient(loss, &posed.q, &posed.t, n))
}
