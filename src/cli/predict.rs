//! `morefusion predict`: single-view poses of the labelled objects of one RGB-D frame, as JSON
//! and as an overlay PNG with each predicted model drawn on the image.

use super::choices::{DeviceArg, OccupancyArg};
use super::predict_frame::FrameArgs;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, anyhow};
use morefusion_data::geometry::{pose_to_rows, quat_to_wxyz};
use morefusion_data::metrics::PoseErrors;
use morefusion_predict::network_file::ModelFile as NetworkFile;
use morefusion_predict::{Outcome, Predictor};
use morefusion_viz::visualize::{label_color, pose_overlay};
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A model file from `morefusion export` (or a checkpoint).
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
    /// Output folder for poses.json and overlay.png.
    #[arg(long, default_value = "predict-out")]
    out: PathBuf,
    /// cpu (burn-flex), wgpu or cuda.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

pub fn run(a: Args) -> anyhow::Result<()> {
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
            "--occupancy {}: oracle cases need ground truth; use none or observed",
            a.occupancy.name()
        );
    }
    let (frame, source) = a.input.read(&models)?;
    let has_truth = a.input.has_truth();
    let predictor = Predictor::new(&net, device, file.sample_config(), case, models.clone());
    let t = std::time::Instant::now();
    let outcomes = predictor.predict_frame(&frame);
    let secs = t.elapsed().as_secs_f64();
    let mut poses = Vec::new();
    let mut skipped = Vec::new();
    let mut drawn = Vec::new();
    let mut colors = Vec::new();
    for o in &outcomes {
        match o {
            Outcome::Predicted(p) => {
                let name = models
                    .get(p.class_id)
                    .map(|m| m.class.name.clone())
                    .unwrap_or_default();
                let t = p.pose.translation.vector;
                let errors = frame
                    .instances
                    .iter()
                    .find(|i| i.id == p.instance_id)
                    .zip(models.get(p.class_id))
                    .filter(|_| has_truth)
                    .map(|(inst, m)| {
                        let e = PoseErrors::compute(
                            &m.points,
                            &inst.cad_to_cam,
                            &p.pose,
                            m.class.symmetric,
                        );
                        json!({"add": e.add, "add_s": e.add_s, "add_or_add_s": e.add_or_add_s})
                    });
                poses.push(json!({
                    "instance_id": p.instance_id,
                    "class_id": p.class_id,
                    "class": name,
                    "confidence": p.confidence,
                    "quaternion_wxyz": quat_to_wxyz(&p.pose.rotation),
                    "translation": [t.x, t.y, t.z],
                    "T_cad2cam": pose_to_rows(&p.pose),
                    "errors": errors,
                }));
                if let Some(m) = models.get(p.class_id) {
                    drawn.push((&m.mesh, p.pose));
                    colors.push(label_color(p.instance_id));
                }
                println!(
                    "instance {:>3} {:<24} confidence {:.3}  t = ({:+.3}, {:+.3}, {:+.3}) m",
                    p.instance_id, name, p.confidence, t.x, t.y, t.z
                );
            }
            Outcome::Skipped {
                instance_id,
                reason,
            } => {
                println!("instance {instance_id:>3} skipped: {reason}");
                skipped.push(json!({"instance_id": instance_id, "reason": reason}));
            }
        }
    }
    std::fs::create_dir_all(&a.out).with_context(|| a.out.display().to_string())?;
    let doc = json!({
        "model": a.model.display().to_string(),
        "frame": source,
        "seconds": secs,
        "poses": poses,
        "skipped": skipped,
    });
    let json_path = a.out.join("poses.json");
    morefusion_data::atomic::write_atomic(
        &json_path,
        serde_json::to_string_pretty(&doc)?.as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    let overlay = pose_overlay(&frame.intrinsics, &frame.rgb, &drawn, &colors);
    let png = a.out.join("overlay.png");
    overlay.save_png(&png).map_err(|e| anyhow!(e))?;
    println!(
        "{} poses, {} skipped, {secs:.2} s; wrote {} and {}",
        poses.len(),
        skipped.len(),
        json_path.display(),
        png.display()
    );
    Ok(())
}
