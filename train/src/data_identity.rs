//! What a run was trained and validated on, as one line stored in its checkpoints: each
//! training source's instance count (and draws), the validation split's name and instance
//! count, and a checksum of each generated dataset's `dataset.json` (which records the
//! generator settings, seed, scene count and object models). Paths are left out, so that the
//! same data reached by another spelling is the same identity. `train --resume` compares it
//! with the data it finds: a dataset regenerated with other settings is not mixed into a run,
//! nor its best checkpoint chosen across two validation sets.

use std::path::Path;

use crate::config::{DrawPolicy, TrainConfig};
use crate::training_set::TrainingSet;

/// The identity line of `cfg`'s data: the training set `train` (every source) and `val`
/// instances of the validation split.
pub fn data_identity(cfg: &TrainConfig, train: &TrainingSet, val: usize) -> String {
    let sources: Vec<String> = train
        .parts()
        .iter()
        .map(|p| match p.draw {
            DrawPolicy::All => format!("{} instances", p.items),
            DrawPolicy::WithReplacement => {
                format!("{} draws of {} instances", p.items, p.dataset.targets())
            }
        })
        .collect();
    let mut folders: Vec<&Path> = vec![cfg.data.dataset.as_path()];
    folders.extend(cfg.data.extra.iter().map(|x| x.dataset.as_path()));
    let sums: Vec<String> = folders
        .iter()
        .map(|f| match std::fs::read(f.join("dataset.json")) {
            Ok(bytes) => format!("{:016x}", xxhash_rust::xxh3::xxh3_64(&bytes)),
            Err(_) => "-".into(),
        })
        .collect();
    format!(
        "train {}: {}; val {}: {val} instances; dataset.json xxh3 {}",
        cfg.data.train_split,
        sources.join(" + "),
        cfg.data.val_split,
        sums.join(" + ")
    )
}
