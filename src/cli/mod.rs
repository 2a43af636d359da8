//! Subcommands, one file each.

mod arg_checks;
mod bench;
mod bench_icc;
mod bench_learning;
mod bench_run;
mod choices;
mod compare;
mod demo;
mod eval;
mod eval_refine;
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
mod refine_eval_outputs;
mod run;
mod run_outputs;
mod train;
mod translation_args;

use arg_checks::{
    frame_stride, non_negative, not_an_input, outputs_not_inputs, utf8_path, worker_threads,
    writable_dir, writable_file,
};
use clap::{Parser, Subcommand};

/// The flag a Ctrl-C or SIGTERM raises: `train` and `run` finish the iteration or frame they
/// are in, write their outputs and exit non-zero; a second signal quits at once (whatever is
/// on disk is whole: every output is written atomically or published at the end). `doing` is
/// printed at the first signal ("stopping after this frame").
fn stop_on_signal(
    doing: &'static str,
) -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use std::sync::atomic::{AtomicBool, Ordering};
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\n{doing} (a second Ctrl-C quits at once)");
    })
    .map_err(|e| anyhow::anyhow!("cannot install the Ctrl-C handler: {e}"))?;
    Ok(stop)
}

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
    /// Time ICC's joint refinement (10 procedural objects, 32^3 grids) on a device.
    BenchIcc(bench_icc::Args),
    /// Frames per second of the multi-view system (`run` without outputs) over a sequence.
    BenchRun(bench_run::Args),
    /// Train MoreFusion or DenseFusion* (resumable; checkpoints, metrics log, validation AUC).
    Train(train::Args),
    /// Evaluate a checkpoint: ADD / ADD-S / ADD(-S) AUC per class, BOP results, curves.
    Eval(eval::Args),
    /// Compare two evaluations of the same instances: AUC differences with bootstrap intervals.
    Compare(compare::Args),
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

/// The layout of `dataset`: `--format` when given, else what the folder is (see
/// `DatasetFormat::detect`), else `fallback` (the training config's), else generated.
fn dataset_format(
    arg: Option<choices::DatasetFormat>,
    dataset: &std::path::Path,
    fallback: Option<morefusion_train::config::DatasetFormat>,
) -> anyhow::Result<morefusion_train::config::DatasetFormat> {
    use morefusion_train::config::DatasetFormat;
    match arg {
        Some(f) => Ok(f),
        None => Ok(DatasetFormat::detect(dataset)
            .or(fallback)
            .unwrap_or(DatasetFormat::ClutteredYcb)),
    }
}

/// The Burn device of a `--device` option, checked to run.
fn device(d: choices::DeviceChoice) -> anyhow::Result<burn::tensor::Device> {
    d.device().map_err(anyhow::Error::msg)
}

/// The Burn devices of `--device cpu|wgpu --devices N`.
fn devices(d: choices::DeviceChoice, count: usize) -> anyhow::Result<Vec<burn::tensor::Device>> {
    d.devices(count).map_err(anyhow::Error::msg)
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Generate(a) => generate::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Models(a) => models::run(a),
        Command::BenchNetwork(a) => bench::run(a),
        Command::BenchLearning(a) => bench_learning::run(a),
        Command::BenchIcc(a) => bench_icc::run(a),
        Command::BenchRun(a) => bench_run::run(a),
        Command::InspectSample(a) => inspect_sample::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Export(a) => export::run(a),
        Command::Predict(a) => predict::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Run(a) => run::run(a),
        Command::Refine(a) => refine::run_refine(a),
        Command::RefineEval(a) => refine_eval::run_refine_eval(a),
    }
}
