//! `morefusion run`: the multi-view system over a sequence (a scene folder of a generated or a
//! BOP dataset): fused map, per-frame poses, spawned CAD models, a reconstruction PLY, overlays
//! and timings.

use super::choices::{CameraPoses, DeviceChoice};
use super::run_outputs::{write_frame, write_summary};
use super::translation_args::{TranslationArgs, single_view_predictor};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, anyhow};
use burn::tensor::Device;
use morefusion_data::folder_lock::FolderLock;
use morefusion_data::models::ModelSet;
use morefusion_data::publish::Publication;
use morefusion_data::sequence::Sequence;
use morefusion_infer::pipeline::{Pipeline, PipelineConfig, PoseSource};
use morefusion_infer::refine::Method;
use morefusion_infer::sequence::{SequenceRun, SequenceSummary};
use morefusion_predict::Predictor;
use morefusion_predict::TranslationSource;
use morefusion_predict::network_file::ModelFile as NetworkFile;
use morefusion_train::progress::{self, println_above};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A scene folder of a generated dataset (`<dataset>/<scene>`), of a BOP split
    /// (`<root>/<split>/<scene>`, images in id order) or a YCB-Video sequence
    /// (`<root>/data/<seq>`, frames in name order; give --models); camera poses from the
    /// dataset where it has them, else by RGB-D odometry.
    #[arg(long)]
    sequence: PathBuf,
    /// Exported model (or checkpoint) for the single-view estimates ...
    #[arg(long)]
    model: Option<PathBuf>,
    /// ... or, without --model, true poses perturbed by this much (metres per axis), a stand-in
    /// estimator that exercises fusion, refinement and CAD alignment alone.
    #[arg(long, default_value_t = 0.01)]
    simulate_translation: f64,
    /// Rotation of the stand-in estimator's perturbation, degrees.
    #[arg(long, default_value_t = 10.0)]
    simulate_rotation: f64,
    /// The refinement of the hypotheses: none, icp, icc or icc+icp.
    #[arg(long, value_enum, default_value_t = Method::IccIcp)]
    refine: Method,
    /// Models folder ("procedural"; default: the model's, else the dataset's (BOP:
    /// `<root>/models`), else procedural).
    #[arg(long)]
    models: Option<PathBuf>,
    #[arg(long, default_value = "run-out")]
    out: PathBuf,
    /// Frames of the sequence to process (default: all).
    #[arg(long, value_parser = super::arg_checks::count(1, super::arg_checks::MAX_FRAMES))]
    max_frames: Option<usize>,
    /// Camera poses: "dataset" (the frames' T_cam2world, the robot-arm case), "odometry"
    /// (RGB-D odometry from the depth; the dataset's poses, when present, only anchor the first
    /// frame and measure the drift), or "auto" (the dataset's when the first frame has one).
    #[arg(long, value_enum, default_value_t = CameraPoses::Auto)]
    poses: CameraPoses,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    // With a network: the translation of its fitted poses (as `eval --translation`).
    #[command(flatten)]
    translation: TranslationArgs,
    /// cpu (flex), wgpu, cuda or ndarray: the network and ICC run there.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
}

/// The files and folder `run` writes into `--out`.
const OUTPUTS: [&str; 7] = [
    "poses.jsonl",
    "overlays",
    "spawned.json",
    "trajectory.txt",
    "reconstruction.ply",
    "scene.glb",
    "summary.json",
];

pub fn run(a: Args) -> anyhow::Result<()> {
    let translation = a.translation.source()?;
    super::non_negative("--simulate-translation", a.simulate_translation)?;
    super::non_negative("--simulate-rotation", a.simulate_rotation)?;
    let method = a.refine;
    let seq = a
        .sequence
        .canonicalize()
        .with_context(|| a.sequence.display().to_string())?;
    let ds = Sequence::open(&seq)?;
    let inputs: Vec<PathBuf> = [Some(seq.clone()), a.model.clone(), a.models.clone()]
        .into_iter()
        .flatten()
        .collect();
    super::outputs_not_inputs("--out", &a.out, &OUTPUTS, &inputs)?;
    super::writable_dir("--out", &a.out)?;
    let _lock = FolderLock::acquire(&a.out, "morefusion run").map_err(|e| anyhow!(e))?;
    let setup = Setup::new(
        a.model.as_deref(),
        a.models.as_deref(),
        &ds,
        a.device,
        translation,
        method,
    )?;
    let models = setup.models.clone();
    let pipe = setup.pipeline(StandIn {
        translation: a.simulate_translation,
        rotation_deg: a.simulate_rotation,
        seed: a.seed,
    });
    let runner = SequenceRun::new(pipe, &models, a.poses);
    let n = a.max_frames.unwrap_or(ds.len()).min(ds.len());
    let stop = super::stop_on_signal("stopping after this frame")?;
    // The outputs grow in a stage folder inside --out and replace the earlier run's together
    // at the end (or at Ctrl-C / SIGTERM, with the frames done): a kill leaves the earlier run.
    let publication = Publication::begin(&a.out).map_err(|e| anyhow!(e))?;
    let t0 = std::time::Instant::now();
    let (summary, last, done) = run_frames(&ds, runner, n, publication.stage(), &models, &stop)?;
    let secs = t0.elapsed().as_secs_f64();
    if last.is_none() {
        anyhow::bail!(
            "{}: none of the {done} frames read could be processed (the reasons are above); \
             nothing written to {}",
            seq.display(),
            a.out.display()
        );
    }
    write_summary(publication.stage(), &summary, &models, secs, last.as_ref())?;
    publication.commit().map_err(|e| anyhow!(e))?;
    println!(
        "wrote {}/{{poses.jsonl (per frame), trajectory.txt, spawned.json, reconstruction.ply, scene.glb, summary.json, overlays/}}",
        a.out.display()
    );
    print!("{}", summary.report(&models, secs));
    if done < n {
        anyhow::bail!(
            "interrupted after {done} of {n} frames: {} holds the outputs of those frames",
            a.out.display()
        );
    }
    Ok(())
}

/// The last processed frame and its camera pose (for the scene's cloud).
type LastFrame = (
    morefusion_data::frame::Frame,
    morefusion_data::geometry::Pose,
);

/// Runs the first `n` frames of `ds` (or until `stop` is raised), writing each frame's outputs
/// into `out`. Returns the summary, the last processed frame and the frames gone through.
fn run_frames(
    ds: &Sequence,
    mut runner: SequenceRun<'_>,
    n: usize,
    out: &Path,
    models: &ModelSet,
    stop: &AtomicBool,
) -> anyhow::Result<(SequenceSummary, Option<LastFrame>, usize)> {
    std::fs::create_dir_all(out.join("overlays")).with_context(|| out.display().to_string())?;
    let poses_path = out.join("poses.jsonl");
    let mut poses_file =
        std::fs::File::create(&poses_path).with_context(|| poses_path.display().to_string())?;
    let mut last = None;
    let bar = progress::bar(n as u64, "frames", true);
    let mut done = 0;
    for f in 0..n {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        bar.inc(1);
        done = f + 1;
        let frame = match ds.read(f) {
            Ok(fr) => fr,
            Err(e) => {
                println_above(&bar, format!("frame {f}: skipped ({e})"));
                continue;
            }
        };
        let step = runner.process(f, &frame);
        for note in &step.notes {
            println_above(&bar, note.clone());
        }
        let processed = match step.outcome {
            Ok(p) => p,
            Err(why) => {
                println_above(&bar, format!("frame {f}: skipped ({why})"));
                continue;
            }
        };
        write_frame(out, &mut poses_file, f, &frame, &processed, models)?;
        let spawned = processed
            .report
            .objects
            .iter()
            .filter(|o| o.spawned)
            .count();
        bar.set_message(format!(
            "{} instances, {spawned} spawned",
            runner.instances()
        ));
        last = Some((frame, processed.cam_to_world));
    }
    bar.finish_and_clear();
    poses_file
        .sync_all()
        .with_context(|| poses_path.display().to_string())?;
    Ok((runner.finish(), last, done))
}

/// The stand-in estimator's perturbation of the true poses (see `run --simulate-translation`).
pub(super) struct StandIn {
    pub translation: f64,
    pub rotation_deg: f64,
    pub seed: u64,
}

/// What `run` and `bench-run` share: the models, the network's predictor (with `--model`) and
/// the pipeline's settings.
pub(super) struct Setup {
    pub models: Arc<ModelSet>,
    predictor: Option<Predictor>,
    cfg: PipelineConfig,
    device: Device,
}

impl Setup {
    /// The models of `model` (or `models`, else the sequence's) and its predictor on `device`.
    pub fn new(
        model: Option<&Path>,
        models: Option<&Path>,
        ds: &Sequence,
        device: DeviceChoice,
        translation: TranslationSource,
        refine: Method,
    ) -> anyhow::Result<Self> {
        let file = model
            .map(|m| NetworkFile::read(m).map_err(|e| anyhow!(e)))
            .transpose()?;
        let models = Arc::new(match (&file, models) {
            (Some(f), m) => f.models(m).map_err(|e| anyhow!(e))?,
            (None, Some(m)) if m.as_os_str() != "procedural" => ModelSet::load_folder(m)?,
            (None, Some(_)) => ModelSet::procedural(),
            (None, None) => ds.models()?,
        });
        let device = super::device(device)?;
        let predictor = file
            .as_ref()
            .map(|f| single_view_predictor(f, models.clone(), &device, translation))
            .transpose()?;
        let cfg = PipelineConfig {
            refine,
            classes: file
                .as_ref()
                .map(|f| f.trained_classes())
                .unwrap_or_default(),
            ..PipelineConfig::default()
        };
        Ok(Self {
            models,
            predictor,
            cfg,
            device,
        })
    }

    /// Whether the estimates come from a network.
    pub fn has_network(&self) -> bool {
        self.predictor.is_some()
    }

    /// A fresh pipeline: the network's estimates, else the stand-in's.
    pub fn pipeline(&self, stand_in: StandIn) -> Pipeline<'_> {
        let source = match &self.predictor {
            Some(p) => PoseSource::Network(p),
            None => PoseSource::PerturbedTruth {
                translation: stand_in.translation,
                rotation_deg: stand_in.rotation_deg,
                seed: stand_in.seed,
            },
        };
        Pipeline::new(&self.models, source, self.cfg.clone()).with_device(&self.device)
    }
}
