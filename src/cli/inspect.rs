//! `morefusion inspect`: a contact sheet of a scene of a generated, YCB-Video or BOP dataset.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use morefusion_data::format::{DatasetInfo, scene_dir};
use morefusion_data::frame::ClutteredYcb;
use morefusion_data::models::{ModelSet, ModelSource};
use morefusion_train::config::DatasetFormat;
use morefusion_train::source::open_split;
use morefusion_viz::visualize::frames_contact_sheet;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset folder: a generated dataset (dataset.json), a YCB-Video root or a BOP root.
    dir: PathBuf,
    /// cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long, value_enum)]
    format: Option<DatasetFormat>,
    /// YCB-Video image set or BOP split folder (required for those layouts).
    #[arg(long)]
    split: Option<String>,
    /// Object models (YCB-Video: visibility and axis lengths; default: <dir>/models when it
    /// holds models, else fixed 5 cm axes).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Scene index (YCB-Video: the sequence number; BOP: the scene id).
    #[arg(long, default_value_t = 0)]
    scene: u32,
    /// Frames to show (image ids; default: the first, middle and last).
    #[arg(long, value_delimiter = ',')]
    frames: Vec<u32>,
    /// Output PNG (default: <dir>/inspect-<scene>.png).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let format = super::dataset_format(a.format, &a.dir, None)?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| a.dir.join(format!("inspect-{:06}.png", a.scene)));
    super::writable_file("--out", &out)?;
    // The preview sheets `generate` and `inspect` write into the dataset folder are outputs.
    let own_sheet = out
        .file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("inspect-") && n.ends_with(".png"));
    if !own_sheet {
        super::not_an_input("--out", &out, &[&a.dir])?;
    }
    if format == DatasetFormat::ClutteredYcb {
        let info = DatasetInfo::read(&a.dir.join("dataset.json"))?;
        // Axis length: 0.4 x the class's bounding-box diagonal when its models can be loaded.
        let models = match (&a.models, &info.models) {
            (Some(m), _) => Some(ModelSet::load_folder(m)?),
            (None, ModelSource::Procedural) => Some(ModelSet::procedural()),
            (None, ModelSource::Folder { path }) => ModelSet::load_folder(path).ok(),
        };
        let n = write_contact_sheet(&a.dir, &info, a.scene, &a.frames, models.as_ref(), &out)?;
        println!("wrote {} ({n} frames of scene {})", out.display(), a.scene);
        return Ok(());
    }
    let split = a.split.as_deref().ok_or_else(|| {
        anyhow!(
            "--split is needed for a {} dataset (a YCB-Video image set such as keyframe, or a \
             BOP split folder such as test)",
            if format == DatasetFormat::Bop {
                "BOP"
            } else {
                "YCB-Video"
            }
        )
    })?;
    let models = match &a.models {
        Some(m) => Some(ModelSet::load_folder(m)?),
        None => ModelSet::load_folder(&a.dir.join("models")).ok(),
    };
    let list = open_split(format, &a.dir, split).map_err(|e| anyhow!(e))?;
    let what = format!("{} ({split})", a.dir.display());
    let chosen = list
        .scene_frames(a.scene, &a.frames, &what)
        .map_err(|e| anyhow!(e))?;
    let frames = chosen
        .iter()
        .map(|&i| list.read_with(i, models.as_ref()))
        .collect::<Result<Vec<_>, _>>()?;
    save_sheet(&frames, models.as_ref(), &out)?;
    println!(
        "wrote {} ({} frames of scene {} of {split})",
        out.display(),
        frames.len(),
        a.scene
    );
    Ok(())
}

/// Writes the contact sheet of `frames` to `out`; pose axes 0.4 x the class's bounding-box
/// diagonal when its model is in `models`, else 5 cm.
fn save_sheet(
    frames: &[morefusion_data::frame::Frame],
    models: Option<&ModelSet>,
    out: &Path,
) -> anyhow::Result<()> {
    let axis = |class_id: u32| {
        models
            .and_then(|m| m.get(class_id))
            .map(|m| m.diagonal() * 0.4)
            .unwrap_or(0.05)
    };
    frames_contact_sheet(frames, axis)
        .save_png(out)
        .with_context(|| format!("{}: cannot write the contact sheet", out.display()))
}

/// Writes the contact sheet of `scene` (default frames: first, middle, last); returns the
/// number of frames shown.
pub fn write_contact_sheet(
    dir: &Path,
    info: &DatasetInfo,
    scene: u32,
    frames: &[u32],
    models: Option<&ModelSet>,
    out: &Path,
) -> anyhow::Result<usize> {
    let sdir = scene_dir(dir, scene);
    if !sdir.join("scene.json").exists() {
        anyhow::bail!(
            "{}: scene {} is not in this dataset (it has {} scenes)",
            sdir.display(),
            scene,
            info.scenes
        );
    }
    let last = info.frames_per_scene.saturating_sub(1);
    let mut frames = if frames.is_empty() {
        vec![0, last / 2, last]
    } else {
        frames.to_vec()
    };
    frames.dedup();
    if let Some(bad) = frames.iter().find(|&&f| f > last) {
        anyhow::bail!("--frames {bad}: scenes have frames 0..={last}");
    }
    let ds = ClutteredYcb::open(dir)?;
    let frames = frames
        .iter()
        .map(|&f| ds.read_frame(scene, f))
        .collect::<Result<Vec<_>, _>>()?;
    save_sheet(&frames, models, out)?;
    Ok(frames.len())
}
