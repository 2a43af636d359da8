//! `morefusion inspect`: a contact sheet of a generated scene.

use std::path::PathBuf;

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
    /// Frames to show (default: 0, 7 and the last).
    #[arg(long, value_delimiter = ',')]
    frames: Vec<u32>,
    /// Output PNG (default: <dir>/inspect-<scene>.png).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let info = DatasetInfo::read(&a.dir.join("dataset.json"))?;
    let sdir = scene_dir(&a.dir, a.scene);
    if !sdir.join("scene.json").exists() {
        anyhow::bail!("{}: scene {} is not in this dataset (it has {} scenes)", sdir.display(), a.scene, info.scenes);
    }
    let last = info.frames_per_scene.saturating_sub(1);
    let frames = if a.frames.is_empty() {
        let mut f = vec![0, last / 2, last];
        f.dedup();
        f
    } else {
        a.frames.clone()
    };
    if let Some(bad) = frames.iter().find(|&&f| f > last) {
        anyhow::bail!("--frames {bad}: scenes have frames 0..={last}");
    }
    // Axis length: half the class's bounding-box diagonal when its models can be loaded.
    let models = match &info.models {
        ModelSource::Procedural => Some(ModelSet::procedural()),
        ModelSource::Folder { path } => ModelSet::load_folder(path).ok(),
    };
    let axis = |class_id: u32| models.as_ref().and_then(|m| m.get(class_id)).map(|m| m.diagonal() * 0.4).unwrap_or(0.05);
    let sheet = scene_contact_sheet(&sdir, &frames, axis)?;
    let out = a.out.unwrap_or_else(|| a.dir.join(format!("inspect-{:06}.png", a.scene)));
    sheet.save_png(&out).with_context(|| format!("{}: cannot write the contact sheet", out.display()))?;
    println!("wrote {} ({} frames of scene {})", out.display(), frames.len(), a.scene);
    Ok(())
}
