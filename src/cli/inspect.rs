//! `morefusion inspect`: a contact sheet of a generated scene.

use std::path::{Path, PathBuf};

use anyhow::Context;
use morefusion_data::format::{DatasetInfo, scene_dir};
use morefusion_data::models::{ModelSet, ModelSource};
use morefusion_data::visualize::scene_contact_sheet;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset folder (holding dataset.json).
    dir: PathBuf,
    /// Scene index.
    #[arg(long, default_value_t = 0)]
    scene: u32,
    /// Frames to show (default: the first, middle and last).
    #[arg(long, value_delimiter = ',')]
    frames: Vec<u32>,
    /// Output PNG (default: <dir>/inspect-<scene>.png).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let info = DatasetInfo::read(&a.dir.join("dataset.json"))?;
    // Axis length: 0.4 x the class's bounding-box diagonal when its models can be loaded.
    let models = match &info.models {
        ModelSource::Procedural => Some(ModelSet::procedural()),
        ModelSource::Folder { path } => ModelSet::load_folder(path).ok(),
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| a.dir.join(format!("inspect-{:06}.png", a.scene)));
    let n = write_contact_sheet(&a.dir, &info, a.scene, &a.frames, models.as_ref(), &out)?;
    println!("wrote {} ({n} frames of scene {})", out.display(), a.scene);
    Ok(())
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
    let axis = |class_id: u32| {
        models
            .and_then(|m| m.get(class_id))
            .map(|m| m.diagonal() * 0.4)
            .unwrap_or(0.05)
    };
    let sheet = scene_contact_sheet(&sdir, &frames, axis)?;
    sheet
        .save_png(out)
        .with_context(|| format!("{}: cannot write the contact sheet", out.display()))?;
    Ok(frames.len())
}
