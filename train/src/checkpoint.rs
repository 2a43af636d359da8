//! Training checkpoints: the network file format of [`morefusion_predict::network_file`]
//! (`MFPOSE02`: header, weights, Adam state, checksum) with the header recording the whole
//! [`TrainConfig`], so that a run resumes with its settings and an exported model knows its
//! classes and models folder.

use std::path::Path;

use morefusion_predict::network_file::{self, TrainingRecord};

use crate::config::TrainConfig;

pub use morefusion_data::atomic::is_temporary_name;
pub use morefusion_predict::network_file::{ClassEntry, KIND_CHECKPOINT, KIND_MODEL, param_ids};

/// The header of a checkpoint or of a model exported from one.
pub type Header = network_file::Header<TrainConfig>;
/// A checkpoint or a model exported from one, with its training config.
pub type NetworkFile = network_file::NetworkFile<TrainConfig>;

impl TrainingRecord for TrainConfig {
    fn models_dir(&self) -> Option<&Path> {
        self.data.models.as_deref()
    }
    fn classes(&self) -> &[u32] {
        &self.data.classes
    }
}

pub use morefusion_data::atomic::write_atomic;

#[cfg(test)]
mod tests {
    use super::*;
    use morefusion_predict::network_file::ModelFile;

    /// A checkpoint's header read for inference only keeps what inference needs.
    #[test]
    fn an_inference_reader_sees_the_trained_classes_and_models_folder() {
        let mut cfg = TrainConfig::from_toml(
            include_str!("../../configs/test_tiny.toml"),
            "test_tiny.toml",
        )
        .expect("the shipped test config");
        cfg.data.models = Some("some/models".into());
        cfg.data.classes = vec![2, 5];
        let json = serde_json::to_string(&cfg).unwrap();
        let seen: network_file::TrainedOn = serde_json::from_str(&json).unwrap();
        assert_eq!(seen.classes(), &[2, 5]);
        assert_eq!(seen.models_dir(), Some(Path::new("some/models")));
        let _: Option<ModelFile> = None;
    }
}
