//! Refinement of all pose hypotheses of one frame (paper §3.3, §4.3): ICC jointly over the
//! objects, ICP per object on its observed depth points, or ICC then ICP.

use std::collections::HashMap;
use std::sync::Arc;

use burn::tensor::Device;
use morefusion_data::frame::Frame;
use morefusion_data::geometry::Pose;
use morefusion_data::models::ModelSet;
use morefusion_inputs::grids::{GridFrame, ObservedGrids, observed_grids};
use morefusion_inputs::sample::median;
use nalgebra::Point3;

use crate::icc::{IccConfig, IccModel, IccObject, icc};
use crate::icp::{IcpConfig, icp};

morefusion_choice::choice! {
    /// A refinement method (paper Figure 9; `--refine`, `--method`); [`Method::ALL`] is the
    /// order of the comparison tables.
    pub enum Method ("method") {
        /// The poses as given.
        None = "none",
        /// Point-to-point then point-to-plane ICP of each object alone.
        Icp = "icp",
        /// Iterative collision checking: all objects jointly (paper §3.3).
        Icc = "icc",
        /// ICC, then ICP.
        IccIcp = "icc+icp",
    }
}

/// `pose` disturbed as a network might err: each translation axis by up to `translation`
/// metres (uniform), then a rotation of `rotation_deg` about a uniformly drawn axis (camera
/// frame).
pub fn perturb(pose: &Pose, translation: f64, rotation_deg: f64, rng: &mut impl rand::Rng) -> Pose {
    use rand::RngExt;
    let d = translation;
    let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0f64),
    ));
    let t = nalgebra::Vector3::new(
        rng.random_range(-d..=d),
        rng.random_range(-d..=d),
        rng.random_range(-d..=d),
    );
    Pose::from_parts(
        nalgebra::Translation3::from(pose.translation.vector + t),
        nalgebra::UnitQuaternion::from_axis_angle(&axis, rotation_deg.to_radians()) * pose.rotation,
    )
}

/// One pose hypothesis of a frame's instance.
#[derive(Debug, Clone, Copy)]
pub struct Hypothesis {
    /// Instance id in the frame's label image.
    pub instance_id: u16,
    /// Its class.
    pub class_id: u32,
    /// The hypothesis, `T_cad2cam`.
    pub pose: Pose,
}

/// Refinement settings.
#[derive(Debug, Clone, Default)]
pub struct RefineConfig {
    /// ICC settings.
    pub icc: IccConfig,
    /// ICP settings.
    pub icp: IcpConfig,
    /// ICP iterations after ICC (the authors' evaluation: 30).
    pub icp_after_icc_iterations: Option<usize>,
}

/// ICC point sets per class, built once; a clone shares the sets built so far (a benchmark's
/// walks over a sequence build them once).
#[derive(Default, Clone)]
pub struct IccModels {
    by_class: HashMap<u32, Arc<IccModel>>,
}

impl IccModels {
    /// The point set of `class_id`, built on first use (`None` for a class not in `models`).
    pub fn get(&mut self, models: &ModelSet, class_id: u32) -> Option<&IccModel> {
        if let std::collections::hash_map::Entry::Vacant(e) = self.by_class.entry(class_id) {
            e.insert(Arc::new(IccModel::from_object(models.get(class_id)?)));
        }
        self.by_class.get(&class_id).map(|m| &**m)
    }
}

/// Observed camera-frame points of instance `id`.
fn observed_points(
    frame: &Frame,
    cloud: &morefusion_data::geometry::OrganizedCloud,
    id: u16,
) -> Vec<[f32; 3]> {
    let w = frame.width();
    (0..frame.label.len())
        .filter(|&i| frame.label[i] == id)
        .filter_map(|i| cloud.get(i as u32 % w, i as u32 / w))
        .map(|p| [p.x, p.y, p.z])
        .collect()
}

/// Largest distance (metres) from a hypothesis' translation to the centroid of an instance's
/// observed points for [`assign_instances`] to give it that instance: an object's origin lies
/// within its extent of its visible surface, and YCB objects are under 0.3 m across.
pub const MAX_ASSIGN_DISTANCE_M: f64 = 0.15;

/// Which instance of the frame each class-level hypothesis `(class_id, pose, score)` is of,
/// for results that name no instance (a BOP results CSV names only the object id): among the
/// frame's labelled instances of that class, the one whose observed points' centroid is
/// nearest the hypothesis' translation, within [`MAX_ASSIGN_DISTANCE_M`]; hypotheses are taken
/// by descending score and an instance is given once. Uses the label image and depth only,
/// not the ground-truth poses.
pub fn assign_instances(frame: &Frame, hyps: &[(u32, Pose, f64)]) -> Vec<Option<u16>> {
    let cloud = frame.cloud();
    let centroids: Vec<(u16, u32, nalgebra::Vector3<f64>)> = frame
        .instances
        .iter()
        .filter(|i| i.class_id > 0)
        .filter_map(|i| {
            let pts = observed_points(frame, &cloud, i.id);
            if pts.is_empty() {
                return None;
            }
            let sum = pts.iter().fold(nalgebra::Vector3::zeros(), |s, p| {
                s + nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
            });
            Some((i.id, i.class_id, sum / pts.len() as f64))
        })
        .collect();
    let mut order: Vec<usize> = (0..hyps.len()).collect();
    order.sort_by(|&a, &b| hyps[b].2.total_cmp(&hyps[a].2));
    let mut taken = vec![false; centroids.len()];
    let mut out = vec![None; hyps.len()];
    for k in order {
        let (class, pose, _) = &hyps[k];
        let best = centroids
            .iter()
            .enumerate()
            .filter(|(j, c)| !taken[*j] && c.1 == *class)
            .map(|(j, c)| (j, (c.2 - pose.translation.vector).norm()))
            .filter(|&(_, d)| d <= MAX_ASSIGN_DISTANCE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((j, _)) = best {
            taken[j] = true;
            out[k] = Some(centroids[j].0);
        }
    }
    out
}

/// Gives an object's ICC grid frame and observed grids (e.g. from a fused map) instead of the
/// single view's.
pub type GridSource<'a> = &'a dyn Fn(&Hypothesis) -> Option<(GridFrame, ObservedGrids)>;

/// Refines the hypotheses of one frame with `method`; returns one pose per hypothesis (the
/// input pose where refinement was not possible) and warnings.
pub fn refine_frame(
    frame: &Frame,
    hypotheses: &[Hypothesis],
    models: &ModelSet,
    icc_models: &mut IccModels,
    method: Method,
    cfg: &RefineConfig,
    device: &Device,
) -> (Vec<Pose>, Vec<String>) {
    refine_frame_with(
        frame, hypotheses, models, icc_models, method, cfg, device, None,
    )
}

/// [`refine_frame`] with the ICC grids from `grids` when given.
#[allow(clippy::too_many_arguments)]
pub fn refine_frame_with(
    frame: &Frame,
    hypotheses: &[Hypothesis],
    models: &ModelSet,
    icc_models: &mut IccModels,
    method: Method,
    cfg: &RefineConfig,
    device: &Device,
    grids: Option<GridSource>,
) -> (Vec<Pose>, Vec<String>) {
    let mut poses: Vec<Pose> = hypotheses.iter().map(|h| h.pose).collect();
    let mut warnings = Vec::new();
    if method == Method::None || hypotheses.is_empty() {
        return (poses, warnings);
    }
    let cloud = frame.cloud();
    let observed: Vec<Vec<[f32; 3]>> = hypotheses
        .iter()
        .map(|h| observed_points(frame, &cloud, h.instance_id))
        .collect();
    if matches!(method, Method::Icc | Method::IccIcp) {
        // Make sure every class's point set exists before borrowing them together.
        for h in hypotheses {
            let _ = icc_models.get(models, h.class_id);
        }
        let mut objects = Vec::new();
        let mut slots = Vec::new();
        for (k, h) in hypotheses.iter().enumerate() {
            let (Some(model), Some(icc_model), Some(centre)) = (
                models.get(h.class_id),
                icc_models.by_class.get(&h.class_id).map(|m| &**m),
                median(&observed[k]),
            ) else {
                warnings.push(format!(
                    "instance {}: no model or no observed points; not refined by ICC",
                    h.instance_id
                ));
                continue;
            };
            let (grid, g) = match grids.and_then(|f| f(h)) {
                Some(x) => x,
                None => {
                    let grid = GridFrame::centred(
                        &centre,
                        model.pitch(),
                        morefusion_data::models::GRID_DIM,
                    );
                    let g = observed_grids(frame, &cloud, h.instance_id, &grid);
                    (grid, g)
                }
            };
            objects.push(IccObject {
                model: icc_model,
                pose: h.pose,
                grid,
                noentry: (0..grid.len())
                    .map(|i| g.nontarget[i] || g.free[i])
                    .collect(),
                target: g.target,
            });
            slots.push(k);
        }
        match icc(&objects, &cfg.icc, device) {
            Ok(r) => {
                warnings.extend(r.warnings);
                for (j, &k) in slots.iter().enumerate() {
                    poses[k] = r.poses[j];
                }
            }
            Err(e) => warnings.push(format!("ICC: {e}")),
        }
    }
    if matches!(method, Method::Icp | Method::IccIcp) {
        let icp_cfg = match (method, cfg.icp_after_icc_iterations) {
            (Method::IccIcp, Some(n)) => IcpConfig {
                max_iterations: n,
                ..cfg.icp
            },
            _ => cfg.icp,
        };
        for (k, h) in hypotheses.iter().enumerate() {
            let Some(model) = models.get(h.class_id) else {
                continue;
            };
            let obs: Vec<Point3<f64>> = observed[k]
                .iter()
                .map(|p| Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect();
            let pts: Vec<Point3<f64>> = model.points.iter().map(|p| p.cast()).collect();
            match icp(&obs, &pts, &poses[k], &icp_cfg) {
                Ok(p) => poses[k] = p,
                Err(e) => warnings.push(format!("instance {}: ICP: {e}", h.instance_id)),
            }
        }
    }
    (poses, warnings)
}
