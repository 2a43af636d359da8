//! RGB-D odometry for sequences without camera poses: each depth frame is registered to a
//! surface model fused from the frames tracked before it (frame-to-model tracking as in
//! KinectFusion, Newcombe et al. 2011), by point-to-plane ICP (Chen & Medioni 1992), coarse to
//! fine over the image.
//!
//! Differences from KinectFusion, by design: the model is a hashed grid of surfels (mean point
//! and mean normal per `model_voxel` cell) rather than a TSDF, and matches are nearest
//! neighbours by k-d tree (kiddo), gated by distance and by normal agreement, rather than
//! projective association of a ray-cast model image. Without colour, a scene that is a single
//! plane cannot be tracked (the step is degenerate); the bin and the objects of a cluttered
//! scene constrain all six degrees of freedom.
//!
//! The first frame fixes the world frame (its `cam_to_world`, the identity unless the caller
//! knows better). A frame that cannot be registered (too few matches, degenerate geometry,
//! a large residual) is reported as lost and neither moves the trajectory nor enters the model.

use std::collections::HashMap;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use morefusion_data::geometry::{OrganizedCloud, Pose};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

use rayon::prelude::*;

use crate::icp::PlaneSystem;

/// How far the model is searched around the frame's points seen from the last pose, beyond
/// the coarsest gate, metres.
const FRAME_MOTION_MARGIN: f64 = 0.2;
/// Points per chunk of a registration pass (see [`Registration::run`]).
const PASS_CHUNK: usize = 1024;

/// A level ends when an iteration moves the camera less than this (metres, and radians).
const STEP_TOLERANCE: f64 = 2e-5;

/// Start hypotheses per frame, turned about the optical axis (see [`Odometry::track`]).
const ROLL_HYPOTHESES: usize = 8;

/// One level of the coarse-to-fine registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpLevel {
    /// Every `stride`-th pixel of every `stride`-th row is a source point.
    pub stride: u32,
    /// Largest correspondence distance, metres.
    pub max_distance: f64,
    /// ICP iterations at this level at most.
    pub iterations: usize,
}

/// Odometry settings.
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryConfig {
    /// Surfel cell size of the model, metres.
    pub model_voxel: f64,
    /// Pixel stride of the points fused into the model.
    pub model_stride: u32,
    /// Coarse to fine.
    pub levels: Vec<IcpLevel>,
    /// Depth returns beyond this are ignored, metres.
    pub max_depth: f64,
    /// Largest angle between a source normal and its match's normal, degrees.
    pub max_normal_angle_deg: f64,
    /// Fewer final matches than this fraction of the source points: lost.
    pub min_match_fraction: f64,
    /// Final point-to-plane RMS residual above this: lost, metres.
    pub max_residual: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        Self {
            model_voxel: 0.005,
            model_stride: 3,
            levels: vec![
                IcpLevel {
                    stride: 8,
                    max_distance: 0.10,
                    iterations: 15,
                },
                IcpLevel {
                    stride: 4,
                    max_distance: 0.03,
                    iterations: 10,
                },
                IcpLevel {
                    stride: 4,
                    max_distance: 0.01,
                    iterations: 5,
                },
            ],
            max_depth: 3.0,
            max_normal_angle_deg: 30.0,
            min_match_fraction: 0.3,
            max_residual: 0.005,
        }
    }
}

impl OdometryConfig {
    /// Checks the values a type cannot express; the message names the field.
    pub fn validate(&self) -> Result<(), InvalidOdometrySettings> {
        let ok = self.model_voxel > 0.0
            && self.model_stride >= 1
            && !self.levels.is_empty()
            && self
                .levels
                .iter()
                .all(|l| l.stride >= 1 && l.max_distance > 0.0 && l.iterations >= 1)
            && self.max_depth > 0.0
            && (0.0..=90.0).contains(&self.max_normal_angle_deg)
            && (0.0..=1.0).contains(&self.min_match_fraction)
            && self.max_residual > 0.0;
        if ok {
            Ok(())
        } else {
            Err(InvalidOdometrySettings {
                settings: format!("{self:?}"),
            })
        }
    }
}

/// Odometry settings a type cannot refuse: a size or stride out of range, no level.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "odometry settings {settings}: expected positive sizes, strides >= 1, at least one level, \
     normal angle in [0, 90], match fraction in [0, 1]"
)]
pub struct InvalidOdometrySettings {
    /// The settings refused, as printed by `Debug`.
    pub settings: String,
}

/// Why a frame could not be registered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OdometryError {
    /// Too few valid depth pixels.
    #[error("the depth image has only {0} usable points (need 100)")]
    TooFewPoints(usize),
    /// Too few points found a model surfel.
    #[error("tracking lost: {matches} of {points} points matched the model (need {needed})")]
    TooFewMatches {
        /// Points that matched.
        matches: usize,
        /// Points tried.
        points: usize,
        /// Matches needed.
        needed: usize,
    },
    /// The point-to-plane system is singular (a plane, a corridor).
    #[error("tracking lost: the geometry in view does not constrain all six degrees of freedom")]
    Degenerate,
    /// The registration left a large residual.
    #[error("tracking lost: residual {rms_mm:.1} mm after registration (limit {limit_mm:.1} mm)")]
    LargeResidual {
        /// RMS point-to-plane residual, millimetres.
        rms_mm: f64,
        /// The limit, millimetres.
        limit_mm: f64,
    },
}

/// The outcome of one registered frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracked {
    /// The registered camera pose.
    pub cam_to_world: Pose,
    /// Matches at the finest level.
    pub matches: usize,
    /// Point-to-plane RMS residual at the finest level, metres.
    pub residual: f64,
    /// ICP iterations over all levels.
    pub iterations: usize,
}

/// A point with its unit normal.
type Oriented = (Point3<f64>, Vector3<f64>);

/// Camera-frame points with unit normals (facing the camera) at every `stride`-th pixel.
/// Normals from the neighbours `2` pixels away; pixels at depth discontinuities are dropped.
pub fn points_with_normals(
    cloud: &OrganizedCloud,
    stride: u32,
    max_depth: f64,
) -> Vec<(Point3<f64>, Vector3<f64>)> {
    const D: u32 = 4;
    let (w, h) = (cloud.width, cloud.height);
    let at = |u: u32, v: u32| {
        cloud
            .get(u, v)
            .map(|p| p.cast::<f64>())
            .filter(|p| p.z <= max_depth)
    };
    let mut out = Vec::new();
    let mut v = D;
    while v + D < h {
        let mut u = D;
        while u + D < w {
            if let (Some(p), Some(l), Some(r), Some(t), Some(b)) = (
                at(u, v),
                at(u - D, v),
                at(u + D, v),
                at(u, v - D),
                at(u, v + D),
            ) {
                // A jump of more than 5% of the depth between neighbours is an edge.
                let jump = 0.05 * p.z;
                if [l, r, t, b].iter().all(|q| (q.z - p.z).abs() < jump) {
                    let n = (r - l).cross(&(b - t));
                    let len = n.norm();
                    if len > 0.0 {
                        let mut n = n / len;
                        if n.dot(&p.coords) > 0.0 {
                            n = -n;
                        }
                        out.push((p, n));
                    }
                }
            }
            u += stride;
        }
        v += stride;
    }
    out
}

#[derive(Debug, Clone, Copy, Default)]
struct Surfel {
    point: Vector3<f64>,
    normal: Vector3<f64>,
    weight: f64,
}

/// Bins of the normal sphere for [`normal_space_weights`]: polar x azimuth.
const NORMAL_BINS: (usize, usize) = (8, 16);

/// Weights that give every direction of surface normal the same say (normal-space
/// equalisation, after the normal-space sampling of Rusinkiewicz & Levoy 2001): a point in a
/// bin of `n` points weighs `1 / max(n, total / 64)`. Without it a view dominated by one plane
/// (a floor, a table) lets the camera slide along that plane.
fn normal_space_weights(normals: &[Vector3<f64>]) -> Vec<f64> {
    let (nt, np) = NORMAL_BINS;
    let bin = |n: &Vector3<f64>| {
        let t = ((n.z.clamp(-1.0, 1.0).acos() / std::f64::consts::PI) * nt as f64) as usize;
        let p = (((n.y.atan2(n.x) / std::f64::consts::TAU) + 0.5) * np as f64) as usize;
        t.min(nt - 1) * np + p.min(np - 1)
    };
    let mut counts = vec![0usize; nt * np];
    let bins: Vec<usize> = normals.iter().map(bin).collect();
    for &b in &bins {
        counts[b] += 1;
    }
    let floor = normals.len() as f64 / 64.0;
    bins.iter()
        .map(|&b| 1.0 / (counts[b] as f64).max(floor))
        .collect()
}

/// A hashed grid of surfels in the world frame.
#[derive(Debug, Clone, Default)]
pub struct SurfaceModel {
    voxel: f64,
    cells: HashMap<[i32; 3], Surfel>,
}

impl SurfaceModel {
    /// An empty model of `voxel`-metre cells.
    pub fn new(voxel: f64) -> Self {
        Self {
            voxel,
            cells: HashMap::new(),
        }
    }

    /// Number of surfels.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// Whether the model has no surfel.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Adds world-frame points and normals.
    pub fn integrate(&mut self, points: impl IntoIterator<Item = (Point3<f64>, Vector3<f64>)>) {
        for (p, n) in points {
            let key = [0, 1, 2].map(|k| (p[k] / self.voxel).floor() as i32);
            let s = self.cells.entry(key).or_default();
            s.point += p.coords;
            s.normal += n;
            s.weight += 1.0;
        }
    }

    /// Mean point and normal of each cell whose normals agree (cells where opposite surfaces
    /// meet, e.g. a thin wall, average to a short normal and are left out). Sorted by cell.
    pub fn surfels(&self) -> Vec<(Point3<f64>, Vector3<f64>)> {
        let inf = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        self.surfels_within(&(-inf), &inf)
    }

    /// [`SurfaceModel::surfels`] of the cells inside the box `[lo, hi]`.
    pub fn surfels_within(
        &self,
        lo: &Point3<f64>,
        hi: &Point3<f64>,
    ) -> Vec<(Point3<f64>, Vector3<f64>)> {
        let (klo, khi) = (
            [0, 1, 2].map(|k| (lo[k] / self.voxel).floor().max(i32::MIN as f64) as i32),
            [0, 1, 2].map(|k| (hi[k] / self.voxel).floor().min(i32::MAX as f64) as i32),
        );
        let mut keys: Vec<&[i32; 3]> = self
            .cells
            .keys()
            .filter(|k| (0..3).all(|i| klo[i] <= k[i] && k[i] <= khi[i]))
            .collect();
        keys.sort_unstable();
        keys.into_iter()
            .filter_map(|k| {
                let s = &self.cells[k];
                let len = s.normal.norm();
                (len > 0.5 * s.weight).then(|| (Point3::from(s.point / s.weight), s.normal / len))
            })
            .collect()
    }
}

/// Frame-to-model RGB-D odometry (depth only).
#[derive(Debug, Clone)]
pub struct Odometry {
    /// The registration settings.
    pub cfg: OdometryConfig,
    /// The surfel model frames are registered against.
    pub model: SurfaceModel,
    /// The last registered pose.
    last: Option<Pose>,
}

impl Odometry {
    /// Odometry with an empty model (refused when `cfg` is not valid).
    pub fn new(cfg: OdometryConfig) -> Result<Self, InvalidOdometrySettings> {
        cfg.validate()?;
        Ok(Self {
            model: SurfaceModel::new(cfg.model_voxel),
            cfg,
            last: None,
        })
    }

    /// The last registered camera pose.
    pub fn pose(&self) -> Option<Pose> {
        self.last
    }

    /// Adds a registered frame's camera-frame points (at the model stride) to the model.
    fn fuse(&mut self, pts: Vec<Oriented>, cam_to_world: &Pose) {
        self.model.integrate(
            pts.into_iter()
                .map(|(p, n)| (cam_to_world * p, cam_to_world * n)),
        );
        self.last = Some(*cam_to_world);
    }

    /// Registers a frame. The first frame is placed at `first_pose` (the identity when `None`)
    /// and starts the model.
    pub fn track(
        &mut self,
        cloud: &OrganizedCloud,
        first_pose: Option<Pose>,
    ) -> Result<Tracked, OdometryError> {
        let Some(last) = self.pose() else {
            return self.start(cloud, first_pose);
        };
        // Each frame starts at the last pose. (A constant-velocity prediction, tried, made the
        // tracking drift away geometrically on generated orbits wherever the motion changed
        // speed; starting at the last pose converged on every frame measured.)
        let coarse = points_with_normals(cloud, 16, self.cfg.max_depth);
        let surfels = self.surfels_near(&coarse, &last)?;
        let coords: Vec<[f64; 3]> = surfels.iter().map(|(p, _)| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::<f64, 3>::new_from_slice(&coords).expect("surfels");
        let reg = Registration {
            tree: &tree,
            surfels: &surfels,
            cos_max: self.cfg.max_normal_angle_deg.to_radians().cos(),
        };
        let mut iterations = 0;
        let start = self.best_roll_start(&reg, &coarse, &last, &mut iterations)?;
        let fit = self.register_levels(&reg, cloud, start, &mut iterations)?;
        self.check_fit(&fit)?;
        let pts = points_with_normals(cloud, self.cfg.model_stride, self.cfg.max_depth);
        self.fuse(pts, &fit.pose);
        Ok(Tracked {
            cam_to_world: fit.pose,
            matches: fit.matches,
            residual: fit.residual,
            iterations,
        })
    }

    /// The first frame: placed at `first_pose` (the identity when `None`), it starts the model.
    fn start(
        &mut self,
        cloud: &OrganizedCloud,
        first_pose: Option<Pose>,
    ) -> Result<Tracked, OdometryError> {
        let pts = points_with_normals(cloud, self.cfg.model_stride, self.cfg.max_depth);
        let n = pts.len();
        if n < 100 {
            return Err(OdometryError::TooFewPoints(n));
        }
        let pose = first_pose.unwrap_or_else(Pose::identity);
        self.fuse(pts, &pose);
        Ok(Tracked {
            cam_to_world: pose,
            matches: n,
            residual: 0.0,
            iterations: 0,
        })
    }

    /// The model near where the frame can be: the box of its `coarse` points seen from the
    /// last pose, grown by the coarsest gate plus the largest expected motion.
    fn surfels_near(
        &self,
        coarse: &[Oriented],
        last: &Pose,
    ) -> Result<Vec<Oriented>, OdometryError> {
        let margin = FRAME_MOTION_MARGIN
            + self
                .cfg
                .levels
                .iter()
                .map(|l| l.max_distance)
                .fold(0.0, f64::max);
        let (mut lo, mut hi) = (
            Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
            Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for (p, _) in coarse {
            let q = last * p;
            lo = lo.inf(&q);
            hi = hi.sup(&q);
        }
        let m = Vector3::repeat(margin);
        let surfels = self.model.surfels_within(&(lo - m), &(hi + m));
        if surfels.len() < 100 {
            return Err(OdometryError::TooFewPoints(surfels.len()));
        }
        Ok(surfels)
    }

    /// Start hypotheses: the last pose turned about its optical axis in steps of
    /// 360 / ROLL_HYPOTHESES degrees, each registered on a sparse grid of pixels at the
    /// coarsest gate; the one leaving the lowest truncated cost goes on. (A camera looking
    /// straight down can spin about its axis between frames, beyond any single start's basin
    /// of convergence; a near-symmetric bin then fits turned by 90 degrees.)
    fn best_roll_start(
        &self,
        reg: &Registration,
        coarse: &[Oriented],
        last: &Pose,
        iterations: &mut usize,
    ) -> Result<Pose, OdometryError> {
        let first = &self.cfg.levels[0];
        let coarse_weights =
            normal_space_weights(&coarse.iter().map(|(_, n)| *n).collect::<Vec<_>>());
        let mut best: Option<(f64, Pose)> = None;
        for k in 0..ROLL_HYPOTHESES {
            let roll = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                std::f64::consts::TAU * k as f64 / ROLL_HYPOTHESES as f64,
            );
            let start = last * Pose::from_parts(Translation3::identity(), roll);
            // A start far off may match too little to solve for; it just loses.
            let Ok(r) = reg.run(
                coarse,
                &coarse_weights,
                start,
                first.max_distance,
                first.iterations,
            ) else {
                continue;
            };
            *iterations += r.iterations;
            let gate2 = first.max_distance.powi(2);
            let cost = (r.squared_residuals + (coarse.len() - r.matches) as f64 * gate2)
                / coarse.len().max(1) as f64;
            if best.is_none_or(|(c, _)| cost < c) {
                best = Some((cost, r.pose));
            }
        }
        Ok(best.ok_or(OdometryError::Degenerate)?.1)
    }

    /// Coarse-to-fine registration from `start` through the configured levels.
    fn register_levels(
        &self,
        reg: &Registration,
        cloud: &OrganizedCloud,
        start: Pose,
        iterations: &mut usize,
    ) -> Result<LevelFit, OdometryError> {
        let mut fit = LevelFit {
            pose: start,
            matches: 0,
            residual: f64::INFINITY,
            points: 0,
        };
        // Source points and weights per stride, computed once (consecutive levels may share one).
        let mut sources: Vec<(u32, Vec<Oriented>, Vec<f64>)> = Vec::new();
        for level in &self.cfg.levels {
            if !sources.iter().any(|(s, _, _)| *s == level.stride) {
                let src = points_with_normals(cloud, level.stride, self.cfg.max_depth);
                let normals: Vec<Vector3<f64>> = src.iter().map(|(_, n)| *n).collect();
                let weights = normal_space_weights(&normals);
                sources.push((level.stride, src, weights));
            }
            let (_, src, weights) = sources
                .iter()
                .find(|(s, _, _)| *s == level.stride)
                .expect("just computed");
            fit.points = src.len();
            if fit.points < 100 {
                return Err(OdometryError::TooFewPoints(fit.points));
            }
            let r = reg.run(src, weights, fit.pose, level.max_distance, level.iterations)?;
            *iterations += r.iterations;
            fit.pose = r.pose;
            fit.matches = r.matches;
            fit.residual = if r.matches > 0 {
                (r.squared_residuals / r.matches as f64).sqrt()
            } else {
                f64::INFINITY
            };
        }
        Ok(fit)
    }

    /// The finest level's fit is accepted only with enough matches and a small residual.
    fn check_fit(&self, fit: &LevelFit) -> Result<(), OdometryError> {
        let needed = (self.cfg.min_match_fraction * fit.points as f64).ceil() as usize;
        if fit.matches < needed {
            return Err(OdometryError::TooFewMatches {
                matches: fit.matches,
                points: fit.points,
                needed,
            });
        }
        if fit.residual > self.cfg.max_residual {
            return Err(OdometryError::LargeResidual {
                rms_mm: fit.residual * 1e3,
                limit_mm: self.cfg.max_residual * 1e3,
            });
        }
        Ok(())
    }
}

/// Where the finest registration level ended.
struct LevelFit {
    pose: Pose,
    matches: usize,
    /// RMS point-to-plane residual of the matches, metres.
    residual: f64,
    /// Source points of the level.
    points: usize,
}

/// One registration pass's inputs: the model's surfels and their k-d tree.
struct Registration<'a> {
    tree: &'a ImmutableKdTree<f64, 3>,
    surfels: &'a [(Point3<f64>, Vector3<f64>)],
    /// Cosine of the largest normal angle of a match.
    cos_max: f64,
}

/// What a registration pass ended with.
struct Registered {
    pose: Pose,
    matches: usize,
    /// Sum of the matches' squared point-to-plane residuals, square metres.
    squared_residuals: f64,
    iterations: usize,
}

impl Registration<'_> {
    /// Point-to-plane ICP of camera-frame points (with normals and weights) from `pose`.
    fn run(
        &self,
        src: &[(Point3<f64>, Vector3<f64>)],
        weights: &[f64],
        mut pose: Pose,
        max_distance: f64,
        max_iterations: usize,
    ) -> Result<Registered, OdometryError> {
        let gate = max_distance * max_distance;
        let (mut matches, mut squared_residuals, mut iterations) = (0, 0.0, 0);
        for _ in 0..max_iterations {
            iterations += 1;
            // Per pass: matches, squared point-to-plane residuals, and the normal equations,
            // summed per fixed chunk of points and the chunks added in order: the floating-point
            // sums do not depend on how rayon splits the work, so a run is bit-reproducible
            // whatever the number of threads.
            let partials: Vec<(PlaneSystem, usize, f64)> = src
                .par_chunks(PASS_CHUNK)
                .zip(weights.par_chunks(PASS_CHUNK))
                .map(|(points, ws)| {
                    points.iter().zip(ws).fold(
                        (PlaneSystem::default(), 0usize, 0.0),
                        |(mut sys, count, sq), ((p, np), w)| {
                            let q = pose * p;
                            let nn = self
                                .tree
                                .query(&[q.x, q.y, q.z])
                                .nearest_one::<SquaredEuclidean<f64>>()
                                .execute();
                            let (sp, sn) = &self.surfels[nn.item as usize];
                            if nn.distance < gate && (pose * np).dot(sn) > self.cos_max {
                                sys.add(&q, sp, sn, *w);
                                (sys, count + 1, sq + (sp - q).dot(sn).powi(2))
                            } else {
                                (sys, count, sq)
                            }
                        },
                    )
                })
                .collect();
            let (sys, count, sq) = partials
                .into_iter()
                .fold((PlaneSystem::default(), 0usize, 0.0), |a, b| {
                    (a.0.merge(b.0), a.1 + b.1, a.2 + b.2)
                });
            (matches, squared_residuals) = (count, sq);
            if count < 6 {
                break;
            }
            let step = sys.solve().ok_or(OdometryError::Degenerate)?;
            pose = step * pose;
            if step.translation.vector.norm() < STEP_TOLERANCE
                && step.rotation.angle() < STEP_TOLERANCE
            {
                break;
            }
        }
        Ok(Registered {
            pose,
            matches,
            squared_residuals,
            iterations,
        })
    }
}

/// Drift of an estimated trajectory against the truth, both in the same world frame (the
/// estimate anchored at the first frame's true pose).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TrajectoryErrors {
    /// Frames compared.
    pub frames: usize,
    /// Absolute trajectory error: RMS of the camera position errors, metres.
    pub ate_rmse: f64,
    /// Largest camera position error, metres.
    pub max_translation: f64,
    /// Largest camera orientation error, degrees.
    pub max_rotation_deg: f64,
    /// Position and orientation error at the last frame.
    pub final_translation: f64,
    /// Orientation error at the last frame, degrees.
    pub final_rotation_deg: f64,
    /// Mean relative pose error between consecutive frames (translation metres, degrees).
    pub rpe_translation: f64,
    /// Mean relative rotation error between consecutive frames, degrees.
    pub rpe_rotation_deg: f64,
    /// Length of the true camera path, metres.
    pub path_length: f64,
}

impl TrajectoryErrors {
    /// `pairs`: (estimate, truth) per frame, in order. `None` for an empty list.
    pub fn compute(pairs: &[(Pose, Pose)]) -> Option<Self> {
        let (last_est, last_truth) = pairs.last()?;
        let t_err = |e: &Pose, t: &Pose| (e.translation.vector - t.translation.vector).norm();
        let r_err = |e: &Pose, t: &Pose| e.rotation.angle_to(&t.rotation).to_degrees();
        let n = pairs.len();
        let ate = (pairs.iter().map(|(e, t)| t_err(e, t).powi(2)).sum::<f64>() / n as f64).sqrt();
        let (mut rpe_t, mut rpe_r, mut path) = (0.0, 0.0, 0.0);
        for w in pairs.windows(2) {
            let de = w[0].0.inverse() * w[1].0;
            let dt = w[0].1.inverse() * w[1].1;
            rpe_t += t_err(&de, &dt);
            rpe_r += r_err(&de, &dt);
            path += t_err(&w[0].1, &w[1].1);
        }
        let steps = (n - 1).max(1) as f64;
        Some(Self {
            frames: n,
            ate_rmse: ate,
            max_translation: pairs.iter().map(|(e, t)| t_err(e, t)).fold(0.0, f64::max),
            max_rotation_deg: pairs.iter().map(|(e, t)| r_err(e, t)).fold(0.0, f64::max),
            final_translation: t_err(last_est, last_truth),
            final_rotation_deg: r_err(last_est, last_truth),
            rpe_translation: rpe_t / steps,
            rpe_rotation_deg: rpe_r / steps,
            path_length: path,
        })
    }
}

/// A trajectory in the TUM RGB-D benchmark's text format
/// (`timestamp tx ty tz qx qy qz qw` per line; here the timestamp is the frame index).
pub fn tum_trajectory(poses: &[(usize, Pose)]) -> String {
    let mut s = String::from("# frame tx ty tz qx qy qz qw (T_cam2world, metres)\n");
    for (f, p) in poses {
        let t = p.translation.vector;
        let q = p.rotation.coords; // (x, y, z, w)
        s.push_str(&format!(
            "{f} {:.6} {:.6} {:.6} {:.7} {:.7} {:.7} {:.7}\n",
            t.x, t.y, t.z, q.x, q.y, q.z, q.w
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectory_errors_of_hand_made_paths() {
        let at = |x: f64| Pose::translation(x, 0.0, 0.0);
        let truth = [at(0.0), at(0.1), at(0.2)];
        let est = [at(0.0), at(0.11), at(0.23)];
        let pairs: Vec<(Pose, Pose)> = est.iter().copied().zip(truth).collect();
        let e = TrajectoryErrors::compute(&pairs).unwrap();
        let ate = ((0.01f64.powi(2) + 0.03f64.powi(2)) / 3.0).sqrt();
        assert!((e.ate_rmse - ate).abs() < 1e-12, "{e:?}");
        assert!((e.final_translation - 0.03).abs() < 1e-12);
        assert!((e.rpe_translation - 0.015).abs() < 1e-12);
        assert!((e.path_length - 0.2).abs() < 1e-12);
        assert_eq!(e.max_rotation_deg, 0.0);
        let turned = Pose::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 5f64.to_radians()),
        );
        let e = TrajectoryErrors::compute(&[(turned, Pose::identity())]).unwrap();
        assert!((e.final_rotation_deg - 5.0).abs() < 1e-9);
        assert!(TrajectoryErrors::compute(&[]).is_none());
    }

    #[test]
    fn tum_lines_have_eight_fields() {
        let s = tum_trajectory(&[(0, Pose::identity()), (3, Pose::translation(1.0, 2.0, 3.0))]);
        let lines: Vec<&str> = s.lines().skip(1).collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(
            lines[1],
            "3 1.000000 2.000000 3.000000 0.0000000 0.0000000 0.0000000 1.0000000"
        );
    }

    #[test]
    fn surfels_of_opposite_normals_are_dropped() {
        let mut m = SurfaceModel::new(0.01);
        let p = Point3::new(0.001, 0.001, 0.001);
        m.integrate([(p, Vector3::z()), (p, -Vector3::z())]);
        m.integrate([(Point3::new(0.5, 0.0, 0.0), Vector3::x())]);
        let s = m.surfels();
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].1, Vector3::x());
    }

    #[test]
    fn bad_settings_are_refused() {
        let cfg = OdometryConfig {
            levels: vec![],
            ..OdometryConfig::default()
        };
        assert!(
            Odometry::new(cfg)
                .unwrap_err()
                .to_string()
                .contains("at least one level")
        );
    }
}
