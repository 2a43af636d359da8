//! The training loop of `morefusion train`: Adam (constant rate as the paper, or with the
//! warm-up and decay of [`crate::lr_schedule`]) on the
//! confidence-weighted pose loss (paper eq. 3) with the ADD -> ADD-S warm-up, validation on a
//! fixed subset by class-mean ADD(-S) AUC, and resumable checkpoints (`latest.mfpose`,
//! `best.mfpose`) holding the weights and the Adam state.
//!
//! The data order is a pure function of (seed, epoch, position), and each item's random draws
//! of (seed, epoch, index), so a resumed run sees exactly the batches it would have seen.
//!
//! The pieces: `RunData` (models, splits, schedule), `start_state` (fresh or resumed),
//! [`crate::prefetch`] (the next batches built meanwhile), `optimiser_step`,
//! `validation_row`; [`train`] is the loop over them with the checkpoint policy.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use crate::progress::println_above;
use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::Device;
use morefusion_data::models::ModelSet;
use morefusion_inputs::grids::OccupancyCase;
use morefusion_model::ModelError;
use morefusion_model::input::FlatSample;
use morefusion_model::loss::Warmup;
use morefusion_model::network::PoseNet;

use crate::checkpoint::{ClassEntry, Header, NetworkFile};
use crate::config::TrainConfig;
use crate::data::{DatasetConfig, DrawMode, SampleDataset};
use crate::data_parallel::{ShardRun, step_gradients};
use crate::error::RunError;
pub use crate::error::TrainError;
pub use crate::prefetch::batch_indices;
use crate::prefetch::{BatchPlan, Prefetch};
pub use crate::run_folder::{BEST, CONFIG, LATEST, METRICS, changed_settings};
use crate::run_folder::{HeldRunFolder, check_run_folder, remove_stale_temporaries};
pub use crate::run_log::{LogRow, read_log};
use crate::run_log::{append_rows, truncate_log};
use crate::source::open_split;
use crate::training_set::TrainingSet;
pub use crate::validation::{ValResult, val_subset, validate};
use burn::data::dataset::Dataset;

/// Mixed into the seed of the per-iteration dropout stream.
const DROPOUT_STREAM: u64 = 0xD50F_0A7E_11C3_5EED;

/// How to run a training job.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The run folder (`latest.mfpose`, `best.mfpose`, `metrics.jsonl`, `config.toml`).
    pub out: PathBuf,
    /// Continue the run in `out` from `latest.mfpose` (refused where there is none).
    pub resume: bool,
    /// Base (non-autodiff) devices; training runs on their autodiff wrappers, the batch split
    /// over them (see [`crate::data_parallel`]). The first also validates and holds the weights
    /// and the optimiser.
    pub devices: Vec<Device>,
    /// Show a progress bar (and print validation lines above it).
    pub progress: bool,
    /// Stop after this many iterations of this invocation (tests; a stand-in for a kill).
    pub stop_after: Option<usize>,
    /// On `resume`, accept a config that differs from the checkpoint's (the differing keys are
    /// printed); without it such a resume is refused.
    pub allow_changed_settings: bool,
    /// Set (by a SIGINT / SIGTERM handler) to stop after the current iteration: the state is
    /// checkpointed to `latest.mfpose` and [`train`] returns [`TrainError::Interrupted`].
    pub stop: Option<Arc<AtomicBool>>,
}

/// What a training run did.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Iteration this invocation started at (0, or the checkpoint's on resume).
    pub start_iteration: usize,
    /// Iteration it stopped at.
    pub end_iteration: usize,
    /// Iterations of the whole run.
    pub total_iterations: usize,
    /// Iterations per epoch (training items / batch, rounded up).
    pub iterations_per_epoch: usize,
    /// Loss of the last step (`None` if no step ran).
    pub last_loss: Option<f64>,
    /// Loss of this invocation's first step.
    pub first_loss: Option<f64>,
    /// Best validation ADD(-S) AUC (in [0, 1]) and its iteration.
    pub best_auc: Option<(f64, usize)>,
    /// Training samples per second over this invocation.
    pub samples_per_s: f64,
    /// Wall time of this invocation, seconds.
    pub seconds: f64,
}

impl TrainSummary {
    /// What `morefusion train` prints at the end: the iterations and speed, the first and last
    /// loss, the best validation ADD(-S) AUC and the run's files in `out`.
    pub fn report(&self, out: &std::path::Path) -> String {
        let mut lines = vec![format!(
            "done: iterations {}..{} of {} ({} per epoch) in {:.0} s, {:.1} samples/s",
            self.start_iteration,
            self.end_iteration,
            self.total_iterations,
            self.iterations_per_epoch,
            self.seconds,
            self.samples_per_s
        )];
        if let (Some(a), Some(b)) = (self.first_loss, self.last_loss) {
            lines.push(format!("loss: first {a:.4}, last {b:.4}"));
        }
        if let Some((auc, it)) = self.best_auc {
            // A resume can carry a best AUC whose file was moved away since: name the file only
            // where it is.
            let best = out.join(BEST);
            let file = if best.exists() {
                format!(" -> {}", best.display())
            } else {
                format!(" ({} is not there: moved away or deleted)", best.display())
            };
            lines.push(format!(
                "best validation ADD(-S) AUC {:.2} at iteration {it}{file}",
                auc * 100.0
            ));
        }
        lines.push(format!(
            "checkpoint: {}; metrics: {}",
            out.join(LATEST).display(),
            out.join(METRICS).display()
        ));
        lines.join("\n") + "\n"
    }
}

/// Fixed schedule numbers derived from the config and the dataset size.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    /// Training items / batch, rounded up.
    pub iterations_per_epoch: usize,
    /// Iterations of the run (`iterations`, or `epochs` x iterations per epoch).
    pub total: usize,
    /// Iterations of the ADD-loss warm-up before ADD-S is used for symmetric classes (eq. 3).
    pub warmup: usize,
    /// Validate (and maybe keep `best`) every this many iterations.
    pub val_every: usize,
}

impl Schedule {
    /// The schedule of `cfg` for a training set of `instances` items.
    pub fn new(cfg: &TrainConfig, instances: usize) -> Self {
        let t = &cfg.train;
        let ipe = instances.div_ceil(t.batch).max(1);
        let total = t
            .iterations
            .unwrap_or_else(|| (t.epochs * ipe as f64).ceil() as usize)
            .max(1);
        Self {
            iterations_per_epoch: ipe,
            total,
            warmup: (t.warmup_epochs * ipe as f64).round() as usize,
            val_every: t
                .val_every
                .unwrap_or_else(|| (t.val_every_epochs * ipe as f64).round() as usize)
                .max(1),
        }
    }
}

fn adam() -> ModuleOptimizer {
    // Chainer's Adam defaults (notes §2.6): eps 1e-8, no weight decay.
    AdamConfig::new().with_epsilon(1e-8).init()
}

/// The data of a run: the object models, the training set, the validation set and its fixed
/// subset, the sample settings and the schedule.
struct RunData {
    models: Arc<ModelSet>,
    train_ds: Arc<TrainingSet>,
    val_ds: SampleDataset,
    val_idx: Vec<usize>,
    sample: morefusion_inputs::sample::SampleConfig,
    sched: Schedule,
    /// `data_identity` of the training and validation data, stored in every checkpoint.
    identity: String,
}

impl RunData {
    /// Opens the models and both splits of `cfg`; refuses a batch larger than the training set.
    fn open(cfg: &TrainConfig) -> Result<Self, TrainError> {
        let models = Arc::new(ModelSet::from_option(cfg.data.models.as_deref())?);
        check_class_heads(cfg, &models)?;
        warn_validation_on_training_data(cfg);
        let val_list = open_split(cfg.data.format, &cfg.data.dataset, &cfg.data.val_split)?;
        let sample = cfg.sample_config();
        let train_ds = Arc::new(TrainingSet::open(
            cfg,
            &models,
            &DrawMode::Train {
                augmentation: cfg.augmentation(),
            },
        )?);
        if train_ds.parts().len() > 1 {
            eprintln!("combined training set, {} items per epoch:", train_ds.len());
            for line in train_ds.describe() {
                eprintln!("  {line}");
            }
        }
        let case = OccupancyCase::from_eval_name(&cfg.train.val_occupancy)?;
        let val_ds = SampleDataset::new(
            val_list.source,
            val_list.split,
            models.clone(),
            DatasetConfig {
                sample: morefusion_inputs::sample::SampleConfig {
                    full_grids: case.needs_full(),
                    ..sample.clone()
                },
                model_points: cfg.data.model_points,
                classes: cfg.data.classes.clone(),
                seed: cfg.train.seed,
            },
            DrawMode::Eval { case },
        )
        .map_err(|error| TrainError::Source {
            what: format!("{} ({})", cfg.data.dataset.display(), cfg.data.val_split),
            error,
        })?;
        let val_idx = val_subset(val_ds.len(), cfg.train.val_instances);
        let identity = crate::data_identity::data_identity(cfg, &train_ds, val_ds.len());
        let sched = Schedule::new(cfg, train_ds.len());
        if cfg.train.batch > train_ds.len() {
            return Err(TrainError::BatchTooLarge {
                batch: cfg.train.batch,
                split: cfg.data.train_split.clone(),
                dataset: cfg.data.dataset.clone(),
                instances: train_ds.len(),
            });
        }
        Ok(Self {
            models,
            train_ds,
            val_ds,
            val_idx,
            sample,
            sched,
            identity,
        })
    }
}

/// Every class trained on (`[data] classes`, else every class of the models) has an output
/// of the network: ids `1..=[network] classes`. Without this check, ids beyond were clamped to
/// the last head and trained and evaluated through it.
fn check_class_heads(cfg: &TrainConfig, models: &ModelSet) -> Result<(), TrainError> {
    let heads = cfg.network.classes();
    let ids = if cfg.data.classes.is_empty() {
        models.class_ids()
    } else {
        cfg.data.classes.clone()
    };
    match ids.iter().find(|&&id| id == 0 || id as usize > heads) {
        Some(id) => Err(crate::error::ConfigError::value(format!(
            "class {id} is trained on but [network] classes = {heads} (expected class ids \
             1..={heads}; raise [network] classes or leave the class out of [data] classes)"
        ))
        .into()),
        None => Ok(()),
    }
}

/// Says so when validation measures training frames (the same split for both, or a
/// `[[data.extra]]` source of the validation split): right for a memorisation check, wrong for
/// choosing `best.mfpose`; `dataset.json` refuses such an overlap between its own splits.
fn warn_validation_on_training_data(cfg: &TrainConfig) {
    let d = &cfg.data;
    if d.train_split == d.val_split {
        eprintln!(
            "warning: [data] train_split = val_split = \"{}\": validation measures training \
             frames (best.mfpose is then the best fit to them, not the best on new scenes)",
            d.val_split
        );
    }
    let same = |a: &std::path::Path, b: &std::path::Path| {
        a == b || matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
    };
    for (i, x) in d.extra.iter().enumerate() {
        if x.split == d.val_split && same(&x.dataset, &d.dataset) {
            eprintln!(
                "warning: [[data.extra]] {} ({}): split \"{}\" is the validation split: \
                 validation measures training frames",
                i + 1,
                x.dataset.display(),
                x.split
            );
        }
    }
}

/// Where a run starts: the network, Adam, the iteration and the best validation so far.
struct StartState {
    net: PoseNet,
    optim: ModuleOptimizer,
    iteration: usize,
    best: Option<(f64, usize)>,
}

/// A fresh seeded network (the same config gives the same initial weights), or, with
/// `opts.resume`, the state of `latest.mfpose` after the checks of a resume (same network,
/// optimiser state present, settings unchanged unless allowed); the log is cut back to the
/// checkpoint (resume) or removed (a new run).
fn start_state(
    cfg: &TrainConfig,
    opts: &TrainOptions,
    ad: &Device,
    latest: &std::path::Path,
    log_path: &std::path::Path,
    identity: &str,
    classes: &[ClassEntry],
) -> Result<StartState, TrainError> {
    let fresh = || -> Result<PoseNet, ModelError> {
        // Initialised on the host's generator and moved to the training device, so that a seed
        // gives the same initial weights on every device (each backend's generator draws other
        // numbers from the same seed). `fork`, not `to_device`: the moved parameters must be
        // leaves of the training device's graph, not the outputs of a move that the first
        // backward pass would consume.
        let host = Device::flex().autodiff();
        host.seed(cfg.train.seed);
        let mut net = cfg.network.init(&host).fork(ad);
        if let Some(w) = &cfg.train.imagenet {
            net = net.load_imagenet(w)?;
        }
        Ok(net.freeze_pretrained(cfg.train.freeze_stem, cfg.train.freeze_batch_norm))
    };
    if !opts.resume {
        if log_path.exists() {
            std::fs::remove_file(log_path).map_err(RunError::io(log_path))?;
        }
        let net = match &cfg.train.init {
            Some(path) => init_from(path, cfg, classes, fresh()?)?,
            None => fresh()?,
        };
        return Ok(StartState {
            net,
            optim: adam(),
            iteration: 0,
            best: None,
        });
    }
    let latest = latest.to_path_buf();
    let file = NetworkFile::read(&latest)?;
    if network_differs(&file, cfg)?.is_some() {
        return Err(TrainError::NetworkDiffers { checkpoint: latest });
    }
    let Some(record) = file.optimizer_record()? else {
        return Err(TrainError::NoOptimiserState { checkpoint: latest });
    };
    let mut changed = match &file.header.config {
        Some(old) => changed_settings(old, cfg)?,
        None => vec!["(the checkpoint has no training config)".to_string()],
    };
    // Checkpoints written before the identity was recorded have none: nothing to compare.
    let data_changed = file
        .header
        .data_identity
        .as_deref()
        .is_some_and(|old| old != identity);
    if data_changed {
        changed.push(format!(
            "the data ({} -> {identity})",
            file.header.data_identity.as_deref().unwrap_or_default()
        ));
    }
    if !changed.is_empty() {
        if !opts.allow_changed_settings {
            return Err(TrainError::ChangedSettings {
                checkpoint: latest,
                changed,
                config: opts.out.join(CONFIG),
            });
        }
        eprintln!(
            "resuming with changed settings (--allow-changed-settings): {}",
            changed.join(", ")
        );
    }
    let net = file.load_into(fresh()?)?;
    truncate_log(log_path, file.header.iteration)?;
    if data_changed && file.header.best_auc.is_some() {
        eprintln!(
            "the data changed: the best validation AUC so far was measured on other data and is \
             forgotten (best.mfpose is replaced at the next validation)"
        );
    }
    Ok(StartState {
        net,
        optim: adam().load_record(record),
        iteration: file.header.iteration,
        best: if data_changed {
            None
        } else {
            file.header.best_auc
        },
    })
}

/// The file's `[network]` and the config's as JSON when they differ (a resume or `train.init`
/// needs the same network).
fn network_differs(
    file: &NetworkFile,
    cfg: &TrainConfig,
) -> Result<Option<(String, String)>, TrainError> {
    let saved = serde_json::to_string(&file.header.network).map_err(TrainError::Json)?;
    let now = serde_json::to_string(&cfg.network).map_err(TrainError::Json)?;
    Ok((saved != now).then_some((saved, now)))
}

/// `net` (the config's network) with the weights of the network file `path` (`train.init`),
/// which must hold the same network for the same classes (ids and names, in order).
fn init_from(
    path: &std::path::Path,
    cfg: &TrainConfig,
    classes: &[ClassEntry],
    net: PoseNet,
) -> Result<PoseNet, TrainError> {
    let file = NetworkFile::read(path)?;
    let differs = |reason: String| TrainError::InitDiffers {
        path: path.to_path_buf(),
        reason,
    };
    if let Some((saved, now)) = network_differs(&file, cfg)? {
        return Err(differs(format!(
            "its [network] is {saved}, the config's {now}"
        )));
    }
    let names = |c: &[ClassEntry]| -> Vec<String> {
        c.iter().map(|c| format!("{} {}", c.id, c.name)).collect()
    };
    let (saved, now) = (names(&file.header.classes), names(classes));
    if saved != now {
        return Err(differs(format!(
            "its classes are [{}], the dataset's [{}]",
            saved.join(", "),
            now.join(", ")
        )));
    }
    Ok(file.load_into(net)?)
}

/// What one optimiser step measured.
#[derive(Debug, Clone, Copy)]
struct StepStats {
    /// The batch loss (paper eq. 3).
    loss: f64,
    /// The batch's ADD(-S) of the most confident point, metres.
    add_or_add_s: f64,
    /// Items per second of the step.
    samples_per_s: f64,
    /// Whether symmetric classes used ADD-S (after the warm-up).
    symmetric: bool,
}

/// One optimiser step on `items` at iteration `it`: the gradients (the batch split over
/// `devices`), the divergence check, Adam at the scheduled rate. Returns the updated network
/// and what the step measured.
#[allow(clippy::too_many_arguments)]
fn optimiser_step(
    cfg: &TrainConfig,
    data: &RunData,
    net: PoseNet,
    optim: &mut ModuleOptimizer,
    lr: f64,
    items: &[FlatSample],
    it: usize,
    devices: &[Device],
    latest: &std::path::Path,
) -> Result<(PoseNet, StepStats), TrainError> {
    let ts = Instant::now();
    let symmetric = Warmup {
        iterations: data.sched.warmup,
    }
    .symmetric_active(it);
    // The dropout masks of the PSP decoder come from the backend's generator: seeding it per
    // iteration (and device) makes a resumed run draw the masks an uninterrupted one would.
    let dropout_seed =
        morefusion_data::format::scene_seed(cfg.train.seed ^ DROPOUT_STREAM, it as u32);
    // One device: the batch whole, or in `shards` accumulated one after another; several:
    // one shard per device, concurrently.
    let (shards, run) = match devices {
        [one] => (vec![one.clone(); cfg.train.shards], ShardRun::Sequential),
        _ => (devices.to_vec(), ShardRun::Parallel),
    };
    let step = step_gradients(
        &net,
        items,
        cfg.data.crop,
        data.sample.grid_dim,
        symmetric,
        &shards,
        dropout_seed,
        run,
    )?;
    if !step.loss.is_finite() {
        return Err(TrainError::Diverged {
            iteration: it,
            loss: step.loss,
            latest: latest.exists().then(|| latest.to_path_buf()),
        });
    }
    let net = optim.step(lr, net, step.grads);
    net.sync_running_stats();
    let stats = StepStats {
        loss: step.loss,
        add_or_add_s: step.add,
        samples_per_s: items.len() as f64 / ts.elapsed().as_secs_f64(),
        symmetric,
    };
    Ok((net, stats))
}

/// Validation after iteration `it`: the AUC on the fixed subset, printed above the bar; its
/// log row.
fn validation_row(
    cfg: &TrainConfig,
    data: &RunData,
    net: &PoseNet,
    it: usize,
    device: &Device,
    bar: &indicatif::ProgressBar,
) -> Result<(LogRow, f64), TrainError> {
    let v = validate(
        net,
        &data.val_ds,
        &data.val_idx,
        &data.models,
        cfg.data.crop,
        data.sample.grid_dim,
        device,
    )?;
    println_above(
        bar,
        format!(
            "iteration {it}: validation ADD(-S) AUC {:.2}, ADD-S AUC {:.2}, rotation median {:.1} deg ({} instances, {} missed)",
            v.auc * 100.0,
            v.auc_add_s * 100.0,
            v.rotation_median_deg,
            v.instances,
            v.missed
        ),
    );
    let row = LogRow::Val {
        iteration: it,
        epoch: it as f64 / data.sched.iterations_per_epoch as f64,
        auc: v.auc,
        auc_add_s: v.auc_add_s,
        instances: v.instances,
        missed: v.missed,
        rotation_median_deg: v
            .rotation_median_deg
            .is_finite()
            .then_some(v.rotation_median_deg),
    };
    Ok((row, v.auc))
}

/// Trains according to `cfg` into `opts.out`.
pub fn train(cfg: &TrainConfig, opts: &TrainOptions) -> Result<TrainSummary, TrainError> {
    cfg.validate()?;
    let data = RunData::open(cfg)?;
    let sched = data.sched;
    let latest = opts.out.join(LATEST);
    let log_path = opts.out.join(METRICS);
    let (device, folder) = prepare_run_folder(cfg, opts)?;
    let train_devices: Vec<Device> = opts.devices.iter().map(|d| d.clone().autodiff()).collect();
    let started = start_state(
        cfg,
        opts,
        &device.clone().autodiff(),
        &latest,
        &log_path,
        &data.identity,
        &Header::class_table(&data.models),
    );
    let StartState {
        mut net,
        mut optim,
        iteration: start,
        mut best,
    } = match started {
        Ok(s) => s,
        Err(e) => {
            // A refused start (a wrong `train.init`, say) leaves no folder it made.
            folder.remove_if_new_and_empty();
            return Err(e);
        }
    };
    crate::checkpoint::write_atomic(&opts.out.join(CONFIG), cfg.to_toml().as_bytes())?;
    let end = match opts.stop_after {
        Some(n) => (start + n).min(sched.total),
        None => sched.total,
    };
    let prefetch = Prefetch::start(
        data.train_ds.clone(),
        BatchPlan {
            seed: cfg.train.seed,
            batch: cfg.train.batch,
            iterations_per_epoch: sched.iterations_per_epoch,
        },
        start,
        end,
    );
    let bar = crate::progress::bar(sched.total as u64, "it", opts.progress);
    bar.set_position(start as u64);
    bar.reset_eta();
    let run = Run {
        cfg,
        opts,
        data: &data,
        device: &device,
        latest: &latest,
        log_path: &log_path,
        bar: &bar,
        end,
    };
    let t0 = Instant::now();
    let (mut first_loss, mut last_loss) = (None, None);
    let mut samples = 0usize;
    let mut it = start;
    let mut interrupted = false;
    let lr_schedule = cfg.lr_schedule(sched.total);
    for (k, items) in prefetch.batches() {
        debug_assert_eq!(k, it);
        let items = items?;
        let lr = lr_schedule.lr(it);
        let (stepped, step) = optimiser_step(
            cfg,
            &data,
            net,
            &mut optim,
            lr,
            &items,
            it,
            &train_devices,
            &latest,
        )?;
        net = stepped;
        it += 1;
        samples += items.len();
        first_loss.get_or_insert(step.loss);
        last_loss = Some(step.loss);
        let stop = run.record(&net, &optim, it, lr, &step, &mut best)?;
        if stop && it < end {
            interrupted = true;
            break;
        }
    }
    drop(prefetch);
    bar.finish_and_clear();
    if interrupted {
        return Err(TrainError::Interrupted {
            iteration: it,
            total: sched.total,
            latest,
        });
    }
    let seconds = t0.elapsed().as_secs_f64();
    Ok(TrainSummary {
        start_iteration: start,
        end_iteration: it,
        total_iterations: sched.total,
        iterations_per_epoch: sched.iterations_per_epoch,
        first_loss,
        last_loss,
        best_auc: best,
        samples_per_s: samples as f64 / seconds.max(1e-9),
        seconds,
    })
}

/// Creates the run folder and locks it (a second `train` into it is refused, naming this
/// process), checks it (new, or resumable with `opts.resume`), clears stale temporaries and
/// checks the devices against the batch. Returns the first device (the one validation runs
/// on) and the held folder.
fn prepare_run_folder(
    cfg: &TrainConfig,
    opts: &TrainOptions,
) -> Result<(Device, HeldRunFolder), TrainError> {
    let folder = HeldRunFolder::take(&opts.out)?;
    if let Err(e) = check_run_folder(&opts.out, opts.resume) {
        folder.remove_if_new_and_empty();
        return Err(e.into());
    }
    remove_stale_temporaries(&opts.out);
    let device = opts.devices.first().cloned().ok_or(TrainError::NoDevice)?;
    if opts.devices.len() > cfg.train.batch {
        return Err(TrainError::TooManyDevices {
            devices: opts.devices.len(),
            batch: cfg.train.batch,
        });
    }
    if opts.devices.len() > 1 && cfg.train.shards > 1 {
        return Err(crate::error::ConfigError::value(format!(
            "[train] shards = {} with {} devices: shards split the batch on one device (with \
             several, each device runs one shard)",
            cfg.train.shards,
            opts.devices.len()
        ))
        .into());
    }
    Ok((device, folder))
}

/// What the bookkeeping after each step needs of a run.
struct Run<'a> {
    cfg: &'a TrainConfig,
    opts: &'a TrainOptions,
    data: &'a RunData,
    /// Where validation runs.
    device: &'a Device,
    latest: &'a std::path::Path,
    log_path: &'a std::path::Path,
    bar: &'a indicatif::ProgressBar,
    /// The iteration this sitting stops at.
    end: usize,
}

impl Run<'_> {
    /// The header of a checkpoint at `iteration` with the best validation so far.
    fn header(&self, iteration: usize, best: Option<(f64, usize)>) -> Header {
        Header {
            kind: crate::checkpoint::KIND_CHECKPOINT.into(),
            network: self.cfg.network.clone(),
            crop: self.cfg.data.crop,
            points: self.cfg.data.points,
            grid: self.data.sample.grid_dim,
            classes: Header::class_table(&self.data.models),
            config: Some(self.cfg.clone()),
            iteration,
            best_auc: best,
            param_ids: Vec::new(),
            data_identity: Some(self.data.identity.clone()),
        }
    }

    /// After iteration `it`: the progress bar, validation when due (a new best written to
    /// `best.mfpose`), the log rows, and `latest.mfpose` when due or stopping. Returns whether
    /// a stop was asked for (Ctrl-C).
    fn record(
        &self,
        net: &PoseNet,
        optim: &ModuleOptimizer,
        it: usize,
        lr: f64,
        step: &StepStats,
        best: &mut Option<(f64, usize)>,
    ) -> Result<bool, TrainError> {
        let (cfg, sched) = (self.cfg, self.data.sched);
        self.bar.set_position(it as u64);
        self.bar.set_message(format!(
            "loss {:.4}  ADD(-S) {:.1} mm  {:.1} samples/s",
            step.loss,
            step.add_or_add_s * 1000.0,
            step.samples_per_s
        ));
        let mut rows = vec![LogRow::Train {
            iteration: it,
            epoch: it as f64 / sched.iterations_per_epoch as f64,
            loss: step.loss,
            add_or_add_s: step.add_or_add_s,
            samples_per_s: step.samples_per_s,
            symmetric_loss: step.symmetric,
            lr,
        }];
        let validate_now = it.is_multiple_of(sched.val_every) || it == sched.total;
        if validate_now {
            let (val_row, auc) = validation_row(cfg, self.data, net, it, self.device, self.bar)?;
            rows.push(val_row);
            if best.is_none_or(|(b, _)| auc > b) {
                *best = Some((auc, it));
                NetworkFile::pack(self.header(it, *best), net, None)?
                    .write(&self.opts.out.join(BEST))?;
            }
        }
        append_rows(self.log_path, &rows)?;
        let stop = self
            .opts
            .stop
            .as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::SeqCst));
        if validate_now || it.is_multiple_of(cfg.train.checkpoint_every) || it == self.end || stop {
            NetworkFile::pack(self.header(it, *best), net, Some(optim.to_record()))?
                .write(self.latest)?;
        }
        Ok(stop)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_report_names_losses_best_auc_and_files() {
        let s = TrainSummary {
            start_iteration: 100,
            end_iteration: 400,
            total_iterations: 400,
            iterations_per_epoch: 358,
            last_loss: Some(0.04321),
            first_loss: Some(0.1),
            best_auc: Some((0.5312, 300)),
            samples_per_s: 4.96,
            seconds: 967.6,
        };
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a");
        std::fs::create_dir_all(&a).unwrap();
        std::fs::write(a.join(BEST), b"").unwrap();
        let d = a.display();
        assert_eq!(
            s.report(&a),
            format!(
                "done: iterations 100..400 of 400 (358 per epoch) in 968 s, 5.0 samples/s\n\
                 loss: first 0.1000, last 0.0432\n\
                 best validation ADD(-S) AUC 53.12 at iteration 300 -> {d}/best.mfpose\n\
                 checkpoint: {d}/latest.mfpose; metrics: {d}/metrics.jsonl\n"
            )
        );
        // A resumed run whose best.mfpose was moved away does not point at it (second probe).
        std::fs::remove_file(a.join(BEST)).unwrap();
        let report = s.report(&a);
        assert!(
            report.contains("53.12 at iteration 300 (") && report.contains("is not there"),
            "{report}"
        );
        let none_run = TrainSummary {
            last_loss: None,
            first_loss: None,
            best_auc: None,
            ..s
        };
        assert_eq!(
            none_run.report(std::path::Path::new("r")).lines().count(),
            2
        );
    }
}
