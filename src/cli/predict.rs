//! `morefusion predict`: single-view poses of the labelled objects of one RGB-D frame, as JSON
//! and as an overlay PNG with each predicted model drawn on the image.

use super::choices::{DeviceArg, FormatArg, OccupancyArg};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, anyhow};
use morefusion_data::format::FrameMeta;
use morefusion_data::frame::{Frame, Instance, read_loose_frame};
use morefusion_data::geometry::{Intrinsics, pose_to_rows, quat_to_wxyz};
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::ModelSet;
use morefusion_predict::network_file::ModelFile as NetworkFile;
use morefusion_predict::{Outcome, Predictor};
use morefusion_train::source::open_split;
use morefusion_viz::visualize::{label_color, pose_overlay};
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A model file from `morefusion export` (or a checkpoint).
    #[arg(long)]
    model: PathBuf,
    /// RGB PNG.
    #[arg(long, required_unless_present = "dataset")]
    color: Option<PathBuf>,
    /// 16-bit depth PNG.
    #[arg(long, required_unless_present = "dataset")]
    depth: Option<PathBuf>,
    /// Label PNG: instance ids (with a meta.json camera) or class ids (YCB-Video style).
    #[arg(long, required_unless_present = "dataset")]
    labels: Option<PathBuf>,
    /// A generated `<frame>-meta.json` (intrinsics, depth scale, label -> class) or `fx,fy,cx,cy`.
    #[arg(long, required_unless_present = "dataset")]
    camera: Option<String>,
    /// Instead of the four files above: a dataset (generated, YCB-Video or BOP) and --frame.
    /// Its ground truth then gives each pose's ADD / ADD-S in poses.json.
    #[arg(long, conflicts_with_all = ["color", "depth", "labels", "camera"], requires = "frame")]
    dataset: Option<PathBuf>,
    /// With --dataset: cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long, value_enum, requires = "dataset")]
    format: Option<FormatArg>,
    /// With --dataset: the split holding the frame (generated: all; YCB-Video: an image set;
    /// BOP: a split folder such as test).
    #[arg(long, default_value = "all", requires = "dataset")]
    split: String,
    /// With --dataset: the frame as `SCENE/IMAGE` (the scene_id / image_id of eval's
    /// results.json; YCB-Video: sequence / frame numbers).
    #[arg(long, requires = "dataset")]
    frame: Option<String>,
    /// Depth units per metre when --camera gives numbers (YCB-Video: 10000).
    #[arg(long, default_value_t = 10000.0)]
    depth_scale: f64,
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

/// The frame to predict on, from the loose files or from `--dataset` / `--frame`, and where
/// it came from (for poses.json).
fn read_frame(a: &Args, models: &ModelSet) -> anyhow::Result<(Frame, String)> {
    let (Some(dataset), Some(id)) = (&a.dataset, &a.frame) else {
        let (color, depth, labels, cam) = match (&a.color, &a.depth, &a.labels, &a.camera) {
            (Some(c), Some(d), Some(l), Some(k)) => (c, d, l, k),
            _ => anyhow::bail!(
                "--color, --depth, --labels and --camera (or --dataset and --frame) are needed"
            ),
        };
        let (intr, scale, instances) = camera(cam, color, a.depth_scale)?;
        let frame = read_loose_frame(color, depth, labels, intr, scale, instances)
            .map_err(|e| anyhow!(e))?;
        return Ok((frame, color.display().to_string()));
    };
    let parse = || -> Option<(u32, u32)> {
        let (s, i) = id.split_once('/')?;
        Some((s.trim().parse().ok()?, i.trim().parse().ok()?))
    };
    let key = parse()
        .ok_or_else(|| anyhow!("--frame {id}: expected SCENE/IMAGE, two numbers such as 48/1"))?;
    let format = super::dataset_format(a.format, dataset, None)?;
    let list = open_split(format, dataset, &a.split).map_err(|e| anyhow!(e))?;
    let k = list.ids.iter().position(|&x| x == key).ok_or_else(|| {
        anyhow!(
            "--frame {id}: no such frame in the `{}` split of {} ({} frames{})",
            a.split,
            dataset.display(),
            list.len(),
            list.ids
                .first()
                .map(|(s, i)| format!(", the first {s}/{i}"))
                .unwrap_or_default()
        )
    })?;
    let frame = list.read(k, models).map_err(|e| anyhow!(e))?;
    let source = format!("{} {}", dataset.display(), frame.id);
    Ok((frame, source))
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
    let (frame, source) = read_frame(&a, &models)?;
    let has_truth = a.dataset.is_some();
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
