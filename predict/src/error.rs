//! What can go wrong with a network file (`predict::network_file`): reading, checking, loading
//! the weights into a network, writing. Every message names what was wrong and, where the user
//! can do something, what to do; [`NetworkFileError::InFile`] adds the file's path.
//!
//! A wrapped error is part of the message, not a `source`, as in `DataError`: a chain printer
//! (`{:#}`) would otherwise print it twice.

use std::path::PathBuf;

use morefusion_data::DataError;

/// An error of a checkpoint or exported model file.
#[derive(Debug, thiserror::Error)]
pub enum NetworkFileError {
    /// The file could not be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        error: std::io::Error,
    },
    /// A problem with the content of the file at `path`.
    #[error("{}: {inner}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with its content.
        inner: Box<NetworkFileError>,
    },
    /// A file of format 1 (no checksum): only `morefusion export` reads it, to convert it.
    #[error(
        "written by an older morefusion (format 1, without a checksum); convert it once with \
         `morefusion export --checkpoint OLD --out NEW` (this checks its header and that its \
         weights are finite; the optimiser state is not kept, so training cannot be resumed \
         from the result)"
    )]
    OldFormat,
    /// Not a network file at all.
    #[error("not a morefusion checkpoint or model file (wrong magic bytes)")]
    WrongMagic,
    /// The file ends before the length of `section`.
    #[error("truncated before the {section} section")]
    TruncatedBefore {
        /// `header`, `weights` or `optimiser`.
        section: &'static str,
    },
    /// The file ends inside `section`.
    #[error("truncated: the {section} section needs {needed} bytes, {left} are left")]
    TruncatedSection {
        /// `header`, `weights` or `optimiser`.
        section: &'static str,
        /// Bytes the section's length field announces.
        needed: u64,
        /// Bytes left in the file.
        left: usize,
    },
    /// The file ends before its checksum.
    #[error("truncated: the checksum needs 8 bytes after the sections, {left} are left")]
    TruncatedChecksum {
        /// Bytes left after the sections.
        left: usize,
    },
    /// Bytes after the end of the content.
    #[error(
        "{count} unexpected bytes after the end of the file's content{}",
        if *checksummed { " (appended to or damaged)" } else { "" }
    )]
    TrailingBytes {
        /// How many.
        count: usize,
        /// Whether the file has a checksum (format 2), after which nothing may follow.
        checksummed: bool,
    },
    /// The content changed after it was written.
    #[error(
        "damaged: the checksum does not match the content (stored {stored:016x}, computed \
         {computed:016x}); the file changed after it was written"
    )]
    ChecksumMismatch {
        /// The checksum in the file.
        stored: u64,
        /// The checksum of the content read.
        computed: u64,
    },
    /// The header is not the JSON of a header.
    #[error("damaged header: {0}")]
    DamagedHeader(serde_json::Error),
    /// The header parses but a value makes no sense (the message starts with `header:`).
    #[error("{0}")]
    InvalidHeader(String),
    /// An exported model must not carry an optimiser state.
    #[error("damaged: an exported model that carries an optimiser state")]
    ModelWithOptimiser,
    /// The weights section is not a burnpack record.
    #[error("damaged weights: {0}")]
    DamagedWeights(String),
    /// The weights belong to another network configuration.
    #[error("weights do not fit the network configuration: {0}")]
    WeightsMismatch(String),
    /// A parameter holds NaN or infinite values.
    #[error(
        "damaged weights: {parameter} holds NaN or infinite values (a diverged training run or a \
         damaged file); use an earlier checkpoint"
    )]
    NonFiniteWeights {
        /// The parameter's path in the network, e.g. `head.rotation.weight`.
        parameter: String,
    },
    /// The optimiser section is not a burnpack record.
    #[error("damaged optimiser state: {0}")]
    DamagedOptimiser(String),
    /// The network or optimiser state could not be serialised.
    #[error("cannot serialise the {what}: {message}")]
    Serialise {
        /// `weights`, `optimiser state` or `header`.
        what: &'static str,
        /// What the serialiser said.
        message: String,
    },
    /// The models give a class another grid pitch than the network was trained with.
    #[error(
        "class {class} ({name}): the models give a grid pitch of {models_mm:.2} mm but the network \
         was trained at {trained_mm:.2} mm; pass the models it was trained with (--models)"
    )]
    PitchMismatch {
        /// Class id.
        class: u32,
        /// Class name.
        name: String,
        /// Pitch of the models given, millimetres.
        models_mm: f64,
        /// Pitch recorded in the file, millimetres.
        trained_mm: f64,
    },
    /// The models folder recorded in the file (where the network was trained, or what its
    /// `export --models-as` wrote) is not a folder here, and none was given.
    #[error(
        "{}: the models folder this network was trained with (recorded in its file) is not \
         here; pass --models DIR with those object models (e.g. path/to/YCB_Video_Models)",
        dir.display()
    )]
    RecordedModelsMissing {
        /// The recorded folder.
        dir: PathBuf,
    },
    /// Loading the object models or writing the file failed.
    #[error(transparent)]
    Data(#[from] DataError),
}

impl NetworkFileError {
    /// What is wrong with the file's content, without the [`NetworkFileError::InFile`] layer
    /// that names the file.
    pub fn content(&self) -> &NetworkFileError {
        match self {
            Self::InFile { inner, .. } => inner.content(),
            other => other,
        }
    }
}

/// The message, for the callers that report errors as text.
impl From<NetworkFileError> for String {
    fn from(e: NetworkFileError) -> Self {
        e.to_string()
    }
}

/// Why the network gave no pose for an instance (`Predictor`): the instance yields no network
/// input, or the network could not be run on it.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    /// The instance yields no sample (too few valid points, too small in the image...); the
    /// reason as the sampler states it.
    #[error("{0}")]
    NoSample(String),
    /// The class of the instance has no object model among those given.
    #[error("class {0} has no object model (not among the models given)")]
    UnknownClass(u32),
    /// Extracting the sample or its occupancy input failed.
    #[error(transparent)]
    Input(#[from] DataError),
    /// Batching the inputs onto the device failed.
    #[error(transparent)]
    Model(#[from] morefusion_model::ModelError),
    /// The batch holding the instance could not be run (the error, as text: it is shared by
    /// every instance of the batch).
    #[error("{0}")]
    Batch(String),
    /// The network returned fewer poses than it was given inputs.
    #[error("the network returned no pose")]
    NoOutput,
}

/// The message, for the callers that report errors as text.
impl From<PredictError> for String {
    fn from(e: PredictError) -> Self {
        e.to_string()
    }
}
