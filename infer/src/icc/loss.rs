//! The ICC objective (paper §3.3, eqs. 7-9; notes §3.3-3.5) and its gradient by Burn autodiff,
//! evaluated only at the voxels where its terms can be non-zero: the penalty
//! `sum_v I_i(v) X_i(v)` and its normaliser `sum_v I_i(v)` at the voxels object `i` occupies
//! (`I_i` is zero elsewhere), the reward `sum_v S_i(v) T_i(v)` at the occupied voxels that are
//! observed surface. The dense `[objects, dim^3]` form (kept as the tests' reference) computes
//! the same sums over every voxel of every grid; here the tensors hold a few thousand voxels
//! per object instead of 32^3.

use super::{IccConfig, IccObject};
use burn::tensor::{Device, Int, Tensor, TensorData};
use morefusion_model::occupancy_voxelize::{
    NO_POINT, host_coordinates, nearest_points_of_lists, occupancy_of_offsets, reaches_grid,
};
use morefusion_model::quaternion::quaternion_to_matrix;
use nalgebra::Point3;

/// Added to the penalty's normaliser so that an object occupying nothing divides by no zero.
const NORMALISER_EPS: f64 = 1e-9;

/// The ICC loss of the current parameters and its gradient per parameter.
pub(super) struct Problem {
    /// Number of objects taking part, their point counts padded to `p`.
    pub(super) n: usize,
    pub(super) p: usize,
    pub(super) dim: usize,
    /// CAD-frame points `[n, p, 3]` (padding repeats the first point).
    pub(super) points: Vec<f32>,
    /// Signed distance per (object, point), padding copies.
    pub(super) sdf: Vec<f32>,
    /// Largest distance of an object's points from its CAD origin, metres.
    pub(super) radius: Vec<f64>,
    /// Surface points `[n, ps, 3]` (padding repeats the first), `ps` per object.
    pub(super) surface: Vec<f32>,
    pub(super) ps: usize,
    pub(super) origins: Vec<[f64; 3]>,
    pub(super) pitches: Vec<f64>,
    /// Observed surface voxels of each object, `[n, dim^3]`.
    pub(super) target: Vec<bool>,
    /// Observed no-entry voxels of each object's grid, `[n, dim^3]`.
    pub(super) noentry: Vec<bool>,
    pub(super) target_total: f64,
}

/// The voxel terms of one evaluation, gathered on the host: per term the row of its point in
/// the stacked camera-frame points (`[n * p]` solid points, then `[n * ps]` surface points), the
/// grid it is evaluated in and that voxel's centre (voxel coordinates).
#[derive(Default)]
struct Terms {
    rows: Vec<i64>,
    grids: Vec<usize>,
    centres: Vec<f32>,
}

impl Terms {
    /// The term of point `row` at `voxel` (flat over `[n, dim, dim, dim]`).
    fn push(&mut self, row: usize, voxel: usize, dim: usize) {
        let cells = dim * dim * dim;
        let c = voxel % cells;
        self.rows.push(row as i64);
        self.grids.push(voxel / cells);
        self.centres.extend_from_slice(&[
            (c / (dim * dim)) as f32,
            ((c / dim) % dim) as f32,
            (c % dim) as f32,
        ]);
    }

    fn len(&self) -> usize {
        self.rows.len()
    }

    fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

/// Borrowed views of per-grid coordinate lists.
fn slices(lists: &[Vec<f32>]) -> Vec<&[f32]> {
    lists.iter().map(Vec::as_slice).collect()
}

/// The pose parameters as leaves of the autodiff graph and the camera-frame points they give.
pub(super) struct Posed {
    /// Quaternions `[n, 4]` (w, x, y, z), tracked.
    pub(super) q: Tensor<2>,
    /// Translations `[n, 3]`, metres, tracked.
    pub(super) t: Tensor<2>,
    /// Transposed rotations `[n, 3, 3]`.
    pub(super) rot_t: Tensor<3>,
    /// Each object's points in the camera frame, `[n, p, 3]`.
    pub(super) world: Tensor<3>,
}

impl Problem {
    /// The problem of the objects `active` (indices into `objects`), their point sets padded to
    /// the largest.
    pub(super) fn new(objects: &[IccObject], active: &[usize]) -> Self {
        let n = active.len();
        let p = active
            .iter()
            .map(|&k| objects[k].model.points.len())
            .max()
            .unwrap_or(1);
        let dim = objects[active[0]].grid.dim;
        let cells = dim * dim * dim;
        let mut points = Vec::with_capacity(n * p * 3);
        let mut sdf = Vec::with_capacity(n * p);
        let ps = active
            .iter()
            .map(|&k| objects[k].model.surface.len())
            .max()
            .unwrap_or(0);
        let mut surface = Vec::with_capacity(n * ps * 3);
        let (mut target, mut noentry) =
            (Vec::with_capacity(n * cells), Vec::with_capacity(n * cells));
        for &k in active {
            let o = &objects[k];
            for j in 0..p {
                let i = if j < o.model.points.len() { j } else { 0 };
                let q = o.model.points[i];
                points.extend_from_slice(&[q.x, q.y, q.z]);
                sdf.push(o.model.sdf.get(i).copied().unwrap_or(0.0));
            }
            for j in 0..ps {
                let q = o
                    .model
                    .surface
                    .get(j)
                    .or(o.model.surface.first())
                    .or(o.model.points.first())
                    .copied()
                    .unwrap_or_else(Point3::origin);
                surface.extend_from_slice(&[q.x, q.y, q.z]);
            }
            target.extend_from_slice(&o.target);
            noentry.extend_from_slice(&o.noentry);
        }
        Problem {
            n,
            p,
            dim,
            points,
            sdf,
            surface,
            ps,
            radius: active
                .iter()
                .map(|&k| {
                    objects[k]
                        .model
                        .points
                        .iter()
                        .map(|q| q.coords.norm() as f64)
                        .fold(0.0, f64::max)
                })
                .collect(),
            origins: active.iter().map(|&k| objects[k].grid.origin).collect(),
            pitches: active.iter().map(|&k| objects[k].grid.pitch).collect(),
            target_total: target.iter().filter(|&&b| b).count() as f64,
            target,
            noentry,
        }
    }

    /// The parameters `[n * 7]` as tracked leaves and the camera-frame points `x R^T + t`.
    pub(super) fn posed(&self, params: &[f64], device: &Device) -> Posed {
        let (n, p) = (self.n, self.p);
        let leaf = |range: std::ops::Range<usize>| -> Vec<f32> {
            (0..n)
                .flat_map(|i| params[i * 7 + range.start..i * 7 + range.end].to_vec())
                .map(|x| x as f32)
                .collect()
        };
        let q = Tensor::<2>::from_data(TensorData::new(leaf(0..4), [n, 4]), device).require_grad();
        let t = Tensor::<2>::from_data(TensorData::new(leaf(4..7), [n, 3]), device).require_grad();
        let rot_t = quaternion_to_matrix(q.clone()).swap_dims(1, 2); // [n, 3, 3]
        let pts = Tensor::<3>::from_data(TensorData::new(self.points.clone(), [n, p, 3]), device);
        let world = pts.matmul(rot_t.clone()) + t.clone().reshape([n, 1, 3]);
        Posed { q, t, rot_t, world }
    }

    /// Interior weight (notes §3.3) of each of `voxels`: `max(sdf + offset, 0)` of its nearest
    /// point over the largest such value in its grid (`nearest` over every voxel of every grid;
    /// `point_sdf(g, k)` the distance of point `k` of grid `g`'s list). The surface weight is
    /// `1 - w_in`.
    pub(super) fn interior_weights(
        &self,
        nearest: &[u32],
        voxels: &[usize],
        offset: f32,
        point_sdf: impl Fn(usize, usize) -> f32,
    ) -> Vec<f32> {
        let cells = self.dim * self.dim * self.dim;
        let s = |v: usize| (point_sdf(v / cells, nearest[v] as usize) + offset).max(0.0);
        let mut max = vec![0f32; self.n];
        for (v, &k) in nearest.iter().enumerate() {
            if k != NO_POINT {
                max[v / cells] = max[v / cells].max(s(v));
            }
        }
        voxels
            .iter()
            .map(|&v| {
                let m = max[v / cells];
                if m > 0.0 { s(v) / m } else { s(v) }
            })
            .collect()
    }

    /// Whether the reward is the occupancy of the surface points ([`IccConfig::surface_points`]
    /// and the models have some), else the surface-weighted occupancy of the solid points.
    fn rewards_surface_points(&self, cfg: &IccConfig) -> bool {
        cfg.surface_points && self.ps > 0
    }

    /// The continuous voxel coordinates in grid `g` of camera-frame points `world` (flat
    /// `[k * 3]`), computed as [`Problem::occupancy`] does on the device.
    fn to_grid(&self, g: usize, world: &[f32]) -> Vec<f32> {
        world
            .chunks_exact(3)
            .flat_map(|q| self.point_to_grid(g, q))
            .collect()
    }

    /// [`Problem::to_grid`] of one point `q` (`[3]`).
    fn point_to_grid(&self, g: usize, q: &[f32]) -> [f32; 3] {
        let o = self.origins[g].map(|v| v as f32);
        let ip = 1.0 / self.pitches[g] as f32;
        [(q[0] - o[0]) * ip, (q[1] - o[1]) * ip, (q[2] - o[2]) * ip]
    }

    /// Loss and gradient at `params` (`[n * 7]`): paper §3.3's `L_c+ - L_c-`, each object's
    /// occupied space against the impenetrable grid (the others' occupancy and the no-entry
    /// space), minus its intersection with the observed surface (the target grid).
    ///
    /// The nearest points are searched on the host; the voxel terms of all three sums (own
    /// occupancy at the occupied voxels, the others' there, the surface points' at the target
    /// voxels) then go through one occupancy computation on the device (eqs. 5-6), split after.
    pub(super) fn evaluate(
        &self,
        params: &[f64],
        cfg: &IccConfig,
        device: &Device,
    ) -> (f64, Vec<f64>) {
        let (n, p, ps, dim) = (self.n, self.p, self.ps, self.dim);
        let cells = dim * dim * dim;
        let th = cfg.threshold_voxels;
        let posed = self.posed(params, device);
        let surface_world = self.rewards_surface_points(cfg).then(|| {
            let sp =
                Tensor::<3>::from_data(TensorData::new(self.surface.clone(), [n, ps, 3]), device);
            sp.matmul(posed.rot_t.clone()) + posed.t.clone().reshape([n, 1, 3])
        });
        let world_host = host_coordinates(&posed.world);
        let mut terms = Terms::default();
        // Own occupancy: the voxels each object occupies, the only ones where I_i and S_i are
        // non-zero.
        let own: Vec<Vec<f32>> = (0..n)
            .map(|g| self.to_grid(g, &world_host[g * p * 3..(g + 1) * p * 3]))
            .collect();
        let nearest = nearest_points_of_lists(&slices(&own), dim, th);
        let occupied: Vec<usize> = (0..nearest.len())
            .filter(|&v| nearest[v] != NO_POINT)
            .collect();
        for &v in &occupied {
            terms.push((v / cells) * p + nearest[v] as usize, v, dim);
        }
        // The others' occupancy at the occupied voxels outside no-entry space.
        let (at, w_others) =
            self.others_terms(&occupied, &world_host, params, cfg, &mut terms, device);
        let others_end = terms.len();
        // The surface points' occupancy at the target voxels.
        if let Some(sw) = &surface_world {
            let host = host_coordinates(sw);
            let lists: Vec<Vec<f32>> = (0..n)
                .map(|g| self.to_grid(g, &host[g * ps * 3..(g + 1) * ps * 3]))
                .collect();
            let nearest_s = nearest_points_of_lists(&slices(&lists), dim, th);
            for v in (0..nearest_s.len()).filter(|&v| self.target[v] && nearest_s[v] != NO_POINT) {
                terms.push(n * p + (v / cells) * ps + nearest_s[v] as usize, v, dim);
            }
        }
        if terms.is_empty() {
            return (0.0, vec![0.0; n * 7]);
        }
        let stacked = match surface_world {
            Some(sw) => Tensor::cat(
                vec![
                    posed.world.clone().reshape([n * p, 3]),
                    sw.reshape([n * ps, 3]),
                ],
                0,
            ),
            None => posed.world.clone().reshape([n * p, 3]),
        };
        let occ = self.occupancy(stacked, &terms, th, device);
        let m = occupied.len();
        let part = |r: std::ops::Range<usize>| occ.clone().slice([r]);
        let penalty_and_surface = (m > 0).then(|| {
            let others = (others_end > m).then(|| (at, part(m..others_end) * w_others));
            self.penalty_and_surface(part(0..m), &nearest, &occupied, others, cfg, device)
        });
        let (penalty, own_surface) = match penalty_and_surface {
            Some((pen, surf)) => (Some(pen), surf),
            None => (None, None),
        };
        let reward = if self.rewards_surface_points(cfg) {
            (terms.len() > others_end).then(|| part(others_end..terms.len()).sum())
        } else {
            own_surface
        };
        let loss = match (penalty, reward) {
            (Some(pen), Some(r)) => pen - r.div_scalar(self.target_total),
            (Some(pen), None) => pen,
            (None, Some(r)) => r.div_scalar(-self.target_total),
            (None, None) => return (0.0, vec![0.0; n * 7]),
        };
        let value: f32 = loss.clone().into_scalar();
        if !loss.is_tracked() {
            // No point of any object reaches any grid (a pose tens of centimetres from its
            // object): the loss is a constant and every gradient zero.
            return (value as f64, vec![0.0; n * 7]);
        }
        (value as f64, gradient(loss, &posed.q, &posed.t, n))
    }

    /// Eqs. 5-6 for every term at once: each term's point (a row of `stacked`, camera frame)
    /// in its grid's voxel coordinates, against its voxel centre, `[terms]`.
    fn occupancy(&self, stacked: Tensor<2>, terms: &Terms, th: f64, device: &Device) -> Tensor<1> {
        let k = terms.len();
        let rows = Tensor::<1, Int>::from_data(TensorData::new(terms.rows.clone(), [k]), device);
        let origin: Vec<f32> = terms
            .grids
            .iter()
            .flat_map(|&g| self.origins[g].map(|v| v as f32))
            .collect();
        let inv_pitch: Vec<f32> = terms
            .grids
            .iter()
            .map(|&g| 1.0 / self.pitches[g] as f32)
            .collect();
        let constant = |v: Vec<f32>, cols: usize| {
            Tensor::<2>::from_data(TensorData::new(v, [k, cols]), device)
        };
        let vox = (stacked.select(0, rows) - constant(origin, 3)) * constant(inv_pitch, 1);
        occupancy_of_offsets(vox - constant(terms.centres.clone(), 3), th)
    }

    /// The others' terms (pushed onto `terms`): at each occupied voxel outside no-entry space
    /// that another object's point reaches, that nearest point in the voxel's grid. Returns
    /// the voxels' positions in `occupied` and the others' interior weights there (no offset,
    /// notes §3.4; ones without the weighting), `[k]`.
    fn others_terms(
        &self,
        occupied: &[usize],
        world: &[f32],
        params: &[f64],
        cfg: &IccConfig,
        terms: &mut Terms,
        device: &Device,
    ) -> (Vec<i64>, Tensor<1>) {
        let (p, dim) = (self.p, self.dim);
        let cells = dim * dim * dim;
        // Per grid the other objects' points that can reach it: rows and grid coordinates.
        let (rows, coords): (Vec<Vec<usize>>, Vec<Vec<f32>>) = self
            .others_in_reach(params, cfg)
            .iter()
            .enumerate()
            .map(|(g, objects)| {
                let (mut rows, mut coords) = (Vec::new(), Vec::new());
                for row in objects.iter().flat_map(|&j| j * p..(j + 1) * p) {
                    let q = self.point_to_grid(g, &world[row * 3..row * 3 + 3]);
                    if reaches_grid(&q, dim) {
                        rows.push(row);
                        coords.extend_from_slice(&q);
                    }
                }
                (rows, coords)
            })
            .unzip();
        let nearest = nearest_points_of_lists(&slices(&coords), dim, cfg.threshold_voxels);
        let (at, voxels): (Vec<i64>, Vec<usize>) = occupied
            .iter()
            .enumerate()
            .filter(|&(_, &v)| !self.noentry[v] && nearest[v] != NO_POINT)
            .map(|(k, &v)| (k as i64, v))
            .unzip();
        for &v in &voxels {
            terms.push(rows[v / cells][nearest[v] as usize], v, dim);
        }
        let w = if cfg.sdf_weighting {
            self.interior_weights(&nearest, &voxels, 0.0, |g, k| self.sdf[rows[g][k]])
        } else {
            vec![1.0; voxels.len()]
        };
        let k = w.len();
        (at, Tensor::<1>::from_data(TensorData::new(w, [k]), device))
    }

    /// Eq. 7 with the authors' pooling, `sum_v I(v) X(v) / (sum_v I(v) + eps)` over the
    /// `occupied` voxels (own occupancy `occ` `[m]`, `X = max(no-entry, the others' weighted
    /// occupancy)`: no-entry is 0 or 1 and the others' weighted occupancy below 1, so `X` is 1
    /// at no-entry voxels and the others' occupancy elsewhere; `others`: their positions and
    /// values), and, without the surface points, the reward's `sum_v S(v) T(v)`.
    fn penalty_and_surface(
        &self,
        occ: Tensor<1>,
        nearest: &[u32],
        occupied: &[usize],
        others: Option<(Vec<i64>, Tensor<1>)>,
        cfg: &IccConfig,
        device: &Device,
    ) -> (Tensor<1>, Option<Tensor<1>>) {
        let m = occupied.len();
        let vector = |w: Vec<f32>| Tensor::<1>::from_data(TensorData::new(w, [m]), device);
        let (interior, surface) = if cfg.sdf_weighting {
            let w_in = self.interior_weights(nearest, occupied, cfg.sdf_offset as f32, |g, k| {
                self.sdf[g * self.p + k]
            });
            let w_surf = w_in.iter().map(|w| 1.0 - w).collect();
            (occ.clone() * vector(w_in), occ * vector(w_surf))
        } else {
            (occ.clone(), occ)
        };
        let blocked = occupied
            .iter()
            .map(|&v| self.noentry[v] as u8 as f32)
            .collect();
        let mut inside = (interior.clone() * vector(blocked)).sum();
        if let Some((at, values)) = others {
            let k = at.len();
            let at = Tensor::<1, Int>::from_data(TensorData::new(at, [k]), device);
            inside = inside + (interior.clone().select(0, at) * values).sum();
        }
        let penalty = inside / interior.sum().add_scalar(NORMALISER_EPS);
        let surface = (!self.rewards_surface_points(cfg))
            .then(|| self.on_target(surface, occupied, device))
            .flatten();
        (penalty, surface)
    }

    /// `sum_v S(v) T(v)` of the surface-weighted occupancy `surface` `[m]` of the `occupied`
    /// voxels, `None` where none of them is a target voxel.
    fn on_target(
        &self,
        surface: Tensor<1>,
        occupied: &[usize],
        device: &Device,
    ) -> Option<Tensor<1>> {
        let at: Vec<i64> = (0..occupied.len())
            .filter(|&k| self.target[occupied[k]])
            .map(|k| k as i64)
            .collect();
        let k = at.len();
        (k > 0).then(|| {
            let at = Tensor::<1, Int>::from_data(TensorData::new(at, [k]), device);
            surface.select(0, at).sum()
        })
    }

    /// Per grid `i`, the other objects whose bounding sphere at `params` reaches the grid, plus
    /// the truncation.
    pub(super) fn others_in_reach(&self, params: &[f64], cfg: &IccConfig) -> Vec<Vec<usize>> {
        let (n, dim) = (self.n, self.dim);
        (0..n)
            .map(|i| {
                let margin = (0.5 + cfg.threshold_voxels) * self.pitches[i];
                let lo = self.origins[i].map(|o| o - margin);
                let hi = self.origins[i].map(|o| o + (dim as f64 - 1.0) * self.pitches[i] + margin);
                (0..n)
                    .filter(|&j| {
                        let c = &params[j * 7 + 4..j * 7 + 7];
                        let d2: f64 = (0..3)
                            .map(|a| {
                                let v = c[a].clamp(lo[a], hi[a]) - c[a];
                                v * v
                            })
                            .sum();
                        j != i && d2 <= self.radius[j] * self.radius[j]
                    })
                    .collect()
            })
            .collect()
    }
}

/// The gradient of `loss` per parameter, `[n * 7]` (each object's quaternion `[w, x, y, z]`
/// then translation); a leaf the loss does not reach gets zeros.
pub(super) fn gradient(loss: Tensor<1>, q: &Tensor<2>, t: &Tensor<2>, n: usize) -> Vec<f64> {
    let grads = loss.backward();
    let host = |g: Option<Tensor<2>>, len: usize| -> Vec<f64> {
        g.map(|g| {
            g.into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap_or_default()
                .into_iter()
                .map(f64::from)
                .collect()
        })
        .unwrap_or_else(|| vec![0.0; len])
    };
    let gq = host(q.grad(&grads), q.shape().num_elements());
    let gt = host(t.grad(&grads), t.shape().num_elements());
    let mut grad = vec![0.0; n * 7];
    for i in 0..n {
        grad[i * 7..i * 7 + 4].copy_from_slice(&gq[i * 4..i * 4 + 4]);
        grad[i * 7 + 4..i * 7 + 7].copy_from_slice(&gt[i * 3..i * 3 + 3]);
    }
    grad
}

#[cfg(test)]
mod tests {
    use super::super::dense_reference::evaluate_dense;
    use super::super::{IccModel, IccObject, pose_params};
    use super::*;
    use crate::icc_bench;
    use morefusion_data::geometry::Pose;
    use morefusion_data::models::ModelSet;
    use morefusion_inputs::grids::GridFrame;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    /// The sparse objective against the dense one over every voxel, on the benchmark's ten
    /// objects (neighbouring grids overlap) pushed into each other, under each weighting and
    /// reward, with no interior at all and with no surface points: the same loss and gradient up to the order of the
    /// float sums.
    #[test]
    fn the_sparse_objective_is_the_dense_one() {
        let set = ModelSet::procedural();
        let models: Vec<IccModel> = icc_bench::models(&set).unwrap();
        let mut objects: Vec<IccObject> = icc_bench::objects(&set, &models).unwrap();
        // Neighbours pushed 5 cm towards each other and turned: they interpenetrate.
        for (i, o) in objects.iter_mut().enumerate() {
            let shift = if i % 2 == 0 { 0.025 } else { -0.025 };
            o.pose = Pose::from_parts(
                Translation3::from(o.pose.translation.vector + Vector3::new(shift, 0.0, 0.0)),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3 * i as f64) * o.pose.rotation,
            );
        }
        let device = Device::flex().autodiff();
        let active: Vec<usize> = (0..objects.len()).collect();
        let problem = Problem::new(&objects, &active);
        let params: Vec<f64> = objects.iter().flat_map(|o| pose_params(&o.pose)).collect();
        let configs = [
            IccConfig::default(),
            IccConfig {
                sdf_offset: 0.02,
                ..IccConfig::default()
            },
            IccConfig {
                sdf_weighting: false,
                surface_points: false,
                ..IccConfig::default()
            },
            IccConfig {
                surface_points: false,
                ..IccConfig::default()
            },
            // No point deeper than the offset: every interior weight is zero (not 0 / 0).
            IccConfig {
                sdf_offset: -1.0,
                ..IccConfig::default()
            },
        ];
        for cfg in &configs {
            assert_sparse_is_dense(&problem, &params, cfg, &device);
        }
        // Models without surface points: the reward falls back to the solid points' surface
        // weights even with `surface_points` on.
        let bare: Vec<IccModel> = objects
            .iter()
            .map(|o| IccModel {
                surface: Vec::new(),
                ..o.model.clone()
            })
            .collect();
        let bare_objects: Vec<IccObject> = objects
            .iter()
            .zip(&bare)
            .map(|(o, model)| IccObject { model, ..o.clone() })
            .collect();
        let problem = Problem::new(&bare_objects, &active);
        assert_eq!(problem.ps, 0);
        assert_sparse_is_dense(&problem, &params, &IccConfig::default(), &device);
    }

    /// An object whose solid points all lie out of its grid's reach while a surface point sits
    /// near an observed target voxel's centre: no penalty term, the reward alone, which lowers
    /// the loss below zero, as the dense form has it.
    #[test]
    fn a_reward_without_a_penalty_lowers_the_loss() {
        let on_target = Point3::new(0.002, -0.001, 0.001);
        let model = IccModel {
            points: vec![Point3::new(1.0, 0.0, 0.0)],
            sdf: vec![0.01],
            surface: vec![on_target],
        };
        let grid = GridFrame::centred(&Point3::origin(), 0.01, 16);
        let mut target = vec![false; grid.len()];
        target[grid.voxel_of(&on_target.cast()).unwrap()] = true;
        let objects = [IccObject {
            model: &model,
            pose: Pose::identity(),
            grid,
            noentry: vec![false; grid.len()],
            target,
        }];
        let problem = Problem::new(&objects, &[0]);
        let params = pose_params(&objects[0].pose);
        let (cfg, device) = (IccConfig::default(), Device::flex().autodiff());
        let (loss, grad) = problem.evaluate(&params, &cfg, &device);
        let (dense, dense_grad) = evaluate_dense(&problem, &params, &cfg, &device);
        assert!(loss < -0.1, "loss {loss}");
        assert!((loss - dense).abs() < 1e-6, "loss {loss} vs dense {dense}");
        for (g, d) in grad.iter().zip(&dense_grad) {
            assert!((g - d).abs() < 1e-5, "{grad:?} vs dense {dense_grad:?}");
        }
    }

    /// Another object is in reach of a grid exactly when its bounding sphere (radius: its
    /// farthest point from its origin) meets the box of the grid's voxel centres widened by half
    /// a voxel plus the truncation: checked 0.1 mm inside and outside that box beyond each face
    /// and beyond a corner; an object is never in reach of its own grid.
    #[test]
    fn another_object_is_in_reach_exactly_when_its_sphere_meets_the_widened_grid() {
        let r = 0.05;
        let model = IccModel {
            points: vec![
                Point3::new(r as f32, 0.0, 0.0),
                Point3::new(0.0, -0.03, 0.0),
            ],
            sdf: vec![0.0; 2],
            surface: Vec::new(),
        };
        let (pitch, dim) = (0.01, 8);
        let grid = GridFrame {
            origin: [0.1, -0.2, 0.5],
            pitch,
            dim,
        };
        let elsewhere = GridFrame {
            origin: [5.0, 5.0, 5.0],
            ..grid
        };
        let object = |grid| IccObject {
            model: &model,
            pose: Pose::identity(),
            grid,
            noentry: vec![false; dim * dim * dim],
            target: vec![false; dim * dim * dim],
        };
        let objects = [object(grid), object(elsewhere)];
        let problem = Problem::new(&objects, &[0, 1]);
        let cfg = IccConfig::default();
        let margin = (0.5 + cfg.threshold_voxels) * pitch;
        let lo = grid.origin.map(|o| o - margin);
        let hi = grid.origin.map(|o| o + (dim - 1) as f64 * pitch + margin);
        let mid: [f64; 3] = std::array::from_fn(|a| (lo[a] + hi[a]) / 2.0);
        let reaches = |c: [f64; 3]| {
            let params = [
                1.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 1.0, 0.0, 0.0, 0.0, c[0], c[1], c[2],
            ];
            let reach = problem.others_in_reach(&params, &cfg);
            assert!(
                !reach[0].contains(&0) && !reach[1].contains(&1),
                "{reach:?}"
            );
            reach[0] == [1]
        };
        for (gap, inside) in [(r - 1e-4, true), (r + 1e-4, false)] {
            for a in 0..3 {
                for beyond in [lo[a] - gap, hi[a] + gap] {
                    let mut c = mid;
                    c[a] = beyond;
                    assert_eq!(reaches(c), inside, "axis {a} at {beyond}, gap {gap}");
                }
            }
            let corner = hi.map(|h| h + gap / 3f64.sqrt());
            assert_eq!(reaches(corner), inside, "corner, gap {gap}");
        }
    }

    fn assert_sparse_is_dense(problem: &Problem, params: &[f64], cfg: &IccConfig, device: &Device) {
        let (loss, grad) = problem.evaluate(params, cfg, device);
        let (dense, dense_grad) = evaluate_dense(problem, params, cfg, device);
        assert!(
            (loss - dense).abs() <= 1e-6 * (1.0 + dense.abs()),
            "{cfg:?}: loss {loss} vs dense {dense}"
        );
        let scale = dense_grad.iter().fold(0f64, |m, g| m.max(g.abs()));
        assert!(scale > 1e-3, "{cfg:?}: the gradient vanishes");
        for (k, (g, d)) in grad.iter().zip(&dense_grad).enumerate() {
            assert!(
                (g - d).abs() <= 1e-5 * scale,
                "{cfg:?}: parameter {k}: {g} vs dense {d} (largest {scale})"
            );
        }
    }
}
