//! `morefusion-train`: training, validation, evaluation and network files (single-view inference: `morefusion-predict`).
//!
//! - [`config`]: the experiment TOML (strict parsing); [`error`]: its errors.
//! - [`data`]: Burn datasets of pose samples and their batcher.
//! - [`source`]: opening a dataset split.
//! - [`data_parallel`]: one step's gradients with the batch split over several devices.
//! - [`lr_schedule`]: learning-rate warm-up and decay.
//! - [`prefetch`]: the next training batches, built while the network runs.
//! - [`progress`]: the progress bars of the long commands.
//! - [`training_set`]: the training split combined with further sources (paper §4.2).
//! - [`trainer`]: the training loop and resumable checkpoints.
//! - [`validation`]: the validation AUC during training (the error table of `eval`).
//! - [`run_files`], [`run_folder`], [`run_log`]: the run folder's file names, its checks and its
//!   `metrics.jsonl`.
//! - [`checkpoint`]: checkpoint / exported-model files.
//! - [`eval_results`]: `eval`'s per-instance results read back and paired (`compare`).

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod data_identity;
pub mod data_parallel;
pub mod error;
pub mod eval_results;
pub mod evaluate;
pub mod lr_schedule;
pub mod prefetch;
pub mod progress;
pub mod run_files;
pub mod run_folder;
pub mod run_log;
pub mod source;
pub mod trainer;
pub mod training_set;
pub mod validation;
