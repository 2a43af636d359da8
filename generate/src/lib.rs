//! `morefusion-generate`: the Cluttered-YCB generator (paper §4): settled piles ([`physics`],
//! the only code that links rapier3d), camera trajectories ([`camera_path`]), rendered RGB-D
//! frames with labels, poses and visibility, written in the format of
//! [`morefusion_data::format`].
//!
//! Every scene draws from its own random stream (seeded by the dataset seed and the scene
//! index), so a dataset is byte-identical for a seed whatever the number of jobs, and an
//! interrupted run resumes where it stopped: a scene is written to a temporary folder and
//! renamed when complete; complete scenes are skipped.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use morefusion_data::error::{DataError, Result};
use morefusion_data::format::{
    self, DEPTH_SCALE, DatasetInfo, FORMAT_NAME, FORMAT_VERSION, FrameMeta, InstanceMeta, Split,
};
use morefusion_data::geometry::Pose;
use morefusion_data::imageio;
use morefusion_data::mesh::{Aabb, Mesh};
use morefusion_data::models::ModelSet;
use morefusion_data::render::{Ground, Light, RenderObject, render};
use morefusion_data::scene::SceneLayout;

pub mod camera_path;
pub mod physics;

use camera_path::camera_trajectory;
use physics::generate_scene;

/// The settings, seed and label conventions of a generated dataset (part of `dataset.json`).
pub use morefusion_data::format::{BIN_INSTANCE_ID, GeneratorConfig, scene_seed};
use morefusion_data::trajectory::LookAtBox;

/// One rendered frame, ready to write (the readers' frame is `morefusion_data::frame::Frame`).
pub struct RenderedFrame {
    /// Colour, RGB8 row-major, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
    /// Depth per pixel, `depth_m = value / meta.depth_scale`; 0 = no return.
    pub depth: Vec<u16>,
    /// Instance id per pixel (0 = nothing, `BIN_INSTANCE_ID` = bin and ground).
    pub label: Vec<u16>,
    /// Intrinsics, poses, classes and visibilities of the frame (`meta.json`).
    pub meta: FrameMeta,
}

/// Lays out one scene and renders all its frames.
pub fn make_scene(
    models: &ModelSet,
    cfg: &GeneratorConfig,
    seed: u64,
    scene: u32,
) -> Result<(SceneLayout, Vec<RenderedFrame>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(scene_seed(seed, scene));
    let classes = if cfg.classes.is_empty() {
        models.class_ids()
    } else {
        cfg.classes.clone()
    };
    let layout = generate_scene(models, &classes, &cfg.scene, &mut rng)?;
    let bin_mesh = layout.bin.mesh();
    let pile = look_at_box(models, &layout, &bin_mesh, cfg.trajectory.look_at)?;
    let centre = Point3::new(0.0, 0.0, layout.bin.extents[2] / 2.0);
    let cams = camera_trajectory(
        &centre,
        &pile,
        cfg.frames as usize,
        &cfg.trajectory,
        &mut rng,
    )?;
    let lights: Vec<Light> = (0..cfg.frames)
        .map(|_| {
            if cfg.random_light {
                Light::random(&mut rng)
            } else {
                Light::default()
            }
        })
        .collect();
    let frames = cams
        .par_iter()
        .zip(lights.par_iter())
        .map(|(cam_to_world, light)| {
            render_frame(models, cfg, &layout, &bin_mesh, cam_to_world, light)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((layout, frames))
}

/// The box the cameras look at (world frame): the objects' centres or their bodies and the
/// bin's; the bin's interior when the scene has no objects.
fn look_at_box(
    models: &ModelSet,
    layout: &SceneLayout,
    bin_mesh: &Mesh,
    look_at: LookAtBox,
) -> Result<Aabb> {
    let mut pile: Option<Aabb> = None;
    let mut grow = |c: Point3<f64>| match &mut pile {
        Some(b) => b.grow(&c),
        None => pile = Some(Aabb { min: c, max: c }),
    };
    for o in &layout.objects {
        let b = models.require(o.class_id)?.aabb();
        match look_at {
            LookAtBox::ObjectCentres => grow(o.pose * b.center()),
            LookAtBox::AllBodies => {
                for k in 0..8 {
                    let corner = Point3::new(
                        if k & 1 == 0 { b.min.x } else { b.max.x },
                        if k & 2 == 0 { b.min.y } else { b.max.y },
                        if k & 4 == 0 { b.min.z } else { b.max.z },
                    );
                    grow(o.pose * corner);
                }
            }
        }
    }
    if look_at == LookAtBox::AllBodies {
        for p in &bin_mesh.positions {
            grow(p.cast());
        }
    }
    Ok(pile.unwrap_or(layout.bin.interior()))
}

/// Renders the scene's bin, ground and objects from the camera at `cam_to_world`.
fn render_frame(
    models: &ModelSet,
    cfg: &GeneratorConfig,
    layout: &SceneLayout,
    bin_mesh: &Mesh,
    cam_to_world: &Pose,
    light: &Light,
) -> Result<RenderedFrame> {
    let world_to_cam = cam_to_world.inverse();
    let mut objects = vec![RenderObject {
        mesh: bin_mesh,
        pose: world_to_cam,
        instance_id: BIN_INSTANCE_ID,
    }];
    for (i, o) in layout.objects.iter().enumerate() {
        let model = models.require(o.class_id)?;
        objects.push(RenderObject {
            mesh: &model.mesh,
            pose: world_to_cam * o.pose,
            instance_id: BIN_INSTANCE_ID + 1 + i as u16,
        });
    }
    let out = render(
        &cfg.camera,
        &objects,
        Some(&Ground::new(world_to_cam)),
        light,
    );
    let depth = out.depth.iter().map(|&d| depth_to_u16(d)).collect();
    let instances = objects
        .iter()
        .enumerate()
        .map(|(i, o)| InstanceMeta {
            instance_id: o.instance_id,
            class_id: if i == 0 {
                0
            } else {
                layout.objects[i - 1].class_id
            },
            cad_to_cam: o.pose,
            visibility: out.visibility(i),
        })
        .collect();
    let meta = FrameMeta {
        k: cfg.camera.to_rows(),
        width: cfg.camera.width,
        height: cfg.camera.height,
        depth_scale: DEPTH_SCALE,
        cam_to_world: Some(*cam_to_world),
        instances,
    };
    Ok(RenderedFrame {
        rgb: out.rgb,
        depth,
        label: out.label,
        meta,
    })
}

/// Metres to depth-PNG units; beyond the 16-bit range is "no return".
fn depth_to_u16(d: f32) -> u16 {
    let v = (d as f64 * DEPTH_SCALE).round();
    if d > 0.0 && v < u16::MAX as f64 {
        v as u16
    } else {
        0
    }
}

/// Writes a scene atomically: into `<root>/.tmp-<scene>` first, renamed when complete.
pub fn write_scene(
    root: &Path,
    scene: u32,
    layout: &SceneLayout,
    frames: &[RenderedFrame],
) -> Result<()> {
    let final_dir = format::scene_dir(root, scene);
    let tmp = root.join(format!(".tmp-{scene:06}"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| DataError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| DataError::io(&tmp, e))?;
    // Each file written, with its size and checksum for `files.json`.
    let write = |path: PathBuf, bytes: Vec<u8>| -> Result<(String, FileEntry)> {
        let entry = FileEntry::of(&bytes);
        std::fs::write(&path, bytes).map_err(|e| DataError::io(&path, e))?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok((name, entry))
    };
    let per_frame: Vec<Vec<(String, FileEntry)>> = frames
        .par_iter()
        .enumerate()
        .map(|(f, frame)| -> Result<Vec<(String, FileEntry)>> {
            let (w, h) = (frame.meta.width, frame.meta.height);
            let f = f as u32;
            let meta = serde_json::to_vec_pretty(&frame.meta)
                .map_err(|e| DataError::invalid(e.to_string()))?;
            Ok(vec![
                write(
                    format::frame_file(&tmp, f, "color.png"),
                    imageio::encode_rgb(w, h, &frame.rgb)?,
                )?,
                write(
                    format::frame_file(&tmp, f, "depth.png"),
                    imageio::encode_u16(w, h, &frame.depth)?,
                )?,
                write(
                    format::frame_file(&tmp, f, "label.png"),
                    imageio::encode_u16(w, h, &frame.label)?,
                )?,
                write(format::frame_file(&tmp, f, "meta.json"), meta)?,
            ])
        })
        .collect::<Result<_>>()?;
    let files: std::collections::BTreeMap<String, FileEntry> =
        per_frame.into_iter().flatten().collect();
    let manifest =
        serde_json::to_vec_pretty(&files).map_err(|e| DataError::invalid(e.to_string()))?;
    write(tmp.join(SCENE_FILES), manifest)?;
    // scene.json last: its presence marks a finished scene.
    let scene_json =
        serde_json::to_vec_pretty(layout).map_err(|e| DataError::invalid(e.to_string()))?;
    write(tmp.join("scene.json"), scene_json)?;
    std::fs::rename(&tmp, &final_dir).map_err(|e| DataError::io(&final_dir, e))
}

/// The list of a scene's frame files with their sizes and checksums, beside `scene.json`.
pub const SCENE_FILES: &str = "files.json";

/// Size and XXH3-64 checksum of a written file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// File size in bytes.
    pub bytes: u64,
    /// XXH3-64 of the file's bytes, 16 lower-case hex digits.
    pub xxh3: String,
}

impl FileEntry {
    fn of(bytes: &[u8]) -> Self {
        Self {
            bytes: bytes.len() as u64,
            xxh3: format!("{:016x}", xxhash_rust::xxh3::xxh3_64(bytes)),
        }
    }
}

/// Why a finished-looking scene folder is not whole, or `None` when every file of its
/// `files.json` is there with its size and checksum. A scene written before `files.json`
/// existed is checked for the presence of its frame files only.
pub fn scene_damage(dir: &Path, frames_per_scene: u32) -> Option<String> {
    let manifest = dir.join(SCENE_FILES);
    if !manifest.exists() {
        for f in 0..frames_per_scene {
            for kind in ["color.png", "depth.png", "label.png", "meta.json"] {
                let p = format::frame_file(dir, f, kind);
                if !p.exists() {
                    return Some(format!("{} is missing", p.display()));
                }
            }
        }
        return None;
    }
    let files: std::collections::BTreeMap<String, FileEntry> = match std::fs::read(&manifest)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
    {
        Some(f) => f,
        None => return Some(format!("{} is unreadable", manifest.display())),
    };
    if files.len() != 4 * frames_per_scene as usize {
        return Some(format!(
            "{} lists {} files, expected {}",
            manifest.display(),
            files.len(),
            4 * frames_per_scene
        ));
    }
    for (name, want) in &files {
        let p = dir.join(name);
        let Ok(bytes) = std::fs::read(&p) else {
            return Some(format!("{} is missing or unreadable", p.display()));
        };
        let got = FileEntry::of(&bytes);
        if got != *want {
            return Some(format!(
                "{} has {} bytes / checksum {}, expected {} bytes / {}",
                p.display(),
                got.bytes,
                got.xxh3,
                want.bytes,
                want.xxh3
            ));
        }
    }
    None
}

/// What a generation run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Scenes generated and written in this run.
    pub scenes_written: u32,
    /// Scenes found complete (every file verified against `files.json`) and left as they were.
    pub scenes_skipped: u32,
    /// Finished-looking scenes that were damaged and written again: what was wrong with each.
    pub scenes_repaired: Vec<String>,
    /// Frames written in this run.
    pub frames_written: u64,
    /// Objects placed in the scenes written.
    pub objects_placed: u64,
    /// Wall-clock seconds of the run.
    pub seconds: f64,
}

impl Summary {
    /// Frames written per wall-clock second (0 for an instantaneous run).
    pub fn frames_per_second(&self) -> f64 {
        if self.seconds > 0.0 {
            self.frames_written as f64 / self.seconds
        } else {
            0.0
        }
    }
}

/// Options of [`generate`].
#[derive(Debug, Clone)]
pub struct GenerateOptions {
    /// Dataset root folder.
    pub out: PathBuf,
    /// Scenes in the dataset (existing complete ones are kept).
    pub scenes: u32,
    /// Dataset seed: scene `i` is drawn from `scene_seed(seed, i)`, so the same seed gives the same bytes.
    pub seed: u64,
    /// Worker threads; 0 = all cores.
    pub jobs: usize,
}

/// Whether `out` holds a scene folder (`000000`, ...), finished or not.
fn holds_scenes(out: &Path) -> bool {
    std::fs::read_dir(out).is_ok_and(|entries| {
        entries.flatten().any(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.len() == 6 && name.bytes().all(|b| b.is_ascii_digit()) && e.path().is_dir()
        })
    })
}

/// Removes the `.tmp-<scene>` folders of scenes a killed generator was writing. Called with
/// the folder's lock held, so no generator is writing any of them.
fn remove_scene_scratch(out: &Path) -> Result<()> {
    for entry in std::fs::read_dir(out)
        .map_err(|e| DataError::io(out, e))?
        .flatten()
    {
        if entry.file_name().to_string_lossy().starts_with(".tmp-") && entry.path().is_dir() {
            std::fs::remove_dir_all(entry.path()).map_err(|e| DataError::io(entry.path(), e))?;
        }
    }
    Ok(())
}

/// Creates `dataset.json` (or checks that an existing one was made with the same settings, and
/// extends its scene count) before any scene is written.
fn prepare_root(models: &ModelSet, cfg: &GeneratorConfig, opts: &GenerateOptions) -> Result<()> {
    let out = &opts.out;
    std::fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    let probe = out.join(".write-test");
    std::fs::write(&probe, b"")
        .map_err(|e| DataError::format(out, format!("output folder is not writable: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    let info_path = out.join("dataset.json");
    let mut info = DatasetInfo {
        format: FORMAT_NAME.to_string(),
        version: FORMAT_VERSION,
        classes: models.classes.clone(),
        models: models.source.clone(),
        camera: cfg.camera,
        depth_scale: DEPTH_SCALE,
        scenes: opts.scenes,
        frames_per_scene: cfg.frames,
        seed: opts.seed,
        generator: cfg.clone(),
        split: Split::five_to_one(opts.scenes),
    };
    if info_path.exists() {
        let old = DatasetInfo::read(&info_path)?;
        let same = old.models == info.models
            && old.seed == info.seed
            && old.generator == info.generator
            && old.classes == info.classes;
        if !same && !holds_scenes(out) {
            // A run stopped before its first scene: nothing was made with the old settings,
            // so a corrected re-run starts the dataset afresh.
            eprintln!(
                "{}: made with other settings but holds no scene yet: written again",
                info_path.display()
            );
        } else if !same {
            return Err(DataError::format(
                &info_path,
                "this folder holds a dataset generated with other settings (models, seed or generator config); choose another --out or delete it",
            ));
        }
        if same && old.scenes > info.scenes {
            info.scenes = old.scenes;
            info.split = old.split;
        }
    }
    let bytes = serde_json::to_vec_pretty(&info).map_err(|e| DataError::invalid(e.to_string()))?;
    format::write_atomic(&info_path, &bytes)
}

/// Generates `opts.scenes` scenes into `opts.out`; `progress` is called after each scene with
/// (scene index, frames written for it, whether it was skipped).
pub fn generate(
    models: &ModelSet,
    cfg: &GeneratorConfig,
    opts: &GenerateOptions,
    progress: &(dyn Fn(u32, u32, bool) + Sync),
) -> Result<Summary> {
    if opts.scenes == 0 {
        return Err(DataError::invalid(
            "--scenes 0: expected at least one scene".to_string(),
        ));
    }
    cfg.validate()?;
    for &c in &cfg.classes {
        models.require(c)?;
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| DataError::io(&opts.out, e))?;
    // One generator per dataset folder: a second is refused naming this process.
    let _lock =
        morefusion_data::folder_lock::FolderLock::acquire(&opts.out, "morefusion generate")?;
    remove_scene_scratch(&opts.out)?;
    prepare_root(models, cfg, opts)?;
    let start = Instant::now();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs)
        .build()
        .map_err(|e| {
            DataError::invalid(format!("cannot start {} worker threads: {e}", opts.jobs))
        })?;
    type SceneOutcome = (bool, Option<String>, u32, usize);
    let results: Vec<Result<SceneOutcome>> = pool.install(|| {
        (0..opts.scenes)
            .into_par_iter()
            .map(|s| {
                let dir = format::scene_dir(&opts.out, s);
                let mut repaired = None;
                if dir.join("scene.json").exists() {
                    match scene_damage(&dir, cfg.frames) {
                        None => {
                            progress(s, 0, true);
                            return Ok((true, None, 0, 0));
                        }
                        Some(why) => {
                            std::fs::remove_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
                            repaired = Some(why);
                        }
                    }
                }
                let (layout, frames) = make_scene(models, cfg, opts.seed, s)?;
                write_scene(&opts.out, s, &layout, &frames)?;
                progress(s, frames.len() as u32, false);
                Ok((false, repaired, frames.len() as u32, layout.objects.len()))
            })
            .collect()
    });
    let mut summary = Summary::default();
    for r in results {
        let (skipped, repaired, frames, objects) = r?;
        if skipped {
            summary.scenes_skipped += 1;
        } else {
            summary.scenes_written += 1;
            summary.frames_written += frames as u64;
            summary.objects_placed += objects as u64;
        }
        if let Some(why) = repaired {
            summary.scenes_repaired.push(why);
        }
    }
    summary.seconds = start.elapsed().as_secs_f64();
    Ok(summary)
}
