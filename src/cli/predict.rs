//! `morefusion predict`: single-view poses of the labelled objects of one RGB-D frame, as JSON
//! and as an overlay PNG with each predicted model drawn on the image.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, anyhow};
use morefusion_data::format::FrameMeta;
use morefusion_data::frame::{Instance, read_loose_frame};
use morefusion_data::geometry::{Intrinsics, pose_to_rows, quat_to_wxyz};
use morefusion_data::grids::OccupancyCase;
use morefusion_data::visualize::{label_color, pose_overlay};
use morefusion_train::checkpoint::NetworkFile;
use morefusion_train::predict::{Outcome, Predictor};
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A model file from `morefusion export` (or a checkpoint).
    #[arg(long)]
    model: PathBuf,
    /// RGB PNG.
    #[arg(long)]
    color: PathBuf,
    /// 16-bit depth PNG.
    #[arg(long)]
    depth: PathBuf,
    /// Label PNG: instance ids (with a meta.json camera) or class ids (YCB-Video style).
    #[arg(long)]
    labels: PathBuf,
    /// A generated `<frame>-meta.json` (intrinsics, depth scale, label -> class) or `fx,fy,cx,cy`.
    #[arg(long)]
    camera: String,
    /// Depth units per metre when --camera gives numbers (YCB-Video: 10000).
    #[arg(long, default_value_t = 10000.0)]
    depth_scale: f64,
    /// Models folder ("procedural" for the embedded objects; default: as in training).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Occupancy input: none or observed.
    #[arg(long, default_value = "observed")]
    occupancy: String,
    /// Output folder for poses.json and overlay.png.
    #[arg(long, default_value = "predict-out")]
    out: PathBuf,
    /// cpu (burn-flex), wgpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
}

fn camera(
    spec: &str,
    color: &Path,
    depth_scale: f64,
) -> anyhow::Result<(Intrinsics, f64, Option<Vec<Instance>>)> {
    let p = Path::new(spec);
    if spec.ends_with(".json") || p.is_file() {
        let meta = FrameMeta::read(p).map_err(|e| anyhow!(e))?;
        let intr = meta.intrinsics().map_err(|e| anyhow!("{spec}: {e}"))?;
        let instances = meta.instances.iter().map(Instance::from_meta).collect();
        return Ok((intr, meta.depth_scale, Some(instances)));
    }
    let v: Vec<f64> = spec
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow!("--camera {spec}: expected a meta.json file or fx,fy,cx,cy"))?;
    if v.len() != 4 {
        anyhow::bail!("--camera {spec}: expected four numbers fx,fy,cx,cy");
    }
    let (w, h) = image::image_dimensions(color)
        .with_context(|| format!("{}: cannot read the image size", color.display()))?;
    let intr = Intrinsics {
        width: w,
        height: h,
        fx: v[0],
        fy: v[1],
        cx: v[2],
        cy: v[3],
    };
    intr.validate()
        .map_err(|e| anyhow!("--camera {spec}: {e}"))?;
    Ok((intr, depth_scale, None))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let file = NetworkFile::read(&a.model).map_err(|e| anyhow!(e))?;
    let device = super::device(&a.device)?;
    let net = file
        .network(&device)
        .map_err(|e| anyhow!("{}: {e}", a.model.display()))?;
    let models = Arc::new(file.models(a.models.as_deref()).map_err(|e| anyhow!(e))?);
    super::writable_dir("--out", &a.out)?;
    let case =
        OccupancyCase::from_eval_name(&a.occupancy).map_err(|e| anyhow!("--occupancy: {e}"))?;
    if case.needs_full() {
        anyhow::bail!(
            "--occupancy {}: oracle cases need ground truth; use none or observed",
            a.occupancy
        );
    }
    let (intr, scale, instances) = camera(&a.camera, &a.color, a.depth_scale)?;
    let frame = read_loose_frame(&a.color, &a.depth, &a.labels, intr, scale, instances)
        .map_err(|e| anyhow!(e))?;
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
                poses.push(json!({
                    "instance_id": p.instance_id,
                    "class_id": p.class_id,
                    "class": name,
                    "confidence": p.confidence,
                    "quaternion_wxyz": quat_to_wxyz(&p.pose.rotation),
                    "translation": [t.x, t.y, t.z],
                    "T_cad2cam": pose_to_rows(&p.pose),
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
        "color": a.color.display().to_string(),
        "seconds": secs,
        "poses": poses,
        "skipped": skipped,
    });
    let json_path = a.out.join("poses.json");
    morefusion_train::checkpoint::write_atomic(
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
