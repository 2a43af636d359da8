//! The training set of an experiment: the main dataset's train split, optionally combined with
//! further sources as in the paper's §4.2 ("we trained models using combined dataset of
//! Cluttered-YCB and YCB-Video dataset"; notes §2.1: YCB-Video `trainreal` every 8th frame,
//! the synthetic YCB-Video frames drawn with replacement as often as there are real training
//! instances, all of Cluttered YCB's train split; both YCB-Video parts keep instances with at
//! least 50 valid points and half of them inside their box).
//!
//! The parts are laid end to end: index `i` of an epoch belongs to the part whose range holds
//! it. A part drawn `all` maps its range onto its instances one to one; a part drawn
//! `with_replacement` maps each index to a uniformly random instance, redrawn every epoch.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use morefusion_data::error::DataError;
use morefusion_data::format::scene_seed;
use morefusion_data::models::ModelSet;
use morefusion_model::input::FlatSample;

use crate::config::{DatasetFormat, DrawPolicy, TrainConfig};
use crate::data::{DatasetConfig, DrawMode, SampleDataset};
use crate::error::TrainError;
use crate::source::open_split;

/// One source of the training set.
pub struct Part {
    /// What it is, for messages: `dataset (split[, every n-th image])`.
    pub name: String,
    /// Its samples.
    pub dataset: SampleDataset,
    /// How an epoch draws from it.
    pub draw: DrawPolicy,
    /// Items per epoch: the instance count (`all`) or the draws (`with_replacement`).
    pub items: usize,
}

/// The training parts laid end to end, as one indexable set.
pub struct TrainingSet {
    parts: Vec<Part>,
    /// Start index of each part.
    offsets: Vec<usize>,
    seed: u64,
    epoch: AtomicU64,
}

impl TrainingSet {
    /// A set of `parts`; `items` of a `with_replacement` part given as `None` becomes the item
    /// count of the part before it (the authors' synthetic frames: as many as the real ones).
    pub fn new(
        parts: Vec<(String, SampleDataset, DrawPolicy, Option<usize>)>,
        seed: u64,
    ) -> Result<Self, TrainError> {
        let mut out: Vec<Part> = Vec::new();
        for (name, dataset, draw, items) in parts {
            let items = match draw {
                DrawPolicy::All => dataset.targets(),
                DrawPolicy::WithReplacement => match (items, out.last()) {
                    (Some(n), _) => n,
                    (None, Some(prev)) => prev.items,
                    (None, None) => dataset.targets(),
                },
            };
            out.push(Part {
                name,
                dataset,
                draw,
                items,
            });
        }
        if out.is_empty() {
            return Err(TrainError::NoParts);
        }
        let mut offsets = Vec::with_capacity(out.len());
        let mut total = 0;
        for p in &out {
            offsets.push(total);
            total += p.items;
        }
        Ok(Self {
            parts: out,
            offsets,
            seed,
            epoch: AtomicU64::new(0),
        })
    }

    /// Opens the experiment's training set: the main dataset's train split, then each
    /// `[[data.extra]]` source in order, each with its own filters.
    pub fn open(
        cfg: &TrainConfig,
        models: &Arc<ModelSet>,
        mode: &DrawMode,
    ) -> Result<Self, TrainError> {
        let ds_cfg = |sample| DatasetConfig {
            sample,
            model_points: cfg.data.model_points,
            classes: cfg.data.classes.clone(),
            seed: cfg.train.seed,
        };
        let mut parts = Vec::new();
        let main = open_split(cfg.data.format, &cfg.data.dataset, &cfg.data.train_split)?;
        let name = format!("{} ({})", cfg.data.dataset.display(), cfg.data.train_split);
        let ds = SampleDataset::from_list(
            main,
            models.clone(),
            ds_cfg(cfg.sample_config()),
            mode.clone(),
        )
        .map_err(|error| TrainError::Source {
            what: name.clone(),
            error,
        })?;
        parts.push((name, ds, DrawPolicy::All, None));
        for (i, x) in cfg.data.extra.iter().enumerate() {
            let what = format!("[[data.extra]] {} ({})", i + 1, x.dataset.display());
            let format = match x.format {
                Some(f) => f,
                None => DatasetFormat::detect(&x.dataset)
                    .ok_or_else(|| TrainError::UnknownLayout { what: what.clone() })?,
            };
            let source = |error| TrainError::Source {
                what: what.clone(),
                error,
            };
            let list = open_split(format, &x.dataset, &x.split)
                .map_err(source)?
                .image_stride(x.frame_stride);
            let name = format!(
                "{} ({}{})",
                x.dataset.display(),
                x.split,
                if x.frame_stride > 1 {
                    format!(", every {}th image", x.frame_stride)
                } else {
                    String::new()
                }
            );
            let sample = cfg.sample_config_for(format, x.min_points, x.min_in_box);
            let ds = SampleDataset::from_list(list, models.clone(), ds_cfg(sample), mode.clone())
                .map_err(source)?;
            parts.push((name, ds, x.draw, x.items));
        }
        Self::new(parts, cfg.train.seed)
    }

    /// Items per epoch, all parts together.
    pub fn len(&self) -> usize {
        self.offsets.last().copied().unwrap_or(0) + self.parts.last().map_or(0, |p| p.items)
    }

    /// Whether an epoch has no items.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The sources, main split first.
    pub fn parts(&self) -> &[Part] {
        &self.parts
    }

    /// Sets the epoch mixed into every random stream (the parts' and the redraws').
    pub fn set_epoch(&self, epoch: u64) {
        self.epoch.store(epoch, Ordering::Relaxed);
        for p in &self.parts {
            p.dataset.set_epoch(epoch);
        }
    }

    /// The part and the instance of that part behind item `index` in the current epoch.
    pub fn locate(&self, index: usize) -> (usize, usize) {
        let index = index % self.len().max(1);
        let k = self.offsets.partition_point(|&o| o <= index) - 1;
        let local = index - self.offsets[k];
        let part = &self.parts[k];
        let instance = match part.draw {
            DrawPolicy::All => local,
            DrawPolicy::WithReplacement => {
                let epoch = self.epoch.load(Ordering::Relaxed);
                let h = scene_seed(
                    self.seed ^ epoch.wrapping_mul(0xD6E8_FEB8_6659_FD93) ^ (k as u64) << 56,
                    local as u32,
                );
                (h % part.dataset.targets() as u64) as usize
            }
        };
        (k, instance)
    }

    /// The flattened item `index` (drawn as its part says).
    pub fn item(&self, index: usize) -> Result<FlatSample, DataError> {
        let (k, instance) = self.locate(index);
        let part = &self.parts[k];
        match part.draw {
            DrawPolicy::All => part.dataset.item(instance),
            // Each draw its own augmentation stream, even when an instance is drawn twice.
            DrawPolicy::WithReplacement => part
                .dataset
                .item_with_stream(instance, (1u64 << 32) | index as u64),
        }
    }

    /// One line per part: name, draw and items per epoch.
    pub fn describe(&self) -> Vec<String> {
        self.parts
            .iter()
            .map(|p| match p.draw {
                DrawPolicy::All => format!("{}: {} instances", p.name, p.items),
                DrawPolicy::WithReplacement => format!(
                    "{}: {} draws with replacement from {} instances",
                    p.name,
                    p.items,
                    p.dataset.targets()
                ),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::open_split;
    use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};
    use morefusion_inputs::augment::Augmentation;
    use morefusion_inputs::sample::SampleConfig;

    fn dataset(dir: &std::path::Path, scenes: u32, frames: u32, seed: u64) {
        let cfg = GeneratorConfig {
            frames,
            ..GeneratorConfig::default()
        };
        generate(
            &ModelSet::procedural(),
            &cfg,
            &GenerateOptions {
                out: dir.into(),
                scenes,
                seed,
                jobs: 0,
            },
            &|_, _, _| {},
        )
        .unwrap();
    }

    fn cfg() -> DatasetConfig {
        DatasetConfig {
            sample: SampleConfig {
                crop: 32,
                points: 20,
                min_points: 1,
                full_grids: false,
                ..SampleConfig::default()
            },
            model_points: 10,
            ..Default::default()
        }
    }

    fn train_mode() -> DrawMode {
        DrawMode::Train {
            augmentation: Augmentation {
                enabled: false,
                ..Augmentation::default()
            },
        }
    }

    #[test]
    fn image_stride_keeps_every_nth_image_of_each_scene_from_its_first() {
        let tmp = tempfile::tempdir().unwrap();
        dataset(tmp.path(), 2, 5, 1);
        let list = open_split(DatasetFormat::ClutteredYcb, tmp.path(), "all").unwrap();
        assert_eq!(list.len(), 10);
        let kept = list.clone().image_stride(2);
        // Frames 0..5 of each scene: 0, 2, 4 kept.
        let images: Vec<u32> = kept.ids.iter().map(|&(_, i)| i).collect();
        assert_eq!(images, vec![0, 2, 4, 0, 2, 4]);
        assert_eq!(list.clone().image_stride(8).len(), 2);
        assert_eq!(list.clone().image_stride(1).len(), 10);
        // The sample dataset over the thinned list indexes only those frames' instances.
        let models = Arc::new(ModelSet::procedural());
        let all =
            SampleDataset::from_list(list.clone(), models.clone(), cfg(), train_mode()).unwrap();
        let thinned =
            SampleDataset::from_list(list.image_stride(5), models, cfg(), train_mode()).unwrap();
        assert!(
            thinned.targets() > 0 && thinned.targets() * 3 < all.targets(),
            "{} of {}",
            thinned.targets(),
            all.targets()
        );
    }

    #[test]
    fn parts_are_drawn_in_their_proportions_and_with_replacement_redraws_each_epoch() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        dataset(a.path(), 1, 3, 2);
        dataset(b.path(), 1, 2, 3);
        let models = Arc::new(ModelSet::procedural());
        let open = |dir: &std::path::Path| {
            let list = open_split(DatasetFormat::ClutteredYcb, dir, "all").unwrap();
            SampleDataset::from_list(list, models.clone(), cfg(), train_mode()).unwrap()
        };
        let (na, nb) = (open(a.path()).targets(), open(b.path()).targets());
        let set = TrainingSet::new(
            vec![
                ("a".into(), open(a.path()), DrawPolicy::All, None),
                // As many draws as the part before: the authors' synthetic YCB-Video.
                (
                    "b".into(),
                    open(b.path()),
                    DrawPolicy::WithReplacement,
                    None,
                ),
                (
                    "b again".into(),
                    open(b.path()),
                    DrawPolicy::WithReplacement,
                    Some(7),
                ),
            ],
            0,
        )
        .unwrap();
        assert_eq!(set.len(), na + na + 7);
        let parts: Vec<usize> = (0..set.len()).map(|i| set.locate(i).0).collect();
        assert_eq!(parts.iter().filter(|&&k| k == 0).count(), na);
        assert_eq!(parts.iter().filter(|&&k| k == 1).count(), na);
        assert_eq!(parts.iter().filter(|&&k| k == 2).count(), 7);
        // `all`: each instance of part a once, in order.
        let a_instances: Vec<usize> = (0..na).map(|i| set.locate(i).1).collect();
        assert_eq!(a_instances, (0..na).collect::<Vec<_>>());
        // With replacement: in range, some instance drawn twice when there are more draws
        // than instances, and another draw in another epoch.
        let draws =
            |set: &TrainingSet| -> Vec<usize> { (na..2 * na).map(|i| set.locate(i).1).collect() };
        let first = draws(&set);
        assert!(first.iter().all(|&j| j < nb), "{first:?} of {nb}");
        if na > nb {
            let mut d = first.clone();
            d.sort();
            d.dedup();
            assert!(d.len() < first.len());
        }
        set.set_epoch(1);
        assert_ne!(first, draws(&set));
        // Item `na` is part b's drawn instance, with its own stream.
        let (k, j) = set.locate(na);
        assert_eq!(k, 1);
        let b_ds = open(b.path());
        b_ds.set_epoch(1);
        let direct = b_ds.item_with_stream(j, (1u64 << 32) | na as u64).unwrap();
        let item = set.item(na).unwrap();
        assert_eq!(item.translation, direct.translation);
        assert_eq!(item.pixels, direct.pixels);
        // Two draws of one instance get different random streams (point sampling).
        let (k1, j1) = set.locate(na);
        let later = (na + 1..2 * na).find(|&i| set.locate(i) == (k1, j1));
        if let Some(i) = later {
            assert_ne!(set.item(na).unwrap().pixels, set.item(i).unwrap().pixels);
        }
    }
}
