//! `morefusion bench-icc`: the time of ICC's joint refinement on the benchmark problem of
//! `morefusion_infer::icc_bench` (10 procedural objects, 32^3 grids), as the criterion bench
//! `infer/benches/icc.rs` times it, for machines that carry the binary only (tools/gpu_run.sh).

use super::bench::{peak_rss_mib, sync};
use super::choices::DeviceChoice;
use std::time::Instant;

use morefusion_data::error_table::median;
use morefusion_data::models::ModelSet;
use morefusion_infer::icc::{IccConfig, icc};
use morefusion_infer::icc_bench;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// ICC iterations per refinement (the early stop is off: every iteration runs).
    #[arg(long, default_value_t = 30)]
    iterations: usize,
    /// Timed refinements after one warm-up.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// cpu (flex), wgpu, cuda or ndarray: ICC's autodiff runs there.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.iterations == 0 || a.repeats == 0 {
        anyhow::bail!(
            "--iterations {} --repeats {}: expected 1 or more of each",
            a.iterations,
            a.repeats
        );
    }
    let set = ModelSet::procedural();
    let models = icc_bench::models(&set)?;
    let objects = icc_bench::objects(&set, &models)?;
    let device = super::device(a.device)?.autodiff();
    let cfg = IccConfig {
        max_iterations: a.iterations,
        early_stop_passes: usize::MAX,
        ..IccConfig::default()
    };
    let mut times = Vec::new();
    for i in 0..=a.repeats {
        let t = Instant::now();
        icc(&objects, &cfg, &device)?;
        sync(&device)?;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    let (lo, hi) = times
        .iter()
        .fold((f64::INFINITY, 0f64), |(lo, hi), &t| (lo.min(t), hi.max(t)));
    println!(
        "ICC {} iterations x {} objects on {}: median {:.3} s over {} (min {lo:.3}, max {hi:.3}); peak RSS {:.0} MiB",
        a.iterations,
        objects.len(),
        a.device.name(),
        median(times),
        a.repeats,
        peak_rss_mib().unwrap_or(f64::NAN)
    );
    Ok(())
}
