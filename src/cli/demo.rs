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

/// The files a demo's training run holds: the trainer's and `plot`'s.
const DEMO_RUN_FILES: [&str; 7] = [
    morefusion_train::run_files::LATEST,
    morefusion_train::run_files::BEST,
    morefusion_train::run_files::METRICS,
    morefusion_train::run_files::CONFIG,
    "loss.png",
    "add.png",
    "val_auc.png",
];

/// Removes `run_dir` for a fresh demo run, but only when it is an earlier demo's: nothing in it
/// but the files a demo writes, and its config trains on this demo's dataset `data`. Anything
/// else (a user's run, a checkpoint trained on other data) is refused, never deleted.
fn remove_earlier_demo_run(
    run_dir: &std::path::Path,
    data: &std::path::Path,
) -> anyhow::Result<()> {
    let refuse = |why: String| {
        anyhow::anyhow!(
            "{}: holds a training run that is not an earlier demo's ({why}); move it away or \
             choose another --out",
            run_dir.display()
        )
    };
    for entry in std::fs::read_dir(run_dir).with_context(|| run_dir.display().to_string())? {
        let name = entry?.file_name();
        let name = name.to_string_lossy();
        if !DEMO_RUN_FILES.contains(&name.as_ref()) {
            return Err(refuse(format!("`{name}` is not a file the demo writes")));
        }
    }
    let config = run_dir.join(morefusion_train::run_files::CONFIG);
    let trained_on = morefusion_train::config::TrainConfig::read(&config)
        .map(|c| c.data.dataset)
        .map_err(|e| refuse(format!("its config: {e}")))?;
    let same = same_file::is_same_file(&trained_on, data).unwrap_or(false);
    if !same {
        return Err(refuse(format!(
            "trained on {}, not {}",
            trained_on.display(),
            data.display()
        )));
    }
    std::fs::remove_dir_all(run_dir).with_context(|| run_dir.display().to_string())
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
        remove_earlier_demo_run(&run_dir, &a.out.join("cy"))?;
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
