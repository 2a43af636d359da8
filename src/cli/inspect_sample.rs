//! `morefusion inspect-sample`: a picture of one network input.

use std::path::PathBuf;

use morefusion_data::frame::ClutteredYcb;
use morefusion_data::models::{ModelSet, ModelSource};
use morefusion_inputs::sample::{Extracted, Mode, SampleConfig, extract_sample};
use morefusion_viz::visualize::sample_sheet;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Generated dataset folder.
    dir: PathBuf,
    #[arg(long, default_value_t = 0)]
    scene: u32,
    #[arg(long, default_value_t = 0)]
    frame: u32,
    /// Instance id (its label value; objects start at 2).
    #[arg(long)]
    instance: u16,
    /// Models folder, when the dataset was made from one that has moved.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Output PNG (default: <dir>/sample-<scene>-<frame>-<instance>.png).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let ds = ClutteredYcb::open(&a.dir)?;
    let models = match (&a.models, &ds.info.models) {
        (Some(dir), _) => ModelSet::load_folder(dir)?,
        (None, ModelSource::Procedural) => ModelSet::procedural(),
        (None, ModelSource::Folder { path }) => ModelSet::load_folder(path)?,
    };
    let frame = ds.read_frame(a.scene, a.frame)?;
    let Some(index) = frame.instances.iter().position(|i| i.id == a.instance) else {
        let ids: Vec<u16> = frame
            .instances
            .iter()
            .filter(|i| i.class_id > 0)
            .map(|i| i.id)
            .collect();
        anyhow::bail!(
            "frame {}: no instance {} (objects: {ids:?})",
            frame.id,
            a.instance
        );
    };
    let cloud = frame.cloud();
    let s = match extract_sample(
        &frame,
        &cloud,
        index,
        &models,
        &SampleConfig::default(),
        Mode::Eval,
    )? {
        Extracted::Sample(s) => s,
        Extracted::Skipped(why) => anyhow::bail!("no sample: {why}"),
    };
    let out = a.out.unwrap_or_else(|| {
        a.dir.join(format!(
            "sample-{:06}-{:06}-{}.png",
            a.scene, a.frame, a.instance
        ))
    });
    sample_sheet(&s).save_png(&out)?;
    let count = |g: &[bool]| g.iter().filter(|&&v| v).count();
    println!(
        "wrote {}: class {} ({}), {} valid points, pitch {:.2} mm, voxels self {} / other {} / free {} / unknown {}",
        out.display(),
        s.class_id,
        models.require(s.class_id)?.class.name,
        s.valid_points,
        s.grid.pitch * 1e3,
        count(&s.observed.target),
        count(&s.observed.nontarget),
        count(&s.observed.free),
        count(&s.observed.unknown())
    );
    Ok(())
}
