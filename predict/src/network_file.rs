//! Checkpoints and exported models: one file holding a JSON header (what network, which
//! classes, which sample settings, where training stood) and the `burn::store` burnpack bytes of
//! the weights and, for training checkpoints, of the Adam state.
//!
//! Layout (format 2): `MFPOSE02`, then three sections, each a little-endian `u64` length and its
//! bytes: header JSON, model burnpack, optimiser burnpack (empty in an exported model); then the
//! XXH3-64 checksum of everything before it (little-endian `u64`). Files are written to a
//! temporary name, synced and renamed, so a killed process never leaves half a file.
//!
//! On load, in this order: magic and format version (format 1 files, which had no checksum, are
//! refused with the command that converts them), section lengths, no trailing bytes, the
//! checksum, the header's values (kind, classes, sizes), and, once loaded into the network,
//! that every weight is finite.

use std::path::Path;

use burn::module::Module;
use burn::optim::OptimizerRecord;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};
use morefusion_data::models::ModelSet;

pub use crate::error::NetworkFileError;
use morefusion_model::network::{NetworkConfig, PoseNet};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Magic bytes of the current format (2: with a checksum).
const MAGIC: &[u8; 8] = b"MFPOSE02";
/// Magic bytes of format 1 (no checksum), readable only by [`NetworkFile::read_legacy`].
const MAGIC_V1: &[u8; 8] = b"MFPOSE01";
/// Header `kind` of a resumable training checkpoint.
pub const KIND_CHECKPOINT: &str = "checkpoint";
/// Header `kind` of an exported inference model.
pub const KIND_MODEL: &str = "model";

/// Per class what inference needs without the model folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassEntry {
    /// Class id.
    pub id: u32,
    /// Class name (e.g. `002_master_chef_can`).
    pub name: String,
    /// Whether ADD-S (the symmetric loss and metric) is used for the class.
    pub symmetric: bool,
    /// Grid pitch the network was trained with, metres (class diagonal / 32).
    pub pitch: f64,
}

/// What a network file records of the experiment that trained it: the training config in a
/// checkpoint written by `morefusion-train` (its `TrainConfig`), or, for readers that only run
/// the network, the part of it inference needs ([`TrainedOn`]).
pub trait TrainingRecord: Serialize + DeserializeOwned + Clone + std::fmt::Debug {
    /// The models folder the network was trained with (`None`: the embedded procedural set).
    fn models_dir(&self) -> Option<&Path>;
    /// The classes trained on (empty: all).
    fn classes(&self) -> &[u32];
}

/// The part of a training config that inference reads: `data.models` and `data.classes`
/// (every other key is ignored, so any training config parses). Read-only: writing a file
/// with it would drop the rest of the config, so files are written by `morefusion-train`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TrainedOn {
    /// The `[data]` table of the training config.
    pub data: TrainedData,
}

/// See [`TrainedOn`].
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TrainedData {
    /// The models folder (`None`: the embedded procedural set).
    #[serde(default)]
    pub models: Option<std::path::PathBuf>,
    /// The classes trained on (empty: all).
    #[serde(default)]
    pub classes: Vec<u32>,
}

impl TrainingRecord for TrainedOn {
    fn models_dir(&self) -> Option<&Path> {
        self.data.models.as_deref()
    }
    fn classes(&self) -> &[u32] {
        &self.data.classes
    }
}

/// Everything about a network file but its weights; `C` is the training config it records.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound(deserialize = "C: DeserializeOwned"))]
pub struct Header<C> {
    /// `checkpoint` (resumable) or `model` (exported for inference).
    pub kind: String,
    /// The network configuration the weights belong to.
    pub network: NetworkConfig,
    /// Crop side and points per instance the network expects.
    pub crop: usize,
    /// Points per instance.
    pub points: usize,
    /// Voxels per side of the occupancy grids.
    pub grid: usize,
    /// The classes the network was trained on, with what inference needs of each.
    pub classes: Vec<ClassEntry>,
    /// The experiment (checkpoints only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<C>,
    /// Iterations done.
    pub iteration: usize,
    /// Best validation class-mean ADD(-S) AUC so far, and the iteration it came at.
    #[serde(default)]
    pub best_auc: Option<(f64, usize)>,
    /// Ids of the float parameters in visiting order, which key the optimiser state; restored on
    /// load so that the Adam moments find their parameters again.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub param_ids: Vec<(String, u64)>,
    /// What the training and validation data were (checkpoints; `train::data_identity`): a
    /// resume on other data is refused. Absent in files written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_identity: Option<String>,
}

/// Float parameter ids by module path.
#[derive(Default)]
struct CollectIds {
    path: Vec<String>,
    ids: Vec<(String, u64)>,
}

impl burn::module::ModuleVisitor for CollectIds {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<burn::tensor::Tensor<D>>) {
        self.ids.push((self.path.join("."), p.id.val()));
    }
}

/// Sets float parameter ids by module path.
struct AssignIds<'a> {
    path: Vec<String>,
    ids: &'a std::collections::HashMap<String, u64>,
}

impl burn::module::ModuleMapper for AssignIds<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(
        &mut self,
        mut p: burn::module::Param<burn::tensor::Tensor<D>>,
    ) -> burn::module::Param<burn::tensor::Tensor<D>> {
        if let Some(&id) = self.ids.get(&self.path.join(".")) {
            p.id = burn::module::ParamId::from(id);
        }
        p
    }
}

/// `(module path, id)` of the float parameters of `net`.
pub fn param_ids(net: &PoseNet) -> Vec<(String, u64)> {
    let mut v = CollectIds::default();
    net.visit(&mut v);
    v.ids
}

/// Finds the first float parameter (by module path) with a NaN or infinite value.
#[derive(Default)]
struct FiniteCheck {
    path: Vec<String>,
    first_bad: Option<String>,
}

impl burn::module::ModuleVisitor for FiniteCheck {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<burn::tensor::Tensor<D>>) {
        if self.first_bad.is_some() {
            return;
        }
        let all_finite = p
            .val()
            .is_finite()
            .all()
            .into_data()
            .iter::<bool>()
            .next()
            .unwrap_or(false);
        if !all_finite {
            self.first_bad = Some(self.path.join("."));
        }
    }
}

impl<C> Header<C> {
    /// Checks the values a loader relies on: a known kind, a non-empty class table with unique
    /// ids and positive finite pitches, positive sizes.
    pub fn validate(&self) -> Result<(), NetworkFileError> {
        if self.kind != KIND_CHECKPOINT && self.kind != KIND_MODEL {
            return Err(NetworkFileError::InvalidHeader(format!(
                "header: unknown kind {:?} (expected \"{KIND_CHECKPOINT}\" or \"{KIND_MODEL}\")",
                self.kind
            )));
        }
        if self.classes.is_empty() {
            return Err(NetworkFileError::InvalidHeader(
                "header: the class table is empty".into(),
            ));
        }
        self.network
            .validate()
            .map_err(|e| NetworkFileError::InvalidHeader(format!("header: {e}")))?;
        let heads = self.network.classes();
        let mut seen = std::collections::HashSet::new();
        for c in &self.classes {
            if c.id == 0 || c.id as usize > heads {
                return Err(NetworkFileError::InvalidHeader(format!(
                    "header: class {} ({}) has no output of the network's {heads} classes \
                     (expected ids 1..={heads})",
                    c.id, c.name
                )));
            }
            if !seen.insert(c.id) {
                return Err(NetworkFileError::InvalidHeader(format!(
                    "header: class {} appears twice",
                    c.id
                )));
            }
            if !(c.pitch.is_finite() && c.pitch > 0.0) {
                return Err(NetworkFileError::InvalidHeader(format!(
                    "header: class {} ({}) has grid pitch {} (expected a positive length in metres)",
                    c.id, c.name, c.pitch
                )));
            }
        }
        for (name, v) in [
            ("crop", self.crop),
            ("points", self.points),
            ("grid", self.grid),
        ] {
            if v == 0 {
                return Err(NetworkFileError::InvalidHeader(format!(
                    "header: {name} is 0 (expected a positive size)"
                )));
            }
        }
        if self.kind == KIND_CHECKPOINT && self.config.is_none() {
            return Err(NetworkFileError::InvalidHeader(
                "header: a training checkpoint without its training config".into(),
            ));
        }
        Ok(())
    }

    /// The class table of a model set at the pitches the samples use.
    pub fn class_table(models: &ModelSet) -> Vec<ClassEntry> {
        models
            .iter()
            .map(|m| ClassEntry {
                id: m.class.id,
                name: m.class.name.clone(),
                symmetric: m.class.symmetric,
                pitch: m.pitch(),
            })
            .collect()
    }
}

/// A loaded network file.
pub struct NetworkFile<C> {
    /// The header (network, classes, sizes, training config, iteration).
    pub header: Header<C>,
    /// The network's weights, burnpack bytes.
    pub model: Vec<u8>,
    /// The Adam state, burnpack bytes (empty in an exported model).
    pub optimizer: Vec<u8>,
}

fn section(out: &mut Vec<u8>, bytes: &[u8]) {
    out.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
    out.extend_from_slice(bytes);
}

/// A network file read for running the network only (see [`TrainedOn`]).
pub type ModelFile = NetworkFile<TrainedOn>;

impl<C: TrainingRecord> NetworkFile<C> {
    /// Packs a network (and optionally the optimiser state) under `header`.
    pub fn pack(
        mut header: Header<C>,
        net: &PoseNet,
        optimizer: Option<OptimizerRecord>,
    ) -> Result<Self, NetworkFileError> {
        header.param_ids = if optimizer.is_some() {
            param_ids(net)
        } else {
            Vec::new()
        };
        let model = net
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|e| NetworkFileError::Serialise {
                what: "weights",
                message: e.to_string(),
            })?
            .to_vec();
        let optimizer = match optimizer {
            Some(r) => r
                .into_bytes()
                .map_err(|e| NetworkFileError::Serialise {
                    what: "optimiser state",
                    message: e.to_string(),
                })?
                .to_vec(),
            None => Vec::new(),
        };
        Ok(Self {
            header,
            model,
            optimizer,
        })
    }

    /// Writes the file atomically (a temporary file, then a rename): header, weights, optimiser state and checksum.
    pub fn write(&self, path: &Path) -> Result<(), NetworkFileError> {
        let header =
            serde_json::to_vec_pretty(&self.header).map_err(|e| NetworkFileError::Serialise {
                what: "header",
                message: e.to_string(),
            })?;
        let mut out =
            Vec::with_capacity(header.len() + self.model.len() + self.optimizer.len() + 32);
        out.extend_from_slice(MAGIC);
        section(&mut out, &header);
        section(&mut out, &self.model);
        section(&mut out, &self.optimizer);
        let sum = xxhash_rust::xxh3::xxh3_64(&out);
        out.extend_from_slice(&sum.to_le_bytes());
        // Temporary name, synced, renamed: a killed process never leaves half a file.
        Ok(morefusion_data::atomic::write_atomic(path, &out)?)
    }

    /// Reads a file written by [`Self::write`]; a missing, foreign, old (format 1), truncated,
    /// extended or damaged file, or one whose header makes no sense, is an error saying so.
    pub fn read(path: &Path) -> Result<Self, NetworkFileError> {
        Self::read_versions(path, false)
    }

    /// As [`Self::read`], but also accepts format 1 files (no checksum; the header and, on
    /// load, the weights are still checked). Only for converting them (`morefusion export`).
    pub fn read_legacy(path: &Path) -> Result<Self, NetworkFileError> {
        Self::read_versions(path, true)
    }

    fn read_versions(path: &Path, legacy: bool) -> Result<Self, NetworkFileError> {
        let bytes = std::fs::read(path).map_err(|error| NetworkFileError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::parse(&bytes, legacy).map_err(|e| NetworkFileError::InFile {
            path: path.to_path_buf(),
            inner: Box::new(e),
        })
    }

    /// Parses the bytes of a network file (see the module documentation for what is checked).
    pub fn parse(bytes: &[u8], legacy: bool) -> Result<Self, NetworkFileError> {
        let v1 = bytes.len() >= 8 && &bytes[..8] == MAGIC_V1;
        if v1 && !legacy {
            return Err(NetworkFileError::OldFormat);
        }
        if bytes.len() < 8 || (!v1 && &bytes[..8] != MAGIC) {
            return Err(NetworkFileError::WrongMagic);
        }
        let mut at = 8usize;
        let mut take = |section: &'static str| -> Result<Vec<u8>, NetworkFileError> {
            let len_end = at.checked_add(8).filter(|&e| e <= bytes.len());
            let Some(len_end) = len_end else {
                return Err(NetworkFileError::TruncatedBefore { section });
            };
            let len = u64::from_le_bytes(bytes[at..len_end].try_into().expect("8 bytes"));
            let end = usize::try_from(len)
                .ok()
                .and_then(|len| len_end.checked_add(len))
                .filter(|&e| e <= bytes.len())
                .ok_or(NetworkFileError::TruncatedSection {
                    section,
                    needed: len,
                    left: bytes.len() - len_end,
                })?;
            at = end;
            Ok(bytes[len_end..end].to_vec())
        };
        let header = take("header")?;
        let model = take("weights")?;
        let optimizer = take("optimiser")?;
        let body_end = at;
        if !v1 {
            let left = bytes.len() - body_end;
            if left < 8 {
                return Err(NetworkFileError::TruncatedChecksum { left });
            }
            if left > 8 {
                return Err(NetworkFileError::TrailingBytes {
                    count: left - 8,
                    checksummed: true,
                });
            }
            let stored = u64::from_le_bytes(bytes[body_end..].try_into().expect("8 bytes"));
            let sum = xxhash_rust::xxh3::xxh3_64(&bytes[..body_end]);
            if stored != sum {
                return Err(NetworkFileError::ChecksumMismatch {
                    stored,
                    computed: sum,
                });
            }
        } else if body_end != bytes.len() {
            return Err(NetworkFileError::TrailingBytes {
                count: bytes.len() - body_end,
                checksummed: false,
            });
        }
        let header: Header<C> =
            serde_json::from_slice(&header).map_err(NetworkFileError::DamagedHeader)?;
        header.validate()?;
        if header.kind == KIND_MODEL && !optimizer.is_empty() {
            return Err(NetworkFileError::ModelWithOptimiser);
        }
        Ok(Self {
            header,
            model,
            optimizer,
        })
    }

    /// Builds the network of the header on `device` and loads the weights; weights of another
    /// configuration are an error.
    pub fn network(&self, device: &Device) -> Result<PoseNet, NetworkFileError> {
        self.load_into(self.header.network.init(device))
    }

    /// Loads the weights into `net`, which must have the header's configuration.
    pub fn load_into(&self, net: PoseNet) -> Result<PoseNet, NetworkFileError> {
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(self.model.clone()))
            .map_err(|e| NetworkFileError::DamagedWeights(e.to_string()))?;
        let net = net
            .try_load_record(record)
            .map_err(|e| NetworkFileError::WeightsMismatch(e.to_string()))?;
        let mut finite = FiniteCheck::default();
        net.visit(&mut finite);
        if let Some(name) = finite.first_bad {
            return Err(NetworkFileError::NonFiniteWeights { parameter: name });
        }
        if self.header.param_ids.is_empty() {
            return Ok(net);
        }
        let ids: std::collections::HashMap<String, u64> =
            self.header.param_ids.iter().cloned().collect();
        Ok(net.map(&mut AssignIds {
            path: Vec::new(),
            ids: &ids,
        }))
    }

    /// The optimiser state, when the file has one.
    pub fn optimizer_record(&self) -> Result<Option<OptimizerRecord>, NetworkFileError> {
        if self.optimizer.is_empty() {
            return Ok(None);
        }
        OptimizerRecord::from_bytes(Bytes::from_bytes_vec(self.optimizer.clone()))
            .map(Some)
            .map_err(|e| NetworkFileError::DamagedOptimiser(e.to_string()))
    }
}

impl<C: TrainingRecord> NetworkFile<C> {
    /// The object models to use with this network: `override_dir` (`"procedural"` for the
    /// embedded set), else the models folder of the training config, else the embedded set.
    /// Models whose grid pitch differs from the training one by more than 1% are an error (the
    /// network would see grids at another scale).
    pub fn models(&self, override_dir: Option<&Path>) -> Result<ModelSet, NetworkFileError> {
        let dir = match override_dir {
            Some(d) if d.as_os_str() == "procedural" => None,
            Some(d) => Some(d.to_path_buf()),
            None => {
                let recorded = self.header.config.as_ref().and_then(|c| c.models_dir());
                if let Some(dir) = recorded.filter(|d| !d.is_dir()) {
                    return Err(NetworkFileError::RecordedModelsMissing {
                        dir: dir.to_path_buf(),
                    });
                }
                recorded.map(Path::to_path_buf)
            }
        };
        let models = ModelSet::from_option(dir.as_deref())?;
        for entry in &self.header.classes {
            if let Some(m) = models.get(entry.id) {
                let p = m.pitch();
                if (p - entry.pitch).abs() > 0.01 * entry.pitch {
                    return Err(NetworkFileError::PitchMismatch {
                        class: entry.id,
                        name: entry.name.clone(),
                        models_mm: p * 1000.0,
                        trained_mm: entry.pitch * 1000.0,
                    });
                }
            }
        }
        Ok(models)
    }

    /// Classes the network was trained on (empty = all).
    pub fn trained_classes(&self) -> Vec<u32> {
        self.header
            .config
            .as_ref()
            .map(|c| c.classes().to_vec())
            .unwrap_or_default()
    }

    /// Sample settings of the network.
    pub fn sample_config(&self) -> morefusion_inputs::sample::SampleConfig {
        morefusion_inputs::sample::SampleConfig {
            crop: self.header.crop,
            points: self.header.points,
            grid_dim: self.header.grid,
            ..Default::default()
        }
    }
}

impl<C: TrainingRecord> NetworkFile<C> {
    /// A [`crate::Predictor`] of this network on the CPU (flex) with occupancy case
    /// `case`.
    pub fn predictor(
        &self,
        models: std::sync::Arc<ModelSet>,
        case: morefusion_inputs::grids::OccupancyCase,
        device: &Device,
    ) -> Result<crate::Predictor, NetworkFileError> {
        let net = self.network(device)?;
        Ok(crate::Predictor::new(
            &net,
            device.clone(),
            self.sample_config(),
            case,
            models,
        ))
    }
}
