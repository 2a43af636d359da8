//! The outputs of `morefusion refine-eval`: `summary.json`, `refine.md`, `refine.csv`,
//! `refine_classes.csv` and the AUC-by-visibility plot `refine.png`, each written whole (temp
//! file, then rename).

use std::path::Path;

use anyhow::anyhow;
use morefusion_data::atomic::write_atomic;
use morefusion_infer::refine_eval::MethodComparison;
use morefusion_viz::plot::{LinePlot, PALETTE, Series};

/// Writes the comparison's files into `out` (created if missing); `md` is its markdown table.
pub fn write_outputs(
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
