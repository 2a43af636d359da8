//! `morefusion eval`: ADD / ADD-S / ADD(-S) AUC of a checkpoint or exported model on a split.

use super::choices::{DatasetFormat, DeviceChoice, OccupancyArg};
use super::translation_args::TranslationArgs;
use std::path::PathBuf;
use std::sync::Arc;

use super::eval_refine::refine_results;
use anyhow::anyhow;
use morefusion_infer::refine::Method;
use morefusion_predict::Predictor;
use morefusion_train::checkpoint::NetworkFile;
use morefusion_train::evaluate::{OCCLUDED_VISIBILITY, evaluate, table, write_outputs};
use morefusion_train::source::open_split;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A training checkpoint (`runs/<name>/best.mfpose`) or an exported model.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Dataset folder (default: the one the network was trained on).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// cluttered_ycb, ycb_video or bop (default: detected from the folder, else as in training).
    #[arg(long, value_enum)]
    format: Option<DatasetFormat>,
    /// Split (train / val / all, a YCB-Video image set such as keyframe, or a BOP split folder
    /// such as test).
    #[arg(long, default_value = "val")]
    split: String,
    /// Occupancy input: none, observed, target (oracle of the target's free space), target+bg.
    #[arg(long, value_enum, default_value_t = OccupancyArg::Observed)]
    occupancy: OccupancyArg,
    #[command(flatten)]
    translation: TranslationArgs,
    /// Refine each frame's poses jointly before scoring them: none, icp, icc or icc+icp (the
    /// whole table then describes the refined poses).
    #[arg(long, value_enum, default_value_t = Method::None)]
    refine: Method,
    /// Models folder ("procedural" for the embedded objects; default: as in training).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Classes to evaluate, comma separated (default: those trained on).
    #[arg(long, value_delimiter = ',')]
    classes: Vec<u32>,
    /// Evaluate every K-th frame of the split only (an evenly spread subset, e.g. of
    /// `--split train` to compare with val: under- or over-fitting).
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Evaluate only the first N frames (after `--every`).
    #[arg(long, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_FRAMES))]
    max_frames: Option<usize>,
    /// Output folder (default: beside the checkpoint,
    /// eval-<dataset>-<split>[-every<K>][-first<N>]-<occupancy>[-<translation>][-<refinement>]).
    #[arg(long)]
    out: Option<PathBuf>,
    /// cpu (burn-flex), wgpu, cuda or ndarray.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
}

/// `eval`'s folder without `--out`: beside the checkpoint, named by everything that selects
/// the instances and their poses (dataset folder, split, frame stride and count, occupancy,
/// translation), so that evaluating another dataset or subset never replaces earlier results:
/// `eval-<dataset>-<split>[-every<K>][-first<N>]-<occupancy>[-<translation>][-<refinement>]`.
fn default_out(a: &Args, dataset: &std::path::Path) -> PathBuf {
    let name = dataset
        .canonicalize()
        .ok()
        .as_deref()
        .unwrap_or(dataset)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    let mut folder = format!("eval-{name}-{}", a.split.replace('/', "_"));
    if a.every > 1 {
        folder += &format!("-every{}", a.every);
    }
    if let Some(n) = a.max_frames {
        folder += &format!("-first{n}");
    }
    folder += &format!(
        "-{}{}",
        a.occupancy.name().replace('+', "_"),
        a.translation.suffix("-")
    );
    let method = a.refine;
    if method != Method::None {
        folder += &format!("-{}", method.name().replace('+', "_"));
    }
    a.checkpoint
        .parent()
        .unwrap_or(std::path::Path::new("."))
        .join(folder)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let translation = a.translation.source()?;
    let file = NetworkFile::read(&a.checkpoint).map_err(|e| anyhow!(e))?;
    let device = super::device(a.device)?;
    let net = file
        .network(&device)
        .map_err(|e| anyhow!("{}: {e}", a.checkpoint.display()))?;
    let models = Arc::new(file.models(a.models.as_deref()).map_err(|e| anyhow!(e))?);
    let trained = file.header.config.as_ref();
    let dataset = a
        .dataset
        .clone()
        .or_else(|| trained.map(|c| c.data.dataset.clone()))
        .ok_or_else(|| anyhow!("--dataset: this model file names no dataset; pass one"))?;
    let format = super::dataset_format(a.format, &dataset, trained.map(|c| c.data.format))?;
    let out = a.out.clone().unwrap_or_else(|| default_out(&a, &dataset));
    let case = a.occupancy.case();
    let every = super::frame_stride(a.every)?;
    let list = open_split(format, &dataset, &a.split)
        .map_err(|e| anyhow!(e))?
        .every(every);
    list.check_models(&models).map_err(|e| anyhow!(e))?;
    super::writable_dir("--out", &out)?;
    let classes = if a.classes.is_empty() {
        file.trained_classes()
    } else {
        a.classes.clone()
    };
    let mut predictor = Predictor::new(
        &net,
        device.clone(),
        file.sample_config(),
        case,
        models.clone(),
    );
    predictor.translation = translation;
    let frames = a.max_frames.unwrap_or(usize::MAX).min(list.len());
    println!(
        "evaluating {} on {} ({}, {frames} frames, occupancy {})",
        a.checkpoint.display(),
        dataset.display(),
        a.split,
        a.occupancy.name()
    );
    let t = std::time::Instant::now();
    let mut results =
        evaluate(&predictor, &list, &classes, a.max_frames, true).map_err(|e| anyhow!(e))?;
    if results.is_empty() {
        anyhow::bail!(
            "no target instances of the chosen classes in {} frames",
            frames
        );
    }
    let method = a.refine;
    if method != Method::None {
        let changed = refine_results(&mut results, &list, &models, method, &device)?;
        println!(
            "refined {changed} of {} poses with {}",
            results.len(),
            method.name()
        );
    }
    let secs = t.elapsed().as_secs_f64();
    let refined = if method == Method::None {
        String::new()
    } else {
        format!(", refined {}", method.name())
    };
    let all = table(
        &format!(
            "All instances ({} split, occupancy {}{}{refined})",
            a.split,
            a.occupancy.name(),
            a.translation.suffix(", translation ")
        ),
        &results,
        &models,
        |_| true,
    );
    let occluded = table(
        &format!("Visibility < {OCCLUDED_VISIBILITY}{refined}"),
        &results,
        &models,
        |r| r.visibility < OCCLUDED_VISIBILITY,
    );
    println!("{}", all.markdown());
    println!("{}", occluded.markdown());
    write_outputs(&out, &results, &models, &all, &occluded).map_err(|e| anyhow!(e))?;
    println!(
        "{} instances in {frames} frames, {secs:.1} s ({:.1} frames/s, {:.1} instances/s); \
         outputs in {} (table.md, table.csv, occluded.csv, summary.json, results.json, bop.csv, auc.png, rotation_error.png)",
        results.len(),
        frames as f64 / secs,
        results.len() as f64 / secs,
        out.display()
    );
    Ok(())
}
