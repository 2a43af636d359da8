//! `morefusion bench-learning`: a regression check of *learning speed*: trains a config for N
//! iterations from its seed into a scratch folder and reports the validation ADD(-S) / ADD-S
//! AUC reached (and when), with the seconds per step. Deterministic for a config, dataset and
//! seed, so a change that slows learning shows as a lower AUC at the same N.

use super::choices::DeviceChoice;
use std::path::PathBuf;

use anyhow::anyhow;
use morefusion_train::config::TrainConfig;
use morefusion_train::trainer::{LogRow, METRICS, TrainOptions, train};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Experiment TOML (e.g. configs/test_tiny.toml or configs/cpu_small.toml).
    #[arg(long)]
    config: PathBuf,
    /// Dataset folder (overrides the config's).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Models folder (overrides the config's; "procedural" for the embedded objects).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Iterations to train (the schedule is planned over these).
    #[arg(long, default_value_t = 100, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_TRAIN_ITERATIONS))]
    iterations: usize,
    /// Validate every this many iterations (default: at the end only).
    #[arg(long, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_TRAIN_ITERATIONS))]
    val_every: Option<usize>,
    /// Validation instances (default: the config's).
    #[arg(long)]
    val_instances: Option<usize>,
    /// Keep the run here instead of a temporary folder.
    #[arg(long)]
    out: Option<PathBuf>,
    /// cpu (burn-flex), wgpu, cuda or ndarray.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
    /// Write the result as JSON here too.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.iterations == 0 {
        anyhow::bail!("--iterations 0: expected at least one iteration");
    }
    let mut cfg = TrainConfig::read(&a.config).map_err(|e| anyhow!(e))?;
    if let Some(d) = a.dataset {
        cfg.data.dataset = d;
    }
    if let Some(m) = a.models {
        cfg.data.models = (m.as_os_str() != "procedural").then_some(m);
    }
    cfg.train.iterations = Some(a.iterations);
    cfg.train.val_every = Some(a.val_every.unwrap_or(a.iterations).max(1));
    if let Some(n) = a.val_instances {
        cfg.train.val_instances = n;
    }
    cfg.validate().map_err(|e| anyhow!(e))?;
    if let Some(path) = &a.json {
        super::writable_file("--json", path)?;
        let mut inputs = vec![a.config.as_path(), cfg.data.dataset.as_path()];
        if let Some(m) = &cfg.data.models {
            inputs.push(m.as_path());
        }
        super::not_an_input("--json", path, &inputs)?;
    }
    let scratch = tempfile::tempdir()?;
    let out = a.out.clone().unwrap_or_else(|| scratch.path().join("run"));
    println!(
        "bench-learning: {} for {} iterations on {} (seed {})",
        a.config.display(),
        a.iterations,
        cfg.data.dataset.display(),
        cfg.train.seed
    );
    let s = train(
        &cfg,
        &TrainOptions {
            out: out.clone(),
            resume: false,
            devices: super::devices(a.device, 1)?,
            progress: true,
            stop_after: None,
            allow_changed_settings: false,
            stop: None,
        },
    )
    .map_err(|e| anyhow!(e))?;
    let log = std::fs::read_to_string(out.join(METRICS))?;
    let vals: Vec<(usize, f64, f64)> = log
        .lines()
        .filter_map(|l| serde_json::from_str::<LogRow>(l).ok())
        .filter_map(|r| match r {
            LogRow::Val {
                iteration,
                auc,
                auc_add_s,
                ..
            } => Some((iteration, 100.0 * auc, 100.0 * auc_add_s)),
            _ => None,
        })
        .collect();
    let step_s = s.seconds / (s.end_iteration - s.start_iteration).max(1) as f64;
    println!("| iteration | val ADD(-S) AUC | val ADD-S AUC |\n|---:|---:|---:|");
    for (it, a, b) in &vals {
        println!("| {it} | {a:.2} | {b:.2} |");
    }
    let last = vals.last().copied();
    println!(
        "{} iterations in {:.0} s ({step_s:.2} s per step, {:.1} samples/s); final val ADD(-S) AUC {}",
        s.end_iteration,
        s.seconds,
        s.samples_per_s,
        last.map_or("-".into(), |v| format!("{:.2}", v.1))
    );
    if let Some(path) = &a.json {
        let j = serde_json::json!({
            "config": a.config,
            "iterations": a.iterations,
            "seconds": s.seconds,
            "seconds_per_step": step_s,
            "validation": vals.iter().map(|(it, a, b)| serde_json::json!({
                "iteration": it, "auc_add_or_add_s": a, "auc_add_s": b
            })).collect::<Vec<_>>(),
        });
        morefusion_data::atomic::write_atomic(path, serde_json::to_string_pretty(&j)?.as_bytes())
            .map_err(|e| anyhow!(e))?;
    }
    Ok(())
}
