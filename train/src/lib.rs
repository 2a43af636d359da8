//! `morefusion-train`: Burn datasets and batching of MoreFusion samples (training and evaluation
//! inputs). Training loop, checkpoints and evaluation come with the training issue.

pub mod data;
