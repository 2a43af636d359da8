//! `morefusion predict`: single-view poses of the labelled objects of one RGB-D frame,
//! optionally refined jointly (`--refine icc+icp`), printed one line per object and written
//! as `poses.json`, an overlay PNG with each model drawn on the image, and a 3D scene
//! (`scene.glb`: the coloured point cloud, the models at their poses, the camera).

use super::choices::{DeviceChoice, OccupancyArg};
use super::predict_frame::FrameArgs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::anyhow;
use burn::tensor::Device;
use morefusion_data::frame::Frame;
use morefusion_data::geometry::{Pose, pose_to_rows, quat_to_wxyz};
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::ModelSet;
use morefusion_data::publish::Publication;
use morefusion_infer::refine::{Hypothesis, IccModels, Method, RefineConfig, refine_frame};
use morefusion_predict::network_file::ModelFile as NetworkFile;
use morefusion_predict::{Outcome, Predictor};
use morefusion_viz::scene3d::{
    Scene3d, SceneCamera, SceneFrame, SceneObject, frame_points, write_glb,
};
use morefusion_viz::visualize::{label_color, pose_overlay};
use serde_json::{Value, json};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A model file from `morefusion export` (or a checkpoint), e.g. models/ycb21.mfpose.
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    input: FrameArgs,
    /// Models folder ("procedural" for the embedded objects; default: as in training).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Occupancy input: none or observed.
    #[arg(long, value_enum, default_value_t = OccupancyArg::Observed)]
    occupancy: OccupancyArg,
    /// Refine the network's poses jointly: none, icp, icc (collision checks, paper §3.3) or
    /// icc+icp.
    #[arg(long, value_enum, default_value_t = Method::None)]
    refine: Method,
    /// Output folder for poses.json, overlay.png and scene.glb.
    #[arg(long, default_value = "predict-out")]
    out: PathBuf,
    /// cpu (burn-flex), wgpu, cuda or ndarray.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
}

/// One object's estimate (and refinement).
struct Estimate {
    instance_id: u16,
    class_id: u32,
    name: String,
    confidence: f32,
    pose: Pose,
    refined: Option<Pose>,
}

/// A pose as poses.json writes it, with its errors against the truth where the frame has it.
fn pose_json(
    frame: &Frame,
    models: &ModelSet,
    e: &Estimate,
    pose: &Pose,
    truth: bool,
) -> serde_json::Value {
    let t = pose.translation.vector;
    let errors = frame
        .instances
        .iter()
        .find(|i| i.id == e.instance_id)
        .zip(models.get(e.class_id))
        .filter(|_| truth)
        .map(|(inst, m)| {
            let x = PoseErrors::compute(&m.points, &inst.cad_to_cam, pose, m.class.symmetric);
            json!({"add": x.add, "add_s": x.add_s, "add_or_add_s": x.add_or_add_s})
        });
    json!({
        "quaternion_wxyz": quat_to_wxyz(&pose.rotation),
        "translation": [t.x, t.y, t.z],
        "T_cad2cam": pose_to_rows(pose),
        "errors": errors,
    })
}

/// The line printed for a pose: translation (m) and quaternion (w, x, y, z).
fn pose_line(p: &Pose) -> String {
    let t = p.translation.vector;
    let q = quat_to_wxyz(&p.rotation);
    format!(
        "t = ({:+.3}, {:+.3}, {:+.3}) m  q = ({:+.3}, {:+.3}, {:+.3}, {:+.3})",
        t.x, t.y, t.z, q[0], q[1], q[2], q[3]
    )
}

/// The 3D scene of the frame: its coloured cloud, the camera at the origin, each estimate
/// (see-through where a refinement is drawn beside it).
fn scene_glb(frame: &Frame, models: &ModelSet, estimates: &[Estimate]) -> Vec<u8> {
    let points = frame_points(frame, &Pose::identity());
    let mut objects = Vec::new();
    for e in estimates {
        let base = format!("instance {} {}", e.instance_id, e.name);
        objects.push(SceneObject {
            name: if e.refined.is_some() {
                format!("{base} estimate")
            } else {
                base.clone()
            },
            class_id: e.class_id,
            pose: e.pose,
            ghost: e.refined.is_some(),
        });
        if let Some(r) = e.refined {
            objects.push(SceneObject {
                name: format!("{base} refined"),
                class_id: e.class_id,
                pose: r,
                ghost: false,
            });
        }
    }
    write_glb(&Scene3d {
        models,
        frame: SceneFrame::Camera,
        points,
        cameras: vec![SceneCamera {
            name: "camera".into(),
            intrinsics: frame.intrinsics,
            cam_to_scene: Pose::identity(),
        }],
        objects,
        voxels: (Vec::new(), 0.0),
    })
}

/// The files `predict` writes into `--out`.
const OUTPUTS: [&str; 3] = ["poses.json", "overlay.png", "scene.glb"];

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut inputs = a.input.input_paths();
    inputs.push(a.model.clone());
    super::outputs_not_inputs("--out", &a.out, &OUTPUTS, &inputs)?;
    let file = NetworkFile::read(&a.model).map_err(|e| anyhow!(e))?;
    let device = super::device(a.device)?;
    let net = file
        .network(&device)
        .map_err(|e| anyhow!("{}: {e}", a.model.display()))?;
    let models = Arc::new(file.models(a.models.as_deref()).map_err(|e| anyhow!(e))?);
    super::writable_dir("--out", &a.out)?;
    let case = a.occupancy.case();
    if case.needs_full() {
        anyhow::bail!(
            "--occupancy {}: the oracle occupancy cases are for evaluating the network against \
             the ground truth (`morefusion eval --occupancy`); predict takes none or observed",
            a.occupancy.name()
        );
    }
    let (frame, source, has_truth) = a.input.read(&models)?;
    let predictor = Predictor::new(
        &net,
        device.clone(),
        file.sample_config(),
        case,
        models.clone(),
    );
    let t = std::time::Instant::now();
    let outcomes = predictor.predict_frame(&frame);
    let secs = t.elapsed().as_secs_f64();
    let (mut estimates, skipped) = estimates_of(&outcomes, &models);
    let method = a.refine;
    let refine_secs = refine_estimates(&frame, &models, &mut estimates, method, &device);
    let poses = print_poses(&frame, &models, &estimates, method, has_truth);
    let doc = json!({
        "model": a.model.display().to_string(),
        "frame": source,
        "refine": method.name(),
        "seconds": secs,
        "refine_seconds": refine_secs,
        "poses": poses,
        "skipped": skipped,
    });
    // All three files or none: written into a stage folder, moved into --out together.
    let publication = Publication::begin(&a.out).map_err(|e| anyhow!(e))?;
    let stage = publication.stage();
    morefusion_data::atomic::write_atomic(
        &stage.join(OUTPUTS[0]),
        serde_json::to_string_pretty(&doc)?.as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    write_pictures(stage, &frame, &models, &estimates)?;
    publication.commit().map_err(|e| anyhow!(e))?;
    let [json_path, png, glb] = OUTPUTS.map(|name| a.out.join(name));
    println!(
        "{} poses, {} skipped, {secs:.2} s{}; wrote {}, {} and {}",
        estimates.len(),
        skipped.len(),
        if method == Method::None {
            String::new()
        } else {
            format!(" + {refine_secs:.2} s {}", method.name())
        },
        json_path.display(),
        png.display(),
        glb.display()
    );
    Ok(())
}

/// The network's estimates, and the skipped instances (printed) as JSON rows.
fn estimates_of(outcomes: &[Outcome], models: &ModelSet) -> (Vec<Estimate>, Vec<Value>) {
    let mut estimates = Vec::new();
    let mut skipped = Vec::new();
    for o in outcomes {
        match o {
            Outcome::Predicted(p) => estimates.push(Estimate {
                instance_id: p.instance_id,
                class_id: p.class_id,
                name: models
                    .get(p.class_id)
                    .map(|m| m.class.name.clone())
                    .unwrap_or_default(),
                confidence: p.confidence,
                pose: p.pose,
                refined: None,
            }),
            Outcome::Skipped {
                instance_id,
                reason,
            } => {
                println!("instance {instance_id:>3} skipped: {reason}");
                skipped.push(json!({"instance_id": instance_id, "reason": reason}));
            }
        }
    }
    (estimates, skipped)
}

/// Refines the estimates jointly with `method` (their `refined` poses; warnings printed).
/// Returns the seconds it took (0 for `none`).
fn refine_estimates(
    frame: &Frame,
    models: &ModelSet,
    estimates: &mut [Estimate],
    method: Method,
    device: &Device,
) -> f64 {
    if method == Method::None || estimates.is_empty() {
        return 0.0;
    }
    let hyps: Vec<Hypothesis> = estimates
        .iter()
        .map(|e| Hypothesis {
            instance_id: e.instance_id,
            class_id: e.class_id,
            pose: e.pose,
        })
        .collect();
    let t = std::time::Instant::now();
    let (poses, warnings) = refine_frame(
        frame,
        &hyps,
        models,
        &mut IccModels::default(),
        method,
        &RefineConfig::default(),
        &device.clone().autodiff(),
    );
    let refine_secs = t.elapsed().as_secs_f64();
    for w in warnings {
        println!("refinement: {w}");
    }
    for (e, p) in estimates.iter_mut().zip(poses) {
        e.refined = Some(p);
    }
    refine_secs
}

/// One printed line per object (and its refined pose), and its `poses.json` row.
fn print_poses(
    frame: &Frame,
    models: &ModelSet,
    estimates: &[Estimate],
    method: Method,
    has_truth: bool,
) -> Vec<Value> {
    let mut poses = Vec::new();
    for e in estimates {
        println!(
            "instance {:>3} {:<24} confidence {:.3}  {}",
            e.instance_id,
            e.name,
            e.confidence,
            pose_line(&e.pose)
        );
        let mut entry = json!({
            "instance_id": e.instance_id,
            "class_id": e.class_id,
            "class": e.name,
            "confidence": e.confidence,
        });
        let est = pose_json(frame, models, e, &e.pose, has_truth);
        for (k, v) in est.as_object().into_iter().flatten() {
            entry[k] = v.clone();
        }
        if let Some(r) = &e.refined {
            println!("    refined ({}){:<22}{}", method.name(), "", pose_line(r));
            entry["refined"] = pose_json(frame, models, e, r, has_truth);
        }
        poses.push(entry);
    }
    poses
}

/// The overlay of the final poses (refined where refined) and the 3D scene, into `out`.
fn write_pictures(
    out: &Path,
    frame: &Frame,
    models: &ModelSet,
    estimates: &[Estimate],
) -> anyhow::Result<()> {
    let mut drawn = Vec::new();
    let mut colors = Vec::new();
    for e in estimates {
        if let Some(m) = models.get(e.class_id) {
            drawn.push((&m.mesh, e.refined.unwrap_or(e.pose)));
            colors.push(label_color(e.instance_id));
        }
    }
    let overlay = pose_overlay(&frame.intrinsics, &frame.rgb, &drawn, &colors);
    overlay
        .save_png(&out.join(OUTPUTS[1]))
        .map_err(|e| anyhow!(e))?;
    morefusion_data::atomic::write_atomic(
        &out.join(OUTPUTS[2]),
        &scene_glb(frame, models, estimates),
    )
    .map_err(|e| anyhow!(e))
}
