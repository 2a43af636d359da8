//! `morefusion models`: render every object model (front and back) into one PNG.

use std::path::PathBuf;

use morefusion_data::models::ModelSet;
use morefusion_viz::visualize::models_sheet;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// YCB-Video style models folder; without it the built-in procedural objects.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Output PNG.
    #[arg(long, default_value = "models.png")]
    out: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let models = ModelSet::from_option(a.models.as_deref())?;
    let sheet = models_sheet(&models);
    sheet.save_png(&a.out)?;
    println!(
        "wrote {} ({} classes; two views each, in class-id order)",
        a.out.display(),
        models.class_ids().len()
    );
    for m in models.iter() {
        println!(
            "  {:2} {:24} diag {:.4} m  pitch {:.2} mm  {} triangles{}  {} collision pieces  {} ICC points{}",
            m.class.id,
            m.class.name,
            m.diagonal(),
            m.pitch() * 1e3,
            m.mesh.triangles.len(),
            if m.mesh.closed { " (closed)" } else { "" },
            m.collision.len(),
            m.icc_points().len(),
            if m.class.symmetric {
                "  (symmetric)"
            } else {
                ""
            }
        );
    }
    Ok(())
}
