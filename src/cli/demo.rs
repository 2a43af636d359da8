//! `morefusion demo`: the whole single-view pipeline on the embedded procedural objects, with
//! nothing else present: generate a small Cluttered-YCB dataset, train the tiny network on it,
//! evaluate it on the val split and print the ADD(-S) table.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;

use super::{Cli, run as run_command};

/// The tiny experiment, embedded so the demo needs no file from the repository.
const TINY_CONFIG: &str = include_str!("../../configs/test_tiny.toml");

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder for the dataset, the run and the evaluation.
    #[arg(long, default_value = "demo")]
    out: PathBuf,
    /// Scenes to generate (5 of 6 train, 1 of 6 val).
    #[arg(long, default_value_t = 12)]
    scenes: u32,
    /// Training iterations of the tiny network.
    #[arg(long, default_value_t = 300)]
    iterations: usize,
}

fn step(args: &[&str]) -> anyhow::Result<()> {
    let mut argv = vec!["morefusion"];
    argv.extend_from_slice(args);
    eprintln!("\n$ {}", argv.join(" "));
    run_command(Cli::try_parse_from(&argv)?)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| a.out.display().to_string())?;
    let path = |s: &str| a.out.join(s).to_string_lossy().into_owned();
    let config = a.out.join("test_tiny.toml");
    std::fs::write(&config, TINY_CONFIG).with_context(|| config.display().to_string())?;
    let scenes = a.scenes.to_string();
    step(&["generate", "--out", &path("cy"), "--scenes", &scenes])?;
    let run_dir = a.out.join("run");
    if run_dir.join(morefusion_train::trainer::LATEST).exists() {
        std::fs::remove_dir_all(&run_dir).with_context(|| run_dir.display().to_string())?;
    }
    let iterations = a.iterations.to_string();
    step(&[
        "train",
        "--config",
        &config.to_string_lossy(),
        "--dataset",
        &path("cy"),
        "--out",
        &path("run"),
        "--iterations",
        &iterations,
    ])?;
    step(&["plot", &path("run")])?;
    step(&[
        "eval",
        "--checkpoint",
        &path("run/best.mfpose"),
        "--dataset",
        &path("cy"),
        "--out",
        &path("eval"),
    ])?;
    step(&[
        "export",
        "--checkpoint",
        &path("run/best.mfpose"),
        "--out",
        &path("model.mfpose"),
    ])?;
    eprintln!(
        "\ndemo done: dataset {0}/cy, run {0}/run (loss.png, val_auc.png), evaluation {0}/eval \
         (table.md, auc.png), model {0}/model.mfpose",
        a.out.display()
    );
    Ok(())
}
