//! `morefusion-train`: training, validation, evaluation and network files.
//!
//! - [`config`]: the experiment TOML (strict parsing).
//! - [`data`]: Burn datasets of pose samples and their batcher.
//! - [`source`]: opening a dataset split.
//! - [`data_parallel`]: one step's gradients with the batch split over several devices.
//! - [`lr_schedule`]: learning-rate warm-up and decay.
//! - [`training_set`]: the training split combined with further sources (paper §4.2).
//! - [`trainer`]: the training loop, validation and resumable checkpoints.
//! - [`checkpoint`]: checkpoint / exported-model files.
//! - [`predict`]: single-view inference over a frame.

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod data_parallel;
pub mod evaluate;
pub mod lr_schedule;
pub mod predict;
pub mod source;
pub mod trainer;
pub mod training_set;
