//! One RGB-D frame with instance labels and ground truth, whatever dataset it came from, and the
//! readers of the generated Cluttered-YCB format and of the real YCB-Video layout.

use std::path::{Path, PathBuf};

use crate::error::{DataError, Result};
use crate::format::{self, DatasetInfo, FrameMeta};
use crate::geometry::{Intrinsics, OrganizedCloud, Pose};
use crate::imageio::{self, Image};
use crate::models::ModelSet;
use crate::render::{RenderObject, render_alone_mask};
use crate::scene::SceneLayout;
use crate::ycb_video::YcbVideoMeta;

/// One object instance of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    /// Its value in the label image.
    pub id: u16,
    /// Class id 1..=21 (0 = bin, never a target).
    pub class_id: u32,
    /// `T_cad2cam`.
    pub cad_to_cam: Pose,
    /// Visible / alone pixels, when known.
    pub visibility: Option<f64>,
}

impl Instance {
    /// The instance of a generated frame's `meta.json` entry.
    pub fn from_meta(m: &crate::format::InstanceMeta) -> Self {
        Self {
            id: m.instance_id,
            class_id: m.class_id,
            cad_to_cam: m.cad_to_cam,
            visibility: Some(m.visibility),
        }
    }
}

/// An RGB-D frame with labels, camera and ground truth.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Where it came from, for messages: `<scene>/<frame>` or a YCB-Video id.
    pub id: String,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Row-major RGB8.
    pub rgb: Vec<u8>,
    /// Metres, row-major; 0 = no return.
    pub depth: Vec<f32>,
    /// Instance id per pixel; 0 = background.
    pub label: Vec<u16>,
    /// `T_cam2world` when the dataset has it.
    pub cam_to_world: Option<Pose>,
    /// The objects of the frame with their poses and visibilities.
    pub instances: Vec<Instance>,
    /// The bin and ground of a generated scene (for the background "full" grids).
    pub layout: Option<SceneLayout>,
}

impl Frame {
    /// Image width, pixels.
    pub fn width(&self) -> u32 {
        self.intrinsics.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> u32 {
        self.intrinsics.height
    }

    /// The depth back-projected: one camera-frame point per pixel.
    pub fn cloud(&self) -> OrganizedCloud {
        OrganizedCloud::from_depth(&self.depth, &self.intrinsics)
            .expect("frame images share the camera size")
    }

    /// Checks that the images agree in size with the camera.
    fn validate(&self, what: &Path) -> Result<()> {
        let n = (self.width() * self.height()) as usize;
        if self.rgb.len() != 3 * n || self.depth.len() != n || self.label.len() != n {
            return Err(DataError::format(
                what,
                format!(
                    "image sizes disagree: colour {} px, depth {} px, label {} px, camera {}x{}",
                    self.rgb.len() / 3,
                    self.depth.len(),
                    self.label.len(),
                    self.width(),
                    self.height()
                ),
            ));
        }
        Ok(())
    }
}

/// The image at `path` has the size `w` x `h` that `source` (a meta file or the colour image)
/// gives.
pub(crate) fn same_size<T>(
    path: &Path,
    img: &Image<T>,
    w: u32,
    h: u32,
    source: &Path,
) -> Result<()> {
    if img.width != w || img.height != h {
        return Err(DataError::format(
            path,
            format!(
                "image is {}x{}, expected {w}x{h} (the size given by {})",
                img.width,
                img.height,
                source.display()
            ),
        ));
    }
    Ok(())
}

/// Every non-zero value of the label image is an instance id of the meta.
fn check_labels(path: &Path, label: &[u16], meta: &FrameMeta) -> Result<()> {
    let mut known = vec![false; 1 << 16];
    known[0] = true;
    for inst in &meta.instances {
        known[inst.instance_id as usize] = true;
    }
    if let Some(v) = label.iter().find(|&&v| !known[v as usize]) {
        return Err(DataError::format(
            path,
            format!("label value {v} is not an instance id of the frame's meta.json"),
        ));
    }
    Ok(())
}

/// A generated Cluttered-YCB dataset on disk.
#[derive(Debug, Clone)]
pub struct ClutteredYcb {
    /// The dataset folder.
    pub root: PathBuf,
    /// Its `dataset.json`.
    pub info: DatasetInfo,
}

morefusion_choice::choice! {
    /// Which split of a generated dataset.
    pub enum SplitName ("split") {
        /// The training scenes.
        Train = "train",
        /// The validation scenes.
        Val = "val",
        /// Every scene.
        All = "all",
    }
}

impl ClutteredYcb {
    /// Opens a generated dataset (reads and checks `dataset.json`).
    pub fn open(root: &Path) -> Result<Self> {
        let info = DatasetInfo::read(&root.join("dataset.json"))?;
        Ok(Self {
            root: root.to_path_buf(),
            info,
        })
    }

    /// The `(scene, frame)` pairs of a split. A scene of the split without its finished
    /// `scene.json` (generation stopped, or a folder deleted) is an error naming the scenes.
    pub fn frames(&self, split: SplitName) -> Result<Vec<(u32, u32)>> {
        let scenes: Vec<u32> = match split {
            SplitName::Train => self.info.split.train.clone(),
            SplitName::Val => self.info.split.val.clone(),
            SplitName::All => (0..self.info.scenes).collect(),
        };
        let missing: Vec<String> = scenes
            .iter()
            .filter(|&&s| !format::scene_dir(&self.root, s).join("scene.json").exists())
            .map(|s| format!("{s:06}"))
            .collect();
        if !missing.is_empty() {
            let shown: Vec<&str> = missing.iter().take(8).map(String::as_str).collect();
            return Err(DataError::format(
                &self.root,
                format!(
                    "{} of the {} scenes of this split are missing or unfinished (no scene.json): \
                     {}{}; finish them with `morefusion generate` on this folder (it resumes)",
                    missing.len(),
                    scenes.len(),
                    shown.join(", "),
                    if missing.len() > shown.len() {
                        ", ..."
                    } else {
                        ""
                    }
                ),
            ));
        }
        Ok(scenes
            .into_iter()
            .flat_map(|s| (0..self.info.frames_per_scene).map(move |f| (s, f)))
            .collect())
    }

    /// Checks a frame's meta against the dataset: its classes are the bin (0) or among
    /// `dataset.json`'s classes.
    pub fn check_meta(&self, meta: &FrameMeta, path: &Path) -> Result<()> {
        for inst in &meta.instances {
            if inst.class_id != 0 && !self.info.classes.iter().any(|c| c.id == inst.class_id) {
                return Err(DataError::format(
                    path,
                    format!(
                        "instance {} has class {}, which is not among the classes of \
                         dataset.json",
                        inst.instance_id, inst.class_id
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Checks that `models` are the object models the dataset was generated with: the same
    /// kind (the embedded procedural shapes, which carry the YCB names, or a folder) and, for
    /// folders, the same class names. A dataset rendered from the YCB meshes read with the
    /// procedural shapes would train and score against the wrong geometry. A folder at another
    /// path with the same classes is accepted (data moves between machines); classes without a
    /// model here are left to the caller (a network may cover a subset).
    pub fn check_models(&self, models: &ModelSet) -> Result<()> {
        use crate::models::ModelSource;
        let describe = |m: &ModelSource| match m {
            ModelSource::Folder { path } => format!("the models folder {}", path.display()),
            ModelSource::Procedural => "the embedded procedural objects".to_string(),
        };
        let kinds_differ = matches!(
            (&self.info.models, &models.source),
            (ModelSource::Procedural, ModelSource::Folder { .. })
                | (ModelSource::Folder { .. }, ModelSource::Procedural)
        );
        let renamed: Vec<String> = self
            .info
            .classes
            .iter()
            .filter_map(|c| {
                let m = models.get(c.id)?;
                (m.class.name != c.name).then(|| format!("{} {} is {}", c.id, c.name, m.class.name))
            })
            .collect();
        if !kinds_differ && renamed.is_empty() {
            return Ok(());
        }
        let why = if kinds_differ {
            format!("the models given are {}", describe(&models.source))
        } else {
            format!("in the models given class {}", renamed.join(", "))
        };
        Err(DataError::format(
            self.root.join("dataset.json"),
            format!(
                "generated with {}, but {why}; pass the models it was generated with (--models \
                 DIR, or --models procedural)",
                describe(&self.info.models)
            ),
        ))
    }

    /// Reads one frame.
    pub fn read_frame(&self, scene: u32, frame: u32) -> Result<Frame> {
        let dir = format::scene_dir(&self.root, scene);
        let meta_path = format::frame_file(&dir, frame, "meta.json");
        let meta = FrameMeta::read(&meta_path)?;
        self.check_meta(&meta, &meta_path)?;
        let intr = meta
            .intrinsics()
            .map_err(|e| DataError::format(&meta_path, e.to_string()))?;
        let color_path = format::frame_file(&dir, frame, "color.png");
        let color = imageio::read_rgb(&color_path)?;
        same_size(&color_path, &color, intr.width, intr.height, &meta_path)?;
        let depth_path = format::frame_file(&dir, frame, "depth.png");
        let depth = imageio::read_u16(&depth_path)?;
        same_size(&depth_path, &depth, intr.width, intr.height, &meta_path)?;
        let label_path = format::frame_file(&dir, frame, "label.png");
        let label = imageio::read_label(&label_path)?;
        same_size(&label_path, &label, intr.width, intr.height, &meta_path)?;
        check_labels(&label_path, &label.data, &meta)?;
        let scene_path = dir.join("scene.json");
        let layout: SceneLayout = serde_json::from_slice(
            &std::fs::read(&scene_path).map_err(|e| DataError::io(&scene_path, e))?,
        )
        .map_err(|e| DataError::format(&scene_path, format!("not a valid scene.json: {e}")))?;
        let scale = meta.depth_scale;
        let f = Frame {
            id: format!("{scene:06}/{frame:06}"),
            intrinsics: intr,
            rgb: color.data,
            depth: depth
                .data
                .iter()
                .map(|&d| (d as f64 / scale) as f32)
                .collect(),
            label: label.data,
            cam_to_world: meta.cam_to_world,
            instances: meta.instances.iter().map(Instance::from_meta).collect(),
            layout: Some(layout),
        };
        f.validate(&meta_path)?;
        Ok(f)
    }
}

/// The real YCB-Video dataset: `data/<seq>/<frame>-{color,depth,label}.png`, `-meta.mat`,
/// `image_sets/<split>.txt` (lines `<seq>/<frame>`), and `models/`.
#[derive(Debug, Clone)]
pub struct YcbVideo {
    /// The dataset root (`data/`, `image_sets/`).
    pub root: PathBuf,
}

impl YcbVideo {
    /// Opens a YCB-Video root (refused without `data/`).
    pub fn open(root: &Path) -> Result<Self> {
        if !root.join("data").is_dir() {
            return Err(DataError::format(
                root,
                "not a YCB-Video folder: expected data/<seq>/<frame>-color.png",
            ));
        }
        Ok(Self {
            root: root.to_path_buf(),
        })
    }

    /// Frame ids (`<seq>/<frame>`) listed in `image_sets/<name>.txt`; `syn` (without such a
    /// file) is every frame of the synthetic `data_syn/` folder, ids `data_syn/<frame>`.
    pub fn image_set(&self, name: &str) -> Result<Vec<String>> {
        let path = self.root.join("image_sets").join(format!("{name}.txt"));
        if name == SYN_SPLIT && !path.exists() {
            let dir = self.root.join(SYN_FOLDER);
            let entries = std::fs::read_dir(&dir).map_err(|e| DataError::io(&dir, e))?;
            let mut ids: Vec<String> = entries
                .filter_map(|e| e.ok())
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    name.strip_suffix("-meta.mat")
                        .map(|f| format!("{SYN_FOLDER}/{f}"))
                })
                .collect();
            ids.sort();
            return Ok(ids);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| DataError::io(&path, e))?;
        // A frame listed twice would be evaluated (and weigh in the AUC) twice.
        let mut first_line = std::collections::HashMap::new();
        let mut ids = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let id = line.trim();
            if id.is_empty() {
                continue;
            }
            if let Some(first) = first_line.insert(id.to_string(), n + 1) {
                return Err(DataError::format(
                    &path,
                    format!(
                        "line {}: frame {id} is listed twice (also line {first})",
                        n + 1
                    ),
                ));
            }
            ids.push(id.to_string());
        }
        Ok(ids)
    }

    /// Path prefix of frame `id`: `data/<seq>/<frame>`, or `data_syn/<frame>` for synthetic ids.
    pub fn prefix(&self, id: &str) -> PathBuf {
        if id.starts_with(&format!("{SYN_FOLDER}/")) {
            self.root.join(id)
        } else {
            self.root.join("data").join(id)
        }
    }

    /// Reads frame `<seq>/<frame>`; see [`read_ycb_video_frame`].
    pub fn read_frame(&self, id: &str, models: Option<&ModelSet>) -> Result<Frame> {
        read_ycb_video_frame(&self.prefix(id), models)
    }
}

/// The split name of YCB-Video's synthetic frames (the authors' `data_syn`, 80k frames).
pub const SYN_SPLIT: &str = "syn";
/// Folder of YCB-Video's synthetic frames.
pub const SYN_FOLDER: &str = "data_syn";

/// Reads a YCB-Video frame from its path prefix (`.../000001` for `000001-color.png` etc.).
/// The label image holds class ids, so instance id = class id. With `models`, visibility is
/// computed by rendering each model alone at its pose.
pub fn read_ycb_video_frame(prefix: &Path, models: Option<&ModelSet>) -> Result<Frame> {
    let file = |kind: &str| {
        let name = format!(
            "{}-{kind}",
            prefix.file_name().and_then(|n| n.to_str()).unwrap_or("")
        );
        prefix.with_file_name(name)
    };
    let color_path = file("color.png");
    let color = imageio::read_rgb(&color_path)?;
    let depth_path = file("depth.png");
    let depth = imageio::read_u16(&depth_path)?;
    same_size(&depth_path, &depth, color.width, color.height, &color_path)?;
    let label_path = file("label.png");
    let label = imageio::read_label(&label_path)?;
    same_size(&label_path, &label, color.width, color.height, &color_path)?;
    let meta_path = file("meta.mat");
    let meta = YcbVideoMeta::read(&meta_path)?;
    let intr = meta
        .intrinsics(color.width, color.height)
        .map_err(|e| DataError::format(&meta_path, e.to_string()))?;
    let mut instances = Vec::new();
    for (&class_id, pose) in meta.class_ids.iter().zip(&meta.poses) {
        if class_id == 0 || class_id > u16::MAX as u32 {
            return Err(DataError::format(
                &meta_path,
                format!("class id {class_id} in cls_indexes is not a YCB-Video class"),
            ));
        }
        let visibility = models.and_then(|m| m.get(class_id)).map(|m| {
            let mask = render_alone_mask(
                &intr,
                &RenderObject {
                    mesh: &m.mesh,
                    pose: *pose,
                    instance_id: 1,
                },
            );
            let alone = mask.iter().filter(|&&v| v).count();
            let visible = label
                .data
                .iter()
                .zip(&mask)
                .filter(|(l, m)| **m && **l as u32 == class_id)
                .count();
            if alone == 0 {
                0.0
            } else {
                (visible as f64 / alone as f64).min(1.0)
            }
        });
        instances.push(Instance {
            id: class_id as u16,
            class_id,
            cad_to_cam: *pose,
            visibility,
        });
    }
    let f = Frame {
        id: prefix.display().to_string(),
        intrinsics: intr,
        rgb: color.data,
        depth: depth
            .data
            .iter()
            .map(|&d| (d as f64 / meta.factor_depth) as f32)
            .collect(),
        label: label.data,
        cam_to_world: None,
        instances,
        layout: None,
    };
    f.validate(&meta_path)?;
    Ok(f)
}

/// A frame from loose files (`morefusion predict`): an RGB PNG, a 16-bit depth PNG (metres =
/// value / `depth_scale`) and a label PNG of the same size. `instances` maps label values to
/// class ids; without it every label value is its own class id (the YCB-Video convention).
/// Ground-truth poses are unknown (identity) unless the instances carry them.
pub fn read_loose_frame(
    color: &Path,
    depth: &Path,
    label: &Path,
    intrinsics: Intrinsics,
    depth_scale: f64,
    instances: Option<Vec<Instance>>,
) -> Result<Frame> {
    if !(depth_scale > 0.0 && depth_scale.is_finite()) {
        return Err(DataError::invalid(format!(
            "depth scale {depth_scale}: expected a positive number (units per metre)"
        )));
    }
    let rgb = imageio::read_rgb(color)?;
    let (w, h) = (rgb.width, rgb.height);
    if w != intrinsics.width || h != intrinsics.height {
        return Err(DataError::format(
            color,
            format!(
                "image is {w}x{h} but the camera is {}x{}",
                intrinsics.width, intrinsics.height
            ),
        ));
    }
    let d = imageio::read_u16(depth)?;
    same_size(depth, &d, w, h, color)?;
    let l = imageio::read_label(label)?;
    same_size(label, &l, w, h, color)?;
    let instances = match instances {
        Some(v) => v,
        None => {
            let mut ids: Vec<u16> = l.data.iter().copied().filter(|&v| v > 0).collect();
            ids.sort_unstable();
            ids.dedup();
            ids.into_iter()
                .map(|id| Instance {
                    id,
                    class_id: id as u32,
                    cad_to_cam: Pose::identity(),
                    visibility: None,
                })
                .collect()
        }
    };
    let f = Frame {
        id: color.display().to_string(),
        intrinsics,
        rgb: rgb.data,
        depth: d
            .data
            .iter()
            .map(|&v| (v as f64 / depth_scale) as f32)
            .collect(),
        label: l.data,
        cam_to_world: None,
        instances,
        layout: None,
    };
    f.validate(color)?;
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An image set that lists a frame twice is refused naming both lines; blank lines and
    /// surrounding spaces are not frames.
    #[test]
    fn an_image_set_listing_a_frame_twice_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(tmp.path().join("data")).unwrap();
        std::fs::create_dir_all(tmp.path().join("image_sets")).unwrap();
        let set = tmp.path().join("image_sets/keyframe.txt");
        std::fs::write(&set, "0048/000001\n\n 0048/000002 \n").unwrap();
        let ds = YcbVideo::open(tmp.path()).unwrap();
        assert_eq!(
            ds.image_set("keyframe").unwrap(),
            ["0048/000001", "0048/000002"]
        );
        std::fs::write(&set, "0048/000001\n0048/000002\n0048/000001\n").unwrap();
        let err = ds.image_set("keyframe").unwrap_err().to_string();
        assert!(
            err.contains("keyframe.txt") && err.contains("line 3") && err.contains("line 1"),
            "{err}"
        );
    }
}
