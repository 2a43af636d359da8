//! The outputs of `morefusion refine-eval`: `summary.json`, `refine.md`, `refine.csv`,
//! `refine_classes.csv` and the AUC-by-visibility plot `refine.png`, each written whole (temp
//! file, then rename).

use std::path::Path;

use anyhow::anyhow;
use morefusion_data::atomic::write_atomic;
use morefusion_infer::refine_eval::MethodComparison;
use morefusion_viz::plot::{LinePlot, PALETTE, Series};
use serde_json::json;

/// What a comparison ran on: its title and `summary.json`'s header.
pub struct RunInfo<'a> {
    /// The dataset's folder.
    pub dataset: &'a Path,
    /// The split compared.
    pub split: &'a str,
    /// Frames compared.
    pub frames: usize,
    /// One frame in `every` of the split.
    pub every: usize,
    /// Where the hypotheses come from, in words.
    pub hypotheses: String,
}

/// Writes the comparison's files into `out` and prints its tables; `name` names a class id.
pub fn report(
    out: &Path,
    comparison: &MethodComparison,
    info: &RunInfo,
    name: &dyn Fn(u32) -> String,
) -> anyhow::Result<()> {
    let every = match info.every {
        1 => String::new(),
        k => format!(" (one in {k})"),
    };
    let md = comparison.markdown(
        &format!(
            "ADD(-S) AUC (pooled over instances) by visibility, {} split of {}, {} frames{every}; hypotheses: {}",
            info.split,
            info.dataset.display(),
            info.frames,
            info.hypotheses
        ),
        name,
    );
    let summary = json!({
        "dataset": info.dataset.display().to_string(),
        "split": info.split,
        "frames": info.frames,
        "every": info.every,
        "hypotheses": info.hypotheses,
        "methods": comparison.methods_json(),
        "classes": comparison.classes_json(),
    });
    write_outputs(out, comparison, &md, &summary)?;
    println!("{md}");
    println!(
        "wrote {}/refine.md, refine.csv, refine_classes.csv, refine.png, summary.json",
        out.display()
    );
    Ok(())
}

/// Writes the comparison's files into `out` (created if missing); `md` is its markdown table.
fn write_outputs(
    out: &Path,
    comparison: &MethodComparison,
    md: &str,
    summary: &serde_json::Value,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).map_err(|e| anyhow!("{}: {e}", out.display()))?;
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(summary)?.as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    write_atomic(&out.join("refine.md"), md.as_bytes()).map_err(|e| anyhow!(e))?;
    write_atomic(&out.join("refine.csv"), comparison.csv().as_bytes()).map_err(|e| anyhow!(e))?;
    write_atomic(
        &out.join("refine_classes.csv"),
        comparison.class_csv().as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    let series = comparison
        .curves()
        .into_iter()
        .zip(PALETTE)
        .map(|((name, points), color)| Series {
            name: name.to_string(),
            color,
            points,
        })
        .collect();
    LinePlot {
        title: "ADD(-S) AUC by visibility".into(),
        x_label: "visibility".into(),
        y_label: "AUC".into(),
        series,
        x_range: Some((0.0, 1.0)),
        y_range: Some((0.0, 100.0)),
        legend_at_bottom: true,
    }
    .render(720, 480)
    .save_png(&out.join("refine.png"))
    .map_err(|e| anyhow!(e))
}
