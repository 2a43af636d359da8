//! What can go wrong in the network crate: choosing and probing a device, reading a network
//! configuration, loading or saving weights, batching samples. Each message names the value or
//! file and what was expected.
//!
//! A wrapped error is part of the message, not a `source`, as in `DataError`: a chain printer
//! (`{:#}`) would otherwise print it twice.

use std::path::PathBuf;

/// An error of `morefusion-model`.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The backend is not compiled into this build.
    #[error("{}", not_built(device))]
    NotBuilt {
        /// `wgpu`, `cuda` or `ndarray`.
        device: &'static str,
    },
    /// `--devices 0`.
    #[error("--devices 0: at least one device is needed")]
    NoDevices,
    /// Several CPU devices asked for.
    #[error(
        "--devices {count} with --device cpu: burn-flex is one device that already uses every \
         core; several devices need --device wgpu or cuda (one per GPU)"
    )]
    SeveralCpuDevices {
        /// How many were asked for.
        count: usize,
    },
    /// The backend is built but no adapter / driver runs it.
    #[error("--device {device}: {hint}{}", if detail.is_empty() { String::new() } else { format!(" ({detail})") })]
    Unusable {
        /// `wgpu`, `cuda` or `ndarray`.
        device: &'static str,
        /// What to install.
        hint: &'static str,
        /// The backend's own words, shortened (may be empty).
        detail: String,
    },
    /// The probe's 1 + 2 did not give 3.
    #[error("{device}: 1 + 2 gave {got}: the backend is broken")]
    BrokenBackend {
        /// The device, as Burn prints it.
        device: String,
        /// What the sum gave.
        got: f32,
    },
    /// One GPU of a data-parallel set is not usable.
    #[error("--devices {count}: GPU {index}: {inner}")]
    Gpu {
        /// How many devices were asked for.
        count: usize,
        /// The GPU that failed.
        index: usize,
        /// Why.
        inner: Box<ModelError>,
    },
    /// A network configuration that is not valid TOML of the network table.
    #[error(transparent)]
    NetworkConfig(#[from] toml::de::Error),
    /// A network size out of the range the layers can be built with.
    #[error("[network] {key} = {value}: expected {expected}")]
    NetworkValue {
        /// The key, as the TOML table spells it.
        key: String,
        /// What was given.
        value: String,
        /// The range or value accepted.
        expected: String,
    },
    /// An ImageNet weights file that does not exist.
    #[error("{}: ImageNet weights file not found", path.display())]
    WeightsNotFound {
        /// The file.
        path: PathBuf,
    },
    /// An ImageNet weights file of another format.
    #[error("{}: expected a .pth, .pt or .safetensors file of torchvision's resnet18", path.display())]
    WeightsFormat {
        /// The file.
        path: PathBuf,
    },
    /// The weights file could not be read.
    #[error("{}: cannot load ResNet-18 weights: {message}", path.display())]
    WeightsLoad {
        /// The file.
        path: PathBuf,
        /// What the store said.
        message: String,
    },
    /// The file holds other tensors than torchvision's resnet18 of the network's width.
    #[error(
        "{}: not torchvision resnet18 weights of this width ({applied} tensors applied, errors: {errors})",
        path.display()
    )]
    WeightsMismatch {
        /// The file.
        path: PathBuf,
        /// Tensors that did fit.
        applied: usize,
        /// The store's errors, as it prints them.
        errors: String,
    },
    /// A checkpoint that does not exist.
    #[error("{}: checkpoint not found", path.display())]
    CheckpointNotFound {
        /// The file.
        path: PathBuf,
    },
    /// A checkpoint of another configuration, or damaged.
    #[error("{}: not a checkpoint of this network configuration: {message}", path.display())]
    CheckpointMismatch {
        /// The file.
        path: PathBuf,
        /// What the store said.
        message: String,
    },
    /// The weights could not be written.
    #[error("{}: cannot save the model: {message}", path.display())]
    Save {
        /// The (temporary) file.
        path: PathBuf,
        /// What the store said.
        message: String,
    },
    /// A file operation failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        error: std::io::Error,
    },
    /// An empty batch.
    #[error("cannot batch zero samples")]
    EmptyBatch,
    /// A sample of other sizes than the batch's.
    #[error("sample {sample} of the batch has mismatched shapes: {detail}")]
    BatchShapes {
        /// Index of the sample in the batch.
        sample: usize,
        /// Its sizes and the expected ones.
        detail: String,
    },
    /// A sample whose class id is out of range.
    #[error("sample {sample} of the batch has class id {class}: expected 1..={max}")]
    BatchClass {
        /// Index of the sample in the batch.
        sample: usize,
        /// Its class id.
        class: i64,
        /// The largest class id a network may have.
        max: usize,
    },
}

fn not_built(device: &str) -> String {
    match device {
        "wgpu" => "--device wgpu: this build has no wgpu backend (built with \
                   `--no-default-features`); rebuild with the default features or `--features wgpu`"
            .to_string(),
        "ndarray" => "--device ndarray: this build has no burn-ndarray backend; rebuild with \
                      `--features ndarray` (or use --device cpu, burn-flex, the faster one)"
            .to_string(),
        other => format!(
            "--device {other}: this build has no CUDA backend; rebuild with `--features cuda`"
        ),
    }
}

/// The message, for the callers that report errors as text.
impl From<ModelError> for String {
    fn from(e: ModelError) -> Self {
        e.to_string()
    }
}
