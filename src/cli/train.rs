//! `morefusion train`: trains MoreFusion or DenseFusion* as an experiment config says.

use super::choices::{DatasetFormat, DeviceChoice};
use std::path::PathBuf;

use anyhow::anyhow;
use morefusion_train::config::TrainConfig;
use morefusion_train::trainer::{TrainOptions, train};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Experiment TOML (configs/cluttered_ycb.toml, configs/cpu_small.toml, configs/test_tiny.toml).
    #[arg(long)]
    config: PathBuf,
    /// Run folder (checkpoints, metrics.jsonl, config.toml); default runs/<config name>.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in --out from its latest checkpoint (refused when the settings differ
    /// from the run's; see --allow-changed-settings).
    #[arg(long)]
    resume: bool,
    /// With --resume: accept settings that differ from the run's (they are listed).
    #[arg(long, requires = "resume")]
    allow_changed_settings: bool,
    /// cpu (burn-flex), wgpu, cuda or ndarray.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
    /// Override the config's dataset folder.
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Override the config's dataset format: cluttered_ycb, ycb_video or bop (default: the
    /// config's, or detected from the folder given by --dataset).
    #[arg(long, value_enum)]
    format: Option<DatasetFormat>,
    /// Override the config's training split (YCB-Video: an image set; BOP: a split folder).
    #[arg(long)]
    train_split: Option<String>,
    /// Override the config's validation split.
    #[arg(long)]
    val_split: Option<String>,
    /// Override the config's models folder ("procedural" for the embedded objects).
    #[arg(long)]
    models: Option<PathBuf>,
    /// torchvision ResNet-18 ImageNet weights (`.pth` / `.safetensors`) for the 2D branch
    /// (overrides train.imagenet; nothing is downloaded).
    #[arg(long)]
    imagenet: Option<PathBuf>,
    /// Start a new run from the weights of this network file (an exported model such as
    /// models/ycb21.mfpose, or a run's checkpoint) of the same [network] and classes, instead of
    /// the seeded initial weights: iteration 0, fresh Adam state (overrides train.init).
    #[arg(long, conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// Override the number of iterations.
    #[arg(long)]
    iterations: Option<usize>,
    /// Devices for data-parallel training (with --device wgpu or cuda: GPUs 0..N); the config's batch is
    /// split over them.
    #[arg(long, default_value_t = 1)]
    devices: usize,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(&a.config).map_err(|e| anyhow!("{}: {e}", a.config.display()))?;
    let origin = a.config.display().to_string();
    // --imagenet goes in before validation: it is what makes a freezing config valid.
    let mut cfg = match &a.imagenet {
        None => TrainConfig::from_toml(&text, &origin),
        Some(w) => TrainConfig::from_toml_with_imagenet(&text, &origin, w),
    }
    .map_err(|e| anyhow!(e))?;
    const RECORDED: &str = "the run's config.toml and checkpoints";
    for (flag, path) in [
        ("--dataset", &a.dataset),
        ("--models", &a.models),
        ("--init", &a.init),
    ] {
        if let Some(p) = path {
            super::utf8_path(flag, p, RECORDED)?;
        }
    }
    if let Some(d) = a.dataset {
        if a.format.is_none()
            && let Some(f) = morefusion_train::config::DatasetFormat::detect(&d)
        {
            cfg.data.format = f;
        }
        cfg.data.dataset = d;
    }
    if let Some(f) = a.format {
        cfg.data.format = f;
    }
    if let Some(s) = a.train_split {
        cfg.data.train_split = s;
    }
    if let Some(s) = a.val_split {
        cfg.data.val_split = s;
    }
    if let Some(m) = a.models {
        cfg.data.models = (m.as_os_str() != "procedural").then_some(m);
    }
    if let Some(p) = a.init {
        cfg.train.init = Some(p);
        cfg.validate().map_err(|e| anyhow!("--init: {e}"))?;
    }
    if let Some(n) = a.iterations {
        cfg.train.iterations = Some(n);
        cfg.validate()
            .map_err(|e| anyhow!("--iterations {n}: {e}"))?;
    }
    let out = a.out.unwrap_or_else(|| {
        PathBuf::from("runs").join(
            a.config
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "run".into()),
        )
    });
    let devices = super::devices(a.device, a.devices)?;
    let kind = match cfg.network {
        morefusion_model::network::NetworkConfig::MoreFusion(_) => "MoreFusion",
        morefusion_model::network::NetworkConfig::DenseFusion(_) => "DenseFusion*",
    };
    println!(
        "training {kind} on {} ({} / {}), batch {}{}, lr {}, into {}",
        cfg.data.dataset.display(),
        cfg.data.train_split,
        cfg.data.val_split,
        cfg.train.batch,
        if a.devices > 1 {
            format!(" over {} devices", a.devices)
        } else {
            String::new()
        },
        cfg.train.lr,
        out.display()
    );
    // Ctrl-C / SIGTERM: finish the current iteration, write latest.mfpose, exit non-zero.
    let stop = super::stop_on_signal("stopping after this iteration")?;
    let s = train(
        &cfg,
        &TrainOptions {
            out: out.clone(),
            resume: a.resume,
            devices,
            progress: true,
            stop_after: None,
            allow_changed_settings: a.allow_changed_settings,
            stop: Some(stop),
        },
    )
    .map_err(|e| anyhow!(e))?;
    print!("{}", s.report(&out));
    Ok(())
}
