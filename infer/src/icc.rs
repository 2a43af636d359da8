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

use burn::tensor::Device;
use morefusion_data::geometry::Pose;
use morefusion_data::models::ObjectModel;
use morefusion_inputs::grids::GridFrame;
use morefusion_model::occupancy_voxelize::DEFAULT_THRESHOLD_VOXELS;
use nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[cfg(test)]
mod dense_reference;
mod loss;
mod minimise;

use loss::Problem;
use minimise::{PARAMS_PER_OBJECT, learning_rates, minimise};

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
        let sdf = points
            .par_iter()
            .map(|p| model.signed_distance(p))
            .collect();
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

fn pose_params(p: &Pose) -> [f64; PARAMS_PER_OBJECT] {
    let q = p.rotation.quaternion();
    let t = p.translation.vector;
    [q.w, q.i, q.j, q.k, t.x, t.y, t.z]
}

fn params_pose(v: &[f64]) -> Pose {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(v[0], v[1], v[2], v[3]));
    Pose::from_parts(Translation3::new(v[4], v[5], v[6]), q)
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
    let problem = Problem::new(objects, &active);
    let params: Vec<f64> = active
        .iter()
        .flat_map(|&k| pose_params(&objects[k].pose))
        .collect();
    let lr = learning_rates(active.len(), cfg);
    let run = minimise(params, &lr, cfg, |p| problem.evaluate(p, cfg, device));
    warnings.extend(run.warnings);
    for (slot, &k) in active.iter().enumerate() {
        let pose = params_pose(&run.params[slot * PARAMS_PER_OBJECT..][..PARAMS_PER_OBJECT]);
        if pose.to_homogeneous().iter().all(|v| v.is_finite()) {
            poses[k] = pose;
            refined[k] = true;
        }
    }
    Ok(IccResult {
        poses,
        refined,
        warnings,
        iterations: run.iterations,
        losses: run.losses,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The parameter layout `[w, x, y, z, tx, ty, tz]`, and back.
    #[test]
    fn pose_parameters_are_the_quaternion_then_the_translation() {
        let q = UnitQuaternion::from_quaternion(Quaternion::new(0.5, 0.5, -0.5, 0.5));
        let pose = Pose::from_parts(Translation3::new(0.1, -0.2, 0.7), q);
        let v = pose_params(&pose);
        let want = [0.5, 0.5, -0.5, 0.5, 0.1, -0.2, 0.7];
        for (got, want) in v.iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{v:?}");
        }
        let back = params_pose(&v);
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-9);
    }
}
