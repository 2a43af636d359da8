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
    #[arg(long, default_value_t = 30, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_BENCH_ITERATIONS))]
    iterations: usize,
    /// Timed refinements after one warm-up.
    #[arg(long, default_value_t = 5, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_REPEATS))]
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
    let mut last = None;
    for i in 0..=a.repeats {
        let t = Instant::now();
        let result = icc(&objects, &cfg, &device)?;
        sync(&device)?;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
        last = Some(result);
    }
    let result = last.expect("one refinement at least ran");
    let (lo, hi) = times
        .iter()
        .fold((f64::INFINITY, 0f64), |(lo, hi), &t| (lo.min(t), hi.max(t)));
    // What ran, from the refinement's own account: the iterations and the objects it moved.
    println!(
        "ICC {} iterations x {} objects on {}: median {:.3} s over {} (min {lo:.3}, max {hi:.3}); loss {:.4} -> {:.4}; peak RSS {:.0} MiB",
        result.iterations,
        result.refined.iter().filter(|&&r| r).count(),
        a.device.name(),
        median(times),
        a.repeats,
        result.losses.first().copied().unwrap_or(f64::NAN),
        result.losses.last().copied().unwrap_or(f64::NAN),
        peak_rss_mib().unwrap_or(f64::NAN)
    );
    Ok(())
}
