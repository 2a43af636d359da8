//! The frame `morefusion predict` runs on: four loose files (colour, depth, labels, camera) or
//! a frame of a dataset, with the camera given as a generated `meta.json` or `fx,fy,cx,cy`.

use super::choices::FormatArg;
use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use morefusion_data::format::FrameMeta;
use morefusion_data::frame::{Frame, Instance, read_loose_frame};
use morefusion_data::geometry::Intrinsics;
use morefusion_data::models::ModelSet;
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

impl FrameArgs {
    /// Whether the frame comes from a dataset, which gives its ground truth.
    pub fn has_truth(&self) -> bool {
        self.dataset.is_some()
    }

    /// The frame to predict on, from the loose files or from `--dataset` / `--frame`, and
    /// where it came from (for poses.json).
    pub fn read(&self, models: &ModelSet) -> anyhow::Result<(Frame, String)> {
        let a = self;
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
        let key = parse().ok_or_else(|| {
            anyhow!("--frame {id}: expected SCENE/IMAGE, two numbers such as 48/1")
        })?;
        let format = super::dataset_format(a.format, dataset, None)?;
        let list = open_split(format, dataset, &a.split).map_err(|e| anyhow!(e))?;
        let what = format!("the `{}` split of {}", a.split, dataset.display());
        let k = list.position(key, &what).map_err(|e| anyhow!(e))?;
        let frame = list.read(k, models).map_err(|e| anyhow!(e))?;
        let source = format!("{} {}", dataset.display(), frame.id);
        Ok((frame, source))
    }
}
