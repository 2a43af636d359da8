//! The frame `morefusion predict` runs on: four loose files (colour, depth, labels, camera) or
//! a frame of a dataset, with the camera given as a generated `meta.json` or `fx,fy,cx,cy`.

use super::choices::DatasetFormat;
use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use morefusion_data::format::FrameMeta;
use morefusion_data::frame::{Frame, Instance, read_loose_frame};
use morefusion_data::geometry::Intrinsics;
use morefusion_data::models::ModelSet;
use morefusion_data::ycb_video::YcbVideoMeta;
use morefusion_train::source::open_split;

/// Where the frame comes from: loose files or `--dataset` with `--frame`.
#[derive(Debug, clap::Args)]
pub struct FrameArgs {
    /// RGB PNG.
    #[arg(long, required_unless_present = "dataset")]
    color: Option<PathBuf>,
    /// 16-bit depth PNG.
    #[arg(long, required_unless_present = "dataset")]
    depth: Option<PathBuf>,
    /// Label PNG: instance ids (with a meta.json camera) or class ids (YCB-Video style).
    #[arg(long, required_unless_present = "dataset")]
    labels: Option<PathBuf>,
    /// The camera: a generated `<frame>-meta.json` (intrinsics, depth scale, label -> class), a
    /// YCB-Video `<frame>-meta.mat` (intrinsics, factor_depth, the label image's class ids and
    /// their ground-truth poses), or `fx,fy,cx,cy` in pixels (then the labels are class ids).
    #[arg(long, required_unless_present = "dataset")]
    camera: Option<String>,
    /// Instead of the four files above: a dataset (generated, YCB-Video or BOP) and --frame.
    /// Its ground truth then gives each pose's ADD / ADD-S in poses.json.
    #[arg(long, conflicts_with_all = ["color", "depth", "labels", "camera"], requires = "frame")]
    dataset: Option<PathBuf>,
    /// With --dataset: cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long, value_enum, requires = "dataset")]
    format: Option<DatasetFormat>,
    /// With --dataset: the split holding the frame (generated: all; YCB-Video: an image set;
    /// BOP: a split folder such as test).
    #[arg(long, default_value = "all", requires = "dataset")]
    split: String,
    /// With --dataset: the frame as `SCENE/IMAGE` (the scene_id / image_id of eval's
    /// results.json; YCB-Video: sequence / frame numbers).
    #[arg(long, requires = "dataset")]
    frame: Option<String>,
    /// Depth units per metre when --camera gives numbers (default 10000, YCB-Video's; 1000 for
    /// millimetre PNGs). A meta file gives its own.
    #[arg(long)]
    depth_scale: Option<f64>,
}

/// Depth units per metre of `--camera fx,fy,cx,cy` without `--depth-scale` (YCB-Video's).
const DEFAULT_DEPTH_SCALE: f64 = 10000.0;

/// The camera of `--camera`: intrinsics, depth units per metre, the instances of the label
/// image where a meta file gives them, and whether their poses are ground truth.
type Camera = (Intrinsics, f64, Option<Vec<Instance>>, bool);

/// A YCB-Video `-meta.mat`: the label image holds class ids, each one instance with its pose.
fn ycb_video_camera(p: &Path, color: &Path) -> anyhow::Result<Camera> {
    let meta = YcbVideoMeta::read(p).map_err(|e| anyhow!(e))?;
    let (w, h) = image::image_dimensions(color)
        .with_context(|| format!("{}: cannot read the image size", color.display()))?;
    let intr = meta
        .intrinsics(w, h)
        .map_err(|e| anyhow!("{}: {e}", p.display()))?;
    let instances = meta
        .class_ids
        .iter()
        .zip(&meta.poses)
        .map(|(&c, pose)| {
            let id = u16::try_from(c)
                .map_err(|_| anyhow!("{}: class id {c} is not a label value", p.display()))?;
            Ok(Instance {
                id,
                class_id: c,
                cad_to_cam: *pose,
                visibility: None,
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok((intr, meta.factor_depth, Some(instances), true))
}

fn camera(spec: &str, color: &Path, depth_scale: Option<f64>) -> anyhow::Result<Camera> {
    let p = Path::new(spec);
    if spec.ends_with(".json") || spec.ends_with(".mat") || p.is_file() {
        if let Some(s) = depth_scale {
            anyhow::bail!(
                "--depth-scale {s} with --camera {spec}: the meta file gives the depth scale \
                 (drop --depth-scale, or give the camera as fx,fy,cx,cy)"
            );
        }
        if spec.ends_with(".mat") {
            return ycb_video_camera(p, color);
        }
        let meta = FrameMeta::read(p).map_err(|e| anyhow!(e))?;
        let intr = meta.intrinsics().map_err(|e| anyhow!("{spec}: {e}"))?;
        let instances = meta.instances.iter().map(Instance::from_meta).collect();
        return Ok((intr, meta.depth_scale, Some(instances), false));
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
    let depth_scale = depth_scale.unwrap_or(DEFAULT_DEPTH_SCALE);
    morefusion_data::format::check_depth_scale_named("--depth-scale", depth_scale)
        .map_err(|e| anyhow!(e))?;
    Ok((intr, depth_scale, None, false))
}

/// Refuses label values that the meta file lists no instance for: their pixels would be
/// silently left out.
fn unlisted_labels(frame: &Frame, labels: &Path, cam: &str) -> anyhow::Result<()> {
    let listed: std::collections::BTreeSet<u16> = frame.instances.iter().map(|i| i.id).collect();
    let mut missing: Vec<u16> = frame
        .label
        .iter()
        .copied()
        .filter(|&v| v > 0 && !listed.contains(&v))
        .collect();
    missing.sort_unstable();
    missing.dedup();
    if missing.is_empty() {
        return Ok(());
    }
    let shown: Vec<String> = missing.iter().take(10).map(u16::to_string).collect();
    anyhow::bail!(
        "{}: label values {} have no instance in {cam} (expected every non-zero label to be \
         listed there)",
        labels.display(),
        shown.join(", ")
    )
}

impl FrameArgs {
    /// The files and folders the frame is read from (for the output guard).
    pub fn input_paths(&self) -> Vec<PathBuf> {
        let camera = self
            .camera
            .as_ref()
            .map(PathBuf::from)
            .filter(|p| p.exists());
        [
            &self.color,
            &self.depth,
            &self.labels,
            &camera,
            &self.dataset,
        ]
        .into_iter()
        .flatten()
        .cloned()
        .collect()
    }

    /// The frame to predict on, from the loose files or from `--dataset` / `--frame`, where
    /// it came from (for poses.json), and whether its instances' poses are ground truth (a
    /// dataset's frame, a YCB-Video meta file).
    pub fn read(&self, models: &ModelSet) -> anyhow::Result<(Frame, String, bool)> {
        let a = self;
        let (Some(dataset), Some(id)) = (&a.dataset, &a.frame) else {
            let (color, depth, labels, cam) = match (&a.color, &a.depth, &a.labels, &a.camera) {
                (Some(c), Some(d), Some(l), Some(k)) => (c, d, l, k),
                _ => anyhow::bail!(
                    "--color, --depth, --labels and --camera (or --dataset and --frame) are needed"
                ),
            };
            let (intr, scale, instances, truth) = camera(cam, color, a.depth_scale)?;
            let given = instances.is_some();
            let frame = read_loose_frame(color, depth, labels, intr, scale, instances)
                .map_err(|e| anyhow!(e))?;
            if given {
                unlisted_labels(&frame, labels, cam)?;
            }
            return Ok((frame, color.display().to_string(), truth));
        };
        let parse = || -> Option<(u32, u32)> {
            let (s, i) = id.split_once('/')?;
            Some((s.trim().parse().ok()?, i.trim().parse().ok()?))
        };
        let key = parse().ok_or_else(|| {
            anyhow!("--frame {id}: expected SCENE/IMAGE, two numbers such as 48/1")
        })?;
        let format = super::dataset_format(a.format, dataset, None)?;
        let list = open_split(format, dataset, &a.split).map_err(|e| anyhow!(e))?;
        list.check_models(models).map_err(|e| anyhow!(e))?;
        let what = format!("the `{}` split of {}", a.split, dataset.display());
        let k = list.position(key, &what).map_err(|e| anyhow!(e))?;
        let frame = list.read(k, models).map_err(|e| anyhow!(e))?;
        let source = format!("{} {}", dataset.display(), frame.id);
        Ok((frame, source, true))
    }
}
