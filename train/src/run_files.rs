//! The file names of a run folder (a leaf module: the run folder's checks, its errors and the
//! trainer all name them).

/// The checkpoint training resumes from: weights, optimiser state and where training stood.
pub const LATEST: &str = "latest.mfpose";
/// The checkpoint of the best validation AUC so far.
pub const BEST: &str = "best.mfpose";
/// The training log, one JSON row per logged step and per validation.
pub const METRICS: &str = "metrics.jsonl";
/// The config the run was started with, as parsed (resolved paths, every default written).
pub const CONFIG: &str = "config.toml";
