//! Object models: the YCB-Video class table, models loaded from a YCB-Video style folder, and
//! the per-model geometry every stage needs (bounds, voxel pitch, surface and solid samples,
//! signed distance).

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use nalgebra::Point3;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::mesh::{Aabb, Mesh, Texture};
use crate::sdf::SignedDistance;

/// Voxels per side of the object grids (paper §3.2.1): pitch = bbox diagonal / 32.
pub const GRID_DIM: usize = 32;
/// Number of evaluation points sampled on a model that has no `points.xyz` (as many as the
/// YCB-Video files hold).
pub const EVAL_POINTS: usize = 2621;

/// One object class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassInfo {
    /// 1..=21 in YCB-Video order; 0 is background.
    pub id: u32,
    /// YCB name (`002_master_chef_can`, ...).
    pub name: String,
    /// Evaluated with ADD-S (rotational symmetry in the YCB-Video convention).
    pub symmetric: bool,
    /// Mass in kg, for physics.
    #[serde(default = "default_mass")]
    pub mass_kg: f64,
}

fn default_mass() -> f64 {
    0.3
}

/// The 21 YCB-Video classes: (name, symmetric, mass kg).
const YCB_VIDEO_CLASSES: [(&str, bool, f64); 21] = [
    ("002_master_chef_can", false, 0.414),
    ("003_cracker_box", false, 0.411),
    ("004_sugar_box", false, 0.514),
    ("005_tomato_soup_can", false, 0.349),
    ("006_mustard_bottle", false, 0.603),
    ("007_tuna_fish_can", false, 0.171),
    ("008_pudding_box", false, 0.187),
    ("009_gelatin_box", false, 0.097),
    ("010_potted_meat_can", false, 0.370),
    ("011_banana", false, 0.066),
    ("019_pitcher_base", false, 0.178),
    ("021_bleach_cleanser", false, 1.131),
    ("024_bowl", true, 0.147),
    ("025_mug", false, 0.118),
    ("035_power_drill", false, 0.895),
    ("036_wood_block", true, 0.729),
    ("037_scissors", false, 0.082),
    ("040_large_marker", false, 0.016),
    ("051_large_clamp", true, 0.125),
    ("052_extra_large_clamp", true, 0.102),
    ("061_foam_brick", true, 0.028),
];

/// The built-in YCB-Video class table (ids 1..21).
pub fn ycb_video_classes() -> Vec<ClassInfo> {
    YCB_VIDEO_CLASSES
        .iter()
        .enumerate()
        .map(|(i, &(name, symmetric, mass_kg))| ClassInfo {
            id: i as u32 + 1,
            name: name.to_string(),
            symmetric,
            mass_kg,
        })
        .collect()
}

/// An object model with its derived geometry.
#[derive(Debug)]
pub struct ObjectModel {
    /// Its class.
    pub class: ClassInfo,
    /// The textured render mesh, in the model (CAD) frame.
    pub mesh: Mesh,
    /// Convex pieces for physics: each a set of vertices whose hull is the piece.
    pub collision: Vec<Vec<Point3<f32>>>,
    /// Evaluation points (ADD / ADD-S): `points.xyz` when present, else surface samples.
    pub points: Vec<Point3<f32>>,
    aabb: Aabb,
    sdf: OnceLock<Option<SignedDistance>>,
    solid: OnceLock<crate::solid::SolidGrid>,
}

impl ObjectModel {
    /// Builds a model from its parts; `points` empty means "sample [`EVAL_POINTS`] on the surface".
    pub fn new(
        class: ClassInfo,
        mesh: Mesh,
        collision: Vec<Vec<Point3<f32>>>,
        points: Vec<Point3<f32>>,
    ) -> Result<Self> {
        if mesh.triangles.is_empty() {
            return Err(DataError::invalid(format!(
                "model {}: mesh has no triangles",
                class.name
            )));
        }
        let aabb = mesh.aabb();
        if !(aabb.diagonal() > 0.0 && aabb.diagonal().is_finite()) {
            return Err(DataError::invalid(format!(
                "model {}: degenerate or non-finite bounds {aabb:?}",
                class.name
            )));
        }
        let points = if points.is_empty() {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(class.id as u64);
            mesh.sample_surface(EVAL_POINTS, &mut rng)
        } else {
            points
        };
        Ok(Self {
            class,
            mesh,
            collision,
            points,
            aabb,
            sdf: OnceLock::new(),
            solid: OnceLock::new(),
        })
    }

    /// Bounds of the mesh, CAD frame.
    pub fn aabb(&self) -> Aabb {
        self.aabb
    }

    /// Bounding-box diagonal, metres.
    pub fn diagonal(&self) -> f64 {
        self.aabb.diagonal()
    }

    /// Voxel pitch of the object's grid: diagonal / 32, metres (notes §0, §6.6).
    pub fn pitch(&self) -> f64 {
        self.diagonal() / GRID_DIM as f64
    }

    /// The signed-distance structure, built on first use.
    pub fn sdf(&self) -> &SignedDistance {
        self.sdf
            .get_or_init(|| SignedDistance::new(&self.mesh))
            .as_ref()
            .expect("ObjectModel::new rejects meshes without triangles")
    }

    /// The solid as a fine voxel grid in the CAD frame (64 cells along the longest axis), built on
    /// first use: fast inside queries for the "full" occupancy grids.
    pub fn solid_occupancy(&self) -> &crate::solid::SolidGrid {
        self.solid
            .get_or_init(|| crate::solid::SolidGrid::build(self.sdf()))
    }

    /// Signed distance to the surface, metres, positive inside.
    pub fn signed_distance(&self, p: &Point3<f32>) -> f32 {
        self.sdf().signed_distance(p)
    }

    /// `n` points uniformly on the surface.
    pub fn sample_surface(&self, n: usize, rng: &mut impl rand::Rng) -> Vec<Point3<f32>> {
        self.mesh.sample_surface(n, rng)
    }

    /// `n` points uniformly inside the solid.
    pub fn sample_solid(&self, n: usize, rng: &mut impl rand::Rng) -> Vec<Point3<f32>> {
        self.sdf().sample_solid(n, rng)
    }

    /// Pitch-cell centres inside the mesh (a coarse solid; misses thin walls).
    pub fn solid_grid_points(&self) -> Vec<Point3<f32>> {
        self.sdf().solid_grid_points(self.pitch())
    }

    /// The ICC point set of notes §3.2, as the authors build it: the 64-voxel solid averaged
    /// per pitch cell ([`crate::solid::SolidGrid::cell_points`]), one point in every cell the
    /// solid touches.
    pub fn icc_points(&self) -> Vec<Point3<f32>> {
        self.solid_occupancy().cell_points(self.pitch())
    }
}

/// Where a model set came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ModelSource {
    /// The built-in procedural objects (no files).
    Procedural,
    /// A YCB-Video style models folder.
    Folder {
        /// The folder.
        path: PathBuf,
    },
}

/// The models of all available classes, indexed by class id.
#[derive(Debug, Clone)]
pub struct ModelSet {
    /// Where the models came from.
    pub source: ModelSource,
    /// The full class table (also classes without a model in this set).
    pub classes: Vec<ClassInfo>,
    models: Vec<Option<Arc<ObjectModel>>>,
}

impl ModelSet {
    /// A set of `models` of the class table `classes` (refused when it is empty or a model's
    /// class id is not in the table; a later model of a class replaces an earlier one).
    pub fn new(
        source: ModelSource,
        classes: Vec<ClassInfo>,
        models: Vec<ObjectModel>,
    ) -> Result<Self> {
        if models.is_empty() {
            return Err(DataError::invalid(
                "model set is empty: expected at least one object class".to_string(),
            ));
        }
        let max_id = classes.iter().map(|c| c.id).max().unwrap_or(0) as usize;
        let mut slots = vec![None; max_id + 1];
        for m in models {
            let id = m.class.id as usize;
            if id == 0 || id > max_id {
                return Err(DataError::invalid(format!(
                    "model {} has class id {id}, not in the class table",
                    m.class.name
                )));
            }
            slots[id] = Some(Arc::new(m));
        }
        Ok(Self {
            source,
            classes,
            models: slots,
        })
    }

    /// The model of class `id`, if this set has it.
    pub fn get(&self, id: u32) -> Option<&Arc<ObjectModel>> {
        self.models.get(id as usize).and_then(|m| m.as_ref())
    }

    /// The model of class `id`, or an error naming the id.
    pub fn require(&self, id: u32) -> Result<&Arc<ObjectModel>> {
        self.get(id).ok_or_else(|| {
            DataError::invalid(format!(
                "class id {id}: no model for it (available: {:?})",
                self.class_ids()
            ))
        })
    }

    /// Ids of the classes that have a model, ascending.
    pub fn class_ids(&self) -> Vec<u32> {
        self.models
            .iter()
            .enumerate()
            .filter(|(_, m)| m.is_some())
            .map(|(i, _)| i as u32)
            .collect()
    }

    /// The models present, in class order.
    pub fn iter(&self) -> impl Iterator<Item = &Arc<ObjectModel>> {
        self.models.iter().flatten()
    }

    /// Loads a YCB-Video style models folder: `<dir>/<name>/textured.obj` (+ texture),
    /// optional `points.xyz` and `collision_*.stl`; the class table from `<dir>/objects.json`
    /// when present, else the built-in YCB-Video table. Classes without a folder are skipped;
    /// a folder with none of them is an error. A folder with `models_info.json` is a BOP
    /// models folder ([`Self::load_bop`]).
    pub fn load_folder(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            return Err(DataError::format(
                dir,
                "models folder does not exist or is not a directory",
            ));
        }
        if dir.join(BOP_MODELS_INFO).is_file() {
            return Self::load_bop(dir);
        }
        let table = dir.join("objects.json");
        let classes = if table.exists() {
            read_class_table(&table)?
        } else {
            ycb_video_classes()
        };
        let present: Vec<&ClassInfo> = classes
            .iter()
            .filter(|c| dir.join(&c.name).join("textured.obj").exists())
            .collect();
        // A class the folder's own objects.json lists must be there (without the table, the
        // YCB-Video classes a folder holds are taken, any subset).
        if table.exists()
            && let Some(missing) = classes
                .iter()
                .find(|c| !dir.join(&c.name).join("textured.obj").exists())
        {
            return Err(DataError::format(
                &table,
                format!(
                    "lists class {} ({}) but {} does not exist (expected <class>/textured.obj \
                     for every class of the table; remove the entry or add the mesh)",
                    missing.id,
                    missing.name,
                    dir.join(&missing.name).join("textured.obj").display()
                ),
            ));
        }
        if table.exists() {
            check_collision_pieces(dir, &table)?;
        }
        if present.is_empty() {
            return Err(DataError::format(
                dir,
                format!(
                    "no object class in this models folder: expected <class>/textured.obj for classes such as {}",
                    classes
                        .iter()
                        .take(3)
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        use rayon::prelude::*;
        let models = present
            .par_iter()
            .map(|c| load_model(&dir.join(&c.name), (*c).clone()))
            .collect::<Result<Vec<_>>>()?;
        Self::new(
            ModelSource::Folder {
                path: dir.to_path_buf(),
            },
            classes,
            models,
        )
    }

    /// Loads a BOP models folder: `models_info.json` (object ids, symmetries) and
    /// `obj_<id:06>.ply` in millimetres. Class `id` is the object id, named `obj_<id:06>`;
    /// an object with discrete or continuous symmetries is evaluated with ADD-S. The
    /// evaluation points are surface samples; the collision shape is the mesh's hull.
    pub fn load_bop(dir: &Path) -> Result<Self> {
        let info_path = dir.join(BOP_MODELS_INFO);
        let text = std::fs::read_to_string(&info_path).map_err(|e| DataError::io(&info_path, e))?;
        let info: std::collections::BTreeMap<String, BopModelInfo> = serde_json::from_str(&text)
            .map_err(|e| {
                DataError::format(
                    &info_path,
                    format!("expected {{\"<obj_id>\": {{\"diameter\", ...}}}}: {e}"),
                )
            })?;
        let mut classes = Vec::new();
        let mut keys: std::collections::BTreeMap<u32, &str> = std::collections::BTreeMap::new();
        for (k, v) in &info {
            let id: u32 = k.parse().ok().filter(|&i| i > 0).ok_or_else(|| {
                DataError::format(&info_path, format!("key `{k}`: expected an object id >= 1"))
            })?;
            if let Some(other) = keys.insert(id, k) {
                return Err(DataError::format(
                    &info_path,
                    format!("keys `{other}` and `{k}` are both object {id}: expected each id once"),
                ));
            }
            v.check_symmetries(&info_path, k)?;
            let symmetric = v
                .symmetries_discrete
                .as_ref()
                .is_some_and(|s| !s.is_empty())
                || v.symmetries_continuous
                    .as_ref()
                    .is_some_and(|s| !s.is_empty());
            classes.push((
                ClassInfo {
                    id,
                    name: format!("obj_{id:06}"),
                    symmetric,
                    mass_kg: default_mass(),
                },
                v.diameter,
            ));
        }
        if classes.is_empty() {
            return Err(DataError::format(&info_path, "lists no objects"));
        }
        use rayon::prelude::*;
        let models = classes
            .par_iter()
            .map(|(c, diameter_mm)| load_bop_model(dir, c.clone(), *diameter_mm))
            .collect::<Result<Vec<_>>>()?;
        Self::new(
            ModelSource::Folder {
                path: dir.to_path_buf(),
            },
            classes.into_iter().map(|(c, _)| c).collect(),
            models,
        )
    }

    /// `load_folder(dir)` when a folder is given, else the procedural set.
    pub fn from_option(dir: Option<&Path>) -> Result<Self> {
        match dir {
            Some(d) => Self::load_folder(d),
            None => Ok(Self::procedural()),
        }
    }
}

#[derive(Deserialize)]
struct ClassEntry {
    id: u32,
    name: String,
    #[serde(default)]
    symmetric: bool,
    #[serde(default = "default_mass")]
    mass_kg: f64,
    /// The number of `collision_*.stl` pieces the class folder holds, where stated.
    #[serde(default)]
    collision_pieces: Option<usize>,
}

/// The `collision_*.stl` files of a class folder, sorted.
fn collision_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut stls: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with("collision_") && name.ends_with(".stl")
        })
        .collect();
    stls.sort();
    Ok(stls)
}

/// Checks each class's `collision_pieces` of `objects.json` (where stated) against the
/// `collision_*.stl` files in its folder: a piece missing (or one too many) would change the
/// physics of every generated scene without a word.
fn check_collision_pieces(dir: &Path, table: &Path) -> Result<()> {
    let text = std::fs::read_to_string(table).map_err(|e| DataError::io(table, e))?;
    let entries: Vec<ClassEntry> =
        serde_json::from_str(&text).map_err(|e| DataError::format(table, e.to_string()))?;
    for e in entries {
        let Some(stated) = e.collision_pieces else {
            continue;
        };
        let found = collision_files(&dir.join(&e.name))?.len();
        if found != stated {
            return Err(DataError::format(
                table,
                format!(
                    "class {} ({}) states collision_pieces {stated}, but {} holds {found} \
                     collision_*.stl files",
                    e.id,
                    e.name,
                    dir.join(&e.name).display()
                ),
            ));
        }
    }
    Ok(())
}

/// Reads `objects.json`: a list of `{id, name, symmetric, mass_kg}`.
pub fn read_class_table(path: &Path) -> Result<Vec<ClassInfo>> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let entries: Vec<ClassEntry> = serde_json::from_str(&text).map_err(|e| {
        DataError::format(
            path,
            format!("expected a JSON list of {{id, name, symmetric, mass_kg}}: {e}"),
        )
    })?;
    let mut seen = std::collections::HashSet::new();
    for e in &entries {
        if e.id == 0 || !seen.insert(e.id) {
            return Err(DataError::format(
                path,
                format!("class id {} of {} is 0 or repeated", e.id, e.name),
            ));
        }
        if !(e.mass_kg > 0.0 && e.mass_kg.is_finite()) {
            return Err(DataError::format(
                path,
                format!("class {}: mass_kg {} must be positive", e.name, e.mass_kg),
            ));
        }
    }
    Ok(entries
        .into_iter()
        .map(|e| ClassInfo {
            id: e.id,
            name: e.name,
            symmetric: e.symmetric,
            mass_kg: e.mass_kg,
        })
        .collect())
}

/// The BOP models folder's object table.
const BOP_MODELS_INFO: &str = "models_info.json";

/// Metres per millimetre: BOP models are in millimetres.
const BOP_MODEL_SCALE: f64 = 1e-3;

/// Diagonals (metres) a BOP model may have once read as millimetres: outside, the file is
/// taken for one in other units (a model in metres read as millimetres is 1000x too small).
const BOP_DIAGONAL_RANGE_M: (f64, f64) = (0.005, 5.0);

#[derive(Deserialize)]
struct BopModelInfo {
    /// Millimetres.
    diameter: f64,
    #[serde(default)]
    symmetries_discrete: Option<Vec<serde_json::Value>>,
    #[serde(default)]
    symmetries_continuous: Option<Vec<serde_json::Value>>,
}

/// How far a discrete symmetry's rotation may be from orthonormal (the BOP files print 6-8
/// digits).
const SYMMETRY_ROTATION_TOLERANCE: f64 = 1e-4;

impl BopModelInfo {
    /// Each discrete symmetry a rigid 4x4 transform (a proper rotation, row-major 16 numbers),
    /// each continuous one an axis of non-zero length; the message names the object key.
    fn check_symmetries(&self, info_path: &Path, key: &str) -> Result<()> {
        let bad = |m: String| DataError::format(info_path, format!("object `{key}`: {m}"));
        for (k, s) in self.symmetries_discrete.iter().flatten().enumerate() {
            let m: Vec<f64> = serde_json::from_value(s.clone())
                .ok()
                .filter(|m: &Vec<f64>| m.len() == 16 && m.iter().all(|x| x.is_finite()))
                .ok_or_else(|| {
                    bad(format!(
                        "symmetries_discrete[{k}]: expected 16 finite numbers (a 4x4 transform)"
                    ))
                })?;
            let r = nalgebra::Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
            let off = (r.transpose() * r - nalgebra::Matrix3::identity())
                .abs()
                .max();
            if off > SYMMETRY_ROTATION_TOLERANCE
                || (r.determinant() - 1.0).abs() > SYMMETRY_ROTATION_TOLERANCE
            {
                return Err(bad(format!(
                    "symmetries_discrete[{k}]: the 3x3 part is not a rotation (|R^T R - I| = \
                     {off:.2e}, det = {:.4}): expected a rigid transform",
                    r.determinant()
                )));
            }
        }
        for (k, s) in self.symmetries_continuous.iter().flatten().enumerate() {
            let axis: Option<Vec<f64>> = s
                .get("axis")
                .and_then(|a| serde_json::from_value(a.clone()).ok())
                .filter(|a: &Vec<f64>| a.len() == 3 && a.iter().all(|x| x.is_finite()));
            let norm = axis
                .as_ref()
                .map(|a| a.iter().map(|x| x * x).sum::<f64>().sqrt());
            if !norm.is_some_and(|n| n > 1e-9) {
                return Err(bad(format!(
                    "symmetries_continuous[{k}]: expected an `axis` of three finite numbers, \
                     not all zero"
                )));
            }
        }
        Ok(())
    }
}

/// The most triangles an object mesh may have: the renderer and the physics' convex hulls scale
/// with it (YCB-Video's largest, the pitcher, has about 50,000; decimate a scanned mesh first).
pub const MAX_MODEL_TRIANGLES: usize = 2_000_000;

/// The least surface area of a model, as a fraction of its diagonal squared (a flat square
/// card has 0.5, a cube 2; a mesh below this is degenerate triangles).
const MIN_MODEL_AREA_FRACTION: f64 = 1e-4;

/// A mesh read in `units` is 5 mm to 5 m across, finite, and has at most
/// [`MAX_MODEL_TRIANGLES`] triangles: a mesh in other units, with a stray vertex (1e30), or a
/// raw scan is refused naming the file, before anything is built from it.
fn check_mesh_size(path: &Path, mesh: &Mesh, units: &str) -> Result<()> {
    if mesh.triangles.len() > MAX_MODEL_TRIANGLES {
        return Err(DataError::format(
            path,
            format!(
                "{} triangles: expected at most {MAX_MODEL_TRIANGLES} (decimate the mesh, e.g. \
                 with MeshLab's quadric edge collapse)",
                mesh.triangles.len()
            ),
        ));
    }
    let d = mesh.aabb().diagonal();
    let (lo, hi) = BOP_DIAGONAL_RANGE_M;
    if !(d.is_finite() && (lo..=hi).contains(&d)) {
        return Err(DataError::format(
            path,
            format!(
                "read in {units} the model is {d:.4} m across: expected {lo}-{hi} m (another \
                 unit, or a vertex far from the others?)"
            ),
        ));
    }
    // A mesh whose faces all have (almost) no area renders as nothing: objects generated
    // from it would be invisible in every frame.
    let area = mesh.area();
    if area.is_nan() || area <= MIN_MODEL_AREA_FRACTION * d * d {
        return Err(DataError::format(
            path,
            format!(
                "its {} triangles have a total area of {area:.3e} m^2 (the model is {d:.4} m \
                 across): expected faces with area (degenerate triangles only?)",
                mesh.triangles.len()
            ),
        ));
    }
    Ok(())
}

/// `obj_<id:06>.ply` of a BOP models folder, checked for millimetre units.
fn load_bop_model(dir: &Path, class: ClassInfo, diameter_mm: f64) -> Result<ObjectModel> {
    let path = dir.join(format!("obj_{:06}.ply", class.id));
    let mesh = crate::ply::read_ply_mesh(&path, BOP_MODEL_SCALE)?;
    let d = mesh.aabb().diagonal();
    let (lo, hi) = BOP_DIAGONAL_RANGE_M;
    if !(lo..=hi).contains(&d) {
        return Err(DataError::format(
            &path,
            format!(
                "read in millimetres (BOP) the model is {d:.4} m across: expected {lo}-{hi} m;                  is it in {} (models_info.json gives a diameter of {diameter_mm} mm)?",
                if d > hi {
                    "micrometres or a scaled export"
                } else {
                    "metres"
                }
            ),
        ));
    }
    check_mesh_size(&path, &mesh, "millimetres (BOP)")?;
    let collision = vec![mesh.positions.clone()];
    ObjectModel::new(class, mesh, collision, Vec::new())
        .map_err(|e| DataError::format(&path, e.to_string()))
}

/// Loads one class folder.
pub fn load_model(dir: &Path, class: ClassInfo) -> Result<ObjectModel> {
    let obj = dir.join("textured.obj");
    let mesh = load_obj(&obj)?;
    check_mesh_size(&obj, &mesh, "metres (YCB-Video models)")?;
    let xyz = dir.join("points.xyz");
    let points = if xyz.exists() {
        read_xyz(&xyz)?
    } else {
        Vec::new()
    };
    let mut collision = Vec::new();
    for stl in &collision_files(dir)? {
        collision.push(crate::stl::read_stl(stl)?);
    }
    if collision.is_empty() {
        // No convex pieces: the hull of the whole mesh.
        collision.push(mesh.positions.clone());
    }
    ObjectModel::new(class, mesh, collision, points)
        .map_err(|e| DataError::format(&obj, e.to_string()))
}

/// Loads a textured OBJ (triangulated, single index) and its diffuse texture (or a grey one
/// when the material names none).
pub fn load_obj(path: &Path) -> Result<Mesh> {
    let opts = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, materials) = tobj::load_obj(path, &opts).map_err(|e| {
        DataError::format(path, format!("cannot read as a Wavefront OBJ mesh: {e}"))
    })?;
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut triangles = Vec::new();
    let mut material_id = None;
    for m in &models {
        let mesh = &m.mesh;
        let off = positions.len() as u32;
        let nv = mesh.positions.len() / 3;
        for i in 0..nv {
            positions.push(Point3::new(
                mesh.positions[3 * i],
                mesh.positions[3 * i + 1],
                mesh.positions[3 * i + 2],
            ));
            if mesh.texcoords.len() >= 2 * nv {
                uvs.push([mesh.texcoords[2 * i], mesh.texcoords[2 * i + 1]]);
            } else {
                uvs.push([0.5, 0.5]);
            }
        }
        for t in mesh.indices.chunks_exact(3) {
            if t.iter().any(|&i| i as usize >= nv) {
                return Err(DataError::format(path, "face index out of range"));
            }
            triangles.push([t[0] + off, t[1] + off, t[2] + off]);
        }
        material_id = material_id.or(mesh.material_id);
    }
    if triangles.is_empty() {
        return Err(DataError::format(path, "mesh has no triangles"));
    }
    if positions
        .iter()
        .any(|p| !p.coords.iter().all(|v| v.is_finite()))
    {
        return Err(DataError::format(
            path,
            "mesh has non-finite vertex coordinates",
        ));
    }
    let texture = match (materials, material_id) {
        (Ok(mats), Some(id)) => match mats.get(id).and_then(|m| m.diffuse_texture.clone()) {
            Some(tex) => {
                let tex_path = path.parent().unwrap_or(Path::new(".")).join(tex.trim());
                crate::imageio::load_texture(&tex_path)?
            }
            None => Texture::solid([180, 180, 180]),
        },
        (Err(e), _) => {
            return Err(DataError::format(
                path,
                format!("cannot read its material library: {e}"),
            ));
        }
        _ => Texture::solid([180, 180, 180]),
    };
    Ok(Mesh::new(positions, uvs, triangles, Arc::new(texture)))
}

/// Reads a whitespace-separated `x y z` per line point file.
pub fn read_xyz(path: &Path) -> Result<Vec<Point3<f32>>> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let mut pts = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<f32> = line
            .split_whitespace()
            .take(3)
            .map(|s| s.parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| {
                DataError::format(
                    path,
                    format!("line {}: expected three numbers `x y z`: {e}", ln + 1),
                )
            })?;
        if v.len() < 3 || v.iter().any(|x| !x.is_finite()) {
            return Err(DataError::format(
                path,
                format!("line {}: expected three finite numbers `x y z`", ln + 1),
            ));
        }
        pts.push(Point3::new(v[0], v[1], v[2]));
    }
    if pts.is_empty() {
        return Err(DataError::format(path, "no points"));
    }
    Ok(pts)
}
