//! One scene's frames in time order, from a generated (Cluttered-YCB) dataset or a BOP split:
//! what the multi-view system (`morefusion run`) walks through.

use std::path::Path;

use crate::bop::Bop;
use crate::error::{DataError, Result};
use crate::frame::{ClutteredYcb, Frame};
use crate::models::{ModelSet, ModelSource};

/// The frames of one scene, of a generated dataset or of a BOP split.
pub enum Sequence {
    /// A generated dataset and the scene number.
    Cluttered(Box<ClutteredYcb>, u32),
    /// A BOP dataset, the scene, its image ids in order.
    Bop(Box<Bop>, u32, Vec<u32>),
}

impl Sequence {
    /// Opens the scene folder `folder`: a BOP scene when it holds `scene_gt.json`
    /// (`<root>/<split>/<scene>`), else a scene of a generated dataset (`<dataset>/<scene>`).
    /// The folder must be named by its scene number (e.g. `000005`).
    pub fn open(folder: &Path) -> Result<Self> {
        let scene: u32 = folder
            .file_name()
            .and_then(|s| s.to_str())
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| {
                DataError::format(
                    folder,
                    "expected a scene folder named by its number (e.g. 000005)",
                )
            })?;
        let parent = folder
            .parent()
            .ok_or_else(|| DataError::format(folder, "not a scene folder"))?;
        if folder.join("scene_gt.json").is_file() {
            let split = parent
                .file_name()
                .and_then(|s| s.to_str())
                .ok_or_else(|| DataError::format(folder, "not in a BOP split folder"))?;
            let root = parent
                .parent()
                .ok_or_else(|| DataError::format(folder, "not in a BOP dataset"))?;
            let ds = Bop::open(root, split)?;
            let images: Vec<u32> = ds
                .frames()
                .iter()
                .filter(|(s, _)| *s == scene)
                .map(|(_, i)| *i)
                .collect();
            return Ok(Self::Bop(Box::new(ds), scene, images));
        }
        Ok(Self::Cluttered(
            Box::new(ClutteredYcb::open(parent)?),
            scene,
        ))
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        match self {
            Self::Cluttered(ds, _) => ds.info.frames_per_scene as usize,
            Self::Bop(_, _, images) => images.len(),
        }
    }

    /// Whether the scene has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Frame `k` (0-based, in time order).
    pub fn read(&self, k: usize) -> Result<Frame> {
        match self {
            Self::Cluttered(ds, scene) => ds.read_frame(*scene, k as u32),
            Self::Bop(ds, scene, images) => {
                let image = images.get(k).ok_or_else(|| {
                    DataError::invalid(format!(
                        "frame {k} of BOP scene {scene}: the scene has {} images",
                        images.len()
                    ))
                })?;
                ds.read_frame(*scene, *image)
            }
        }
    }

    /// The models the dataset names: a generated dataset's `dataset.json`, a BOP dataset's
    /// `models/` folder.
    pub fn models(&self) -> Result<ModelSet> {
        match self {
            Self::Cluttered(ds, _) => match &ds.info.models {
                ModelSource::Folder { path } => ModelSet::load_folder(path),
                ModelSource::Procedural => Ok(ModelSet::procedural()),
            },
            Self::Bop(ds, _, _) => {
                let dir = ds.root.join("models");
                if !dir.join("models_info.json").is_file() {
                    return Err(DataError::format(
                        &dir,
                        "no BOP models folder (models_info.json); pass --models",
                    ));
                }
                ModelSet::load_folder(&dir)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_not_named_by_a_number_is_refused_with_its_path() {
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("kitchen");
        std::fs::create_dir(&scene).unwrap();
        let e = Sequence::open(&scene).err().expect("refused").to_string();
        assert!(e.contains("kitchen"), "{e}");
        assert!(e.contains("named by its number"), "{e}");
    }
}
