//! `morefusion bench-network`: forward and training-step timings of a network preset on a
//! synthetic batch, with peak memory.

use super::choices::{DeviceChoice, PresetArg};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use morefusion_data::error_table::median;
use morefusion_model::input::synthetic_batch;
use morefusion_model::loss::{CONFIDENCE_LAMBDA, pose_loss};
use morefusion_model::network::NetworkConfig;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The network preset (without --network or --config).
    #[arg(long, value_enum, default_value_t = PresetArg::Small)]
    preset: PresetArg,
    /// A network TOML (as in `configs/network-*.toml`) instead of a preset.
    #[arg(long)]
    network: Option<std::path::PathBuf>,
    /// An experiment config (configs/cpu_small.toml ...): its network, and its crop, points and
    /// batch where `--crop`, `--points`, `--batch` are not given.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Batch size (default: the config's, else 16).
    #[arg(long)]
    batch: Option<usize>,
    /// Crop side (default: 256 for paper presets, 128 otherwise).
    #[arg(long)]
    crop: Option<usize>,
    /// Points per sample (default: 1000 for paper presets, 500 otherwise).
    #[arg(long)]
    points: Option<usize>,
    /// Timed iterations after one warm-up.
    #[arg(long, default_value_t = 3, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_BENCH_ITERATIONS))]
    iters: usize,
    /// cpu (flex), wgpu, cuda or ndarray.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
    /// Skip the training step.
    #[arg(long)]
    forward_only: bool,
}

/// Waits for `device`'s queued work (a no-op on flex).
pub fn sync(device: &burn::tensor::Device) -> anyhow::Result<()> {
    device
        .sync()
        .map_err(|e| anyhow::anyhow!("{device:?}: the queued work failed: {e:?}"))
}

/// Peak resident memory of this process so far, MiB (Linux `VmHWM`).
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

pub fn run(mut a: Args) -> anyhow::Result<()> {
    let experiment = a
        .config
        .as_ref()
        .map(|p| morefusion_train::config::TrainConfig::read(p).map_err(anyhow::Error::msg))
        .transpose()?;
    if let Some(e) = &experiment {
        a.crop = a.crop.or(Some(e.data.crop));
        a.points = a.points.or(Some(e.data.points));
        a.batch = a.batch.or(Some(e.train.batch));
    }
    let cfg = if let Some(e) = experiment {
        e.network
    } else if let Some(path) = &a.network {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        NetworkConfig::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
    } else {
        a.preset.config()
    };
    let source = match (&a.config, &a.network) {
        (Some(path), _) | (None, Some(path)) => path.display().to_string(),
        (None, None) => format!("preset {}", a.preset.name()),
    };
    let paper = a.preset.is_paper();
    let crop = a.crop.unwrap_or(if paper { 256 } else { 128 });
    let points = a.points.unwrap_or(if paper { 1000 } else { 500 });
    let batch_size = a.batch.unwrap_or(16);
    use morefusion_train::config::{MAX_BATCH, MAX_POINTS};
    if !(1..=MAX_BATCH).contains(&batch_size) {
        anyhow::bail!("--batch {batch_size}: expected 1..={MAX_BATCH}");
    }
    if !(16..=1024).contains(&crop) {
        anyhow::bail!("--crop {crop}: expected 16..=1024 pixels");
    }
    if !(1..=MAX_POINTS).contains(&points) {
        anyhow::bail!("--points {points}: expected 1..={MAX_POINTS}");
    }
    if a.iters == 0 {
        anyhow::bail!("--iters 0: expected 1 or more timed iterations");
    }
    cfg.validate()?;
    let device = super::device(a.device)?;
    let iters = a.iters;
    let net = cfg.init(&device);
    println!(
        "{} ({source}), {} parameters, batch {}, crop {crop}, {points} points, device {:?}",
        match cfg {
            NetworkConfig::MoreFusion(_) => "MoreFusion",
            NetworkConfig::DenseFusion(_) => "DenseFusion*",
        },
        net.num_params(),
        batch_size,
        device
    );
    let batch = synthetic_batch(batch_size, crop, points, 32, 500, 0, &device);
    let mut fwd = Vec::new();
    for i in 0..=iters {
        let t = Instant::now();
        let out = net.forward(&batch);
        let _: f32 = out.confidence.sum().into_scalar();
        if i > 0 {
            fwd.push(t.elapsed().as_secs_f64());
        }
    }
    let mem_fwd = peak_rss_mib();
    println!(
        "forward:            median {:.3} s over {iters} ({:.1} samples/s), peak RSS {:.0} MiB",
        median(fwd.clone()),
        batch_size as f64 / median(fwd),
        mem_fwd.unwrap_or(f64::NAN)
    );
    if a.forward_only {
        return Ok(());
    }
    let ad = device.clone().autodiff();
    let mut net = cfg.init(&ad);
    let batch = synthetic_batch(batch_size, crop, points, 32, 500, 0, &ad);
    let mut optim = AdamConfig::new().init();
    let (mut fb, mut step) = (Vec::new(), Vec::new());
    for i in 0..=iters {
        let t = Instant::now();
        let out = net.forward(&batch);
        // ADD for every sample, so the work matches tools/pytorch_twin.py (ADD-S adds a k-d tree search).
        let loss = pose_loss(&out, &batch, false, CONFIDENCE_LAMBDA);
        let grads = loss.backward();
        // The GPU backends queue their kernels: wait for them before reading the clock.
        sync(&ad)?;
        let t_fb = t.elapsed().as_secs_f64();
        let grads = GradientsParams::from_grads(grads, &net);
        net = optim.step(1e-4, net, grads);
        sync(&ad)?;
        if i > 0 {
            fb.push(t_fb);
            step.push(t.elapsed().as_secs_f64());
        }
    }
    println!(
        "forward + backward: median {:.3} s ({:.1} samples/s); with the Adam step {:.3} s; peak RSS {:.0} MiB",
        median(fb.clone()),
        batch_size as f64 / median(fb),
        median(step),
        peak_rss_mib().unwrap_or(f64::NAN)
    );
    Ok(())
}
