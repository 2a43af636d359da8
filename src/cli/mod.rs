//! Subcommands, one file each.

mod bench;
mod bench_learning;
mod choices;
mod demo;
mod eval;
mod export;
mod generate;
mod inspect;
mod inspect_sample;
mod models;
mod plot;
mod predict;
mod predict_frame;
mod refine;
mod refine_eval;
mod run;
mod run_outputs;
mod train;

use clap::{Parser, Subcommand};

/// MoreFusion (Wada et al., CVPR 2020) in Rust.
#[derive(Debug, Parser)]
#[command(name = "morefusion", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The whole single-view pipeline on the embedded objects: generate, train tiny, evaluate.
    Demo(demo::Args),
    /// Generate a synthetic Cluttered-YCB dataset (physics piles in a bin, RGB-D views).
    Generate(generate::Args),
    /// Write a contact-sheet PNG of a generated dataset's scene.
    Inspect(inspect::Args),
    /// Write a PNG of one network input: crop, sampled points and occupancy grids.
    InspectSample(inspect_sample::Args),
    /// Time the pose network (forward, forward + backward) on a synthetic batch.
    BenchNetwork(bench::Args),
    /// Learning-speed regression check: validation AUC after N iterations of a config.
    BenchLearning(bench_learning::Args),
    /// Train MoreFusion or DenseFusion* (resumable; checkpoints, metrics log, validation AUC).
    Train(train::Args),
    /// Evaluate a checkpoint: ADD / ADD-S / ADD(-S) AUC per class, BOP results, curves.
    Eval(eval::Args),
    /// Export a checkpoint as a self-contained model file for inference.
    Export(export::Args),
    /// Single-view poses of one RGB-D frame, as JSON and an overlay PNG.
    Predict(predict::Args),
    /// Refine poses (a results.json of eval) with ICC, ICP or both.
    Refine(refine::RefineArgs),
    /// Compare none / ICP / ICC / ICC+ICP by visibility (paper Figure 9) on a generated split.
    RefineEval(refine_eval::RefineEvalArgs),
    /// The multi-view system over a sequence: fusion, estimates, ICC, CAD alignment.
    Run(run::Args),
    /// Draw the loss and validation curves of training runs as PNG.
    Plot(plot::Args),
    /// Render every object model into one PNG and list their sizes and grid pitches.
    Models(models::Args),
}

/// Checks that a command-line amount is a finite number >= 0; the error names the flag.
fn non_negative(flag: &str, value: f64) -> anyhow::Result<f64> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        anyhow::bail!("{flag} {value}: expected a finite number >= 0")
    }
}

/// The worker threads of a `--jobs` option: 0 is every core; more than the cores is capped at
/// them (threads beyond the cores only add contention), with a note.
fn worker_threads(jobs: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if jobs > cores {
        eprintln!("--jobs {jobs}: capped at the {cores} cores of this machine");
        cores
    } else {
        jobs
    }
}

/// Makes sure `dir` is (or can become) a folder this process can write into, before any work:
/// a later failure would throw the work away. The error names the flag and the folder.
fn writable_dir(flag: &str, dir: &std::path::Path) -> anyhow::Result<()> {
    if dir.exists() && !dir.is_dir() {
        anyhow::bail!("{flag} {}: is a file, expected a folder", dir.display());
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("{flag} {}: cannot create the folder: {e}", dir.display()))?;
    tempfile::Builder::new()
        .prefix(".write-check")
        .tempfile_in(dir)
        .map(drop)
        .map_err(|e| anyhow::anyhow!("{flag} {}: cannot write there: {e}", dir.display()))
}

/// As [`writable_dir`] for an output file: not a folder, and its folder writable.
fn writable_file(flag: &str, path: &std::path::Path) -> anyhow::Result<()> {
    if path.is_dir() {
        anyhow::bail!(
            "{flag} {}: is a folder, expected a file path",
            path.display()
        );
    }
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    writable_dir(flag, dir)
}

/// The layout of `dataset`: `--format` when given, else what the folder is (see
/// `DatasetFormat::detect`), else `fallback` (the training config's), else generated.
fn dataset_format(
    arg: Option<choices::FormatArg>,
    dataset: &std::path::Path,
    fallback: Option<morefusion_train::config::DatasetFormat>,
) -> anyhow::Result<morefusion_train::config::DatasetFormat> {
    use morefusion_train::config::DatasetFormat;
    match arg {
        Some(f) => Ok(f.into()),
        None => Ok(DatasetFormat::detect(dataset)
            .or(fallback)
            .unwrap_or(DatasetFormat::ClutteredYcb)),
    }
}

/// The Burn device of a `--device` option, checked to run.
fn device(d: choices::DeviceArg) -> anyhow::Result<burn::tensor::Device> {
    morefusion_model::device::DeviceChoice::from(d)
        .device()
        .map_err(anyhow::Error::msg)
}

/// The Burn devices of `--device cpu|wgpu --devices N`.
fn devices(d: choices::DeviceArg, count: usize) -> anyhow::Result<Vec<burn::tensor::Device>> {
    morefusion_model::device::DeviceChoice::from(d)
        .devices(count)
        .map_err(anyhow::Error::msg)
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Generate(a) => generate::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Models(a) => models::run(a),
        Command::BenchNetwork(a) => bench::run(a),
        Command::BenchLearning(a) => bench_learning::run(a),
        Command::InspectSample(a) => inspect_sample::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Export(a) => export::run(a),
        Command::Predict(a) => predict::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Run(a) => run::run(a),
        Command::Refine(a) => refine::run_refine(a),
        Command::RefineEval(a) => refine_eval::run_refine_eval(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn amounts_must_be_finite_and_non_negative() {
        assert_eq!(non_negative("--x", 0.0).unwrap(), 0.0);
        assert_eq!(non_negative("--x", 0.015).unwrap(), 0.015);
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = non_negative("--perturb-translation", bad)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("--perturb-translation") && e.contains(">= 0"),
                "{e}"
            );
        }
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(worker_threads(0), 0);
        assert_eq!(worker_threads(100_000), cores);
    }

    #[test]
    fn output_locations_are_checked_up_front() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("a-file");
        std::fs::write(&file, b"x").unwrap();
        let e = writable_dir("--out", &file).unwrap_err().to_string();
        assert!(e.contains("--out") && e.contains("is a file"), "{e}");
        let e = writable_dir("--out", &file.join("below"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot create"), "{e}");
        let e = writable_file("--out", tmp.path()).unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        let new = tmp.path().join("new/deeper");
        writable_dir("--out", &new).unwrap();
        assert!(new.is_dir());
        assert_eq!(
            std::fs::read_dir(&new).unwrap().count(),
            0,
            "the probe is removed"
        );
        writable_file("--out", &tmp.path().join("x.json")).unwrap();
    }
}
