//! Burn [`Dataset`] and [`Batcher`] of pose samples: frames are read, samples extracted
//! (augmented and with a random occupancy case in training, a named case in evaluation) and
//! flattened in the data loader's worker threads; the batcher only stacks.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::{Dataset, DatasetError};
use burn::tensor::Device;
use morefusion_data::error::DataError;
use morefusion_data::format::FrameMeta;
use morefusion_data::format::scene_seed;
use morefusion_data::frame::{Frame, SplitName};
use morefusion_data::models::ModelSet;
use morefusion_inputs::augment::Augmentation;
use morefusion_inputs::grids::{OccupancyCase, occupancy_input};
use morefusion_inputs::sample::{Extracted, Mode, SampleConfig, extract_sample};
use morefusion_model::input::{FlatSample, PoseBatch};

pub use crate::source::FrameSource;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A frame of a source: `(scene, frame)` or an index into the YCB-Video id list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FrameKey {
    Cluttered(u32, u32),
    YcbVideo(usize),
    Bop(u32, u32),
}

/// How items are drawn.
#[derive(Debug, Clone)]
pub enum DrawMode {
    /// Augmentation, a uniformly random training occupancy case, random model points.
    Train {
        /// The augmentation settings.
        augmentation: Augmentation,
    },
    /// No augmentation, the given case, deterministic points.
    Eval {
        /// The occupancy case of every item.
        case: OccupancyCase,
    },
}

/// Settings of a [`SampleDataset`].
#[derive(Debug, Clone)]
pub struct DatasetConfig {
    /// How one instance becomes a network input (crop, points, grid, filters).
    pub sample: SampleConfig,
    /// Model points per item for the loss (notes §2.4: 500).
    pub model_points: usize,
    /// Classes to keep (empty = all).
    pub classes: Vec<u32>,
    /// Seed of the per-item sampling and augmentation streams.
    pub seed: u64,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            sample: SampleConfig::default(),
            model_points: 500,
            classes: Vec::new(),
            seed: 0,
        }
    }
}

/// Instances of a split as a Burn dataset of flattened samples.
pub struct SampleDataset {
    source: FrameSource,
    models: Arc<ModelSet>,
    cfg: DatasetConfig,
    mode: DrawMode,
    /// (frame, instance index) of every candidate target.
    index: Vec<(FrameKey, usize)>,
    /// Class id and visibility (NaN when unknown) of every candidate target.
    targets: Vec<(u32, f64)>,
    /// Training epoch, mixed into each item's random stream (set by the trainer).
    epoch: AtomicU64,
}

/// How many following items a training draw tries when an instance is skipped (too few points).
const SKIP_RETRIES: usize = 16;

impl SampleDataset {
    /// Indexes the candidate targets of a split: objects (class > 0) with some visibility, of the
    /// selected classes, that have a model.
    pub fn new(
        source: FrameSource,
        split: SplitName,
        models: Arc<ModelSet>,
        cfg: DatasetConfig,
        mode: DrawMode,
    ) -> Result<Self, DataError> {
        Self::build(source, split, None, models, cfg, mode)
    }

    /// As [`Self::new`] over the frames of `list` only (a generated dataset's split thinned by
    /// [`crate::source::FrameList::every`] or [`crate::source::FrameList::image_stride`]).
    pub fn from_list(
        list: crate::source::FrameList,
        models: Arc<ModelSet>,
        cfg: DatasetConfig,
        mode: DrawMode,
    ) -> Result<Self, DataError> {
        let allowed = list.ids.iter().copied().collect();
        Self::build(list.source, list.split, Some(allowed), models, cfg, mode)
    }

    fn build(
        source: FrameSource,
        split: SplitName,
        allowed: Option<std::collections::HashSet<(u32, u32)>>,
        models: Arc<ModelSet>,
        cfg: DatasetConfig,
        mode: DrawMode,
    ) -> Result<Self, DataError> {
        let keep = |class_id: u32| {
            class_id > 0
                && models.get(class_id).is_some()
                && (cfg.classes.is_empty() || cfg.classes.contains(&class_id))
        };
        let mut index = Vec::new();
        let mut targets = Vec::new();
        match &source {
            FrameSource::Cluttered(ds) => {
                ds.check_models(&models)?;
                let unmodelled: Vec<String> = ds
                    .info
                    .classes
                    .iter()
                    .filter(|c| models.get(c.id).is_none())
                    .filter(|c| cfg.classes.is_empty() || cfg.classes.contains(&c.id))
                    .map(|c| format!("{} ({})", c.id, c.name))
                    .collect();
                if !unmodelled.is_empty() {
                    return Err(DataError::format(
                        &ds.root,
                        format!(
                            "classes {} of the dataset have no object model among the models \
                             given (pass the models the dataset was generated with, --models)",
                            unmodelled.join(", ")
                        ),
                    ));
                }
                for (s, f) in ds.frames(split)? {
                    if allowed.as_ref().is_some_and(|a| !a.contains(&(s, f))) {
                        continue;
                    }
                    let dir = morefusion_data::format::scene_dir(&ds.root, s);
                    let meta_path = morefusion_data::format::frame_file(&dir, f, "meta.json");
                    let meta = FrameMeta::read(&meta_path)?;
                    ds.check_meta(&meta, &meta_path)?;
                    for (k, inst) in meta.instances.iter().enumerate() {
                        if keep(inst.class_id) && inst.visibility > 0.0 {
                            index.push((FrameKey::Cluttered(s, f), k));
                            targets.push((inst.class_id, inst.visibility));
                        }
                    }
                }
            }
            FrameSource::YcbVideo(ds, ids) => {
                for (i, id) in ids.iter().enumerate() {
                    let meta = morefusion_data::ycb_video::YcbVideoMeta::read(
                        &ds.prefix(id).with_file_name(format!(
                            "{}-meta.mat",
                            id.rsplit('/').next().unwrap_or(id)
                        )),
                    )?;
                    for (k, &c) in meta.class_ids.iter().enumerate() {
                        if keep(c) {
                            index.push((FrameKey::YcbVideo(i), k));
                            targets.push((c, f64::NAN));
                        }
                    }
                }
            }
            FrameSource::Bop(ds, ids) => {
                for &(s, im) in ids {
                    for (k, (c, vis)) in ds.instance_classes(s, im)?.into_iter().enumerate() {
                        // `visib_fract` 0: not in view; unknown visibility is kept.
                        if keep(c) && vis.is_none_or(|v| v > 0.0) {
                            index.push((FrameKey::Bop(s, im), k));
                            targets.push((c, vis.unwrap_or(f64::NAN)));
                        }
                    }
                }
            }
        }
        if index.is_empty() {
            return Err(DataError::invalid("the dataset split has no target instances (no frames, or no visible objects of the chosen classes)".to_string()));
        }
        Ok(Self {
            source,
            models,
            cfg,
            mode,
            index,
            targets,
            epoch: AtomicU64::new(0),
        })
    }

    /// Class id of target `index`.
    pub fn target_class(&self, index: usize) -> u32 {
        self.targets[index % self.targets.len()].0
    }

    /// Visibility of target `index` (NaN when the dataset does not store it).
    pub fn target_visibility(&self, index: usize) -> f64 {
        self.targets[index % self.targets.len()].1
    }

    /// Sets the epoch mixed into the training random streams.
    pub fn set_epoch(&self, epoch: u64) {
        self.epoch.store(epoch, Ordering::Relaxed);
    }

    fn read(&self, key: FrameKey) -> Result<Frame, DataError> {
        match (&self.source, key) {
            (FrameSource::Cluttered(ds), FrameKey::Cluttered(s, f)) => ds.read_frame(s, f),
            (FrameSource::YcbVideo(ds, ids), FrameKey::YcbVideo(i)) => ds.read_frame(&ids[i], None),
            (FrameSource::Bop(ds, _), FrameKey::Bop(s, im)) => ds.read_frame(s, im),
            _ => unreachable!("keys come from their own source"),
        }
    }

    /// Number of candidate targets.
    pub fn targets(&self) -> usize {
        self.index.len()
    }

    /// The flattened item `index`, or why it could not be made.
    pub fn item(&self, index: usize) -> Result<FlatSample, DataError> {
        self.item_with_stream(index, index as u64)
    }

    /// Item `index` with the random stream `stream` (augmentation, points, occupancy case):
    /// [`Self::item`] uses the index itself; draws with replacement give each draw its own.
    pub fn item_with_stream(&self, index: usize, stream: u64) -> Result<FlatSample, DataError> {
        let seed = scene_seed(
            self.cfg.seed
                ^ self
                    .epoch
                    .load(Ordering::Relaxed)
                    .wrapping_mul(0xA24B_AED4_963E_E407)
                ^ (stream >> 32).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            stream as u32,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let tries = match self.mode {
            DrawMode::Train { .. } => SKIP_RETRIES,
            DrawMode::Eval { .. } => 1,
        };
        let mut why = String::new();
        for t in 0..tries {
            let (key, k) = self.index[(index + t) % self.index.len()];
            let frame = self.read(key)?;
            let cloud = frame.cloud();
            let mode = match &self.mode {
                DrawMode::Train { augmentation } => Mode::Train {
                    rng: &mut rng,
                    augmentation,
                },
                DrawMode::Eval { .. } => Mode::Eval,
            };
            let sample =
                match extract_sample(&frame, &cloud, k, &self.models, &self.cfg.sample, mode)? {
                    Extracted::Sample(s) => s,
                    Extracted::Skipped(reason) => {
                        why = reason;
                        continue;
                    }
                };
            let case = match &self.mode {
                DrawMode::Train { .. } => {
                    OccupancyCase::TRAINING[rng.random_range(0..OccupancyCase::TRAINING.len())]
                }
                DrawMode::Eval { case } => *case,
            };
            let case = if case.needs_full() && sample.full.is_none() {
                OccupancyCase::EmptyNontarget
            } else {
                case
            };
            let occ = occupancy_input(&sample.observed, sample.full.as_ref(), case, &mut rng)?;
            let model = self.models.require(sample.class_id)?;
            let m = self.cfg.model_points;
            let pts = &model.points;
            let chosen: Vec<[f32; 3]> = (0..m)
                .map(|i| {
                    let j = match self.mode {
                        DrawMode::Train { .. } => rng.random_range(0..pts.len()),
                        DrawMode::Eval { .. } => (i * pts.len()) / m.max(1),
                    };
                    [pts[j].x, pts[j].y, pts[j].z]
                })
                .collect();
            return Ok(morefusion_predict::flat_sample(
                &sample,
                [&occ.self_, &occ.other, &occ.free],
                &chosen,
                model.class.symmetric,
            ));
        }
        Err(DataError::invalid(format!(
            "item {index}: no usable instance in {tries} tries (last: {why})"
        )))
    }
}

impl Dataset<FlatSample> for SampleDataset {
    fn get(&self, index: usize) -> Result<FlatSample, DatasetError> {
        self.item(index).map_err(DatasetError::new)
    }

    fn len(&self) -> usize {
        self.index.len()
    }
}

/// Stacks flattened samples into a [`PoseBatch`].
#[derive(Debug, Clone)]
pub struct PoseBatcher {
    /// Crop side, pixels.
    pub crop: usize,
    /// Voxel grid side, voxels.
    pub grid: usize,
}

impl Batcher<FlatSample, PoseBatch> for PoseBatcher {
    fn batch(&self, items: Vec<FlatSample>, device: &Device) -> PoseBatch {
        // Items come from SampleDataset, whose shapes are fixed by its config.
        PoseBatch::stack(&items, self.crop, self.grid, device)
            .expect("items of one dataset share their shapes")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::data::dataloader::DataLoaderBuilder;
    use morefusion_data::frame::ClutteredYcb;
    use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};

    #[test]
    fn worker_threads_deliver_batches_of_the_right_shapes() {
        let tmp = tempfile::tempdir().unwrap();
        let models = Arc::new(ModelSet::procedural());
        let gen_cfg = GeneratorConfig {
            frames: 2,
            ..GeneratorConfig::default()
        };
        generate(
            &models,
            &gen_cfg,
            &GenerateOptions {
                out: tmp.path().into(),
                scenes: 1,
                seed: 2,
                jobs: 0,
            },
            &|_, _, _| {},
        )
        .unwrap();
        let ds = ClutteredYcb::open(tmp.path()).unwrap();
        let cfg = DatasetConfig {
            sample: SampleConfig {
                crop: 64,
                points: 100,
                ..SampleConfig::default()
            },
            model_points: 50,
            ..Default::default()
        };
        let train = SampleDataset::new(
            FrameSource::Cluttered(Box::new(ds.clone())),
            SplitName::All,
            models.clone(),
            cfg.clone(),
            DrawMode::Train {
                augmentation: Augmentation::default(),
            },
        )
        .unwrap();
        assert!(train.len() >= 4);
        // Same epoch, same item; another epoch, another draw.
        let a = train.item(0).unwrap();
        assert_eq!(a.points, train.item(0).unwrap().points);
        train.set_epoch(1);
        assert_ne!(a.points, train.item(0).unwrap().points);
        let device = Device::flex();
        let loader = DataLoaderBuilder::new(PoseBatcher { crop: 64, grid: 32 })
            .batch_size(4)
            .shuffle(0)
            .num_workers(2)
            .set_device(device)
            .build(train);
        let batch = loader.iter().next().expect("a batch").expect("no error");
        assert_eq!(batch.rgb.dims(), [4, 3, 64, 64]);
        assert_eq!(batch.pixels.dims(), [4, 100]);
        assert_eq!(batch.points.dims(), [4, 100, 3]);
        assert_eq!(batch.occupancy.dims(), [4, 4, 32, 32, 32]);
        assert_eq!(batch.model_points.dims(), [4, 50, 3]);
        // The four occupancy channels partition every voxel.
        let total: f32 = batch.occupancy.clone().sum().into_scalar();
        assert_eq!(total, (4 * 32 * 32 * 32) as f32);
        // Evaluation items are deterministic.
        let eval = SampleDataset::new(
            FrameSource::Cluttered(Box::new(ds)),
            SplitName::All,
            models,
            cfg,
            DrawMode::Eval {
                case: OccupancyCase::EmptyNontarget,
            },
        )
        .unwrap();
        assert_eq!(eval.item(1).unwrap().pixels, eval.item(1).unwrap().pixels);
    }
}
