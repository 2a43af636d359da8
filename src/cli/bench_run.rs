//! `morefusion bench-run`: frames per second of the multi-view system, `run` without its
//! outputs (no overlays, PLY or poses file): the sequence is read into memory first, then each
//! repeat walks it with a fresh map, and the median repeat is reported with the seconds per
//! frame of each stage. The steady state is timed: the network is loaded and the classes' ICC
//! point sets are built before (the warm-up walk), as a long-running system does once.

use super::bench::peak_rss_mib;
use super::choices::{CameraPoses, DeviceChoice, value_name};
use super::run::{Setup, StandIn};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use morefusion_data::error_table::median;
use morefusion_data::sequence::Sequence;
use morefusion_infer::pipeline::STAGES;
use morefusion_infer::refine::{IccModels, Method};
use morefusion_infer::sequence::SequenceRun;
use morefusion_predict::TranslationSource;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A scene folder, as `run --sequence` (e.g. one of `generate --out D --scenes 6`).
    #[arg(long)]
    sequence: PathBuf,
    /// Exported model (or checkpoint) for the estimates; without it the stand-in estimator
    /// (true poses + up to 1 cm and 10 degrees), as `run`.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Models folder ("procedural"), as `run --models`.
    #[arg(long)]
    models: Option<PathBuf>,
    /// The refinement: none, icp, icc or icc+icp.
    #[arg(long, value_enum, default_value_t = Method::IccIcp)]
    refine: Method,
    /// Frames of the sequence to walk (default: all).
    #[arg(long, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_FRAMES))]
    max_frames: Option<usize>,
    /// Timed walks of the sequence after one warm-up walk.
    #[arg(long, default_value_t = 3, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_REPEATS))]
    repeats: usize,
    /// cpu (flex), wgpu, cuda or ndarray: the network and ICC run there.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
}

/// One walk of the sequence: frames processed, seconds, seconds per frame of each stage.
struct Walk {
    frames: usize,
    secs: f64,
    stages: [f64; 5],
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let ds = Sequence::open(&a.sequence).with_context(|| a.sequence.display().to_string())?;
    let n = a.max_frames.unwrap_or(ds.len()).min(ds.len());
    let frames = (0..n)
        .map(|f| {
            ds.read(f)
                .with_context(|| format!("frame {f} of {}", a.sequence.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let setup = Setup::new(
        a.model.as_deref(),
        a.models.as_deref(),
        &ds,
        a.device,
        TranslationSource::default(),
        a.refine,
    )?;
    // The classes' ICC point sets are built in the warm-up walk and shared by the timed ones:
    // preparing a model set is start-up work, as loading the network is.
    let mut icc_models = IccModels::default();
    let mut walk = || -> Walk {
        let pipe = setup
            .pipeline(StandIn {
                translation: 0.01,
                rotation_deg: 10.0,
                seed: 0,
            })
            .with_icc_models(icc_models.clone());
        let mut runner = SequenceRun::new(pipe, &setup.models, CameraPoses::Auto);
        let t0 = Instant::now();
        let processed = frames
            .iter()
            .enumerate()
            .filter(|(f, frame)| runner.process(*f, frame).outcome.is_ok())
            .count();
        let secs = t0.elapsed().as_secs_f64();
        icc_models = runner.pipeline().icc_models().clone();
        Walk {
            frames: processed,
            secs,
            stages: runner.finish().stage_seconds_per_frame,
        }
    };
    walk(); // warm-up: allocations, the network's first pass, the ICC point sets
    let mut walks: Vec<Walk> = (0..a.repeats).map(|_| walk()).collect();
    walks.sort_by(|x, y| x.secs.total_cmp(&y.secs));
    let mid = &walks[walks.len() / 2];
    let fps: Vec<f64> = walks.iter().map(|w| w.frames as f64 / w.secs).collect();
    let stages: Vec<String> = STAGES
        .iter()
        .zip(mid.stages)
        .map(|(s, t)| format!("{s} {:.1} ms", t * 1000.0))
        .collect();
    println!(
        "run, {} estimator, refine {}, {} frames of {} on {}: median {:.2} frames/s ({:.3} s per frame) over {} walks (min {:.2}, max {:.2}); per frame: {}; peak RSS {:.0} MiB",
        if setup.has_network() {
            "network"
        } else {
            "stand-in"
        },
        value_name(&a.refine),
        mid.frames,
        a.sequence.display(),
        a.device.name(),
        median(fps.clone()),
        mid.secs / mid.frames.max(1) as f64,
        a.repeats,
        fps.iter().copied().fold(f64::INFINITY, f64::min),
        fps.iter().copied().fold(0f64, f64::max),
        stages.join(", "),
        peak_rss_mib().unwrap_or(f64::NAN)
    );
    Ok(())
}
