//! What can go wrong in the training crate's configuration (`config`, `lr_schedule`): reading the
//! experiment TOML, its strict parse, and the values a type cannot express. Each message names
//! the file or key, the value, and what was expected.
//!
//! A wrapped error is part of the message, not a `source`, as in `DataError`: a chain printer
//! (`{:#}`) would otherwise print it twice.

use std::path::PathBuf;

/// An error of an experiment configuration (`configs/*.toml`).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file could not be read.
    #[error("{}: {error}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What the system said.
        error: std::io::Error,
    },
    /// A problem of the config named `origin` (its path, or what the caller calls it).
    #[error("{origin}: {inner}")]
    In {
        /// The file, or the caller's name for the text.
        origin: String,
        /// What is wrong in it.
        inner: Box<ConfigError>,
    },
    /// Not TOML, or TOML that does not fit the config's types (an unknown key of a section, a
    /// string where a number belongs): toml's message names the key and line.
    #[error(transparent)]
    Syntax(#[from] toml::de::Error),
    /// The config has no `[network]` table.
    #[error("missing [network] table")]
    MissingNetwork,
    /// `[train]` is given as something other than a table.
    #[error("[train] must be a table")]
    TrainNotATable,
    /// `[network]` that does not fit the network's types.
    #[error("[network]: {0}")]
    Network(toml::de::Error),
    /// `[network] preset` together with other keys.
    #[error(
        "[network]: `preset` cannot be combined with other keys (copy the preset's table from \
         configs/network-*.toml to change sizes)"
    )]
    PresetWithKeys,
    /// `[network] preset` that is not a string.
    #[error("[network] preset: expected a string")]
    PresetNotAString,
    /// A preset name that is none of the presets.
    #[error(
        "network preset `{0}`: expected paper, paper_densefusion, small, small_densefusion or tiny"
    )]
    UnknownPreset(String),
    /// Keys of the network table that no field reads, as dotted paths.
    #[error("unknown key(s): {}", .0.join(", "))]
    UnknownKeys(Vec<String>),
    /// A value outside what it may be; the message names the key, the value and the range.
    #[error("{0}")]
    Value(String),
    /// Layers frozen with no ImageNet weights to freeze.
    #[error(
        "{keys} = true without train.imagenet: frozen layers would keep their random (or \
         identity) initial values; give ImageNet weights (train.imagenet or --imagenet PATH) or \
         set {keys} = false to train from scratch",
        keys = .keys.join(" and ")
    )]
    FreezeWithoutWeights {
        /// The freezing keys that are set (`train.freeze_stem`, `train.freeze_batch_norm`).
        keys: Vec<&'static str>,
    },
    /// The config could not be written back as TOML.
    #[error("cannot write the config as TOML: {0}")]
    Serialise(toml::ser::Error),
}

impl ConfigError {
    /// A value error with its message.
    pub(crate) fn value(message: impl Into<String>) -> Self {
        Self::Value(message.into())
    }

    /// This error, said of the config named `origin`.
    pub(crate) fn in_origin(self, origin: &str) -> Self {
        Self::In {
            origin: origin.to_string(),
            inner: Box::new(self),
        }
    }

    /// The error without the [`ConfigError::In`] layers that name where it is.
    pub fn content(&self) -> &ConfigError {
        match self {
            Self::In { inner, .. } => inner.content(),
            other => other,
        }
    }
}

impl From<toml::ser::Error> for ConfigError {
    fn from(e: toml::ser::Error) -> Self {
        Self::Serialise(e)
    }
}

/// The message, for the callers that report errors as text.
impl From<ConfigError> for String {
    fn from(e: ConfigError) -> Self {
        e.to_string()
    }
}

/// An error of a run folder (`run_folder`) or its metrics log (`run_log`).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A new run over a folder that holds one.
    #[error(
        "{}: a run is already there ({}); pass --resume to continue it or choose another --out",
        out.display(),
        present.join(", ")
    )]
    RunExists {
        /// The run folder.
        out: PathBuf,
        /// The run files it holds.
        present: Vec<&'static str>,
    },
    /// `--resume` on a folder without a run.
    #[error(
        "--resume: {} holds no run to resume (no {latest}); drop --resume to start one",
        out.display(),
        latest = crate::run_files::LATEST
    )]
    NothingToResume {
        /// The run folder.
        out: PathBuf,
    },
    /// `--resume` on a run whose `latest.mfpose` is gone.
    #[error(
        "--resume: {} has {}{log} but no {latest}, which holds the optimiser state and where \
         training stood; nothing was changed. Restore {latest}, or start a new run in another \
         --out",
        out.display(),
        present.join(" and "),
        latest = crate::run_files::LATEST
    )]
    NoLatest {
        /// The run folder.
        out: PathBuf,
        /// The run files it holds.
        present: Vec<&'static str>,
        /// What its log holds (` (N log rows, up to iteration I)`), or empty.
        log: String,
    },
    /// The run folder is held by another process.
    #[error("{0}")]
    Locked(morefusion_data::DataError),
    /// A file operation failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        error: std::io::Error,
    },
    /// A log line that is not a log row.
    #[error("{}:{line}: {error}", path.display())]
    LogLine {
        /// The log.
        path: PathBuf,
        /// Its line number, from 1.
        line: usize,
        /// What the JSON parser said.
        error: serde_json::Error,
    },
    /// A log row that could not be written as JSON.
    #[error("cannot write a log row: {0}")]
    Serialise(serde_json::Error),
    /// A run's recorded config that no longer parses as TOML.
    #[error(transparent)]
    Config(#[from] toml::de::Error),
    /// An atomic write failed (the message names the file).
    #[error(transparent)]
    Write(#[from] morefusion_data::DataError),
}

impl RunError {
    /// An I/O error of `path`.
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |error| Self::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}

impl From<serde_json::Error> for RunError {
    fn from(e: serde_json::Error) -> Self {
        Self::Serialise(e)
    }
}

/// The message, for the callers that report errors as text.
impl From<RunError> for String {
    fn from(e: RunError) -> Self {
        e.to_string()
    }
}

/// An error of a training run (`trainer::train`, `training_set`): the configuration, the run
/// folder, the data, the network or its files, the devices, or the run itself (diverged,
/// interrupted).
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The run folder or its log.
    #[error(transparent)]
    Run(#[from] RunError),
    /// Reading the data or the object models.
    #[error(transparent)]
    Data(#[from] morefusion_data::DataError),
    /// The network: device, ImageNet weights, batching.
    #[error(transparent)]
    Model(#[from] morefusion_model::ModelError),
    /// A checkpoint: reading, checking, loading, writing.
    #[error(transparent)]
    NetworkFile(#[from] morefusion_predict::error::NetworkFileError),
    /// A source of the training or validation set.
    #[error("{what}: {error}")]
    Source {
        /// The source, as `dataset (split)` or `[[data.extra]] N (dataset)`.
        what: String,
        /// What went wrong reading it.
        error: morefusion_data::DataError,
    },
    /// A `[[data.extra]]` folder of no known layout and without `format`.
    #[error(
        "{what}: not a dataset folder of a known layout (no dataset.json, no data/ with \
         image_sets/, no BOP split folder); set `format`"
    )]
    UnknownLayout {
        /// The source, as `[[data.extra]] N (dataset)`.
        what: String,
    },
    /// A training set of no sources.
    #[error("the training set has no parts")]
    NoParts,
    /// A batch larger than the training set.
    #[error(
        "train.batch = {batch} but the training split ({split} of {}) has {instances} \
         instances: lower the batch or use a larger dataset",
        dataset.display()
    )]
    BatchTooLarge {
        /// The batch.
        batch: usize,
        /// The training split.
        split: String,
        /// The dataset.
        dataset: PathBuf,
        /// Instances of the training set.
        instances: usize,
    },
    /// No device to train on.
    #[error("no training device given")]
    NoDevice,
    /// More devices than samples in a batch.
    #[error(
        "{devices} devices for batch {batch}: every device needs at least one sample of the batch"
    )]
    TooManyDevices {
        /// Devices given.
        devices: usize,
        /// The batch.
        batch: usize,
    },
    /// `--resume` with another network than the checkpoint's.
    #[error("{}: the checkpoint's network differs from the config's [network]", checkpoint.display())]
    NetworkDiffers {
        /// The run's `latest.mfpose`.
        checkpoint: PathBuf,
    },
    /// `train.init` names a network file of another network or other classes.
    #[error(
        "{}: train.init (--init) needs a network file of this config's [network] and classes; \
         this one differs: {reason}",
        path.display()
    )]
    InitDiffers {
        /// The `train.init` file.
        path: PathBuf,
        /// What differs.
        reason: String,
    },
    /// `--resume` from a file without the optimiser state.
    #[error(
        "{}: has no optimiser state (an exported model or a best-only file), so training cannot \
         continue exactly; restore the run's own latest.mfpose or start a new run",
        checkpoint.display()
    )]
    NoOptimiserState {
        /// The run's `latest.mfpose`.
        checkpoint: PathBuf,
    },
    /// `--resume` with other settings, without `--allow-changed-settings`.
    #[error(
        "{}: --resume with other settings than the run was started with: {}; resume with the \
         run's own config ({}), start a new run in another --out, or pass \
         --allow-changed-settings (the best checkpoint is then chosen over validations that may \
         differ)",
        checkpoint.display(),
        changed.join(", "),
        config.display()
    )]
    ChangedSettings {
        /// The run's `latest.mfpose`.
        checkpoint: PathBuf,
        /// The changed keys with their values (`train.batch (4 -> 3)`).
        changed: Vec<String>,
        /// The run's `config.toml`.
        config: PathBuf,
    },
    /// A non-finite loss.
    #[error("iteration {iteration}: the loss is {loss}; stopping ({})", match latest {
        Some(l) => format!("{} is intact: lower train.lr and --resume, or start again", l.display()),
        None => "no checkpoint was written yet: lower train.lr and start again".to_string(),
    })]
    Diverged {
        /// The iteration whose loss was not finite.
        iteration: usize,
        /// The loss.
        loss: f64,
        /// The last checkpoint, if one was written.
        latest: Option<PathBuf>,
    },
    /// A stop was requested (Ctrl-C, SIGTERM); the state is checkpointed.
    #[error(
        "interrupted after iteration {iteration} of {total}: {} holds it; continue with --resume",
        latest.display()
    )]
    Interrupted {
        /// The last iteration done.
        iteration: usize,
        /// Iterations of the run.
        total: usize,
        /// The checkpoint that holds it.
        latest: PathBuf,
    },
    /// The training thread of one device of a data-parallel step panicked.
    #[error("the training thread of device {device} panicked")]
    DeviceThreadPanicked {
        /// The device's index among the training devices.
        device: usize,
    },
    /// A value could not be written as JSON.
    #[error("{0}")]
    Json(serde_json::Error),
}

/// The message, for the callers that report errors as text.
impl From<TrainError> for String {
    fn from(e: TrainError) -> Self {
        e.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrainConfig;
    use std::error::Error as _;

    /// The file is named once, the problem once, and no `source` chain repeats them.
    #[test]
    fn a_config_error_names_its_file_once_and_has_no_chain() {
        let e = TrainConfig::from_toml("[network]\npreset = \"huge\"\n", "my.toml").unwrap_err();
        assert!(
            matches!(e.content(), ConfigError::UnknownPreset(p) if p == "huge"),
            "{e:?}"
        );
        let text = e.to_string();
        assert!(
            text.starts_with("my.toml: network preset `huge`: expected paper"),
            "{text}"
        );
        assert_eq!(text.matches("huge").count(), 1, "{text}");
        assert!(e.source().is_none());
        let missing = TrainConfig::read(std::path::Path::new("/nonexistent/x.toml")).unwrap_err();
        assert!(matches!(missing, ConfigError::Read { .. }), "{missing:?}");
        assert!(
            missing.to_string().starts_with("/nonexistent/x.toml: "),
            "{missing}"
        );
        assert!(missing.source().is_none());
    }
}
