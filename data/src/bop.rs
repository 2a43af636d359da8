//! The BOP layout (Hodaň et al., "BOP: Benchmark for 6D Object Pose Estimation", and the BOP
//! toolkit's format description): ycbv, T-LESS, LM-O and HOPE ship in it.
//!
//! ```text
//! <root>/<split>/<scene:06>/scene_gt.json       {"<im_id>": [{"obj_id", "cam_R_m2c", "cam_t_m2c"}, ...]}
//!                           scene_camera.json   {"<im_id>": {"cam_K", "depth_scale", ["cam_R_w2c", "cam_t_w2c"]}}
//!                           scene_gt_info.json  {"<im_id>": [{"visib_fract", ...}, ...]} (optional)
//!                           rgb/<im:06>.png, depth/<im:06>.png, mask_visib/<im:06>_<gt:06>.png
//! <root>/test_targets_bop19.json                [{"scene_id", "im_id", "obj_id", "inst_count"}] (optional)
//! ```
//!
//! Rotations are row-major, translations in millimetres, depth in millimetres once multiplied by
//! `depth_scale`. An instance is a ground-truth entry of its image: its id in the frame is its
//! index + 1, so two objects of one class are two instances (the label image is built from the
//! visible masks). Only PNG images are read (`train_pbr`'s JPEG colour images are refused with
//! a message).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::format::write_atomic;
use crate::frame::{Frame, Instance, same_size};
use crate::geometry::{Intrinsics, Pose, pose_from_rt};
use crate::imageio;

/// Millimetres per metre: BOP translations and depth are in millimetres.
const MM_PER_M: f64 = 1000.0;

/// Depth units of the frames [`write_scene`] writes, millimetres per PNG unit (0.1 mm, as ycbv:
/// YCB-Video's own depth resolution; up to 6.55 m).
pub const WRITE_DEPTH_SCALE: f64 = 0.1;

/// Translations larger than this (metres) are taken for a unit error (metres given where
/// millimetres are expected is the other way round and shows as sub-millimetre translations).
const MAX_TRANSLATION_M: f64 = 100.0;

#[derive(Debug, Clone, Serialize, Deserialize)]
struct GtEntry {
    #[serde(rename = "cam_R_m2c")]
    r: Vec<f64>,
    #[serde(rename = "cam_t_m2c")]
    t: Vec<f64>,
    obj_id: u32,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CameraEntry {
    #[serde(rename = "cam_K")]
    k: Vec<f64>,
    depth_scale: f64,
    #[serde(rename = "cam_R_w2c", default, skip_serializing_if = "Option::is_none")]
    r_w2c: Option<Vec<f64>>,
    #[serde(rename = "cam_t_w2c", default, skip_serializing_if = "Option::is_none")]
    t_w2c: Option<Vec<f64>>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct GtInfoEntry {
    visib_fract: f64,
    #[serde(default)]
    px_count_visib: u64,
}

#[derive(Debug, Clone, Deserialize)]
struct Target {
    scene_id: u32,
    im_id: u32,
}

/// One scene folder, its JSON files parsed.
#[derive(Debug, Clone)]
struct Scene {
    dir: PathBuf,
    gt: BTreeMap<u32, Vec<GtEntry>>,
    camera: BTreeMap<u32, CameraEntry>,
    info: Option<BTreeMap<u32, Vec<GtInfoEntry>>>,
}

/// One split of a BOP dataset (`<root>/<split>/<scene>/...`).
#[derive(Debug, Clone)]
pub struct Bop {
    /// The dataset root (holding the split folders and `models/`).
    pub root: PathBuf,
    /// The split folder read (`test`, `train_real`, ...).
    pub split: String,
    scenes: BTreeMap<u32, Scene>,
    frames: Vec<(u32, u32)>,
}

/// Reads a JSON object keyed by image id (`"0"`, `"1"`, ...).
fn read_keyed<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<BTreeMap<u32, T>> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let raw: BTreeMap<String, T> = serde_json::from_str(&text).map_err(|e| {
        DataError::format(
            path,
            format!(
                "not a BOP file: {e}{} (expected an object keyed by image id)",
                crate::format::non_json_number_hint(&text, &e)
            ),
        )
    })?;
    raw.into_iter()
        .map(|(k, v)| {
            k.parse::<u32>().map(|k| (k, v)).map_err(|_| {
                DataError::format(path, format!("key `{k}`: expected an image id (a number)"))
            })
        })
        .collect()
}

/// `n` finite numbers, or an error naming the field, image and file.
fn numbers<'a>(v: &'a [f64], n: usize, what: &str, im: u32, path: &Path) -> Result<&'a [f64]> {
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        return Err(DataError::format(
            path,
            format!(
                "image {im}: `{what}` has {} values{}: expected {n} finite numbers{}",
                v.len(),
                if v.iter().any(|x| !x.is_finite()) {
                    " (not all finite)"
                } else {
                    ""
                },
                if n == 9 { " (a row-major 3x3)" } else { "" }
            ),
        ));
    }
    Ok(v)
}

fn rotation(v: &[f64]) -> Matrix3<f64> {
    Matrix3::from_row_slice(v)
}

impl Bop {
    /// Opens `<root>/<split>`: every scene folder (a numeric name) with its `scene_gt.json`,
    /// `scene_camera.json` and, when present, `scene_gt_info.json`. For a split whose name
    /// starts with `test`, `<root>/test_targets_bop19.json` (when present) selects the images.
    pub fn open(root: &Path, split: &str) -> Result<Self> {
        let split_dir = root.join(split);
        if !split_dir.is_dir() {
            return Err(DataError::format(
                root,
                format!(
                    "not a BOP dataset with a `{split}` split: expected the folder {} with \
                     scene folders (000000, 000001, ...)",
                    split_dir.display()
                ),
            ));
        }
        let entries = std::fs::read_dir(&split_dir).map_err(|e| DataError::io(&split_dir, e))?;
        let mut scenes = BTreeMap::new();
        for entry in entries {
            let entry = entry.map_err(|e| DataError::io(&split_dir, e))?;
            let Some(id) = entry
                .file_name()
                .to_str()
                .and_then(|n| n.parse::<u32>().ok())
            else {
                continue;
            };
            let dir = entry.path();
            if !dir.is_dir() {
                continue;
            }
            scenes.insert(id, Scene::read(&dir)?);
        }
        if scenes.is_empty() {
            return Err(DataError::format(
                &split_dir,
                "has no scene folders (expected 000000, 000001, ... with scene_gt.json)",
            ));
        }
        let mut frames: Vec<(u32, u32)> = scenes
            .iter()
            .flat_map(|(&s, scene)| scene.gt.keys().map(move |&im| (s, im)))
            .collect();
        let targets = root.join("test_targets_bop19.json");
        if split.starts_with("test") && targets.exists() {
            let text = std::fs::read_to_string(&targets).map_err(|e| DataError::io(&targets, e))?;
            let list: Vec<Target> = serde_json::from_str(&text).map_err(|e| {
                DataError::format(
                    &targets,
                    format!("expected a list of {{scene_id, im_id, obj_id, inst_count}}: {e}"),
                )
            })?;
            let keep: std::collections::BTreeSet<(u32, u32)> =
                list.iter().map(|t| (t.scene_id, t.im_id)).collect();
            frames.retain(|f| keep.contains(f));
        }
        Ok(Self {
            root: root.to_path_buf(),
            split: split.to_string(),
            scenes,
            frames,
        })
    }

    /// `(scene id, image id)` of every frame, in order.
    pub fn frames(&self) -> &[(u32, u32)] {
        &self.frames
    }

    /// Class (`obj_id`) and visibility (`visib_fract`, when `scene_gt_info.json` is there) of
    /// every ground-truth entry of an image, without reading its images.
    pub fn instance_classes(&self, scene: u32, image: u32) -> Result<Vec<(u32, Option<f64>)>> {
        let (s, gts) = self.gt(scene, image)?;
        let info = s.info.as_ref().and_then(|i| i.get(&image));
        Ok(gts
            .iter()
            .enumerate()
            .map(|(k, g)| (g.obj_id, info.and_then(|i| i.get(k)).map(|i| i.visib_fract)))
            .collect())
    }

    fn gt(&self, scene: u32, image: u32) -> Result<(&Scene, &Vec<GtEntry>)> {
        let s = self.scenes.get(&scene).ok_or_else(|| {
            DataError::format(
                self.root.join(&self.split),
                format!("has no scene {scene:06}"),
            )
        })?;
        let gts = s.gt.get(&image).ok_or_else(|| {
            DataError::format(s.dir.join("scene_gt.json"), format!("has no image {image}"))
        })?;
        Ok((s, gts))
    }

    /// Reads one frame: colour, depth (metres), the label image from the visible masks
    /// (instance id = ground-truth index + 1), intrinsics, ground truth and, when the camera
    /// file has `cam_R_w2c` / `cam_t_w2c`, the camera pose.
    pub fn read_frame(&self, scene: u32, image: u32) -> Result<Frame> {
        let (s, gts) = self.gt(scene, image)?;
        let cam_path = s.dir.join("scene_camera.json");
        let cam = s.camera.get(&image).ok_or_else(|| {
            DataError::format(
                &cam_path,
                format!("has no camera for image {image} (scene_gt.json lists it)"),
            )
        })?;
        let color_path = s.dir.join("rgb").join(format!("{image:06}.png"));
        if !color_path.exists() {
            let jpg = color_path.with_extension("jpg");
            if jpg.exists() {
                return Err(DataError::format(
                    &jpg,
                    "JPEG colour images are not read (PNG only): convert the split's rgb/ to PNG",
                ));
            }
        }
        let color = imageio::read_rgb(&color_path)?;
        let depth_path = s.dir.join("depth").join(format!("{image:06}.png"));
        let depth = imageio::read_u16(&depth_path)?;
        same_size(&depth_path, &depth, color.width, color.height, &color_path)?;
        let intrinsics = cam.intrinsics(image, &cam_path, color.width, color.height)?;
        let cam_to_world = cam.cam_to_world(image, &cam_path)?;
        let (label, instances) = s.instances(gts, image, color.width, color.height, &color_path)?;
        let metres = cam.depth_scale / MM_PER_M;
        let frame = Frame {
            id: format!("{}/{scene:06}/{image:06}", self.split),
            intrinsics,
            rgb: color.data,
            depth: depth
                .data
                .iter()
                .map(|&d| (d as f64 * metres) as f32)
                .collect(),
            label,
            cam_to_world,
            instances,
            layout: None,
        };
        Ok(frame)
    }
}

impl CameraEntry {
    /// The pinhole intrinsics of image `image` (`cam_K` checked to be one) at the colour
    /// image's size, with its depth scale checked.
    fn intrinsics(
        &self,
        image: u32,
        cam_path: &Path,
        width: u32,
        height: u32,
    ) -> Result<Intrinsics> {
        let k = numbers(&self.k, 9, "cam_K", image, cam_path)?;
        if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(DataError::format(
                cam_path,
                format!(
                    "image {image}: `cam_K` = {k:?} is not a pinhole matrix [fx, 0, cx, 0, fy, \
                     cy, 0, 0, 1]"
                ),
            ));
        }
        let intrinsics = Intrinsics::from_rows(
            &[[k[0], k[1], k[2]], [k[3], k[4], k[5]], [k[6], k[7], k[8]]],
            width,
            height,
        )
        .map_err(|e| DataError::format(cam_path, format!("image {image}: {e}")))?;
        // BOP's depth_scale is millimetres per unit: units per metre = 1000 / depth_scale.
        if !(self.depth_scale > 0.0 && self.depth_scale.is_finite()) {
            return Err(DataError::format(
                cam_path,
                format!(
                    "image {image}: `depth_scale` = {}: expected a positive number (mm per \
                     depth unit)",
                    self.depth_scale
                ),
            ));
        }
        crate::format::check_depth_scale_named(
            "units per metre (1000 / `depth_scale`)",
            MM_PER_M / self.depth_scale,
        )
        .map_err(|e| DataError::format(cam_path, format!("image {image}: {e}")))?;
        Ok(intrinsics)
    }

    /// The camera pose of image `image` from `cam_R_w2c` / `cam_t_w2c` (millimetres), when
    /// the file has both.
    fn cam_to_world(&self, image: u32, cam_path: &Path) -> Result<Option<Pose>> {
        let (Some(r), Some(t)) = (&self.r_w2c, &self.t_w2c) else {
            return Ok(None);
        };
        let r = rotation(numbers(r, 9, "cam_R_w2c", image, cam_path)?);
        let t = Vector3::from_column_slice(numbers(t, 3, "cam_t_w2c", image, cam_path)?);
        if !t.norm().is_finite() || t.norm() / MM_PER_M > MAX_TRANSLATION_M {
            return Err(DataError::format(
                cam_path,
                format!(
                    "image {image}: `cam_t_w2c` is {:.0} m from the world origin: \
                     expected millimetres (BOP) within {MAX_TRANSLATION_M} m",
                    t.norm() / MM_PER_M
                ),
            ));
        }
        let w2c = pose_from_rt(&r, &(t / MM_PER_M))
            .map_err(|e| DataError::format(cam_path, format!("image {image}: {e}")))?;
        Ok(Some(w2c.inverse()))
    }
}

impl GtEntry {
    /// Object `k`'s pose in the camera (`cam_R_m2c`, `cam_t_m2c` in millimetres), checked.
    fn cad_to_cam(&self, k: usize, image: u32, gt_path: &Path) -> Result<Pose> {
        if self.obj_id == 0 {
            return Err(DataError::format(
                gt_path,
                format!("image {image}, object {k}: `obj_id` 0 (BOP object ids start at 1)"),
            ));
        }
        let r = rotation(numbers(&self.r, 9, "cam_R_m2c", image, gt_path)?);
        let t = Vector3::from_column_slice(numbers(&self.t, 3, "cam_t_m2c", image, gt_path)?)
            / MM_PER_M;
        if t.norm() > MAX_TRANSLATION_M {
            return Err(DataError::format(
                gt_path,
                format!(
                    "image {image}, object {k}: `cam_t_m2c` is {:.0} m from the camera: \
                     expected millimetres (BOP) of an object in view",
                    t.norm()
                ),
            ));
        }
        pose_from_rt(&r, &t)
            .map_err(|e| DataError::format(gt_path, format!("image {image}, object {k}: {e}")))
    }
}

impl Scene {
    /// The label image of `image` from its visible masks (instance id = ground-truth index +
    /// 1; where masks overlap, the first wins) and its instances.
    fn instances(
        &self,
        gts: &[GtEntry],
        image: u32,
        width: u32,
        height: u32,
        color_path: &Path,
    ) -> Result<(Vec<u16>, Vec<Instance>)> {
        let gt_path = self.dir.join("scene_gt.json");
        let info = self.info.as_ref().and_then(|i| i.get(&image));
        let mut label = vec![0u16; (width * height) as usize];
        let mut instances = Vec::with_capacity(gts.len());
        for (k, g) in gts.iter().enumerate() {
            let id = u16::try_from(k + 1).map_err(|_| {
                DataError::format(&gt_path, format!("image {image}: more than 65535 objects"))
            })?;
            let cad_to_cam = g.cad_to_cam(k, image, &gt_path)?;
            let mask_path = self
                .dir
                .join("mask_visib")
                .join(format!("{image:06}_{k:06}.png"));
            let mask = imageio::read_label(&mask_path)?;
            same_size(&mask_path, &mask, width, height, color_path)?;
            for (l, &m) in label.iter_mut().zip(&mask.data) {
                if m > 0 && *l == 0 {
                    *l = id;
                }
            }
            instances.push(Instance {
                id,
                class_id: g.obj_id,
                cad_to_cam,
                visibility: info.and_then(|i| i.get(k)).map(|i| i.visib_fract),
            });
        }
        Ok((label, instances))
    }
}

impl Scene {
    fn read(dir: &Path) -> Result<Self> {
        let gt_path = dir.join("scene_gt.json");
        let cam_path = dir.join("scene_camera.json");
        for (p, what) in [(&gt_path, "ground truth"), (&cam_path, "cameras")] {
            if !p.exists() {
                return Err(DataError::format(
                    p,
                    format!(
                        "missing: a BOP scene folder needs scene_gt.json and scene_camera.json \
                         (its {what})"
                    ),
                ));
            }
        }
        let info_path = dir.join("scene_gt_info.json");
        let info: Option<BTreeMap<u32, Vec<GtInfoEntry>>> = if info_path.exists() {
            Some(read_keyed(&info_path)?)
        } else {
            None
        };
        let gt: BTreeMap<u32, Vec<GtEntry>> = read_keyed(&gt_path)?;
        if let Some(info) = &info {
            for (im, entries) in info {
                for (k, e) in entries.iter().enumerate() {
                    if !(0.0..=1.0).contains(&e.visib_fract) {
                        return Err(DataError::format(
                            &info_path,
                            format!(
                                "image {im} object {k}: visib_fract = {}: expected a fraction in \
                                 [0, 1]",
                                e.visib_fract
                            ),
                        ));
                    }
                }
            }
            for (im, g) in &gt {
                if let Some(i) = info.get(im).filter(|i| i.len() != g.len()) {
                    return Err(DataError::format(
                        &info_path,
                        format!(
                            "image {im} has {} entries but scene_gt.json has {} objects",
                            i.len(),
                            g.len()
                        ),
                    ));
                }
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            gt,
            camera: read_keyed(&cam_path)?,
            info,
        })
    }
}

/// Writes `frames` (image id, frame) as scene `scene` of the BOP split folder `split_dir`:
/// colour and depth PNGs (depth in units of [`WRITE_DEPTH_SCALE`] mm), one visible mask per
/// object of class > 0 (the bin of generated scenes is left out), and the three JSON files.
/// Visibility is written where the frame knows it. Files are written atomically.
pub fn write_scene(split_dir: &Path, scene: u32, frames: &[(u32, &Frame)]) -> Result<()> {
    let dir = split_dir.join(format!("{scene:06}"));
    for sub in ["rgb", "depth", "mask_visib"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| DataError::io(dir.join(sub), e))?;
    }
    let mut gt = BTreeMap::new();
    let mut camera = BTreeMap::new();
    let mut info = BTreeMap::new();
    let mut all_visible = true;
    for &(im, f) in frames {
        let (w, h) = (f.width(), f.height());
        write_atomic(
            &dir.join("rgb").join(format!("{im:06}.png")),
            &imageio::encode_rgb(w, h, &f.rgb)?,
        )?;
        let depth: Vec<u16> = f
            .depth
            .iter()
            .map(|&d| {
                let v = (d as f64 * MM_PER_M / WRITE_DEPTH_SCALE).round();
                if v.is_finite() && v > 0.0 {
                    v.min(u16::MAX as f64) as u16
                } else {
                    0
                }
            })
            .collect();
        write_atomic(
            &dir.join("depth").join(format!("{im:06}.png")),
            &imageio::encode_u16(w, h, &depth)?,
        )?;
        let mut gts = Vec::new();
        let mut infos = Vec::new();
        for inst in f.instances.iter().filter(|i| i.class_id > 0) {
            let k = gts.len();
            let mask: Vec<u16> = f
                .label
                .iter()
                .map(|&l| if l == inst.id { 255 } else { 0 })
                .collect();
            let visible = mask.iter().filter(|&&m| m > 0).count() as u64;
            let bytes = imageio::encode_u16(w, h, &mask)?;
            write_atomic(
                &dir.join("mask_visib").join(format!("{im:06}_{k:06}.png")),
                &bytes,
            )?;
            let r = inst.cad_to_cam.rotation.to_rotation_matrix();
            let t = inst.cad_to_cam.translation.vector * MM_PER_M;
            gts.push(GtEntry {
                r: r.matrix().transpose().iter().copied().collect(),
                t: t.iter().copied().collect(),
                obj_id: inst.class_id,
            });
            all_visible &= inst.visibility.is_some();
            infos.push(GtInfoEntry {
                visib_fract: inst.visibility.unwrap_or(f64::NAN),
                px_count_visib: visible,
            });
        }
        let (r_w2c, t_w2c) = match f.cam_to_world {
            Some(c2w) => {
                let w2c: Pose = c2w.inverse();
                (
                    Some(
                        w2c.rotation
                            .to_rotation_matrix()
                            .matrix()
                            .transpose()
                            .iter()
                            .copied()
                            .collect(),
                    ),
                    Some(
                        (w2c.translation.vector * MM_PER_M)
                            .iter()
                            .copied()
                            .collect(),
                    ),
                )
            }
            None => (None, None),
        };
        let k = f.intrinsics.to_rows();
        camera.insert(
            im.to_string(),
            CameraEntry {
                k: k.iter().flatten().copied().collect(),
                depth_scale: WRITE_DEPTH_SCALE,
                r_w2c,
                t_w2c,
            },
        );
        gt.insert(im.to_string(), gts);
        info.insert(im.to_string(), infos);
    }
    write_atomic(&dir.join("scene_gt.json"), &to_json(&gt))?;
    write_atomic(&dir.join("scene_camera.json"), &to_json(&camera))?;
    if all_visible {
        write_atomic(&dir.join("scene_gt_info.json"), &to_json(&info))?;
    }
    Ok(())
}

fn to_json<T: Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).expect("maps of finite numbers serialise")
}

/// One row of a BOP results CSV (`scene_id,im_id,obj_id,score,R,t,time`).
#[derive(Debug, Clone, PartialEq)]
pub struct BopResult {
    /// Scene of the image.
    pub scene_id: u32,
    /// Image id within the scene.
    pub im_id: u32,
    /// Object (class) id.
    pub obj_id: u32,
    /// Confidence of the estimate.
    pub score: f64,
    /// `T_cad2cam`, metres.
    pub pose: Pose,
    /// Seconds for the whole image (the same for every row of an image; -1 = unknown).
    pub time: f64,
}

/// The BOP results CSV header.
const RESULTS_HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

/// Reads a BOP results CSV (R row-major, 9 numbers; t in millimetres, 3 numbers, each
/// space-separated). Errors name the file and line.
pub fn read_results_csv(path: &Path) -> Result<Vec<BopResult>> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    // The csv crate splits the fields (quoted ones included) and skips blank lines; the
    // header is checked here so that its message names what was expected.
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(bytes.as_slice());
    let mut records = reader.records();
    let not_csv = |e: csv::Error| {
        let line = e.position().map_or(0, |p| p.line());
        DataError::format(path, format!("line {line}: not CSV text: {e}"))
    };
    let header = records.next().transpose().map_err(not_csv)?;
    let header_text = header
        .as_ref()
        .map(|h| h.iter().collect::<Vec<_>>().join(","))
        .unwrap_or_default();
    if header_text.replace(' ', "") != RESULTS_HEADER {
        return Err(DataError::format(
            path,
            format!(
                "line 1 is {header_text:?}: expected the BOP results header `{RESULTS_HEADER}`"
            ),
        ));
    }
    let mut out = Vec::new();
    for record in records {
        let cols = record.map_err(not_csv)?;
        let line = cols.position().map_or(0, |p| p.line());
        let at = |m: String| DataError::format(path, format!("line {line}: {m}"));
        if cols.len() != 7 {
            return Err(at(format!(
                "{} comma-separated fields: expected 7 ({RESULTS_HEADER})",
                cols.len()
            )));
        }
        let id = |k: usize, name: &str| {
            cols[k].parse::<u32>().map_err(|_| {
                at(format!(
                    "`{name}` = {:?}: expected a whole number",
                    &cols[k]
                ))
            })
        };
        let real = |k: usize, name: &str| {
            cols[k]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    at(format!(
                        "`{name}` = {:?}: expected a finite number",
                        &cols[k]
                    ))
                })
        };
        let list = |k: usize, name: &str, n: usize| -> Result<Vec<f64>> {
            let v: Vec<f64> = cols[k]
                .split_whitespace()
                .map(|x| x.parse::<f64>().ok().filter(|v| v.is_finite()))
                .collect::<Option<_>>()
                .ok_or_else(|| at(format!("`{name}` has a value that is not a finite number")))?;
            if v.len() != n {
                return Err(at(format!(
                    "`{name}` has {} numbers: expected {n}{}",
                    v.len(),
                    if n == 9 {
                        " (row-major 3x3)"
                    } else {
                        " (millimetres)"
                    }
                )));
            }
            Ok(v)
        };
        let r = rotation(&list(4, "R", 9)?);
        let t = Vector3::from_column_slice(&list(5, "t", 3)?) / MM_PER_M;
        let pose = pose_from_rt(&r, &t).map_err(|e| at(e.to_string()))?;
        out.push(BopResult {
            scene_id: id(0, "scene_id")?,
            im_id: id(1, "im_id")?,
            obj_id: id(2, "obj_id")?,
            score: real(3, "score")?,
            pose,
            time: real(6, "time")?,
        });
    }
    Ok(out)
}

/// Writes rows as a BOP results CSV (R to 6 decimals, t in millimetres to 3).
pub fn results_csv(rows: &[BopResult]) -> String {
    let header: Vec<&str> = RESULTS_HEADER.split(',').collect();
    crate::csv_table::csv_text(
        &header,
        rows.iter().map(|r| {
            let m = r.pose.rotation.to_rotation_matrix();
            let rot: Vec<String> = m
                .matrix()
                .transpose()
                .iter()
                .map(|v| format!("{v:.6}"))
                .collect();
            let t = r.pose.translation.vector * MM_PER_M;
            [
                r.scene_id.to_string(),
                r.im_id.to_string(),
                r.obj_id.to_string(),
                format!("{:.6}", r.score),
                rot.join(" "),
                format!("{:.3} {:.3} {:.3}", t.x, t.y, t.z),
                format!("{:.4}", r.time),
            ]
        }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::look_at;
    use nalgebra::{Point3, UnitQuaternion};

    /// A 40x30 frame with two objects of one class and one of another, every value known.
    fn frame() -> Frame {
        let intrinsics = Intrinsics {
            fx: 50.0,
            fy: 52.0,
            cx: 19.5,
            cy: 14.5,
            width: 40,
            height: 30,
        };
        let n = 40 * 30;
        let mut label = vec![0u16; n];
        for (i, l) in label.iter_mut().enumerate() {
            let (u, v) = (i % 40, i / 40);
            *l = match (u, v) {
                (0..=9, _) => 3,
                (10..=19, 0..=14) => 7,
                (20..=29, _) => 9,
                _ => 0,
            };
        }
        let pose = |x: f64, a: f64| {
            Pose::from_parts(
                nalgebra::Translation3::new(x, -0.02, 0.8),
                UnitQuaternion::from_euler_angles(a, 0.3 * a, -a),
            )
        };
        Frame {
            id: "t".into(),
            intrinsics,
            rgb: (0..3 * n).map(|i| (i * 7 % 251) as u8).collect(),
            depth: (0..n)
                .map(|i| {
                    if i % 11 == 0 {
                        0.0
                    } else {
                        0.5 + i as f32 * 1e-4
                    }
                })
                .collect(),
            label,
            cam_to_world: Some(
                look_at(
                    &Point3::new(0.3, -0.2, 0.9),
                    &Point3::origin(),
                    &Vector3::z(),
                )
                .unwrap(),
            ),
            instances: vec![
                Instance {
                    id: 3,
                    class_id: 5,
                    cad_to_cam: pose(-0.1, 0.4),
                    visibility: Some(0.9),
                },
                Instance {
                    id: 7,
                    class_id: 5,
                    cad_to_cam: pose(0.0, -1.2),
                    visibility: Some(0.4),
                },
                Instance {
                    id: 9,
                    class_id: 12,
                    cad_to_cam: pose(0.1, 2.5),
                    visibility: Some(1.0),
                },
            ],
            layout: None,
        }
    }

    #[test]
    fn a_written_scene_reads_back_as_the_same_frame() {
        let tmp = tempfile::tempdir().unwrap();
        let f = frame();
        write_scene(&tmp.path().join("test"), 4, &[(0, &f), (3, &f)]).unwrap();
        let bop = Bop::open(tmp.path(), "test").unwrap();
        assert_eq!(bop.frames(), &[(4, 0), (4, 3)]);
        let g = bop.read_frame(4, 3).unwrap();
        assert_eq!(g.id, "test/000004/000003");
        assert_eq!(g.intrinsics, f.intrinsics);
        assert_eq!(g.rgb, f.rgb);
        // Depth within the 0.1 mm of the PNG units; holes stay holes.
        for (a, b) in g.depth.iter().zip(&f.depth) {
            assert!((a - b).abs() <= 0.5e-4 + 1e-7, "{a} {b}");
            assert_eq!(*a == 0.0, *b == 0.0);
        }
        // Instances renumbered 1, 2, 3 in ground-truth order; two of class 5.
        let ids: Vec<(u16, u32)> = g.instances.iter().map(|i| (i.id, i.class_id)).collect();
        assert_eq!(ids, vec![(1, 5), (2, 5), (3, 12)]);
        for (a, b) in g.instances.iter().zip(&f.instances) {
            assert!(
                (a.cad_to_cam.translation.vector - b.cad_to_cam.translation.vector).norm() < 1e-12
            );
            let rot = |p: &Pose| p.rotation.to_rotation_matrix().into_inner();
            assert!((rot(&a.cad_to_cam) - rot(&b.cad_to_cam)).abs().max() < 1e-12);
            assert_eq!(a.visibility, b.visibility);
        }
        let renumber = |l: u16| match l {
            3 => 1,
            7 => 2,
            9 => 3,
            _ => 0,
        };
        assert!(
            g.label
                .iter()
                .zip(&f.label)
                .all(|(&a, &b)| a == renumber(b))
        );
        let (c, d) = (g.cam_to_world.unwrap(), f.cam_to_world.unwrap());
        assert!((c.translation.vector - d.translation.vector).norm() < 1e-12);
        let (rc, rd) = (
            c.rotation.to_rotation_matrix(),
            d.rotation.to_rotation_matrix(),
        );
        assert!((rc.matrix() - rd.matrix()).abs().max() < 1e-12);
        assert_eq!(
            bop.instance_classes(4, 0).unwrap(),
            vec![(5, Some(0.9)), (5, Some(0.4)), (12, Some(1.0))]
        );
    }

    #[test]
    fn test_targets_select_the_images_of_a_test_split() {
        let tmp = tempfile::tempdir().unwrap();
        let f = frame();
        write_scene(&tmp.path().join("test"), 1, &[(0, &f), (5, &f), (9, &f)]).unwrap();
        std::fs::write(
            tmp.path().join("test_targets_bop19.json"),
            r#"[{"scene_id": 1, "im_id": 5, "obj_id": 5, "inst_count": 2}]"#,
        )
        .unwrap();
        assert_eq!(Bop::open(tmp.path(), "test").unwrap().frames(), &[(1, 5)]);
    }

    /// Writes one scene, lets `damage` change it, and returns the error of opening and
    /// reading its image 0.
    fn error_after(damage: impl FnOnce(&Path)) -> String {
        let tmp = tempfile::tempdir().unwrap();
        let f = frame();
        write_scene(&tmp.path().join("test"), 0, &[(0, &f)]).unwrap();
        damage(&tmp.path().join("test/000000"));
        match Bop::open(tmp.path(), "test").and_then(|b| b.read_frame(0, 0)) {
            Ok(_) => panic!("the damaged scene was read"),
            Err(e) => e.to_string(),
        }
    }

    fn edit(path: &Path, from: &str, to: &str) {
        let text = std::fs::read_to_string(path).unwrap();
        assert!(text.contains(from), "{text}");
        std::fs::write(path, text.replacen(from, to, 1)).unwrap();
    }

    #[test]
    fn damaged_scenes_give_errors_that_name_the_file_and_what_was_expected() {
        let e = error_after(|d| std::fs::remove_file(d.join("scene_gt.json")).unwrap());
        assert!(e.contains("scene_gt.json: missing"), "{e}");
        let e = error_after(|d| {
            edit(
                &d.join("scene_camera.json"),
                "\"cam_K\":[",
                "\"cam_K\":[1.0,",
            )
        });
        assert!(
            e.contains("scene_camera.json")
                && e.contains("`cam_K` has 10 values")
                && e.contains("3x3"),
            "{e}"
        );
        let e = error_after(|d| {
            edit(
                &d.join("scene_camera.json"),
                "\"depth_scale\":0.1",
                "\"depth_scale\":0",
            )
        });
        assert!(e.contains("`depth_scale` = 0"), "{e}");
        // Metres where millimetres are expected: 1000x too small is legal; 1000x too large is
        // named (a translation of 800 m).
        let e = error_after(|d| {
            let p = d.join("scene_gt.json");
            let text = std::fs::read_to_string(&p).unwrap();
            let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
            for t in v["0"][0]["cam_t_m2c"].as_array_mut().unwrap() {
                *t = serde_json::json!(t.as_f64().unwrap() * 1000.0);
            }
            std::fs::write(&p, v.to_string()).unwrap();
        });
        assert!(e.contains("expected millimetres"), "{e}");
        let e =
            error_after(|d| std::fs::remove_file(d.join("mask_visib/000000_000001.png")).unwrap());
        assert!(e.contains("000000_000001.png: file not found"), "{e}");
        let e = error_after(|d| edit(&d.join("scene_gt.json"), "\"obj_id\":5", "\"obj_id\":0"));
        assert!(e.contains("`obj_id` 0"), "{e}");
        let e =
            error_after(|d| std::fs::write(d.join("scene_gt_info.json"), "{\"0\": []}").unwrap());
        assert!(
            e.contains("image 0 has 0 entries but scene_gt.json has 3"),
            "{e}"
        );
        // The third probe: a visibility of 2.0 was accepted.
        let e = error_after(|d| {
            let p = d.join("scene_gt_info.json");
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            v["0"][1]["visib_fract"] = serde_json::json!(2.0);
            std::fs::write(&p, v.to_string()).unwrap();
        });
        assert!(
            e.contains("scene_gt_info.json")
                && e.contains("image 0 object 1: visib_fract = 2")
                && e.contains("[0, 1]"),
            "{e}"
        );
        let e = error_after(|d| std::fs::write(d.join("scene_gt.json"), "{\"x\": []}").unwrap());
        assert!(e.contains("key `x`: expected an image id"), "{e}");
        // A rotation that is not rigid.
        let e = error_after(|d| {
            let p = d.join("scene_gt.json");
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            v["0"][0]["cam_R_m2c"][0] = serde_json::json!(3.0);
            std::fs::write(&p, v.to_string()).unwrap();
        });
        assert!(
            e.contains("image 0, object 0") && e.contains("not a rigid rotation"),
            "{e}"
        );
    }

    #[test]
    fn a_missing_split_or_a_jpeg_colour_image_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let e = Bop::open(tmp.path(), "test").unwrap_err().to_string();
        assert!(e.contains("not a BOP dataset with a `test` split"), "{e}");
        let f = frame();
        write_scene(&tmp.path().join("train_pbr"), 0, &[(0, &f)]).unwrap();
        let d = tmp.path().join("train_pbr/000000/rgb");
        std::fs::rename(d.join("000000.png"), d.join("000000.jpg")).unwrap();
        let e = Bop::open(tmp.path(), "train_pbr")
            .unwrap()
            .read_frame(0, 0)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("000000.jpg: JPEG colour images are not read"),
            "{e}"
        );
    }

    #[test]
    fn results_csv_round_trips_and_bad_rows_are_named() {
        let f = frame();
        let rows: Vec<BopResult> = f
            .instances
            .iter()
            .enumerate()
            .map(|(k, i)| BopResult {
                scene_id: 3,
                im_id: 7,
                obj_id: i.class_id,
                score: 0.5 + k as f64 * 0.1,
                pose: i.cad_to_cam,
                time: 1.25,
            })
            .collect();
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("r.csv");
        std::fs::write(&p, results_csv(&rows)).unwrap();
        let back = read_results_csv(&p).unwrap();
        assert_eq!(back.len(), 3);
        for (a, b) in back.iter().zip(&rows) {
            assert_eq!(
                (a.scene_id, a.im_id, a.obj_id),
                (b.scene_id, b.im_id, b.obj_id)
            );
            assert!((a.score - b.score).abs() < 1e-6 && (a.time - 1.25).abs() < 1e-9);
            // t to 1 um, R to 1e-6 (six decimals).
            assert!((a.pose.translation.vector - b.pose.translation.vector).norm() < 1e-6);
            assert!(a.pose.rotation.angle_to(&b.pose.rotation) < 1e-5);
        }
        let bad = |text: &str| {
            std::fs::write(&p, text).unwrap();
            read_results_csv(&p).unwrap_err().to_string()
        };
        let good = results_csv(&rows);
        let row = good.lines().nth(1).unwrap();
        let e = bad("scene,im\n");
        assert!(e.contains("expected the BOP results header"), "{e}");
        let e = bad(&format!(
            "{RESULTS_HEADER}\n{}\n",
            row.replacen(",", ";", 1)
        ));
        assert!(e.contains("line 2: 6 comma-separated fields"), "{e}");
        let fields: Vec<&str> = row.split(',').collect();
        let with = |k: usize, v: &str| {
            let mut f = fields.clone();
            f[k] = v;
            format!("{RESULTS_HEADER}\n{row}\n{}\n", f.join(","))
        };
        let e = bad(&with(4, "1 0 0 0 1 0 0 0"));
        assert!(e.contains("line 3: `R` has 8 numbers: expected 9"), "{e}");
        let e = bad(&with(4, "2 0 0 0 1 0 0 0 1"));
        assert!(
            e.contains("line 3") && e.contains("not a rigid rotation"),
            "{e}"
        );
        let e = bad(&with(5, "1 2 NaN"));
        assert!(
            e.contains("`t` has a value that is not a finite number"),
            "{e}"
        );
        let e = bad(&with(2, "-1"));
        assert!(
            e.contains("`obj_id` = \"-1\": expected a whole number"),
            "{e}"
        );
    }
}
