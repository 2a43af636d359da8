//! Occupancy grids of a target's surroundings (paper §3.2.1, Figure 3), in the target's grid
//! frame: from one view (self, other, free; unknown is the rest) and "full" ground truth by solid
//! voxelisation of CAD models at their true poses (other targets, and background: bin + ground).
//! Also the training mixture of occupancy cases (notes §2.2, with the XOR bug fixed) and the
//! named evaluation cases.

use nalgebra::{Point3, Vector3};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use morefusion_data::error::{DataError, Result};
use morefusion_data::frame::Frame;
use morefusion_data::geometry::OrganizedCloud;
use morefusion_data::models::{GRID_DIM, ModelSet, ObjectModel};

/// A target's voxel grid: voxel (i, j, k) has its centre at `origin + pitch * (i, j, k)`
/// (camera frame, metres), layout [x][y][z] (x slowest).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridFrame {
    /// Centre of voxel (0, 0, 0), camera frame, metres.
    pub origin: [f64; 3],
    /// Voxel side, metres.
    pub pitch: f64,
    /// Voxels per side.
    pub dim: usize,
}

impl GridFrame {
    /// The standard frame (notes §0): `origin = centre - (dim / 2 - 0.5) * pitch`.
    pub fn centred(centre: &Point3<f64>, pitch: f64, dim: usize) -> Self {
        let half = (dim as f64 / 2.0 - 0.5) * pitch;
        Self {
            origin: [centre.x - half, centre.y - half, centre.z - half],
            pitch,
            dim,
        }
    }

    /// Centre of the grid (between the two middle voxels), camera frame.
    pub fn centre(&self) -> Point3<f64> {
        let half = (self.dim as f64 / 2.0 - 0.5) * self.pitch;
        Point3::new(
            self.origin[0] + half,
            self.origin[1] + half,
            self.origin[2] + half,
        )
    }

    /// Voxels in the grid (`dim^3`).
    pub fn len(&self) -> usize {
        self.dim * self.dim * self.dim
    }

    /// Whether the grid has no voxels.
    pub fn is_empty(&self) -> bool {
        self.dim == 0
    }

    /// Flat index of voxel (i, j, k) in the [x][y][z] layout.
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (i * self.dim + j) * self.dim + k
    }

    /// Centre of voxel (i, j, k), camera frame, metres.
    pub fn voxel_centre(&self, i: usize, j: usize, k: usize) -> Point3<f64> {
        Point3::new(
            self.origin[0] + self.pitch * i as f64,
            self.origin[1] + self.pitch * j as f64,
            self.origin[2] + self.pitch * k as f64,
        )
    }

    /// Continuous voxel coordinates of a point: `(p - origin) / pitch`.
    pub fn to_voxel(&self, p: &Point3<f64>) -> Vector3<f64> {
        Vector3::new(
            (p.x - self.origin[0]) / self.pitch,
            (p.y - self.origin[1]) / self.pitch,
            (p.z - self.origin[2]) / self.pitch,
        )
    }

    /// Index of the voxel holding `p` (nearest centre), if inside the grid.
    #[inline]
    pub fn voxel_of(&self, p: &Point3<f64>) -> Option<usize> {
        // round() is a libm call on baseline x86-64; for a >= 0, `a as usize` is floor(a).
        let d = self.dim as f64;
        let inv = 1.0 / self.pitch;
        let a = [
            (p.x - self.origin[0]) * inv + 0.5,
            (p.y - self.origin[1]) * inv + 0.5,
            (p.z - self.origin[2]) * inv + 0.5,
        ];
        if a.iter().any(|&c| !(0.0..d).contains(&c)) {
            return None;
        }
        Some(self.index(a[0] as usize, a[1] as usize, a[2] as usize))
    }

    /// Calls `f(index, centre)` for every voxel.
    pub fn for_each_voxel(&self, mut f: impl FnMut(usize, Point3<f64>)) {
        for i in 0..self.dim {
            for j in 0..self.dim {
                for k in 0..self.dim {
                    f(self.index(i, j, k), self.voxel_centre(i, j, k));
                }
            }
        }
    }
}

/// A boolean voxel grid.
pub type Grid = Vec<bool>;

/// The single-view grids of one target.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedGrids {
    /// Voxels holding the target's observed points.
    pub target: Grid,
    /// Voxels holding other objects' and the background's observed points (never target).
    pub nontarget: Grid,
    /// Voxels that camera rays cross before their depth hit (never target or nontarget).
    pub free: Grid,
}

impl ObservedGrids {
    /// Voxels that are none of the three.
    pub fn unknown(&self) -> Grid {
        (0..self.target.len())
            .map(|i| !(self.target[i] || self.nontarget[i] || self.free[i]))
            .collect()
    }
}

/// Fraction of half a voxel's diagonal by which a voxel centre must lie in front of the measured
/// depth along its pixel's ray to count as free (the voxel holding the hit stays occupied).
const FREE_MARGIN_VOXELS: f64 = 0.87;

/// Builds the observed grids of instance `target_id` from one view.
pub fn observed_grids(
    frame: &Frame,
    cloud: &OrganizedCloud,
    target_id: u16,
    gf: &GridFrame,
) -> ObservedGrids {
    let n = gf.len();
    let mut target = vec![false; n];
    let mut nontarget = vec![false; n];
    let intr = &frame.intrinsics;
    let (w, h) = (intr.width as i64, intr.height as i64);
    // Only pixels whose rays can reach the grid: the image box of its projected corners.
    let (mut u0, mut v0, mut u1, mut v1) = (0i64, 0i64, w - 1, h - 1);
    let ext = gf.pitch * (gf.dim as f64 - 1.0) + gf.pitch;
    let lo = Point3::new(
        gf.origin[0] - gf.pitch / 2.0,
        gf.origin[1] - gf.pitch / 2.0,
        gf.origin[2] - gf.pitch / 2.0,
    );
    let corners: Vec<Option<(f64, f64)>> = (0..8)
        .map(|c| {
            intr.project(
                &(lo + Vector3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64)
                    * ext),
            )
        })
        .collect();
    if corners.iter().all(|c| c.is_some()) {
        let us = corners.iter().flatten().map(|c| c.0);
        let vs = corners.iter().flatten().map(|c| c.1);
        u0 = (us.clone().fold(f64::MAX, f64::min).floor() as i64).max(0);
        u1 = (us.fold(f64::MIN, f64::max).ceil() as i64).min(w - 1);
        v0 = (vs.clone().fold(f64::MAX, f64::min).floor() as i64).max(0);
        v1 = (vs.fold(f64::MIN, f64::max).ceil() as i64).min(h - 1);
    }
    for v in v0..=v1 {
        for u in u0..=u1 {
            let i = (v * w + u) as usize;
            let Some(p) = cloud.points[i] else { continue };
            if let Some(vx) = gf.voxel_of(&p.cast()) {
                if frame.label[i] == target_id {
                    target[vx] = true;
                } else {
                    nontarget[vx] = true;
                }
            }
        }
    }
    let mut free = vec![false; n];
    let margin = FREE_MARGIN_VOXELS * gf.pitch;
    gf.for_each_voxel(|idx, c| {
        if target[idx] {
            nontarget[idx] = false;
            return;
        }
        if nontarget[idx] {
            return;
        }
        let Some((u, v)) = intr.project(&c) else {
            return;
        };
        if u < -0.5 || v < -0.5 {
            return;
        }
        let (u, v) = ((u + 0.5) as i64, (v + 0.5) as i64);
        if u >= w || v >= h {
            return;
        }
        let d = frame.depth[(v * w + u) as usize] as f64;
        if d > 0.0 && c.z < d - margin {
            free[idx] = true;
        }
    });
    ObservedGrids {
        target,
        nontarget,
        free,
    }
}

/// Ground-truth solid occupancy of CAD models at their true poses.
#[derive(Debug, Clone, PartialEq)]
pub struct FullGrids {
    /// The target's own solid.
    pub target: Grid,
    /// Other instances' solids as labels: 0 = none, k = `others[k - 1]`.
    pub nontarget: Vec<u16>,
    /// Instance ids of the other objects, in label order.
    pub others: Vec<u16>,
    /// Bin and ground (empty when the frame has no layout or camera pose).
    pub background: Grid,
}

/// Marks the target-grid voxels holding any solid cell of `model` at `cad_to_cam` (the authors'
/// binvox solid voxel centres binned into the grid with rounding).
fn solid_into(
    model: &ObjectModel,
    cad_to_cam: &morefusion_data::geometry::Pose,
    gf: &GridFrame,
    mut mark: impl FnMut(usize),
) {
    // Skip objects whose bounding sphere misses the grid.
    let c = cad_to_cam * model.aabb().center();
    let r = model.diagonal() / 2.0 + gf.pitch;
    let (lo, hi) = (
        gf.to_voxel(&(c - Vector3::repeat(r))),
        gf.to_voxel(&(c + Vector3::repeat(r))),
    );
    let d = gf.dim as f64;
    if (0..3).any(|k| hi[k] < -0.5 || lo[k] > d - 0.5) {
        return;
    }
    // Fold the grid transform into the pose: voxel coordinates + 0.5 = A p + b.
    let inv = (1.0 / gf.pitch) as f32;
    let r = cad_to_cam
        .rotation
        .to_rotation_matrix()
        .into_inner()
        .cast::<f32>()
        * inv;
    let t = cad_to_cam.translation.vector.cast::<f32>();
    let b = Vector3::new(
        (t.x - gf.origin[0] as f32) * inv + 0.5,
        (t.y - gf.origin[1] as f32) * inv + 0.5,
        (t.z - gf.origin[2] as f32) * inv + 0.5,
    );
    let dim = gf.dim as f32;
    for p in &model.solid_occupancy().centres {
        let a = r * p.coords + b;
        if a.x >= 0.0 && a.y >= 0.0 && a.z >= 0.0 && a.x < dim && a.y < dim && a.z < dim {
            mark(gf.index(a.x as usize, a.y as usize, a.z as usize));
        }
    }
}

/// Builds the full grids of the instance at `target` (an index into `frame.instances`).
pub fn full_grids(
    frame: &Frame,
    target: usize,
    models: &ModelSet,
    gf: &GridFrame,
) -> Result<FullGrids> {
    let n = gf.len();
    let t = &frame.instances[target];
    let mut target_grid = vec![false; n];
    solid_into(models.require(t.class_id)?, &t.cad_to_cam, gf, |i| {
        target_grid[i] = true
    });
    let mut nontarget = vec![0u16; n];
    let mut others = Vec::new();
    for (k, inst) in frame.instances.iter().enumerate() {
        if k == target || inst.class_id == 0 {
            continue;
        }
        let Some(model) = models.get(inst.class_id) else {
            return Err(DataError::invalid(format!(
                "frame {}: instance {} has class {} without a model",
                frame.id, inst.id, inst.class_id
            )));
        };
        others.push(inst.id);
        let label = others.len() as u16;
        solid_into(model, &inst.cad_to_cam, gf, |i| {
            if !target_grid[i] {
                nontarget[i] = label;
            }
        });
    }
    let mut background = vec![false; n];
    if let (Some(layout), Some(cam_to_world)) = (&frame.layout, &frame.cam_to_world) {
        let slabs = layout.bin.slabs();
        gf.for_each_voxel(|idx, c| {
            let w = cam_to_world * c;
            let in_bin = slabs.iter().any(|(centre, ext)| {
                let d = w.coords - centre;
                d.x.abs() <= ext.x / 2.0 && d.y.abs() <= ext.y / 2.0 && d.z.abs() <= ext.z / 2.0
            });
            if (w.z < 0.0 || in_bin) && !target_grid[idx] {
                background[idx] = true;
            }
        });
    }
    Ok(FullGrids {
        target: target_grid,
        nontarget,
        others,
        background,
    })
}

/// The occupancy the network is given, by channel: self (the target's observed voxels),
/// other (impenetrable, not free) and free; unknown is the rest.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyInput {
    /// The target's own observed voxels.
    pub self_: Grid,
    /// Voxels of other objects and the background (impenetrable, not free).
    pub other: Grid,
    /// Observed free space.
    pub free: Grid,
}

impl OccupancyInput {
    /// The authors' single "impenetrable" channel: other or free.
    pub fn impenetrable(&self) -> Grid {
        self.other
            .iter()
            .zip(&self.free)
            .map(|(a, b)| *a || *b)
            .collect()
    }

    /// Voxels that are neither self, other nor free.
    pub fn unknown(&self) -> Grid {
        (0..self.self_.len())
            .map(|i| !(self.self_[i] || self.other[i] || self.free[i]))
            .collect()
    }
}

/// The nine training cases of notes §2.2 (drawn uniformly), and the named evaluation cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OccupancyCase {
    /// No occupancy at all (self only).
    None,
    /// Observed free space E.
    Empty,
    /// Observed other space N.
    Nontarget,
    /// N or E: the realistic case, used for validation (`observed`).
    EmptyNontarget,
    /// A random non-empty subset of the other instances' full solids Nf.
    NontargetFull,
    /// E or Nf.
    EmptyNontargetFull,
    /// Everything that is none of target, Nf, E, N (notes' O).
    OtherFull,
    /// Nf or O.
    NontargetFullOtherFull,
    /// Everything but the target's full solid.
    EmptyNontargetFullOtherFull,
    /// Evaluation `target`: E or all other instances' full solids (paper "+target-").
    TargetOracle,
    /// Evaluation `target+bg`: E, all other instances' and the background's full solids
    /// (paper "+target- +bg").
    TargetBgOracle,
}

impl OccupancyCase {
    /// The nine cases drawn uniformly in training (notes §2.2).
    pub const TRAINING: [OccupancyCase; 9] = [
        Self::None,
        Self::Empty,
        Self::Nontarget,
        Self::EmptyNontarget,
        Self::NontargetFull,
        Self::EmptyNontargetFull,
        Self::OtherFull,
        Self::NontargetFullOtherFull,
        Self::EmptyNontargetFullOtherFull,
    ];

    /// An evaluation case by its command-line name: `none`, `observed`, `target`, `target+bg`.
    pub fn from_eval_name(name: &str) -> Result<Self> {
        match name {
            "none" => Ok(Self::None),
            "observed" => Ok(Self::EmptyNontarget),
            "target" => Ok(Self::TargetOracle),
            "target+bg" => Ok(Self::TargetBgOracle),
            _ => Err(DataError::invalid(format!(
                "occupancy case `{name}`: expected none, observed, target or target+bg"
            ))),
        }
    }

    /// Whether the case needs the full solids of the ground truth (not only the observation).
    pub fn needs_full(&self) -> bool {
        !matches!(
            self,
            Self::None | Self::Empty | Self::Nontarget | Self::EmptyNontarget
        )
    }
}

/// Combines observed and full grids into the network's occupancy input for `case`. "Minus
/// target" is an and-not (the authors' code used XOR, which leaked target voxels in).
/// `rng` picks the subset of other instances for the `*_full` training cases.
pub fn occupancy_input(
    obs: &ObservedGrids,
    full: Option<&FullGrids>,
    case: OccupancyCase,
    rng: &mut impl Rng,
) -> Result<OccupancyInput> {
    let n = obs.target.len();
    let t = &obs.target;
    let e: Grid = (0..n).map(|i| obs.free[i] && !t[i]).collect();
    let nn: Grid = (0..n).map(|i| obs.nontarget[i] && !t[i]).collect();
    let zeros = vec![false; n];
    if !case.needs_full() {
        let (other, free) = match case {
            OccupancyCase::None => (zeros.clone(), zeros),
            OccupancyCase::Empty => (zeros, e),
            OccupancyCase::Nontarget => (nn, zeros),
            _ => (nn, e),
        };
        return Ok(OccupancyInput {
            self_: t.clone(),
            other,
            free,
        });
    }
    let full = full.ok_or_else(|| {
        DataError::invalid(format!(
            "occupancy case {case:?} needs the full ground-truth grids"
        ))
    })?;
    let tf = &full.target;
    let k = full.others.len();
    // Nf: all other instances for the oracles, a random non-empty subset for training.
    let chosen: Vec<bool> = match case {
        OccupancyCase::TargetOracle | OccupancyCase::TargetBgOracle => vec![true; k + 1],
        _ => {
            let mut c = vec![false; k + 1];
            if k > 0 {
                let size = rng.random_range(1..=k);
                let mut ids: Vec<usize> = (1..=k).collect();
                for s in 0..size {
                    let j = rng.random_range(s..k);
                    ids.swap(s, j);
                    c[ids[s]] = true;
                }
            }
            c
        }
    };
    let nf: Grid = (0..n)
        .map(|i| full.nontarget[i] != 0 && chosen[full.nontarget[i] as usize] && !tf[i] && !t[i])
        .collect();
    let o: Grid = (0..n)
        .map(|i| !tf[i] && !nf[i] && !e[i] && !t[i] && !nn[i])
        .collect();
    let or = |a: &Grid, b: &Grid| -> Grid { a.iter().zip(b).map(|(x, y)| *x || *y).collect() };
    let (other, free) = match case {
        OccupancyCase::NontargetFull => (nf, zeros),
        OccupancyCase::EmptyNontargetFull => (nf, e),
        OccupancyCase::OtherFull => (o, zeros),
        OccupancyCase::NontargetFullOtherFull => (or(&nf, &o), zeros),
        OccupancyCase::EmptyNontargetFullOtherFull => {
            let not_target: Grid = (0..n).map(|i| !tf[i] && !t[i] && !e[i]).collect();
            (not_target, e)
        }
        OccupancyCase::TargetOracle => (nf, e),
        OccupancyCase::TargetBgOracle => {
            let bg: Grid = (0..n)
                .map(|i| full.background[i] && !t[i] && !e[i])
                .collect();
            (or(&nf, &bg), e)
        }
        _ => unreachable!("observed-only cases returned above"),
    };
    // Free space wins over other only where it was observed; keep the channels disjoint.
    let other: Grid = other.iter().zip(&free).map(|(o, f)| *o && !*f).collect();
    Ok(OccupancyInput {
        self_: t.clone(),
        other,
        free,
    })
}

/// The default grid side (32).
pub const DIM: usize = GRID_DIM;

#[cfg(test)]
mod tests {
    use super::*;
    use morefusion_data::frame::Instance;
    use morefusion_data::geometry::{Intrinsics, Pose};
    use morefusion_data::primitives::cuboid;
    use morefusion_data::render::{Light, RenderObject, render};

    fn plane_frame() -> (Frame, GridFrame) {
        // A wide box whose front face is the plane z = 0.6 facing the camera, labelled 2.
        let intr = Intrinsics {
            fx: 300.0,
            fy: 300.0,
            cx: 80.0,
            cy: 60.0,
            width: 160,
            height: 120,
        };
        let mesh = cuboid(Vector3::new(2.0, 2.0, 0.2), [0.0, 1.0, 0.0, 1.0]);
        let pose = Pose::translation(0.0, 0.0, 0.7);
        let out = render(
            &intr,
            &[RenderObject {
                mesh: &mesh,
                pose,
                instance_id: 2,
            }],
            None,
            &Light::default(),
        );
        let frame = Frame {
            id: "plane".into(),
            intrinsics: intr,
            rgb: out.rgb,
            depth: out.depth,
            label: out.label,
            cam_to_world: None,
            instances: vec![Instance {
                id: 2,
                class_id: 1,
                cad_to_cam: pose,
                visibility: Some(1.0),
            }],
            layout: None,
        };
        let gf = GridFrame::centred(&Point3::new(0.0, 0.0, 0.6), 0.005, 32);
        (frame, gf)
    }

    #[test]
    fn plane_marks_front_free_and_behind_unknown() {
        let (frame, gf) = plane_frame();
        let cloud = frame.cloud();
        // As "other" (target id 9 is absent).
        let g = observed_grids(&frame, &cloud, 9, &gf);
        let unknown = g.unknown();
        let (mut checked_front, mut checked_behind) = (0, 0);
        gf.for_each_voxel(|i, c| {
            if c.z < 0.6 - 0.006 {
                assert!(
                    g.free[i],
                    "voxel at z {} in front of the plane is not free",
                    c.z
                );
                checked_front += 1;
            } else if c.z > 0.6 + 0.006 {
                assert!(
                    unknown[i],
                    "voxel at z {} behind the plane is not unknown",
                    c.z
                );
                checked_behind += 1;
            } else if (c.z - 0.6).abs() < 0.002 {
                assert!(g.nontarget[i], "plane voxel at z {} not occupied", c.z);
            }
        });
        assert!(checked_front > 10_000 && checked_behind > 10_000);
        // As the target: the surface voxels are self, and self never overlaps free.
        let g = observed_grids(&frame, &cloud, 2, &gf);
        assert!(g.target.iter().filter(|&&t| t).count() >= 32 * 32);
        assert!(g.target.iter().zip(&g.free).all(|(t, f)| !(*t && *f)));
        assert!(g.target.iter().zip(&g.nontarget).all(|(t, n)| !(*t && *n)));
    }

    #[test]
    fn training_cases_never_put_target_voxels_in_other_or_free() {
        let (frame, gf) = plane_frame();
        let cloud = frame.cloud();
        let obs = observed_grids(&frame, &cloud, 2, &gf);
        let n = gf.len();
        let full = FullGrids {
            target: obs.target.clone(),
            nontarget: vec![0; n],
            others: vec![],
            background: vec![false; n],
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        use rand::SeedableRng;
        for case in OccupancyCase::TRAINING {
            let inp = occupancy_input(&obs, Some(&full), case, &mut rng).unwrap();
            for i in 0..n {
                assert!(!(inp.self_[i] && (inp.other[i] || inp.free[i])), "{case:?}");
                assert!(!(inp.other[i] && inp.free[i]), "{case:?}");
            }
        }
        assert!(
            OccupancyCase::from_eval_name("target+bg").unwrap() == OccupancyCase::TargetBgOracle
        );
        assert!(OccupancyCase::from_eval_name("x").is_err());
    }
}
