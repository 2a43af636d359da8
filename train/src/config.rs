//! The experiment configuration of `morefusion train` (`configs/*.toml`): network, data and
//! schedule. Parsing is strict: an unknown key or a wrong type is an error naming it.

use std::path::{Path, PathBuf};

use morefusion_inputs::augment::Augmentation;
use morefusion_inputs::sample::SampleConfig;
use morefusion_model::network::NetworkConfig;
use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::lr_schedule::{LrDecay, LrSchedule};

morefusion_choice::choice! {
    /// Where training and validation data come from (`[data] format`, `--format`).
    pub enum DatasetFormat ("dataset format") {
        /// A dataset written by `morefusion generate`.
        ClutteredYcb = "cluttered_ycb",
        /// A YCB-Video root (`data/`, `image_sets/`); splits are image-set names.
        YcbVideo = "ycb_video",
        /// A BOP dataset root (`<split>/<scene>/scene_gt.json`, ...); splits are its split
        /// folders (`test`, `train_real`, ...).
        Bop = "bop",
    }
}

impl DatasetFormat {
    /// The layout of the folder `dataset`, when it is one of the three: `dataset.json`
    /// (generated), `data/` with `image_sets/` (YCB-Video), or a split folder holding scene
    /// folders with `scene_gt.json` (BOP).
    pub fn detect(dataset: &Path) -> Option<Self> {
        if dataset.join("dataset.json").is_file() {
            return Some(Self::ClutteredYcb);
        }
        if dataset.join("data").is_dir() && dataset.join("image_sets").is_dir() {
            return Some(Self::YcbVideo);
        }
        let has_scene = |split: &Path| {
            std::fs::read_dir(split).is_ok_and(|mut d| {
                d.any(|e| e.is_ok_and(|e| e.path().join("scene_gt.json").is_file()))
            })
        };
        std::fs::read_dir(dataset)
            .ok()?
            .filter_map(|e| e.ok())
            .any(|e| has_scene(&e.path()))
            .then_some(Self::Bop)
    }
}

/// `[data]`: where the samples come from and how they are cut.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Dataset root; a relative path is taken from the working directory (as every path of the
    /// config).
    pub dataset: PathBuf,
    /// Layout of `dataset` (default: generated Cluttered YCB).
    #[serde(default = "default_format")]
    pub format: DatasetFormat,
    /// YCB-Video-style models folder; absent = the embedded procedural objects.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub models: Option<PathBuf>,
    /// Split trained on (generated: `train`; YCB-Video: an image-set name; BOP: a split folder).
    #[serde(default = "default_train_split")]
    pub train_split: String,
    /// Split validated on during training, named as `train_split`.
    #[serde(default = "default_val_split")]
    pub val_split: String,
    /// Class ids to train on (empty = all).
    #[serde(default)]
    pub classes: Vec<u32>,
    /// Side of the masked crop, pixels (paper 256).
    #[serde(default = "default_crop")]
    pub crop: usize,
    /// Points sampled per instance (paper 1000).
    #[serde(default = "default_points")]
    pub points: usize,
    /// Training skips instances with fewer valid points than this. Unset: the authors' filter
    /// for the format (notes §2.1): 1 for Cluttered YCB (every instance with a point), 50 for
    /// YCB-Video and BOP.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_points: Option<usize>,
    /// Training skips instances with less than this fraction of their valid points inside their
    /// voxel grid's box (the authors' "bounded rate", notes §2.1). Unset: 0.5 for YCB-Video and
    /// BOP, none (0) for Cluttered YCB, as the authors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_in_box: Option<f64>,
    /// Model points per sample in the loss (notes §2.4: 500).
    #[serde(default = "default_model_points")]
    pub model_points: usize,
    /// Colour and mask augmentation in training.
    #[serde(default = "default_true")]
    pub augment: bool,
    /// `[data.augmentation]`: the augmentation's settings, each unset one the authors' (notes
    /// §2.3), e.g. `resize = [0.5, 1.0]`. Unset: all the authors'. `augment = false` turns it
    /// off whatever this says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augmentation: Option<Augmentation>,
    /// Further training sources, drawn after the main dataset's train split: the paper's
    /// combined training set (§4.2) as `[[data.extra]]` tables. Validation stays on the main
    /// dataset.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra: Vec<ExtraSource>,
}

/// How the items of a training source are drawn in each epoch.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DrawPolicy {
    /// Every instance once per epoch.
    #[default]
    All,
    /// `items` instances drawn uniformly with replacement each epoch (the authors' synthetic
    /// YCB-Video frames: as many draws as the real training instances, notes §2.1).
    WithReplacement,
}

/// One further source of the combined training set (`[[data.extra]]`), e.g. the authors'
/// YCB-Video `trainreal` (`split = "train"`, `frame_stride = 8`) and synthetic frames
/// (`split = "trainsyn"`, `draw = "with_replacement"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraSource {
    /// Dataset root (relative paths are taken from the working directory).
    pub dataset: PathBuf,
    /// Layout; unset: detected from the folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<DatasetFormat>,
    /// Split (image set for YCB-Video, split folder for BOP).
    #[serde(default = "default_train_split")]
    pub split: String,
    /// Keeps every n-th image of each scene, counting from its first (`(frame_id - 1) % 8 == 0`
    /// for YCB-Video's 1-based frame ids with 8, the authors' `trainreal`).
    #[serde(default = "default_stride")]
    pub frame_stride: usize,
    /// As `[data] min_points`; unset: the format's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_points: Option<usize>,
    /// As `[data] min_in_box`; unset: the format's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_in_box: Option<f64>,
    /// `all`: each instance once per epoch; `with_replacement`: `items` random draws.
    #[serde(default)]
    pub draw: DrawPolicy,
    /// `with_replacement`: draws per epoch; unset: as many as the source before it has items.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub items: Option<usize>,
}

impl DatasetFormat {
    /// The authors' minimum of valid points per training instance for this format.
    pub fn default_min_points(self) -> usize {
        match self {
            Self::ClutteredYcb => 1,
            Self::YcbVideo | Self::Bop => 50,
        }
    }

    /// The authors' minimum fraction of an instance's points inside its grid box.
    pub fn default_min_in_box(self) -> f64 {
        match self {
            Self::ClutteredYcb => 0.0,
            Self::YcbVideo | Self::Bop => 0.5,
        }
    }
}

/// Checks that `key` of the table `what`, when set, is a fraction in 0..=1.
fn check_fraction(what: &str, key: &str, v: Option<f64>) -> Result<(), ConfigError> {
    match v {
        Some(f) if !(0.0..=1.0).contains(&f) => Err(ConfigError::value(format!(
            "{what} {key} = {f}: expected a fraction in 0..=1"
        ))),
        _ => Ok(()),
    }
}

/// The largest point noise of the augmentation, metres (a standard deviation; the authors'
/// 3 mm, the small network's grid is about 10-30 cm across).
pub const MAX_POINT_NOISE_M: f64 = 0.1;

/// Checks the ranges of a `[data.augmentation]` table: each `[lo, hi]` ordered and inside its
/// domain.
fn check_augmentation(a: &Augmentation) -> Result<(), ConfigError> {
    let ranges: [(&str, [f64; 2], f64, f64); 5] = [
        ("contrast", a.contrast, 0.0, f64::INFINITY),
        ("saturation_value", a.saturation_value, 0.0, f64::INFINITY),
        ("hue", a.hue, 0.0, f64::INFINITY),
        ("blur_sigma", a.blur_sigma, 0.0, 100.0),
        ("resize", a.resize, 0.01, 1.0),
    ];
    for (key, [lo, hi], min, max) in ranges {
        if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
            return Err(ConfigError::value(format!(
                "[data.augmentation] {key} = [{lo}, {hi}]: expected lo <= hi, both in {min}..={max}"
            )));
        }
    }
    check_fraction("[data.augmentation]", "truncate", Some(a.truncate))?;
    check_fraction(
        "[data.augmentation]",
        "point_dropout",
        Some(a.point_dropout),
    )?;
    if !(0.0..=MAX_POINT_NOISE_M).contains(&a.point_noise) {
        return Err(ConfigError::value(format!(
            "[data.augmentation] point_noise = {}: expected metres in 0..={MAX_POINT_NOISE_M} \
             (the authors: 0.003)",
            a.point_noise
        )));
    }
    Ok(())
}

/// `[train]`: optimiser, schedule, validation, checkpoints and the 2D branch's weights.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Global batch size (paper 16).
    #[serde(default = "default_batch")]
    pub batch: usize,
    /// Adam learning rate (paper 1e-4, constant); the peak when a warm-up or decay is set.
    #[serde(default = "default_lr")]
    pub lr: f64,
    /// Iterations of linear learning-rate warm-up to `lr` (0: none, the paper).
    #[serde(default)]
    pub lr_warmup_iterations: usize,
    /// After the warm-up: constant (the paper), cosine or step.
    #[serde(default)]
    pub lr_decay: LrDecay,
    /// Cosine: the last iteration's rate as a fraction of `lr`.
    #[serde(default = "default_lr_final_fraction")]
    pub lr_final_fraction: f64,
    /// Step: fractions of training at which the rate is multiplied by `lr_gamma`.
    #[serde(default = "default_lr_milestones")]
    pub lr_milestones: Vec<f64>,
    /// Step: the factor at each milestone.
    #[serde(default = "default_lr_gamma")]
    pub lr_gamma: f64,
    /// Length of training in epochs over the training instances (paper 30) ...
    #[serde(default = "default_epochs")]
    pub epochs: f64,
    /// ... or in iterations, which wins when set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations: Option<usize>,
    /// Plain ADD for every class during this many epochs, then ADD-S for symmetric ones
    /// (notes §2.5: 1).
    #[serde(default = "default_warmup")]
    pub warmup_epochs: f64,
    /// Validation interval in epochs (the authors: 0.25) ...
    #[serde(default = "default_val_every")]
    pub val_every_epochs: f64,
    /// ... or in iterations, which wins when set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_every: Option<usize>,
    /// Validation instances (a fixed, evenly spaced subset of the val split; 0 = all).
    #[serde(default = "default_val_instances")]
    pub val_instances: usize,
    /// Occupancy case of validation: none, observed, target, target+bg.
    #[serde(default = "default_val_occupancy")]
    pub val_occupancy: String,
    /// Write the `latest` checkpoint every this many iterations.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: usize,
    /// On one device, split each batch into this many shards run one after another, their
    /// gradients accumulated: the same step as training on that many devices (batch norm
    /// normalises each shard by its own statistics), with the memory of one shard. 1 = the
    /// whole batch at once.
    #[serde(default = "default_shards", skip_serializing_if = "is_one")]
    pub shards: usize,
    /// Seed of the initial weights, the data order, augmentation and dropout.
    #[serde(default)]
    pub seed: u64,
    /// torchvision ResNet-18 ImageNet weights (`.pth` or `.safetensors`) for the 2D branch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imagenet: Option<PathBuf>,
    /// Start from the weights of this network file (an exported `.mfpose` model or a run's
    /// checkpoint, of the same `[network]` and classes) instead of the seeded initial weights:
    /// a new run (iteration 0, fresh Adam state, this config's schedule), unlike `--resume`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<PathBuf>,
    /// Freeze the ResNet stem and stage 1 (the authors, with ImageNet weights).
    #[serde(default)]
    pub freeze_stem: bool,
    /// Freeze every batch norm of the 2D branch (the authors, with ImageNet weights).
    #[serde(default)]
    pub freeze_batch_norm: bool,
    /// Not used, kept so that configs and checkpoints that name it still parse: the next
    /// batches' samples are built on the rayon pool the backend shares. A pool of `workers`
    /// threads of their own was measured slower on 2 cores (`cpu_small`, 12 iterations: 38-42 s
    /// with 2 or 1 threads against 35-36 s shared).
    #[serde(default = "default_workers")]
    pub workers: usize,
}

/// A whole experiment.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// `[network]`: the network's sizes (a preset or a full table).
    pub network: NetworkConfig,
    /// `[data]`: the training and validation data.
    pub data: DataConfig,
    /// `[train]`: the schedule.
    pub train: ScheduleConfig,
}

fn default_format() -> DatasetFormat {
    DatasetFormat::ClutteredYcb
}
fn default_train_split() -> String {
    "train".into()
}
fn default_val_split() -> String {
    "val".into()
}
fn default_crop() -> usize {
    256
}
fn default_points() -> usize {
    1000
}
fn default_stride() -> usize {
    1
}
fn default_model_points() -> usize {
    500
}
fn default_true() -> bool {
    true
}
fn default_batch() -> usize {
    16
}
fn default_lr() -> f64 {
    1e-4
}
fn default_lr_final_fraction() -> f64 {
    0.01
}
fn default_lr_milestones() -> Vec<f64> {
    vec![0.6, 0.85]
}
fn default_lr_gamma() -> f64 {
    0.1
}
/// The most iterations a run may have (`[train] iterations`, and every other count of
/// iterations): about 3 years of this CPU's `cpu_small` steps.
pub const MAX_ITERATIONS: usize = 100_000_000;
/// The most epochs a run may have (`[train] epochs`; the paper trains 30).
pub const MAX_EPOCHS: f64 = 100_000.0;

fn default_epochs() -> f64 {
    30.0
}
fn default_warmup() -> f64 {
    1.0
}
fn default_val_every() -> f64 {
    0.25
}
fn default_val_instances() -> usize {
    1000
}
fn default_val_occupancy() -> String {
    "observed".into()
}
fn default_checkpoint_every() -> usize {
    100
}
fn default_shards() -> usize {
    1
}
fn is_one(v: &usize) -> bool {
    *v == 1
}
fn default_workers() -> usize {
    2
}

/// Network presets that `[network] preset = "..."` may name.
pub fn network_preset(name: &str) -> Result<NetworkConfig, ConfigError> {
    Ok(match name {
        "paper" => NetworkConfig::paper(),
        "paper_densefusion" | "paper-densefusion" => NetworkConfig::paper_densefusion(),
        "small" => NetworkConfig::small(),
        "small_densefusion" | "small-densefusion" => NetworkConfig::small_densefusion(),
        "tiny" => NetworkConfig::tiny(),
        other => return Err(ConfigError::UnknownPreset(other.to_string())),
    })
}

/// Keys of `given` absent from `canonical` (what the parsed value serialises back to): the
/// unknown keys, as dotted paths.
fn unknown_keys(given: &toml::Value, canonical: &toml::Value, path: &str, out: &mut Vec<String>) {
    if let (toml::Value::Table(g), toml::Value::Table(c)) = (given, canonical) {
        for (k, v) in g {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            match c.get(k) {
                None => out.push(p),
                Some(cv) => unknown_keys(v, cv, &p, out),
            }
        }
    }
}

/// Parses a network table strictly: `preset = "name"` alone, or a full [`NetworkConfig`].
pub fn parse_network(value: toml::Value) -> Result<NetworkConfig, ConfigError> {
    if let Some(table) = value.as_table()
        && let Some(preset) = table.get("preset")
    {
        if table.len() > 1 {
            return Err(ConfigError::PresetWithKeys);
        }
        let name = preset.as_str().ok_or(ConfigError::PresetNotAString)?;
        return network_preset(name);
    }
    let cfg: NetworkConfig = value.clone().try_into().map_err(ConfigError::Network)?;
    let canonical = toml::Value::try_from(&cfg)?;
    let mut unknown = Vec::new();
    unknown_keys(&value, &canonical, "network", &mut unknown);
    if !unknown.is_empty() {
        return Err(ConfigError::UnknownKeys(unknown));
    }
    cfg.validate()
        .map_err(|e| ConfigError::value(e.to_string()))?;
    Ok(cfg)
}

/// The most points (and model points) per instance a config may ask for (the paper: 1,000):
/// beyond, a batch does not fit in memory.
pub const MAX_POINTS: usize = 20_000;
/// The largest batch a config may ask for (the paper: 16).
pub const MAX_BATCH: usize = 1024;

impl TrainConfig {
    /// Parses a config's text; `origin` names it in messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::parse(text).map_err(|e| e.in_origin(origin))
    }

    /// [`Self::from_toml`] without the origin.
    fn parse(text: &str) -> Result<Self, ConfigError> {
        let mut table: toml::Table = text.parse()?;
        let network = table.remove("network").ok_or(ConfigError::MissingNetwork)?;
        let network = parse_network(network)?;
        // Re-insert the resolved network so the strict parse of the rest sees every section.
        table.insert("network".into(), toml::Value::try_from(&network)?);
        let cfg: Self = toml::Value::Table(table).try_into()?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// As [`Self::from_toml`] with `train.imagenet` set to `weights` (the `--imagenet` flag).
    pub fn from_toml_with_imagenet(
        text: &str,
        origin: &str,
        weights: &Path,
    ) -> Result<Self, ConfigError> {
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::from(e).in_origin(origin))?;
        let train = table
            .entry("train")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let toml::Value::Table(train) = train else {
            return Err(ConfigError::TrainNotATable.in_origin(origin));
        };
        train.insert(
            "imagenet".into(),
            toml::Value::String(weights.to_string_lossy().into_owned()),
        );
        Self::from_toml(&toml::to_string(&table)?, origin)
    }

    /// Reads and parses a config file; relative dataset / models / weights paths are resolved
    /// against the working directory.
    pub fn read(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Checks values a type cannot express.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.check_paths()?;
        self.check_sizes()?;
        self.check_schedule()?;
        self.check_sources()?;
        let t = &self.train;
        if !(1..=t.batch).contains(&t.shards) {
            return Err(ConfigError::value(format!(
                "[train] shards = {}: expected 1..={} (the batch)",
                t.shards, t.batch
            )));
        }
        if t.checkpoint_every == 0 {
            return Err(ConfigError::value(
                "[train] checkpoint_every must be positive",
            ));
        }
        morefusion_inputs::grids::OccupancyCase::from_eval_name(&t.val_occupancy)
            .map_err(|e| ConfigError::value(format!("[train] val_occupancy: {e}")))?;
        Ok(())
    }

    /// Every path is UTF-8.
    fn check_paths(&self) -> Result<(), ConfigError> {
        let (d, t) = (&self.data, &self.train);
        // Every path is stored in the run's config.toml and the checkpoints' headers, which
        // are UTF-8 text.
        let paths = [
            ("[data] dataset", Some(&d.dataset)),
            ("[data] models", d.models.as_ref()),
        ]
        .into_iter()
        .chain([
            ("[train] imagenet", t.imagenet.as_ref()),
            ("[train] init", t.init.as_ref()),
        ])
        .chain(
            d.extra
                .iter()
                .map(|x| ("[[data.extra]] dataset", Some(&x.dataset))),
        );
        for (key, path) in paths {
            if let Some(p) = path
                && p.to_str().is_none()
            {
                return Err(ConfigError::value(format!(
                    "{key} = {}: expected a path that is valid UTF-8 (it is stored in the run's \
                     config.toml and checkpoints)",
                    p.display()
                )));
            }
        }
        Ok(())
    }

    /// Crop, point counts and batch within their bounds.
    fn check_sizes(&self) -> Result<(), ConfigError> {
        let (d, t) = (&self.data, &self.train);
        if d.crop < 16 || d.crop > 1024 {
            return Err(ConfigError::value(format!(
                "[data] crop = {}: expected 16..=1024 pixels",
                d.crop
            )));
        }
        for (key, v) in [("points", d.points), ("model_points", d.model_points)] {
            if !(1..=MAX_POINTS).contains(&v) {
                return Err(ConfigError::value(format!(
                    "[data] {key} = {v}: expected 1..={MAX_POINTS} (the paper: 1000 and 500)"
                )));
            }
        }
        if !(1..=MAX_BATCH).contains(&t.batch) {
            return Err(ConfigError::value(format!(
                "[train] batch = {}: expected 1..={MAX_BATCH} (the paper: 16)",
                t.batch
            )));
        }
        Ok(())
    }

    /// Learning rate, run length, validation interval, warm-up, rate schedule and freezing.
    fn check_schedule(&self) -> Result<(), ConfigError> {
        let t = &self.train;
        if !(t.lr > 0.0 && t.lr.is_finite()) {
            return Err(ConfigError::value(format!(
                "[train] lr = {}: expected a positive number",
                t.lr
            )));
        }
        if t.iterations.is_none() && !(t.epochs > 0.0 && t.epochs.is_finite()) {
            return Err(ConfigError::value(format!(
                "[train] epochs = {}: expected a positive number (or set iterations)",
                t.epochs
            )));
        }
        let bound = |e: morefusion_data::DataError| ConfigError::value(e.to_string());
        morefusion_data::bounds::amount("[train] epochs", t.epochs, 0.0, MAX_EPOCHS)
            .map_err(bound)?;
        if t.iterations == Some(0) {
            return Err(ConfigError::value(
                "[train] iterations = 0: expected a positive number of iterations",
            ));
        }
        if t.val_every == Some(0) {
            return Err(ConfigError::value(
                "[train] val_every = 0: expected a positive number of iterations",
            ));
        }
        for (key, value) in [
            ("[train] iterations", t.iterations),
            ("[train] val_every", t.val_every),
            ("[train] checkpoint_every", Some(t.checkpoint_every)),
            ("[train] lr_warmup_iterations", Some(t.lr_warmup_iterations)),
        ] {
            if let Some(v) = value {
                morefusion_data::bounds::count(key, v as u64, 0..=MAX_ITERATIONS as u64)
                    .map_err(bound)?;
            }
        }
        if !(t.warmup_epochs >= 0.0 && t.warmup_epochs.is_finite()) {
            return Err(ConfigError::value(format!(
                "[train] warmup_epochs = {}: expected a finite number >= 0",
                t.warmup_epochs
            )));
        }
        if !(t.val_every_epochs > 0.0 && t.val_every_epochs.is_finite()) {
            return Err(ConfigError::value(format!(
                "[train] val_every_epochs = {}: expected a finite positive number",
                t.val_every_epochs
            )));
        }
        LrSchedule::validate(t.lr_final_fraction, &t.lr_milestones, t.lr_gamma)?;
        if t.imagenet.is_some() && t.init.is_some() {
            return Err(ConfigError::value(
                "[train] imagenet and init are both set: the init file's weights would replace \
                 the ImageNet ones; give one of them",
            ));
        }
        // Weights from `init` may be pretrained ones (a run started from ImageNet weights).
        if (t.freeze_stem || t.freeze_batch_norm) && t.imagenet.is_none() && t.init.is_none() {
            let keys: Vec<&'static str> = [
                (t.freeze_stem, "train.freeze_stem"),
                (t.freeze_batch_norm, "train.freeze_batch_norm"),
            ]
            .iter()
            .filter(|(on, _)| *on)
            .map(|(_, k)| *k)
            .collect();
            return Err(ConfigError::FreezeWithoutWeights { keys });
        }
        Ok(())
    }

    /// The data's fractions, augmentation and extra sources.
    fn check_sources(&self) -> Result<(), ConfigError> {
        let d = &self.data;
        check_fraction("[data]", "min_in_box", d.min_in_box)?;
        if let Some(a) = &d.augmentation {
            check_augmentation(a)?;
        }
        for (i, x) in d.extra.iter().enumerate() {
            let what = format!("[[data.extra]] {} ({})", i + 1, x.dataset.display());
            check_fraction(&what, "min_in_box", x.min_in_box)?;
            if x.frame_stride == 0 {
                return Err(ConfigError::value(format!(
                    "{what}: frame_stride = 0: expected 1 or more"
                )));
            }
            if x.items == Some(0) {
                return Err(ConfigError::value(format!(
                    "{what}: items = 0: expected a positive number of draws"
                )));
            }
            if x.items.is_some() && x.draw == DrawPolicy::All {
                return Err(ConfigError::value(format!(
                    "{what}: items is for draw = \"with_replacement\" (draw = \"all\" takes \
                     every instance once)"
                )));
            }
        }
        Ok(())
    }

    /// The learning-rate schedule over a run of `total` iterations.
    pub fn lr_schedule(&self, total: usize) -> LrSchedule {
        let t = &self.train;
        LrSchedule {
            peak: t.lr,
            warmup: t.lr_warmup_iterations,
            decay: t.lr_decay,
            final_fraction: t.lr_final_fraction,
            milestones: t.lr_milestones.clone(),
            gamma: t.lr_gamma,
            total,
        }
    }

    /// Sample extraction settings of this experiment (the main dataset's training filters).
    pub fn sample_config(&self) -> SampleConfig {
        self.sample_config_for(self.data.format, self.data.min_points, self.data.min_in_box)
    }

    /// Sample extraction settings for a training source of `format` with these filters (unset:
    /// the format's defaults).
    pub fn sample_config_for(
        &self,
        format: DatasetFormat,
        min_points: Option<usize>,
        min_in_box: Option<f64>,
    ) -> SampleConfig {
        SampleConfig {
            crop: self.data.crop,
            points: self.data.points,
            min_points: min_points.unwrap_or(format.default_min_points()).max(1),
            min_in_box: min_in_box.unwrap_or(format.default_min_in_box()),
            ..SampleConfig::default()
        }
    }

    /// Training augmentation: `[data.augmentation]` over the authors' defaults, off when
    /// `augment = false`.
    pub fn augmentation(&self) -> Augmentation {
        let mut augmentation = self.data.augmentation.clone().unwrap_or_default();
        augmentation.enabled &= self.data.augment;
        augmentation
    }

    /// The config as TOML (stored in checkpoints and run folders).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a config serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
[network]
preset = "tiny"

[data]
dataset = "cy"
crop = 64
points = 100

[train]
batch = 2
iterations = 3
"#;

    #[test]
    fn parses_and_round_trips() {
        let cfg = TrainConfig::from_toml(BASE, "base").unwrap();
        assert_eq!(cfg.data.crop, 64);
        assert_eq!(cfg.train.iterations, Some(3));
        assert_eq!(cfg.train.lr, 1e-4);
        let again = TrainConfig::from_toml(&cfg.to_toml(), "again").unwrap();
        assert_eq!(again.to_toml(), cfg.to_toml());
    }

    #[test]
    fn combined_sources_parse_with_the_authors_filters_per_format() {
        let text = format!(
            "{BASE}\n[[data.extra]]\ndataset = \"ycb\"\nformat = \"ycb_video\"\nframe_stride = 8\n\n\
             [[data.extra]]\ndataset = \"ycb\"\nformat = \"ycb_video\"\nsplit = \"trainsyn\"\n\
             draw = \"with_replacement\"\n"
        );
        let cfg = TrainConfig::from_toml(&text, "x").unwrap();
        assert_eq!(cfg.data.extra.len(), 2);
        assert_eq!(cfg.data.extra[0].frame_stride, 8);
        assert_eq!(cfg.data.extra[0].split, "train");
        assert_eq!(cfg.data.extra[1].draw, DrawPolicy::WithReplacement);
        // Cluttered YCB keeps every instance with a point and has no box filter; YCB-Video
        // and BOP keep 50 points and half of them in the box (notes §2.1).
        let main = cfg.sample_config();
        assert_eq!((main.min_points, main.min_in_box), (1, 0.0));
        let x = &cfg.data.extra[0];
        let ycb = cfg.sample_config_for(DatasetFormat::YcbVideo, x.min_points, x.min_in_box);
        assert_eq!((ycb.min_points, ycb.min_in_box), (50, 0.5));
        let own = cfg.sample_config_for(DatasetFormat::Bop, Some(10), Some(0.25));
        assert_eq!((own.min_points, own.min_in_box), (10, 0.25));
        let again = TrainConfig::from_toml(&cfg.to_toml(), "again").unwrap();
        assert_eq!(again.data.extra, cfg.data.extra);
        // An old run's explicit 50 stays 50.
        let old = TrainConfig::from_toml(
            &BASE.replace("points = 100", "points = 100\nmin_points = 50"),
            "x",
        )
        .unwrap();
        assert_eq!(old.sample_config().min_points, 50);
        for (bad, key) in [
            ("frame_stride = 8", "frame_stride = 0"),
            ("frame_stride = 8", "frame_stride = 8\nmin_in_box = 1.5"),
            ("frame_stride = 8", "frame_stride = 8\nitems = 5"),
            ("frame_stride = 8", "frame_stride = 8\nstride = 2"),
        ] {
            let e = TrainConfig::from_toml(&text.replacen(bad, key, 1), "x")
                .unwrap_err()
                .to_string();
            let name = key.lines().last().unwrap().split(' ').next().unwrap();
            assert!(e.contains(name), "{key}: {e}");
        }
    }

    #[test]
    fn augmentation_table_overrides_the_authors_settings_key_by_key() {
        // Unset: the authors' settings (notes §2.3), and nothing written back.
        let cfg = TrainConfig::from_toml(BASE, "x").unwrap();
        assert_eq!(cfg.augmentation(), Augmentation::default());
        assert!(!cfg.to_toml().contains("augmentation"));
        let text =
            format!("{BASE}\n[data.augmentation]\nresize = [0.5, 1.0]\nblur_sigma = [0.0, 0.5]\n");
        let cfg = TrainConfig::from_toml(&text, "x").unwrap();
        let a = cfg.augmentation();
        assert_eq!((a.resize, a.blur_sigma), ([0.5, 1.0], [0.0, 0.5]));
        assert_eq!(
            Augmentation {
                resize: [0.25, 1.0],
                blur_sigma: [0.0, 1.0],
                ..a.clone()
            },
            Augmentation::default()
        );
        let again = TrainConfig::from_toml(&cfg.to_toml(), "again").unwrap();
        assert_eq!(again.augmentation(), a);
        // `augment = false` wins over the table.
        let off = TrainConfig::from_toml(
            &text.replace("points = 100", "points = 100\naugment = false"),
            "x",
        )
        .unwrap();
        assert!(!off.augmentation().enabled);
        for (bad, key) in [
            ("resize = [0.9, 0.5]", "resize"),
            ("resize = [0.0, 1.0]", "resize"),
            ("resize = [0.5, 1.5]", "resize"),
            ("blur_sigma = [1.0, 0.5]", "blur_sigma"),
            ("truncate = 1.5", "truncate"),
            ("point_noise = -0.001", "point_noise"),
            // The third probe: 1 m of point noise panicked in the network.
            (
                "point_noise = 1.0",
                "point_noise = 1: expected metres in 0..=0.1",
            ),
            ("resise = [0.5, 1.0]", "resise"),
        ] {
            let text = format!("{BASE}\n[data.augmentation]\n{bad}\n");
            let e = TrainConfig::from_toml(&text, "x").unwrap_err().to_string();
            assert!(e.contains(key), "{bad}: {e}");
        }
    }

    #[test]
    fn unknown_keys_and_wrong_types_are_errors_that_name_them() {
        let e = TrainConfig::from_toml(&BASE.replace("crop = 64", "crop = 64\ncorp = 3"), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("corp"), "{e}");
        let e = TrainConfig::from_toml(&BASE.replace("crop = 64", "crop = \"big\""), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("crop"), "{e}");
        let e = TrainConfig::from_toml(&BASE.replace("batch = 2", "bacth = 2"), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bacth"), "{e}");
        let e = TrainConfig::from_toml(&BASE.replace("\"tiny\"", "\"huge\""), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("huge"), "{e}");
        // Inside an inline network table too.
        let inline = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/network-tiny.toml"),
        )
        .unwrap();
        let text = BASE.replace(
            "[network]\npreset = \"tiny\"",
            &format!("[network]\n{}", inline.replace("[pixel", "[network.pixel")),
        );
        TrainConfig::from_toml(&text, "inline").unwrap();
        let bad = text.replace("grid = 32", "grid = 32\ngird = 1");
        let e = TrainConfig::from_toml(&bad, "x").unwrap_err().to_string();
        assert!(e.contains("network.gird"), "{e}");
        let e = TrainConfig::from_toml(&BASE.replace("batch = 2", "batch = 0"), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("batch"), "{e}");
        let e = TrainConfig::from_toml(
            &BASE.replace("batch = 2", "batch = 2\nlr_decay = \"cos\""),
            "x",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("lr_decay"), "{e}");
    }

    #[test]
    fn freezing_without_imagenet_weights_is_refused_naming_the_keys() {
        let frozen = BASE.replace(
            "batch = 2",
            "batch = 2\nfreeze_stem = true\nfreeze_batch_norm = true",
        );
        let e = TrainConfig::from_toml(&frozen, "x").unwrap_err();
        assert!(
            matches!(e.content(), ConfigError::FreezeWithoutWeights { keys }
                if keys == &["train.freeze_stem", "train.freeze_batch_norm"]),
            "{e:?}"
        );
        let e = e.to_string();
        assert!(
            e.starts_with("x: train.freeze_stem and train.freeze_batch_norm = true"),
            "{e}"
        );
        assert!(e.contains("train.imagenet"), "{e}");
        let e = TrainConfig::from_toml(
            &BASE.replace("batch = 2", "batch = 2\nfreeze_batch_norm = true"),
            "x",
        )
        .unwrap_err();
        assert!(
            matches!(e.content(), ConfigError::FreezeWithoutWeights { keys }
                if keys == &["train.freeze_batch_norm"]),
            "{e:?}"
        );
        let e = e.to_string();
        assert!(
            e.contains("train.freeze_batch_norm") && !e.contains("freeze_stem"),
            "{e}"
        );
        // With weights named, freezing is the authors' setting and is accepted.
        let with = frozen.replace("batch = 2", "batch = 2\nimagenet = \"resnet18.pth\"");
        let cfg = TrainConfig::from_toml(&with, "x").unwrap();
        assert!(cfg.train.freeze_stem && cfg.train.freeze_batch_norm);
        // ... and so is the same config with the weights given as `--imagenet`.
        let cfg = TrainConfig::from_toml_with_imagenet(&frozen, "x", Path::new("w.pth")).unwrap();
        assert_eq!(cfg.train.imagenet.as_deref(), Some(Path::new("w.pth")));
    }

    #[test]
    fn every_shipped_config_parses() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        for name in [
            "cluttered_ycb.toml",
            "cluttered_ycb_combined.toml",
            "cpu_small.toml",
            "cpu_small_densefusion.toml",
            "test_tiny.toml",
        ] {
            let cfg = TrainConfig::read(&dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            if name == "cluttered_ycb_combined.toml" {
                let strides: Vec<usize> = cfg.data.extra.iter().map(|x| x.frame_stride).collect();
                assert_eq!(strides, [8, 1]);
                assert_eq!(cfg.data.extra[1].draw, DrawPolicy::WithReplacement);
            }
        }
    }
}
