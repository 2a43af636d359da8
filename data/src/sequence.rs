//! One scene's frames in time order, from a generated (Cluttered-YCB) dataset, a BOP split or
//! a YCB-Video sequence folder: what the multi-view system (`morefusion run`) walks through.

use std::path::{Path, PathBuf};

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
    /// A YCB-Video sequence folder (`data/<seq>`): each frame's path prefix
    /// (`.../000001` for `000001-color.png`, ...), in name order.
    YcbVideo(Vec<PathBuf>),
}

/// The frame prefixes of a YCB-Video sequence folder (every `<frame>-color.png` beside a
/// `<frame>-meta.mat`), sorted; empty when the folder holds none.
fn ycb_video_frames(folder: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(folder) else {
        return Vec::new();
    };
    let mut frames: Vec<PathBuf> = entries
        .flatten()
        .filter_map(|e| {
            let name = e
                .file_name()
                .to_str()?
                .strip_suffix("-color.png")?
                .to_string();
            folder
                .join(format!("{name}-meta.mat"))
                .is_file()
                .then(|| folder.join(name))
        })
        .collect();
    frames.sort();
    frames
}

impl Sequence {
    /// Opens the scene folder `folder`: a YCB-Video sequence when it holds
    /// `<frame>-color.png` with `<frame>-meta.mat` (`<root>/data/<seq>`), a BOP scene when it
    /// holds `scene_gt.json` (`<root>/<split>/<scene>`), else a scene of a generated dataset
    /// (`<dataset>/<scene>`, named by its scene number, e.g. `000005`).
    pub fn open(folder: &Path) -> Result<Self> {
        let ycb = ycb_video_frames(folder);
        if !ycb.is_empty() {
            return Ok(Self::YcbVideo(ycb));
        }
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
        if !parent.join("dataset.json").is_file() {
            return Err(DataError::format(
                folder,
                "not a sequence `run` reads: expected a scene of a generated dataset \
                 (<dataset>/<scene> with <dataset>/dataset.json), of a BOP split \
                 (<root>/<split>/<scene> with scene_gt.json) or a YCB-Video sequence \
                 (<root>/data/<seq> with <frame>-color.png and <frame>-meta.mat)",
            ));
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
            Self::YcbVideo(frames) => frames.len(),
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
            Self::YcbVideo(frames) => {
                let prefix = frames.get(k).ok_or_else(|| {
                    DataError::invalid(format!(
                        "frame {k} of a YCB-Video sequence of {} frames",
                        frames.len()
                    ))
                })?;
                crate::frame::read_ycb_video_frame(prefix, None)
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
            Self::YcbVideo(frames) => Err(DataError::format(
                frames[0].parent().unwrap_or(Path::new(".")),
                "a YCB-Video sequence names no models folder: pass --models \
                 path/to/YCB_Video_Models (or a --model whose models folder is there)",
            )),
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

    /// The third probe: `run` on a YCB-Video sequence said "dataset.json: No such file or
    /// directory". Such a folder is read now, frames in name order; a folder of no known
    /// layout says which layouts `run` reads.
    #[test]
    fn a_ycb_video_sequence_is_read_in_frame_order_and_unknown_folders_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let seq = dir.path().join("data").join("0048");
        std::fs::create_dir_all(&seq).unwrap();
        for f in ["000010", "000001", "000005"] {
            std::fs::write(seq.join(format!("{f}-color.png")), b"").unwrap();
            std::fs::write(seq.join(format!("{f}-meta.mat")), b"").unwrap();
        }
        std::fs::write(seq.join("000020-color.png"), b"").unwrap(); // no meta: not a frame
        let s = Sequence::open(&seq).unwrap();
        let Sequence::YcbVideo(frames) = &s else {
            panic!("not read as YCB-Video")
        };
        let names: Vec<String> = frames
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["000001", "000005", "000010"]);
        assert_eq!(s.len(), 3);
        assert!(s.models().err().unwrap().to_string().contains("--models"));
        let empty = dir.path().join("000003");
        std::fs::create_dir(&empty).unwrap();
        let e = Sequence::open(&empty).err().unwrap().to_string();
        assert!(
            e.contains("not a sequence `run` reads") && e.contains("YCB-Video"),
            "{e}"
        );
    }
}
