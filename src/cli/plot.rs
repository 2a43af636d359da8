//! `morefusion plot`: loss and validation curves of a training run as PNG.

use std::path::PathBuf;

use anyhow::anyhow;
use morefusion_train::trainer::{LogRow, METRICS, read_log};
use morefusion_viz::plot::{LinePlot, PALETTE, Series};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run folders (each with metrics.jsonl); several are drawn on the same axes.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output folder (default: the first run folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Moving-average window of the training curves, iterations.
    #[arg(long, default_value_t = 20)]
    smooth: usize,
}

fn smooth(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let w = window.max(1);
    (0..points.len())
        .map(|i| {
            let lo = i.saturating_sub(w - 1);
            let s: f64 = points[lo..=i].iter().map(|p| p.1).sum();
            (points[i].0, s / (i - lo + 1) as f64)
        })
        .collect()
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (mut loss, mut add, mut auc, mut rotation) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (k, run) in a.runs.iter().enumerate() {
        let rows = read_log(&run.join(METRICS)).map_err(|e| anyhow!(e))?;
        let name = run
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| run.display().to_string());
        let color = PALETTE[k % PALETTE.len()];
        let (mut l, mut d, mut v, mut rot) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for r in &rows {
            match r {
                LogRow::Train {
                    iteration,
                    loss,
                    add_or_add_s,
                    ..
                } => {
                    l.push((*iteration as f64, *loss));
                    d.push((*iteration as f64, add_or_add_s * 1000.0));
                }
                LogRow::Val {
                    iteration,
                    auc,
                    rotation_median_deg,
                    ..
                } => {
                    v.push((*iteration as f64, auc * 100.0));
                    if let Some(r) = rotation_median_deg {
                        rot.push((*iteration as f64, *r));
                    }
                }
            }
        }
        if l.is_empty() {
            anyhow::bail!("{}: no training rows yet", run.join(METRICS).display());
        }
        loss.push(Series {
            name: name.clone(),
            color,
            points: smooth(&l, a.smooth),
        });
        add.push(Series {
            name: name.clone(),
            color,
            points: smooth(&d, a.smooth),
        });
        auc.push(Series {
            name: name.clone(),
            color,
            points: v,
        });
        if !rot.is_empty() {
            rotation.push(Series {
                name,
                color,
                points: rot,
            });
        }
    }
    let out = a.out.unwrap_or_else(|| a.runs[0].clone());
    super::writable_dir("--out", &out)?;
    let mut charts = vec![
        ("loss.png", "training loss (eq. 3)", "loss", loss, None),
        (
            "add.png",
            "training ADD(-S) of the most confident point",
            "mm",
            add,
            None,
        ),
        (
            "val_auc.png",
            "validation ADD(-S) AUC (class mean)",
            "AUC",
            auc,
            Some((0.0, 100.0)),
        ),
    ];
    // Logs from before the rotation median was recorded have none: no chart then.
    if !rotation.is_empty() {
        charts.push((
            "val_rotation.png",
            "validation rotation error (class mean of the asymmetric classes' medians)",
            "degrees",
            rotation,
            Some((0.0, 180.0)),
        ));
    }
    for (file, title, y, series, y_range) in charts {
        let plot = LinePlot {
            title: title.into(),
            x_label: "iteration".into(),
            y_label: y.into(),
            series,
            x_range: None,
            y_range,
            legend_at_bottom: false,
        };
        let path = out.join(file);
        plot.render(800, 480)
            .save_png(&path)
            .map_err(|e| anyhow!(e))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
