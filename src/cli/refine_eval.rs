//! `morefusion refine-eval`: the comparison of paper Figure 9, ADD(-S) AUC of none / ICP / ICC /
//! ICC+ICP by visibility ([`morefusion_infer::refine_eval`]).

use super::choices::{DatasetFormat, DeviceChoice};
use super::translation_args::{TranslationArgs, single_view_predictor};
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::anyhow;
use morefusion_infer::refine::{IccModels, RefineConfig};
use morefusion_infer::refine_eval::{HypothesisSource, MethodComparison};
use morefusion_predict::network_file::ModelFile as NetworkFile;
use morefusion_train::source::open_split;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::refine::models_from;
use super::refine_eval_outputs::{RunInfo, report};

#[derive(Debug, clap::Args)]
pub struct RefineEvalArgs {
    /// Dataset: generated Cluttered YCB, YCB-Video or BOP (needs ground-truth poses).
    #[arg(long)]
    dataset: PathBuf,
    /// cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long, value_enum)]
    format: Option<DatasetFormat>,
    /// Split: train / val / all, a YCB-Video image set, or a BOP split folder.
    #[arg(long, default_value = "val")]
    split: String,
    /// Hypotheses from this network (checkpoint or exported model) ...
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// ... or the true poses perturbed by this much translation (metres, each axis uniform in
    /// +-) and rotation (degrees about a random axis).
    #[arg(long, default_value_t = 0.015)]
    perturb_translation: f64,
    #[arg(long, default_value_t = 15.0)]
    perturb_rotation: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Models folder ("procedural" or a path; default: the checkpoint's, else procedural).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Use every K-th frame of the split (a subset that spans all its scenes).
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// At most this many frames (after `--every`).
    #[arg(long, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_FRAMES))]
    max_frames: Option<usize>,
    /// Output folder for refine.md, refine.csv (by visibility), refine_classes.csv (by class),
    /// refine.png and summary.json (per method: AUC, mean ADD and ADD(-S) in mm, seconds per
    /// frame; per class and mean: ADD(-S) and ADD-S AUC).
    #[arg(long, default_value = "refine-eval")]
    out: PathBuf,
    // With a network: the translation of its fitted poses (as `eval --translation`).
    #[command(flatten)]
    translation: TranslationArgs,
    /// cpu (flex), wgpu, cuda or ndarray: the network and ICC run there.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
}

pub fn run_refine_eval(a: RefineEvalArgs) -> anyhow::Result<()> {
    let translation = a.translation.source()?;
    super::non_negative("--perturb-translation", a.perturb_translation)?;
    super::non_negative("--perturb-rotation", a.perturb_rotation)?;
    let every = super::frame_stride(a.every)?;
    let network = a
        .checkpoint
        .as_ref()
        .map(|c| NetworkFile::read(c).map_err(|e| anyhow!(e)))
        .transpose()?;
    let models = Arc::new(match (&network, &a.models) {
        (Some(f), m) => f.models(m.as_deref()).map_err(|e| anyhow!(e))?,
        (None, m) => models_from(m.as_deref())?,
    });
    let format = super::dataset_format(a.format, &a.dataset, None)?;
    let list = open_split(format, &a.dataset, &a.split)
        .map_err(|e| anyhow!(e))?
        .every(every);
    list.check_models(&models).map_err(|e| anyhow!(e))?;
    super::writable_dir("--out", &a.out)?;
    let base_device = super::device(a.device)?;
    let predictor = network
        .as_ref()
        .map(|f| single_view_predictor(f, models.clone(), &base_device, translation))
        .transpose()?;
    let classes = network
        .as_ref()
        .map(|f| f.trained_classes())
        .unwrap_or_default();
    let mut source = match &predictor {
        Some(p) => HypothesisSource::Network(p),
        None => HypothesisSource::PerturbedTruth {
            translation: a.perturb_translation,
            rotation_deg: a.perturb_rotation,
            rng: Box::new(ChaCha8Rng::seed_from_u64(a.seed)),
        },
    };
    let device = base_device.clone().autodiff();
    let mut icc_models = IccModels::default();
    let cfg = RefineConfig {
        icp_after_icc_iterations: Some(30),
        ..RefineConfig::default()
    };
    let frames = a.max_frames.unwrap_or(usize::MAX).min(list.len());
    let mut comparison = MethodComparison::new();
    let bar = morefusion_train::progress::bar(frames as u64, "frames", true);
    for i in 0..frames {
        let frame = list.read(i, &models).map_err(|e| anyhow!(e))?;
        let hyps = source.hypotheses(&frame, &models, &classes);
        comparison.add_frame(&frame, &hyps, &models, &mut icc_models, &cfg, &device)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let hypotheses = match &a.checkpoint {
        Some(c) => format!(
            "predictions of {}{}",
            c.display(),
            a.translation.suffix(", translation ")
        ),
        None => format!(
            "true poses perturbed by up to {} cm per axis and {} degrees",
            a.perturb_translation * 100.0,
            a.perturb_rotation
        ),
    };
    let info = RunInfo {
        dataset: &a.dataset,
        split: &a.split,
        frames,
        every,
        hypotheses,
    };
    let name = |c: u32| {
        models
            .get(c)
            .map(|m| m.class.name.clone())
            .unwrap_or_default()
    };
    report(&a.out, &comparison, &info, &name)?;
    Ok(())
}
