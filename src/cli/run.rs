//! `morefusion run`: the multi-view system over a sequence (a scene folder of a generated or a
//! BOP dataset): fused map, per-frame poses, spawned CAD models, a reconstruction PLY, overlays
//! and timings.

use super::choices::DeviceArg;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, anyhow};
use indicatif::{ProgressBar, ProgressStyle};
use morefusion_data::bop::Bop;
use morefusion_data::error_table::ErrorTable;
use morefusion_data::frame::{ClutteredYcb, Frame};
use morefusion_data::geometry::{Pose, pose_to_rows};
use morefusion_data::grids::OccupancyCase;
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::ModelSet;
use morefusion_infer::odometry::{Odometry, OdometryConfig, TrajectoryErrors, tum_trajectory};
use morefusion_infer::pipeline::{Pipeline, PipelineConfig, PoseSource, STAGES};
use morefusion_infer::refine::Method;
use morefusion_train::checkpoint::{NetworkFile, write_atomic};
use morefusion_train::trainer::println_above;
use morefusion_viz::visualize::{label_color, pose_overlay};
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A scene folder of a generated dataset (`<dataset>/<scene>`) or of a BOP split
    /// (`<root>/<split>/<scene>`, images in id order); camera poses from the dataset where it
    /// has them, else by RGB-D odometry.
    #[arg(long)]
    sequence: PathBuf,
    /// Exported model (or checkpoint) for the single-view estimates ...
    #[arg(long)]
    model: Option<PathBuf>,
    /// ... or, without --model, true poses perturbed by this much (metres per axis), a stand-in
    /// estimator that exercises fusion, refinement and CAD alignment alone.
    #[arg(long, default_value_t = 0.01)]
    simulate_translation: f64,
    /// Rotation of the stand-in estimator's perturbation, degrees.
    #[arg(long, default_value_t = 10.0)]
    simulate_rotation: f64,
    /// none, icp, icc or icc+icp.
    #[arg(long, default_value = "icc+icp")]
    refine: String,
    /// Models folder ("procedural"; default: the model's, else the dataset's (BOP:
    /// `<root>/models`), else procedural).
    #[arg(long)]
    models: Option<PathBuf>,
    #[arg(long, default_value = "run-out")]
    out: PathBuf,
    #[arg(long)]
    max_frames: Option<usize>,
    /// Camera poses: "dataset" (the frames' T_cam2world, the robot-arm case), "odometry"
    /// (RGB-D odometry from the depth; the dataset's poses, when present, only anchor the first
    /// frame and measure the drift), or "auto" (the dataset's when the first frame has one).
    #[arg(long, value_enum, default_value_t = PoseMode::Auto)]
    poses: PoseMode,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// cpu (flex), wgpu or cuda: the network and ICC run there.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

/// The frames of one scene, of a generated dataset or of a BOP split.
enum Sequence {
    Cluttered(Box<ClutteredYcb>, u32),
    /// The dataset, the scene, its image ids in order.
    Bop(Box<Bop>, u32, Vec<u32>),
}

impl Sequence {
    /// Opens the scene folder `seq`: BOP when it holds `scene_gt.json`, else generated.
    fn open(seq: &Path) -> anyhow::Result<Self> {
        let scene: u32 = seq
            .file_name()
            .and_then(|s| s.to_str())
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| {
                anyhow!(
                    "{}: expected a scene folder named by its number (e.g. 000005)",
                    seq.display()
                )
            })?;
        let parent = seq
            .parent()
            .ok_or_else(|| anyhow!("{}: not a scene folder", seq.display()))?;
        if seq.join("scene_gt.json").is_file() {
            let split = parent
                .file_name()
                .and_then(|s| s.to_str())
                .ok_or_else(|| anyhow!("{}: not in a BOP split folder", seq.display()))?;
            let root = parent
                .parent()
                .ok_or_else(|| anyhow!("{}: not in a BOP dataset", seq.display()))?;
            let ds = Bop::open(root, split).map_err(|e| anyhow!(e))?;
            let images: Vec<u32> = ds
                .frames()
                .iter()
                .filter(|(s, _)| *s == scene)
                .map(|(_, i)| *i)
                .collect();
            return Ok(Self::Bop(Box::new(ds), scene, images));
        }
        Ok(Self::Cluttered(
            Box::new(ClutteredYcb::open(parent).map_err(|e| anyhow!(e))?),
            scene,
        ))
    }

    fn len(&self) -> usize {
        match self {
            Self::Cluttered(ds, _) => ds.info.frames_per_scene as usize,
            Self::Bop(_, _, images) => images.len(),
        }
    }

    fn read(&self, k: usize) -> Result<Frame, morefusion_data::DataError> {
        match self {
            Self::Cluttered(ds, scene) => ds.read_frame(*scene, k as u32),
            Self::Bop(ds, scene, images) => ds.read_frame(*scene, images[k]),
        }
    }

    /// The models the dataset names: a generated dataset's `dataset.json`, a BOP dataset's
    /// `models/` folder.
    fn models(&self) -> anyhow::Result<ModelSet> {
        match self {
            Self::Cluttered(ds, _) => Ok(match &ds.info.models {
                morefusion_data::models::ModelSource::Folder { path } => {
                    ModelSet::load_folder(path)?
                }
                morefusion_data::models::ModelSource::Procedural => ModelSet::procedural(),
            }),
            Self::Bop(ds, _, _) => {
                let dir = ds.root.join("models");
                if !dir.join("models_info.json").is_file() {
                    anyhow::bail!(
                        "{}: no BOP models folder (models_info.json); pass --models",
                        dir.display()
                    );
                }
                Ok(ModelSet::load_folder(&dir)?)
            }
        }
    }
}

fn write_ply(
    path: &Path,
    models: &ModelSet,
    spawned: &[(u32, Pose)],
    background: &[nalgebra::Point3<f64>],
) -> anyhow::Result<()> {
    let mut verts: Vec<([f32; 3], [u8; 3])> = Vec::new();
    let mut faces: Vec<[usize; 3]> = Vec::new();
    for (k, (class_id, pose)) in spawned.iter().enumerate() {
        let Some(m) = models.get(*class_id) else {
            continue;
        };
        let base = verts.len();
        let c = label_color(k as u16 + 1);
        for p in &m.mesh.positions {
            let q = pose * p.cast::<f64>();
            verts.push(([q.x as f32, q.y as f32, q.z as f32], c));
        }
        for t in &m.mesh.triangles {
            faces.push([
                base + t[0] as usize,
                base + t[1] as usize,
                base + t[2] as usize,
            ]);
        }
    }
    for p in background {
        verts.push(([p.x as f32, p.y as f32, p.z as f32], [160, 160, 160]));
    }
    let mut s = String::new();
    s.push_str(&format!(
        "ply\nformat ascii 1.0\ncomment morefusion-rs: spawned CAD models and background occupied voxels (world frame, metres)\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        verts.len(),
        faces.len()
    ));
    for (p, c) in &verts {
        s.push_str(&format!(
            "{:.5} {:.5} {:.5} {} {} {}\n",
            p[0], p[1], p[2], c[0], c[1], c[2]
        ));
    }
    for f in &faces {
        s.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    write_atomic(path, s.as_bytes()).map_err(|e| anyhow!(e))
}

/// Where the camera poses come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum PoseMode {
    /// The frames' camera poses (the robot-arm case).
    Dataset,
    /// Track the camera by RGB-D odometry.
    Odometry,
    /// The dataset's when the first frame has one, else odometry.
    Auto,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    super::non_negative("--simulate-translation", a.simulate_translation)?;
    super::non_negative("--simulate-rotation", a.simulate_rotation)?;
    let mut pose_mode = a.poses;
    let method: Method = a
        .refine
        .parse()
        .map_err(|e: String| anyhow!("--refine: {e}"))?;
    let seq = a
        .sequence
        .canonicalize()
        .with_context(|| a.sequence.display().to_string())?;
    let ds = Sequence::open(&seq)?;
    super::writable_dir("--out", &a.out)?;
    let file = a
        .model
        .as_ref()
        .map(|m| NetworkFile::read(m).map_err(|e| anyhow!(e)))
        .transpose()?;
    let models = Arc::new(match (&file, &a.models) {
        (Some(f), m) => f.models(m.as_deref()).map_err(|e| anyhow!(e))?,
        (None, Some(m)) if m.as_os_str() != "procedural" => ModelSet::load_folder(m)?,
        (None, Some(_)) => ModelSet::procedural(),
        (None, None) => ds.models()?,
    });
    let device = super::device(a.device)?;
    let predictor = file
        .as_ref()
        .map(|f| f.predictor(models.clone(), OccupancyCase::EmptyNontarget, &device))
        .transpose()
        .map_err(|e| anyhow!(e))?;
    let source = match &predictor {
        Some(p) => PoseSource::Network(p),
        None => PoseSource::PerturbedTruth {
            translation: a.simulate_translation,
            rotation_deg: a.simulate_rotation,
            seed: a.seed,
        },
    };
    let cfg = PipelineConfig {
        refine: method,
        classes: file
            .as_ref()
            .map(|f| f.trained_classes())
            .unwrap_or_default(),
        ..PipelineConfig::default()
    };
    let mut pipe = Pipeline::new(&models, source, cfg).with_device(&device);
    std::fs::create_dir_all(a.out.join("overlays")).with_context(|| a.out.display().to_string())?;
    let poses_path = a.out.join("poses.jsonl");
    let mut poses_file =
        std::fs::File::create(&poses_path).with_context(|| poses_path.display().to_string())?;
    let frames = ds.len();
    let n = a.max_frames.unwrap_or(frames).min(frames);
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} frames  {msg}",
        )
        .expect("template"),
    );
    let mut totals = [0.0; 5];
    let mut odometry = Odometry::new(OdometryConfig::default()).map_err(|e| anyhow!(e))?;
    let (mut odometry_seconds, mut odometry_lost) = (0.0, 0usize);
    // (frame, estimated T_cam2world, the dataset's when it has one).
    let mut trajectory: Vec<(usize, Pose, Option<Pose>)> = Vec::new();
    let mut done = 0usize;
    // The errors of every single-view hypothesis.
    let mut single_view = ErrorTable::new();
    let mut last_truth: std::collections::HashMap<u16, (u32, Pose, f64)> = Default::default();
    let t0 = std::time::Instant::now();
    for f in 0..n {
        let frame = match ds.read(f) {
            Ok(fr) => fr,
            Err(e) => {
                println_above(&bar, format!("frame {f}: skipped ({e})"));
                bar.inc(1);
                continue;
            }
        };
        if pose_mode == PoseMode::Auto {
            pose_mode = if frame.cam_to_world.is_some() {
                PoseMode::Dataset
            } else {
                println_above(
                    &bar,
                    format!("frame {f} has no camera pose: tracking the camera by RGB-D odometry"),
                );
                PoseMode::Odometry
            };
        }
        let cam_to_world = match pose_mode {
            PoseMode::Odometry => {
                let t = std::time::Instant::now();
                let tracked = odometry.track(&frame.cloud(), frame.cam_to_world);
                odometry_seconds += t.elapsed().as_secs_f64();
                match tracked {
                    Ok(tr) => tr.cam_to_world,
                    Err(e) => {
                        odometry_lost += 1;
                        println_above(&bar, format!("frame {f}: skipped ({e})"));
                        bar.inc(1);
                        continue;
                    }
                }
            }
            _ => match frame.cam_to_world {
                Some(p) => p,
                None => {
                    println_above(
                        &bar,
                        format!("frame {f}: skipped (no camera pose; use --poses odometry)"),
                    );
                    bar.inc(1);
                    continue;
                }
            },
        };
        trajectory.push((f, cam_to_world, frame.cam_to_world));
        // The truth in the world frame: the dataset's camera pose where known (so odometry drift
        // counts against the estimates), else the estimated one.
        let truth_cam_to_world = frame.cam_to_world.unwrap_or(cam_to_world);
        let report = pipe.process(&frame, &cam_to_world);
        for w in &report.warnings {
            println_above(&bar, format!("frame {f}: {w}"));
        }
        for (i, s) in report.seconds.iter().enumerate() {
            totals[i] += s;
        }
        // Ground truth in the world frame, for the evaluation at the end.
        for inst in &frame.instances {
            if inst.class_id > 0 {
                last_truth.insert(
                    inst.id,
                    (
                        inst.class_id,
                        truth_cam_to_world * inst.cad_to_cam,
                        inst.visibility.unwrap_or(1.0),
                    ),
                );
            }
        }
        for o in report.objects.iter().filter(|o| o.updated) {
            if let (Some(inst), Some(m)) = (
                frame.instances.iter().find(|i| i.id == o.label),
                models.get(o.class_id),
            ) {
                let e = PoseErrors::compute(
                    &m.points,
                    &(truth_cam_to_world * inst.cad_to_cam),
                    &o.world_pose,
                    m.class.symmetric,
                );
                single_view.push(o.class_id, inst.visibility.unwrap_or(f64::NAN), Some(e));
            }
        }
        let line = serde_json::to_string(&json!({
            "frame": f,
            "T_cam2world": pose_to_rows(&cam_to_world),
            "objects": report.objects,
            "created": report.created,
            "spawned_now": report.spawned_now,
            "seconds": report.seconds,
        }))?;
        writeln!(poses_file, "{line}")?;
        poses_file.flush()?;
        // Overlay: spawned models solid, hypotheses too, each in its instance colour.
        let world_to_cam = cam_to_world.inverse();
        let drawn: Vec<(&morefusion_data::mesh::Mesh, Pose)> = report
            .objects
            .iter()
            .filter_map(|o| {
                models
                    .get(o.class_id)
                    .map(|m| (&m.mesh, world_to_cam * o.world_pose))
            })
            .collect();
        let colors: Vec<[u8; 3]> = report
            .objects
            .iter()
            .map(|o| label_color(o.map_id as u16))
            .collect();
        pose_overlay(&frame.intrinsics, &frame.rgb, &drawn, &colors)
            .save_png(&a.out.join("overlays").join(format!("{f:06}.png")))
            .map_err(|e| anyhow!(e))?;
        let spawned: Vec<serde_json::Value> = report
            .objects
            .iter()
            .filter(|o| o.spawned)
            .map(|o| json!({"map_id": o.map_id, "class_id": o.class_id, "T_cad2world": pose_to_rows(&o.world_pose)}))
            .collect();
        write_atomic(
            &a.out.join("spawned.json"),
            serde_json::to_string_pretty(&spawned)?.as_bytes(),
        )
        .map_err(|e| anyhow!(e))?;
        done += 1;
        bar.inc(1);
        bar.set_message(format!(
            "{} instances, {} spawned",
            pipe.map.instances.len(),
            spawned.len()
        ));
    }
    bar.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    write_atomic(
        &a.out.join("trajectory.txt"),
        tum_trajectory(
            &trajectory
                .iter()
                .map(|(f, p, _)| (*f, *p))
                .collect::<Vec<_>>(),
        )
        .as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    let drift = if pose_mode == PoseMode::Odometry {
        let pairs: Vec<(Pose, Pose)> = trajectory
            .iter()
            .filter_map(|(_, e, t)| t.map(|t| (*e, t)))
            .collect();
        TrajectoryErrors::compute(&pairs)
    } else {
        None
    };
    let spawned: Vec<(u32, u32, Pose)> = pipe
        .map
        .instances
        .iter()
        .filter_map(|i| i.spawned.map(|p| (i.id, i.class_id, p)))
        .collect();
    let background = pipe.map.background.occupied_centres(0.5);
    write_ply(
        &a.out.join("reconstruction.ply"),
        &models,
        &spawned.iter().map(|(_, c, p)| (*c, *p)).collect::<Vec<_>>(),
        &background,
    )?;
    // Evaluation: final spawned poses against the truth, and every single-view hypothesis.
    let mut multi = ErrorTable::new();
    let mut rows = Vec::new();
    for (id, class_id, pose) in &spawned {
        let label = pipe.last_label.get(id).copied().unwrap_or(0);
        if let (Some((_, truth, vis)), Some(m)) = (last_truth.get(&label), models.get(*class_id)) {
            let e = PoseErrors::compute(&m.points, truth, pose, m.class.symmetric);
            multi.push(*class_id, *vis, Some(e));
            rows.push(format!(
                "| {id} | {:02} {} | {vis:.2} | {:.1} |",
                class_id,
                m.class.name,
                e.add_or_add_s * 1000.0
            ));
        }
    }
    let objects = last_truth.values().filter(|(_, _, v)| *v > 0.0).count();
    println!("\n| map id | class | visibility (last frame) | ADD(-S) mm |\n|---:|---|---:|---:|");
    for r in &rows {
        println!("{r}");
    }
    println!(
        "\n{done} frames in {secs:.1} s ({:.2} frames/s); {} instances, {} spawned of {objects} objects in view",
        done as f64 / secs,
        pipe.map.instances.len(),
        spawned.len()
    );
    let (spawned_summary, single_summary) = (multi.summary(), single_view.summary());
    println!(
        "ADD(-S) AUC: spawned (multi-view) {:.1} over {} objects, {} within 2 cm; single-view hypotheses {:.1} over {}, {} within 2 cm",
        spawned_summary.auc_add_or_add_s,
        spawned_summary.instances,
        spawned_summary.below_2cm_count,
        single_summary.auc_add_or_add_s,
        single_summary.instances,
        single_summary.below_2cm_count
    );
    let odometry_per_frame = odometry_seconds / (trajectory.len() + odometry_lost).max(1) as f64;
    if pose_mode == PoseMode::Odometry {
        println!(
            "odometry: {} frames tracked, {odometry_lost} lost, {odometry_per_frame:.3} s per frame",
            trajectory.len(),
        );
        if let Some(d) = &drift {
            println!(
                "odometry drift against the dataset's poses over a {:.2} m path: ATE {:.1} mm, final {:.1} mm / {:.2} deg, per frame {:.2} mm / {:.3} deg",
                d.path_length,
                d.ate_rmse * 1e3,
                d.final_translation * 1e3,
                d.final_rotation_deg,
                d.rpe_translation * 1e3,
                d.rpe_rotation_deg
            );
        }
    }
    let summary = json!({
        "camera_poses": if pose_mode == PoseMode::Odometry { "odometry" } else { "dataset" },
        "odometry": (pose_mode == PoseMode::Odometry).then(|| json!({
            "lost_frames": odometry_lost,
            "seconds_per_frame": odometry_per_frame,
            "drift": drift,
        })),
        "frames": done,
        "seconds": secs,
        "instances": pipe.map.instances.len(),
        "objects_in_view": objects,
        "spawned_add_or_add_s": multi.distances(|e| e.add_or_add_s),
        "single_view_add_or_add_s": single_view.distances(|e| e.add_or_add_s),
        "stage_seconds_per_frame": STAGES
            .iter()
            .zip(totals)
            .map(|(s, t)| (s.to_string(), json!(t / done.max(1) as f64)))
            .collect::<serde_json::Map<String, serde_json::Value>>(),
    });
    write_atomic(
        &a.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    print!("seconds per frame:");
    for (i, s) in STAGES.iter().enumerate() {
        print!(" {s} {:.3};", totals[i] / done.max(1) as f64);
    }
    println!(
        "\nwrote {} (per frame), {}, {}, {}, {}/overlays/",
        poses_path.display(),
        a.out.join("trajectory.txt").display(),
        a.out.join("spawned.json").display(),
        a.out.join("reconstruction.ply").display(),
        a.out.display()
    );
    Ok(())
}
