//! ICP, point-to-point (Besl & McKay 1992, closed-form step of Arun et al. 1987) or
//! point-to-plane (Chen & Medioni 1992), between an
//! object's observed depth points and its model points, as the authors' ICPRegistration
//! (notes §3.8): the observed points voxel-downsampled at 1 cm, correspondences gated at 2 cm,
//! nearest neighbours by k-d tree (kiddo). Unlike the authors, the model points are not
//! downsampled: averaging them per 1 cm cell mixes opposite surfaces of thin parts (walls,
//! handles) and biases the fit by millimetres. Usable alone or after ICC.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use morefusion_data::geometry::Pose;
use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::collections::HashMap;

/// ICP settings; defaults are the authors'.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpConfig {
    /// Voxel size of the downsampling, metres.
    pub voxel: f64,
    /// Largest correspondence distance, metres.
    pub max_distance: f64,
    /// Iterations at most.
    pub max_iterations: usize,
    /// Stop when an iteration moves the pose by less than this (metres, and radians).
    pub tolerance: f64,
    /// Point-to-point or point-to-plane.
    pub metric: IcpMetric,
}

/// What each iteration minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IcpMetric {
    /// Squared distances between matched points (the authors' choice).
    PointToPoint,
    /// Squared distances along the model's surface normal at the match (Chen & Medioni 1992):
    /// slides less on flat faces. Normals from the 10 nearest model points (PCA).
    PointToPlane,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            voxel: 0.01,
            max_distance: 0.02,
            max_iterations: 100,
            tolerance: 1e-6,
            metric: IcpMetric::PointToPoint,
        }
    }
}

/// Unit normals of a point set by PCA of each point's `k` nearest neighbours.
fn pca_normals(
    points: &[Point3<f64>],
    tree: &ImmutableKdTree<f64, 3>,
    k: usize,
) -> Vec<Vector3<f64>> {
    let k = std::num::NonZero::new(k.min(points.len()).max(1)).expect("k >= 1");
    points
        .iter()
        .map(|p| {
            let nn = tree
                .query(&[p.x, p.y, p.z])
                .nearest_n::<SquaredEuclidean<f64>>(k)
                .execute();
            let c = nn
                .iter()
                .fold(Vector3::zeros(), |s, r| s + points[r.item as usize].coords)
                / nn.len() as f64;
            let mut cov = Matrix3::zeros();
            for r in &nn {
                let d = points[r.item as usize].coords - c;
                cov += d * d.transpose();
            }
            let eig = cov.symmetric_eigen();
            eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned()
        })
        .collect()
}

/// Normal equations of the point-to-plane step: sum w ((R a + t - b) . n)^2, linearised in the
/// rotation (R a ~ a + w x a), in x = (rotation vector, translation).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct PlaneSystem {
    ata: nalgebra::Matrix6<f64>,
    atb: nalgebra::Vector6<f64>,
}

impl PlaneSystem {
    pub(crate) fn add(&mut self, a: &Point3<f64>, b: &Point3<f64>, n: &Vector3<f64>, w: f64) {
        let c = a.coords.cross(n);
        let row = nalgebra::Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
        self.ata += w * row * row.transpose();
        self.atb += w * row * (b - a).dot(n);
    }

    pub(crate) fn merge(mut self, other: Self) -> Self {
        self.ata += other.ata;
        self.atb += other.atb;
        self
    }

    /// The small rigid motion; `None` for degenerate geometry (e.g. a single plane).
    pub(crate) fn solve(&self) -> Option<Pose> {
        let x = self.ata.cholesky()?.solve(&self.atb);
        let rot = UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2]));
        Some(Pose::from_parts(Translation3::new(x[3], x[4], x[5]), rot))
    }
}

/// The small rigid motion minimising sum ((R a_i + t - b_i) . n_i)^2 (see [`PlaneSystem`]).
fn point_to_plane_step(a: &[Point3<f64>], b: &[Point3<f64>], n: &[Vector3<f64>]) -> Option<Pose> {
    let mut sys = PlaneSystem::default();
    for ((p, q), nv) in a.iter().zip(b).zip(n) {
        sys.add(p, q, nv, 1.0);
    }
    sys.solve()
}

/// Why ICP could not refine a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IcpError {
    /// Fewer than 3 points on either side.
    #[error("ICP needs at least 3 observed and 3 model points (got {observed} and {model})")]
    TooFewPoints {
        /// Observed points.
        observed: usize,
        /// Model points.
        model: usize,
    },
    /// A NaN or infinite initial pose.
    #[error("the initial pose is not finite")]
    NonFinitePose,
}

/// One point per `voxel`-sized cell: the input point nearest the cell's mean (a real surface
/// point; the mean itself falls inside the surface at edges and on curved parts).
pub fn voxel_downsample(points: &[Point3<f64>], voxel: f64) -> Vec<Point3<f64>> {
    let finite = || {
        points
            .iter()
            .filter(|p| p.coords.iter().all(|v| v.is_finite()))
    };
    let key = |p: &Point3<f64>| [0, 1, 2].map(|k| (p[k] / voxel).floor() as i64);
    let mut cells: HashMap<[i64; 3], (Vector3<f64>, usize)> = HashMap::new();
    for p in finite() {
        let e = cells.entry(key(p)).or_insert((Vector3::zeros(), 0));
        e.0 += p.coords;
        e.1 += 1;
    }
    let mut chosen: HashMap<[i64; 3], (f64, Point3<f64>)> = HashMap::new();
    for p in finite() {
        let k = key(p);
        let (s, n) = cells[&k];
        let d = (p.coords - s / n as f64).norm_squared();
        match chosen.get(&k) {
            Some(&(bd, _)) if bd <= d => {}
            _ => {
                chosen.insert(k, (d, *p));
            }
        }
    }
    let mut out: Vec<([i64; 3], Point3<f64>)> =
        chosen.into_iter().map(|(k, (_, p))| (k, p)).collect();
    out.sort_by_key(|(k, _)| *k); // deterministic order
    out.into_iter().map(|(_, p)| p).collect()
}

/// The rigid transform minimising sum |R a_i + t - b_i|^2 (Arun et al.).
fn best_fit(a: &[Point3<f64>], b: &[Point3<f64>]) -> Pose {
    let n = a.len() as f64;
    let ca = a.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let cb = b.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p.coords - ca) * (q.coords - cb).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cb - rot * ca;
    Pose::from_parts(Translation3::from(t), rot)
}

/// Refines `cad_to_cam` so the model points (CAD frame) fit the observed points (camera frame).
pub fn icp(
    observed: &[Point3<f64>],
    model: &[Point3<f64>],
    cad_to_cam: &Pose,
    cfg: &IcpConfig,
) -> Result<Pose, IcpError> {
    if !cad_to_cam.to_homogeneous().iter().all(|v| v.is_finite()) {
        return Err(IcpError::NonFinitePose);
    }
    let src = voxel_downsample(observed, cfg.voxel);
    let dst: Vec<Point3<f64>> = model
        .iter()
        .copied()
        .filter(|p| p.coords.iter().all(|v| v.is_finite()))
        .collect();
    if src.len() < 3 || dst.len() < 3 {
        return Err(IcpError::TooFewPoints {
            observed: src.len(),
            model: dst.len(),
        });
    }
    let tree_pts: Vec<[f64; 3]> = dst.iter().map(|p| [p.x, p.y, p.z]).collect();
    let tree =
        ImmutableKdTree::<f64, 3>::new_from_slice(&tree_pts).expect("non-empty model points");
    let normals = match cfg.metric {
        IcpMetric::PointToPlane => pca_normals(&dst, &tree, 10),
        IcpMetric::PointToPoint => Vec::new(),
    };
    // Work in the CAD frame: T = cam -> cad, starting at the inverse of the hypothesis.
    let mut cam_to_cad = cad_to_cam.inverse();
    let gate = cfg.max_distance * cfg.max_distance;
    for _ in 0..cfg.max_iterations {
        let (mut a, mut b, mut n) = (Vec::new(), Vec::new(), Vec::new());
        for p in &src {
            let q = cam_to_cad * p;
            let nn = tree
                .query(&[q.x, q.y, q.z])
                .nearest_one::<SquaredEuclidean<f64>>()
                .execute();
            if nn.distance < gate {
                a.push(q);
                b.push(dst[nn.item as usize]);
                if let Some(nv) = normals.get(nn.item as usize) {
                    n.push(*nv);
                }
            }
        }
        if a.len() < 6 {
            break;
        }
        let step = match cfg.metric {
            IcpMetric::PointToPoint => best_fit(&a, &b),
            IcpMetric::PointToPlane => match point_to_plane_step(&a, &b, &n) {
                Some(s) => s,
                None => break,
            },
        };
        cam_to_cad = step * cam_to_cad;
        if step.translation.vector.norm() < cfg.tolerance && step.rotation.angle() < cfg.tolerance {
            break;
        }
    }
    Ok(cam_to_cad.inverse())
}

#[cfg(test)]
mod tests {
    use super::*;
    use morefusion_data::models::ModelSet;
    use morefusion_generate::{GeneratorConfig, make_scene};

    /// ADD of a pose against the truth on the model's evaluation points, metres.
    fn add(model: &[Point3<f64>], a: &Pose, b: &Pose) -> f64 {
        model.iter().map(|p| (a * p - b * p).norm()).sum::<f64>() / model.len() as f64
    }

    /// A box (cracker, sugar, pudding or gelatin box): its pose is fully observable from one
    /// view. (Near-symmetric objects seen without their distinguishing part, a pitcher without
    /// its handle, leave a rotation no surface fit can see; ICC and multiple views address those.)
    #[test]
    fn icp_recovers_a_perturbed_pose_on_a_clean_view() {
        let models = ModelSet::procedural();
        let cfg = GeneratorConfig {
            frames: 1,
            ..GeneratorConfig::default()
        };
        let intr = cfg.camera;
        let w = intr.width as usize;
        let mut checked = 0;
        for scene in 0..20 {
            let (_, frames) = make_scene(&models, &cfg, 21, scene).unwrap();
            let f = &frames[0];
            for inst in f
                .meta
                .instances
                .iter()
                .filter(|i| [2, 3, 7, 8].contains(&i.class_id) && i.visibility > 0.6)
            {
                let observed: Vec<Point3<f64>> = (0..f.label.len())
                    .filter(|&i| f.label[i] == inst.instance_id && f.depth[i] > 0)
                    .map(|i| {
                        intr.backproject(
                            (i % w) as f64,
                            (i / w) as f64,
                            f.depth[i] as f64 / f.meta.depth_scale,
                        )
                    })
                    .collect();
                let model = models.require(inst.class_id).unwrap();
                let pts: Vec<Point3<f64>> = model.points.iter().map(|p| p.cast()).collect();
                // 1 cm and 10 degrees off, about an oblique axis.
                let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, 1.0, -0.5));
                let delta = Pose::from_parts(
                    Translation3::new(0.006, -0.005, 0.006),
                    UnitQuaternion::from_axis_angle(&axis, 10f64.to_radians()),
                );
                let start = inst.cad_to_cam * delta;
                let before = add(&pts, &start, &inst.cad_to_cam);
                for metric in [IcpMetric::PointToPoint, IcpMetric::PointToPlane] {
                    let refined = icp(
                        &observed,
                        &pts,
                        &start,
                        &IcpConfig {
                            metric,
                            ..IcpConfig::default()
                        },
                    )
                    .unwrap();
                    let after = add(&pts, &refined, &inst.cad_to_cam);
                    eprintln!(
                        "scene {scene} class {} {metric:?}: ADD {:.1} mm -> {:.2} mm",
                        inst.class_id,
                        before * 1e3,
                        after * 1e3
                    );
                    assert!(
                        before > 0.008 && after < 0.002,
                        "class {} {metric:?}: ADD {before} -> {after}",
                        inst.class_id
                    );
                }
                checked += 1;
            }
            if checked >= 3 {
                return;
            }
        }
        panic!("only {checked} well-visible boxes in 20 scenes");
    }

    #[test]
    fn bad_input_is_an_error() {
        let p = vec![Point3::origin(); 2];
        assert!(matches!(
            icp(&p, &p, &Pose::identity(), &IcpConfig::default()),
            Err(IcpError::TooFewPoints { .. })
        ));
        let mut bad = Pose::identity();
        bad.translation.vector.x = f64::NAN;
        assert_eq!(
            icp(&p, &p, &bad, &IcpConfig::default()),
            Err(IcpError::NonFinitePose)
        );
    }
}
