//! Iterative Collision Check (paper §3.3, eqs. 4-9; notes §3.1-3.6): all objects' poses are
//! refined jointly by gradient descent so that each object's occupancy (its volumetric model
//! points voxelised differentiably, eqs. 4-6) leaves the impenetrable space of its grid (other
//! objects' hypotheses, observed other surfaces and observed free space) and covers its own
//! observed surface.
//!
//! Loss (notes §3.5, pooled over objects; the paper's eqs. 7-9 with the authors' weighting):
//! `L = sum_i sum_v I_i(v) X_i(v) / sum_i sum_v I_i(v) - sum_i sum_v S_i(v) T_i(v) / sum_i sum_v T_i(v)`
//! with `I_i` the interior-weighted and `S_i` the surface-weighted self occupancy, `X_i =
//! max(no-entry_i, interior-weighted occupancy of the other objects in grid i)` and `T_i` the
//! observed target voxels. Without the signed-distance weighting `I = S = O` (the paper's text).
//!
//! Parameters per object: an unnormalised quaternion (w, x, y, z) and a translation, camera
//! frame, updated by Adam (0.01 and 0.001) on gradients from Burn autodiff.

use burn::tensor::{Device, Int, Tensor, TensorData};
use morefusion_data::geometry::Pose;
use morefusion_data::models::ObjectModel;
use morefusion_inputs::grids::GridFrame;
use morefusion_model::occupancy_voxelize::{
    DEFAULT_THRESHOLD_VOXELS, NO_POINT, occupancy_voxelize, occupancy_voxelize_nearest,
};
use morefusion_model::quaternion::quaternion_to_matrix;
use nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Settings of the refinement; defaults are the authors' (notes §3.3-3.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IccConfig {
    /// Adam iterations at most.
    pub max_iterations: usize,
    /// Adam step of the quaternion parameters.
    pub lr_quaternion: f64,
    /// Adam step of the translations, metres.
    pub lr_translation: f64,
    /// Truncation `delta_t` of eq. 5, voxels.
    pub threshold_voxels: f64,
    /// Weight the penalty by interior depth and the reward by closeness to the surface
    /// (the authors' code); `false` uses the uniform occupancy of the paper's equations.
    pub sdf_weighting: bool,
    /// Added to the signed distances before weighting, metres (ROS: 0, example script: 0.02).
    pub sdf_offset: f64,
    /// Reward with the occupancy of the model's surface points instead of the surface-weighted
    /// occupancy of its solid points. The solid voxel centres lie up to a voxel inside the
    /// surface, which moves the authors' optimum about a voxel towards the camera (measured on
    /// a rendered box: loss minimum 6-8 mm off with solid points, at the true pose with surface
    /// points).
    pub surface_points: bool,
    /// Early stop: over the last `window` iterations the loss changed by less than `tolerance`
    /// each, `passes` times in a row. The authors use a tolerance of 0.009; measured here it
    /// stops two interpenetrating boxes after 18 iterations with 4 of 14.5 mm of penetration
    /// left (none left after 30), so the default is 0.001.
    pub early_stop_window: usize,
    /// See `early_stop_window`.
    pub early_stop_tolerance: f64,
    /// See `early_stop_window`.
    pub early_stop_passes: usize,
}

impl Default for IccConfig {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            lr_quaternion: 0.01,
            lr_translation: 0.001,
            threshold_voxels: DEFAULT_THRESHOLD_VOXELS,
            sdf_weighting: true,
            sdf_offset: 0.0,
            surface_points: true,
            early_stop_window: 10,
            early_stop_tolerance: 0.001,
            early_stop_passes: 3,
        }
    }
}

/// The volumetric point set of a class with signed distances (notes §3.2): solid voxel centres
/// at the class pitch, CAD frame, distance positive inside.
#[derive(Debug, Clone)]
pub struct IccModel {
    /// Solid voxel centres, CAD frame, metres.
    pub points: Vec<Point3<f32>>,
    /// Signed distance of each point to the surface, metres, positive inside.
    pub sdf: Vec<f32>,
    /// Points on the surface (the evaluation points thinned to half a voxel), for the reward
    /// when [`IccConfig::surface_points`] is set.
    pub surface: Vec<Point3<f32>>,
}

impl IccModel {
    /// The point set of `model` (its solid's cell points and their signed distances).
    pub fn from_object(model: &ObjectModel) -> Self {
        let points = model.icc_points();
        let sdf = points.iter().map(|p| model.signed_distance(p)).collect();
        let on_surface: Vec<Point3<f64>> = model.points.iter().map(|p| p.cast()).collect();
        let surface = crate::icp::voxel_downsample(&on_surface, model.pitch() / 2.0)
            .iter()
            .map(|p| p.cast())
            .collect();
        Self {
            points,
            sdf,
            surface,
        }
    }
}

/// One object of the scene to refine.
#[derive(Debug, Clone)]
pub struct IccObject<'a> {
    /// Its class's point set.
    pub model: &'a IccModel,
    /// Initial hypothesis `T_cad2cam`.
    pub pose: Pose,
    /// This object's grid (the one its occupancy and observations live in).
    pub grid: GridFrame,
    /// Observed voxels of this object's own surface, `grid.len()` of them.
    pub target: Vec<bool>,
    /// Observed no-entry voxels (other surfaces, free space), `grid.len()` of them.
    pub noentry: Vec<bool>,
}

/// What the refinement did.
#[derive(Debug, Clone)]
pub struct IccResult {
    /// Refined poses, in input order (unrefined objects keep their input pose).
    pub poses: Vec<Pose>,
    /// Whether each object took part.
    pub refined: Vec<bool>,
    /// Why objects were left out.
    pub warnings: Vec<String>,
    /// Iterations run.
    pub iterations: usize,
    /// Loss per iteration (before each update).
    pub losses: Vec<f64>,
}

/// Errors that stop the whole refinement.
#[derive(Debug, thiserror::Error)]
pub enum IccError {
    /// An object's grid of another size than its companion grid.
    #[error("object {index}: grid has {got} voxels but its {what} grid has {expected}")]
    GridSize {
        /// The object, in input order.
        index: usize,
        /// Which companion grid.
        what: &'static str,
        /// Voxels of its grid.
        got: usize,
        /// Voxels of the companion grid.
        expected: usize,
    },
}

/// Hand-rolled Adam over the flat parameter vector (two learning rates).
struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Adam {
    const B1: f64 = 0.9;
    const B2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    fn step(&mut self, params: &mut [f64], grads: &[f64], lr: &[f64]) {
        self.t += 1;
        let (c1, c2) = (1.0 - Self::B1.powi(self.t), 1.0 - Self::B2.powi(self.t));
        for i in 0..params.len() {
            let g = grads[i];
            self.m[i] = Self::B1 * self.m[i] + (1.0 - Self::B1) * g;
            self.v[i] = Self::B2 * self.v[i] + (1.0 - Self::B2) * g * g;
            let (mh, vh) = (self.m[i] / c1, self.v[i] / c2);
            params[i] -= lr[i] * mh / (vh.sqrt() + Self::EPS);
        }
    }
}

fn pose_params(p: &Pose) -> [f64; 7] {
    let q = p.rotation.quaternion();
    let t = p.translation.vector;
    [q.w, q.i, q.j, q.k, t.x, t.y, t.z]
}

fn params_pose(v: &[f64]) -> Pose {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(v[0], v[1], v[2], v[3]));
    Pose::from_parts(Translation3::new(v[4], v[5], v[6]), q)
}

/// The ICC loss of the current parameters and its gradient per parameter.
struct Problem {
    /// Number of objects taking part, their point counts padded to `p`.
    n: usize,
    p: usize,
    dim: usize,
    /// CAD-frame points `[n, p, 3]` (padding repeats the first point).
    points: Vec<f32>,
    /// Signed distance per (object, point), padding copies.
    sdf: Vec<f32>,
    /// Largest distance of an object's points from its CAD origin, metres.
    radius: Vec<f64>,
    /// Surface points `[n, ps, 3]` (padding repeats the first), `ps` per object.
    surface: Vec<f32>,
    ps: usize,
    origins: Vec<[f64; 3]>,
    pitches: Vec<f64>,
    /// `[n, dim^3]` as f32 0/1.
    target: Vec<f32>,
    noentry: Vec<f32>,
    target_total: f64,
}

impl Problem {
    /// Interior and surface weights per voxel from the nearest points' signed distances
    /// (notes §3.3): `w_in = max(sdf + offset, 0) / max_grid`, `w_surf = 1 - w_in` where a point
    /// is near, 0 elsewhere. `point_sdf(g, k)` is the distance of point `k` of grid `g`'s list.
    fn weights(
        &self,
        nearest: &[u32],
        grids: usize,
        cfg: &IccConfig,
        point_sdf: impl Fn(usize, usize) -> f32,
    ) -> (Vec<f32>, Vec<f32>) {
        let cells = self.dim * self.dim * self.dim;
        let mut w_in = vec![0f32; grids * cells];
        let mut w_surf = vec![0f32; grids * cells];
        for g in 0..grids {
            let range = g * cells..(g + 1) * cells;
            let mut max = 0f32;
            for v in range.clone() {
                if nearest[v] != NO_POINT {
                    let s = (point_sdf(g, nearest[v] as usize) + cfg.sdf_offset as f32).max(0.0);
                    w_in[v] = s;
                    max = max.max(s);
                }
            }
            for v in range {
                if nearest[v] == NO_POINT {
                    continue;
                }
                if max > 0.0 {
                    w_in[v] /= max;
                }
                w_surf[v] = 1.0 - w_in[v];
            }
        }
        (w_in, w_surf)
    }

    /// Loss and gradient at `params` (`[n * 7]`): paper §3.3's `L_c+ - L_c-`, each object's
    /// occupied space against the impenetrable grid (the others' occupancy and the no-entry
    /// space), minus its intersection with the observed surface (the target grid).
    fn evaluate(&self, params: &[f64], cfg: &IccConfig, device: &Device) -> (f64, Vec<f64>) {
        let (n, p, dim) = (self.n, self.p, self.dim);
        let cells = dim * dim * dim;
        let f32v = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let q_leaf: Vec<f64> = (0..n)
            .flat_map(|i| params[i * 7..i * 7 + 4].to_vec())
            .collect();
        let t_leaf: Vec<f64> = (0..n)
            .flat_map(|i| params[i * 7 + 4..i * 7 + 7].to_vec())
            .collect();
        let q =
            Tensor::<2>::from_data(TensorData::new(f32v(&q_leaf), [n, 4]), device).require_grad();
        let t =
            Tensor::<2>::from_data(TensorData::new(f32v(&t_leaf), [n, 3]), device).require_grad();
        let rot = quaternion_to_matrix(q.clone()); // [n, 3, 3]
        let pts = Tensor::<3>::from_data(TensorData::new(self.points.clone(), [n, p, 3]), device);
        // Camera-frame points of every object: x R^T + t, [n, p, 3].
        let rot_t = rot.swap_dims(1, 2);
        let world = pts.matmul(rot_t.clone()) + t.clone().reshape([n, 1, 3]);
        let origins: Vec<f32> = self.origins.iter().flatten().map(|&v| v as f32).collect();
        let origins = Tensor::<2>::from_data(TensorData::new(origins, [n, 3]), device);
        let inv_pitch: Vec<f32> = self.pitches.iter().map(|&v| 1.0 / v as f32).collect();
        let inv_pitch = Tensor::<1>::from_data(TensorData::new(inv_pitch, [n]), device);
        // Own grids: object i's points in grid i.
        let origins_own = origins.clone().reshape([n, 1, 3]);
        let inv_pitch_own = inv_pitch.clone().reshape([n, 1, 1]);
        let own = (world.clone() - origins_own.clone()) * inv_pitch_own.clone();
        let (occ, nearest) = occupancy_voxelize_nearest(own, dim, cfg.threshold_voxels);
        let occ = occ.reshape([n, cells]);
        let lists = self.others_in_reach(params, cfg);
        let (occ_o, nearest_o) =
            self.others_occupancy(world, &lists, origins, inv_pitch, cfg, device);
        let constant = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [n, cells]), device);
        let (interior, surface, other_interior) = if cfg.sdf_weighting {
            let (w_in, w_surf) = self.weights(&nearest, n, cfg, |g, k| self.sdf[g * p + k]);
            // The other objects' occupancy is interior-weighted without the offset (notes §3.4).
            let no_offset = IccConfig {
                sdf_offset: 0.0,
                ..cfg.clone()
            };
            let (w_in_o, _) = self.weights(&nearest_o, n, &no_offset, |g, k| self.sdf[lists[g][k]]);
            (
                occ.clone() * constant(w_in),
                occ * constant(w_surf),
                occ_o * constant(w_in_o),
            )
        } else {
            (occ.clone(), occ, occ_o)
        };
        let surface = if cfg.surface_points && self.ps > 0 {
            let sp = Tensor::<3>::from_data(
                TensorData::new(self.surface.clone(), [n, self.ps, 3]),
                device,
            );
            let sw = sp.matmul(rot_t) + t.clone().reshape([n, 1, 3]);
            let sv = (sw - origins_own) * inv_pitch_own;
            occupancy_voxelize(sv, dim, cfg.threshold_voxels).reshape([n, cells])
        } else {
            surface
        };
        let noentry = constant(self.noentry.clone());
        let target = constant(self.target.clone());
        // X_i = max(no-entry, other objects' occupancy).
        let impenetrable = other_interior.max_pair(noentry);
        let interior_total = interior.clone().sum().add_scalar(1e-9);
        let penalty = (interior * impenetrable).sum() / interior_total;
        let loss = if self.target_total > 0.0 {
            penalty - (surface * target).sum().div_scalar(self.target_total)
        } else {
            penalty
        };
        let value: f32 = loss.clone().into_scalar();
        if !loss.is_tracked() {
            // No point of any object reaches any grid (a pose tens of centimetres from its
            // object): the loss is a constant and every gradient zero.
            return (value as f64, vec![0.0; n * 7]);
        }
        (value as f64, gradient(loss, &q, &t, n))
    }

    /// Per grid `i`, the point indices (into the `[n * p]` list) of the other objects whose
    /// bounding sphere at `params` reaches the grid, plus the truncation.
    fn others_in_reach(&self, params: &[f64], cfg: &IccConfig) -> Vec<Vec<usize>> {
        let (n, p, dim) = (self.n, self.p, self.dim);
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
                    .flat_map(|j| (j * p..(j + 1) * p).collect::<Vec<_>>())
                    .collect()
            })
            .collect()
    }

    /// The other objects' occupancy of each grid `[n, cells]` and each voxel's nearest point
    /// (an index into that grid's list): the camera-frame points `world` `[n, p, 3]` of each
    /// grid's `lists`, gathered and padded with a NaN row (skipped by the voxelisation).
    fn others_occupancy(
        &self,
        world: Tensor<3>,
        lists: &[Vec<usize>],
        origins: Tensor<2>,
        inv_pitch: Tensor<1>,
        cfg: &IccConfig,
        device: &Device,
    ) -> (Tensor<2>, Vec<u32>) {
        let (n, p, dim) = (self.n, self.p, self.dim);
        let cells = dim * dim * dim;
        let m = lists.iter().map(Vec::len).max().unwrap_or(0);
        if m == 0 {
            return (
                Tensor::<2>::zeros([n, cells], device),
                vec![NO_POINT; n * cells],
            );
        }
        let pad = n * p; // index of the NaN row
        let idx: Vec<i64> = lists
            .iter()
            .flat_map(|l| (0..m).map(move |k| l.get(k).copied().unwrap_or(pad) as i64))
            .collect();
        let nan = Tensor::<2>::from_data(TensorData::new(vec![f32::NAN; 3], [1, 3]), device);
        let ext = Tensor::cat(vec![world.reshape([n * p, 3]), nan], 0);
        let gathered = ext
            .select(
                0,
                Tensor::<1, Int>::from_data(TensorData::new(idx, [n * m]), device),
            )
            .reshape([n, m, 3]);
        let others = (gathered - origins.reshape([n, 1, 3])) * inv_pitch.reshape([n, 1, 1]);
        let (o, near) = occupancy_voxelize_nearest(others, dim, cfg.threshold_voxels);
        (o.reshape([n, cells]), near)
    }
}

/// The gradient of `loss` per parameter, `[n * 7]` (each object's quaternion `[w, x, y, z]`
/// then translation); a leaf the loss does not reach gets zeros.
fn gradient(loss: Tensor<1>, q: &Tensor<2>, t: &Tensor<2>, n: usize) -> Vec<f64> {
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
    let gq = host(q.grad(&grads), n * 4);
    let gt = host(t.grad(&grads), n * 3);
    let mut grad = vec![0.0; n * 7];
    for i in 0..n {
        grad[i * 7..i * 7 + 4].copy_from_slice(&gq[i * 4..i * 4 + 4]);
        grad[i * 7 + 4..i * 7 + 7].copy_from_slice(&gt[i * 3..i * 3 + 3]);
    }
    grad
}

impl Problem {
    /// The problem of the objects `active` (indices into `objects`), their point sets padded to
    /// the largest.
    fn new(objects: &[IccObject], active: &[usize]) -> Self {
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
            target.extend(o.target.iter().map(|&b| b as u8 as f32));
            noentry.extend(o.noentry.iter().map(|&b| b as u8 as f32));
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
            target_total: target.iter().map(|&v| v as f64).sum(),
            target,
            noentry,
        }
    }
}

/// The ICC loss (eqs. 4-9) of `objects` at their current poses and its gradient, per object
/// `[w, x, y, z, tx, ty, tz]` (the parameters [`icc`] optimises), from Burn's autodiff on
/// `device` (an autodiff device). Every object takes part. For inspection and gradient checks.
pub fn icc_objective(objects: &[IccObject], cfg: &IccConfig, device: &Device) -> (f64, Vec<f64>) {
    let active: Vec<usize> = (0..objects.len()).collect();
    let params: Vec<f64> = objects.iter().flat_map(|o| pose_params(&o.pose)).collect();
    Problem::new(objects, &active).evaluate(&params, cfg, device)
}

/// Refines all objects jointly. `device` must be an autodiff device (e.g.
/// `Device::flex().autodiff()`). Objects with a non-finite pose or no model points are left as
/// they are, with a warning; grids of the wrong size are an error.
pub fn icc(objects: &[IccObject], cfg: &IccConfig, device: &Device) -> Result<IccResult, IccError> {
    let mut warnings = Vec::new();
    let mut active = Vec::new();
    for (k, o) in objects.iter().enumerate() {
        let expected = o.grid.len();
        for (what, g) in [("target", &o.target), ("no-entry", &o.noentry)] {
            if g.len() != expected {
                return Err(IccError::GridSize {
                    index: k,
                    what,
                    got: expected,
                    expected: g.len(),
                });
            }
        }
        if !o.pose.to_homogeneous().iter().all(|v| v.is_finite()) {
            warnings.push(format!(
                "object {k}: the initial pose is not finite; left unrefined"
            ));
        } else if o.model.points.is_empty() {
            warnings.push(format!("object {k}: no model points; left unrefined"));
        } else if objects.iter().any(|x| x.grid.dim != o.grid.dim) {
            warnings.push(format!(
                "object {k}: grids of different sizes; left unrefined"
            ));
        } else {
            active.push(k);
        }
    }
    let mut poses: Vec<Pose> = objects.iter().map(|o| o.pose).collect();
    let mut refined = vec![false; objects.len()];
    if active.is_empty() {
        return Ok(IccResult {
            poses,
            refined,
            warnings,
            iterations: 0,
            losses: Vec::new(),
        });
    }
    let n = active.len();
    let problem = Problem::new(objects, &active);
    let mut params: Vec<f64> = active
        .iter()
        .flat_map(|&k| pose_params(&objects[k].pose))
        .collect();
    let lr: Vec<f64> = (0..n * 7)
        .map(|i| {
            if i % 7 < 4 {
                cfg.lr_quaternion
            } else {
                cfg.lr_translation
            }
        })
        .collect();
    let mut adam = Adam {
        m: vec![0.0; n * 7],
        v: vec![0.0; n * 7],
        t: 0,
    };
    let mut losses: Vec<f64> = Vec::new();
    let mut deltas: Vec<f64> = Vec::new();
    let mut passes = 0;
    let mut best = params.clone();
    let mut iterations = 0;
    let mut diverged = false;
    for _ in 0..cfg.max_iterations {
        let (loss, grad) = problem.evaluate(&params, cfg, device);
        if !loss.is_finite() || grad.iter().any(|g| !g.is_finite()) {
            warnings.push(format!(
                "iteration {iterations}: non-finite loss or gradient; stopped at the last finite poses"
            ));
            diverged = true;
            break;
        }
        best.clone_from(&params);
        if let Some(&prev) = losses.last() {
            deltas.push((loss - prev).abs());
            if deltas.len() > cfg.early_stop_window {
                deltas.remove(0);
            }
        }
        losses.push(loss);
        if deltas.len() == cfg.early_stop_window
            && deltas.iter().all(|&d| d < cfg.early_stop_tolerance)
        {
            passes += 1;
            if passes >= cfg.early_stop_passes {
                break;
            }
        } else {
            passes = 0;
        }
        adam.step(&mut params, &grad, &lr);
        iterations += 1;
    }
    // Unless the last parameters gave a non-finite loss, they are the result.
    if !diverged && params.iter().all(|v| v.is_finite()) {
        best = params;
    }
    for (slot, &k) in active.iter().enumerate() {
        let pose = params_pose(&best[slot * 7..slot * 7 + 7]);
        if pose.to_homogeneous().iter().all(|v| v.is_finite()) {
            poses[k] = pose;
            refined[k] = true;
        }
    }
    Ok(IccResult {
        poses,
        refined,
        warnings,
        iterations,
        losses,
    })
}
