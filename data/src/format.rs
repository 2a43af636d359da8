//! The on-disk format of a generated Cluttered-YCB dataset (documented in `docs/dataset-format.md`):
//!
//! ```text
//! <root>/dataset.json                     DatasetInfo
//! <root>/<scene:06>/scene.json            SceneLayout (bin, objects' T_cad2world)
//! <root>/<scene:06>/<frame:06>-color.png  RGB8
//! <root>/<scene:06>/<frame:06>-depth.png  uint16, depth_m = value / depth_scale, 0 = no return
//! <root>/<scene:06>/<frame:06>-label.png  uint16 instance id, 0 = nothing or ground
//! <root>/<scene:06>/<frame:06>-meta.json  FrameMeta
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::geometry::{Intrinsics, Pose};
use crate::models::{ClassInfo, ModelSource};

/// Name written to `dataset.json`.
pub const FORMAT_NAME: &str = "morefusion-cluttered-ycb";
/// Version of the format described here.
pub const FORMAT_VERSION: u32 = 1;
/// Depth PNG units per metre (0.1 mm steps, as YCB-Video's `factor_depth`).
pub const DEPTH_SCALE: f64 = 10_000.0;

pub use crate::geometry::{optional_pose_rows, pose_rows};

/// Train / val scene ids.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// Training scene ids.
    pub train: Vec<u32>,
    /// Validation scene ids.
    pub val: Vec<u32>,
}

impl Split {
    /// The paper's 5:1 split: every sixth scene (ids 5, 11, 17, ...) is validation.
    pub fn five_to_one(scenes: u32) -> Self {
        let (val, train): (Vec<u32>, Vec<u32>) = (0..scenes).partition(|s| s % 6 == 5);
        Self { train, val }
    }
}

/// `dataset.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub version: u32,
    /// The class table the dataset was generated with.
    pub classes: Vec<ClassInfo>,
    /// Where the object models came from.
    pub models: ModelSource,
    /// The camera of every frame.
    pub camera: Intrinsics,
    /// Depth PNG units per metre.
    pub depth_scale: f64,
    /// Number of scenes.
    pub scenes: u32,
    /// Frames rendered per scene.
    pub frames_per_scene: u32,
    /// The seed the dataset was generated with.
    pub seed: u64,
    /// The generator settings.
    pub generator: GeneratorConfig,
    /// Train / val scene ids.
    pub split: Split,
}

impl DatasetInfo {
    /// Reads and checks `dataset.json`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        let info: Self = serde_json::from_str(&text).map_err(|e| {
            DataError::format(
                path,
                format!(
                    "not a valid dataset.json: {e}{}",
                    non_json_number_hint(&text, &e)
                ),
            )
        })?;
        if info.format != FORMAT_NAME || info.version != FORMAT_VERSION {
            return Err(DataError::format(
                path,
                format!(
                    "format {} v{}: expected {FORMAT_NAME} v{FORMAT_VERSION}",
                    info.format, info.version
                ),
            ));
        }
        info.validate()
            .map_err(|e| DataError::format(path, e.to_string()))?;
        Ok(info)
    }

    /// Checks what the type cannot: a positive depth scale, a valid camera, at least one scene
    /// and frame, unique class ids, and splits of existing scenes that do not overlap.
    pub fn validate(&self) -> Result<()> {
        check_depth_scale(self.depth_scale)?;
        self.camera
            .validate()
            .map_err(|e| DataError::invalid(format!("camera: {e}")))?;
        if self.scenes == 0 || self.frames_per_scene == 0 {
            return Err(DataError::invalid(format!(
                "scenes = {}, frames_per_scene = {}: expected at least one of each",
                self.scenes, self.frames_per_scene
            )));
        }
        let mut ids = std::collections::HashSet::new();
        for c in &self.classes {
            if c.id == 0 || !ids.insert(c.id) {
                return Err(DataError::invalid(format!(
                    "classes: id {} is 0 (the bin) or appears twice",
                    c.id
                )));
            }
        }
        let train = scene_set("split.train", &self.split.train, self.scenes)?;
        scene_set("split.val", &self.split.val, self.scenes)?;
        if let Some(s) = self.split.val.iter().find(|s| train.contains(s)) {
            return Err(DataError::invalid(format!(
                "split: scene {s} is in both train and val (validation would measure \
                 training frames)"
            )));
        }
        Ok(())
    }
}

/// When a JSON parse error sits on a `NaN` / `Infinity` token (which JSON does not have), says
/// so; serde_json alone reports only "expected value".
pub fn non_json_number_hint(text: &str, e: &serde_json::Error) -> &'static str {
    let line = text.lines().nth(e.line().saturating_sub(1)).unwrap_or("");
    let rest = line.get(e.column().saturating_sub(1)..).unwrap_or("");
    let rest = rest.trim_start_matches('-');
    if ["NaN", "nan", "Infinity", "inf"]
        .iter()
        .any(|t| rest.starts_with(t))
    {
        " (NaN and infinities are not JSON numbers: the value is missing or was written by a \
         program that produced a non-finite number)"
    } else {
        ""
    }
}

/// The scenes of one split list as a set; a scene listed twice or not below `scenes` is an
/// error naming the list.
fn scene_set(name: &str, list: &[u32], scenes: u32) -> Result<std::collections::HashSet<u32>> {
    let mut set = std::collections::HashSet::new();
    for &s in list {
        if s >= scenes || !set.insert(s) {
            return Err(DataError::invalid(format!(
                "{name}: scene {s} is listed twice or not below scenes = {scenes}"
            )));
        }
    }
    Ok(set)
}

/// Largest translation accepted in a meta file, metres: anything beyond is a damaged value.
pub const MAX_TRANSLATION_M: f64 = 100.0;

/// Depth units per metre accepted: 1 (metres) to 10^6 (micrometres). YCB-Video writes 10,000,
/// most sensors' millimetre PNGs 1,000, TUM 5,000; a value outside is a wrong unit or a damaged
/// file (a tiny scale puts every pixel kilometres away).
pub const DEPTH_SCALE_RANGE: (f64, f64) = (1.0, 1e6);

/// `scale` (depth units per metre) within [`DEPTH_SCALE_RANGE`]; `what` names it in the message.
pub fn check_depth_scale_named(what: &str, scale: f64) -> Result<()> {
    let (lo, hi) = DEPTH_SCALE_RANGE;
    if !(scale.is_finite() && (lo..=hi).contains(&scale)) {
        return Err(DataError::invalid(format!(
            "{what} = {scale}: expected {lo}..={hi} depth units per metre (1000 for millimetres)"
        )));
    }
    Ok(())
}

fn check_depth_scale(scale: f64) -> Result<()> {
    check_depth_scale_named("depth_scale", scale)
}

/// One instance in a frame's `meta.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceMeta {
    /// Value of its pixels in the label image (1-based).
    pub instance_id: u16,
    /// Class id; 0 = the bin.
    pub class_id: u32,
    /// Pose of the object, `T_cad2cam`.
    #[serde(rename = "T_cad2cam", with = "pose_rows")]
    pub cad_to_cam: Pose,
    /// Visible pixels / pixels of the object rendered alone at this pose (0 when out of view).
    pub visibility: f64,
}

/// `<frame>-meta.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    /// Camera matrix, pixels.
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Depth PNG units per metre.
    pub depth_scale: f64,
    /// `None` for a sequence recorded without camera poses (`morefusion run` then tracks the
    /// camera with its RGB-D odometry).
    #[serde(
        rename = "T_cam2world",
        default,
        skip_serializing_if = "Option::is_none",
        with = "optional_pose_rows"
    )]
    pub cam_to_world: Option<Pose>,
    /// The objects of the frame (in view or not), the bin included.
    pub instances: Vec<InstanceMeta>,
}

impl FrameMeta {
    /// The camera, checked.
    pub fn intrinsics(&self) -> Result<Intrinsics> {
        Intrinsics::from_rows(&self.k, self.width, self.height)
    }

    /// Reads and checks a `meta.json`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        let meta: Self = serde_json::from_str(&text).map_err(|e| {
            DataError::format(
                path,
                format!(
                    "not a valid frame meta.json: {e}{}",
                    non_json_number_hint(&text, &e)
                ),
            )
        })?;
        meta.validate()
            .map_err(|e| DataError::format(path, e.to_string()))?;
        Ok(meta)
    }

    /// Checks what the type cannot: a positive depth scale, unique non-zero instance ids,
    /// visibilities in [0, 1], translations within [`MAX_TRANSLATION_M`].
    pub fn validate(&self) -> Result<()> {
        check_depth_scale(self.depth_scale)?;
        let mut ids = std::collections::HashSet::new();
        for inst in &self.instances {
            if inst.instance_id == 0 || !ids.insert(inst.instance_id) {
                return Err(DataError::invalid(format!(
                    "instance_id {} is 0 (the background) or appears twice",
                    inst.instance_id
                )));
            }
            let t = inst.cad_to_cam.translation.vector;
            let norm = t.norm();
            if !norm.is_finite() || norm > MAX_TRANSLATION_M {
                return Err(DataError::invalid(format!(
                    "instance {}: translation ({}, {}, {}) m is not finite or beyond {} m",
                    inst.instance_id, t.x, t.y, t.z, MAX_TRANSLATION_M
                )));
            }
            if !(0.0..=1.0).contains(&inst.visibility) {
                return Err(DataError::invalid(format!(
                    "instance {}: visibility {} (expected 0 to 1)",
                    inst.instance_id, inst.visibility
                )));
            }
        }
        if let Some(c) = &self.cam_to_world {
            let t = c.translation.vector;
            if !t.norm().is_finite() || t.norm() > MAX_TRANSLATION_M {
                return Err(DataError::invalid(format!(
                    "cam_to_world: translation ({}, {}, {}) m is not finite or beyond {} m",
                    t.x, t.y, t.z, MAX_TRANSLATION_M
                )));
            }
        }
        Ok(())
    }
}

/// Path of a frame file: `<scene_dir>/<frame:06>-<kind>`.
pub fn frame_file(scene_dir: &Path, frame: u32, kind: &str) -> std::path::PathBuf {
    scene_dir.join(format!("{frame:06}-{kind}"))
}

/// Directory of a scene: `<root>/<scene:06>`.
pub fn scene_dir(root: &Path, scene: u32) -> std::path::PathBuf {
    root.join(format!("{scene:06}"))
}

pub use crate::atomic::write_atomic;

/// Instance id of the bin in label images; objects are numbered from 2.
pub const BIN_INSTANCE_ID: u16 = 1;

/// Everything that determines the content of a dataset besides the seed and the models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GeneratorConfig {
    /// Frames per scene.
    pub frames: u32,
    /// The camera.
    pub camera: Intrinsics,
    /// The pile: bin, object counts, drops.
    pub scene: crate::scene::SceneConfig,
    /// The camera path.
    pub trajectory: crate::trajectory::TrajectoryConfig,
    /// Randomise the light direction and strength per frame.
    pub random_light: bool,
    /// Classes to draw from; empty = every class the model set has.
    pub classes: Vec<u32>,
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        Self {
            frames: 15,
            camera: Intrinsics::default(),
            scene: crate::scene::SceneConfig::default(),
            trajectory: crate::trajectory::TrajectoryConfig::default(),
            random_light: true,
            classes: Vec::new(),
        }
    }
}

/// The most frames per scene the generator makes (the authors: 15).
pub const MAX_FRAMES_PER_SCENE: u32 = 1000;
/// The most scenes of one dataset (the paper: 1,200).
pub const MAX_SCENES: u32 = 100_000;
/// The largest generated image side, pixels (the authors: 640 x 480).
pub const MAX_IMAGE_SIDE: u32 = 4096;
/// The most objects in one generated scene (the authors: 8-13).
pub const MAX_OBJECTS_PER_SCENE: usize = 100;

impl GeneratorConfig {
    /// Checks the values a type cannot express.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_FRAMES_PER_SCENE).contains(&self.frames) {
            return Err(DataError::invalid(format!(
                "frames = {}: expected 1..={MAX_FRAMES_PER_SCENE} frames per scene",
                self.frames
            )));
        }
        let c = &self.camera;
        if c.width > MAX_IMAGE_SIDE || c.height > MAX_IMAGE_SIDE {
            return Err(DataError::invalid(format!(
                "camera {}x{} px: expected each side at most {MAX_IMAGE_SIDE} pixels",
                c.width, c.height
            )));
        }
        if self.scene.objects[1] > MAX_OBJECTS_PER_SCENE {
            return Err(DataError::invalid(format!(
                "scene.objects = {:?}: expected at most {MAX_OBJECTS_PER_SCENE} objects per scene",
                self.scene.objects
            )));
        }
        self.camera.validate()?;
        self.scene.validate()?;
        self.trajectory.validate()
    }
}

/// Seed of scene `scene` of a dataset with seed `seed` (SplitMix64 of both).
pub fn scene_seed(seed: u64, scene: u32) -> u64 {
    let mut z = seed ^ (scene as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_five_to_one() {
        let s = Split::five_to_one(12);
        assert_eq!(s.val, vec![5, 11]);
        assert_eq!(s.train.len(), 10);
    }

    #[test]
    fn nan_in_json_is_named() {
        let tmp = std::env::temp_dir().join(format!("nan-meta-{}.json", std::process::id()));
        std::fs::write(
            &tmp,
            r#"{"K":[[500,0,320],[0,500,240],[0,0,1]],"width":640,"height":480,"depth_scale":NaN,"instances":[]}"#,
        )
        .unwrap();
        let e = FrameMeta::read(&tmp).unwrap_err().to_string();
        let _ = std::fs::remove_file(&tmp);
        assert!(
            e.contains("expected value") && e.contains("not JSON numbers"),
            "{e}"
        );
    }

    #[test]
    fn meta_rejects_non_rigid_pose() {
        let json = r#"{"K":[[500,0,320],[0,500,240],[0,0,1]],"width":640,"height":480,"depth_scale":10000,
            "T_cam2world":[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],"instances":[]}"#;
        let err = serde_json::from_str::<FrameMeta>(json)
            .unwrap_err()
            .to_string();
        assert!(err.contains("rigid"), "{err}");
    }
}
