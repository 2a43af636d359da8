//! Opening the dataset and split an experiment names, as a sample source and as a frame list.

use std::path::Path;

use morefusion_data::DataError;
use morefusion_data::bop::Bop;
use morefusion_data::frame::{ClutteredYcb, Frame, SplitName, YcbVideo};
use morefusion_data::models::ModelSet;

use crate::config::DatasetFormat;

/// Where frames come from.
#[derive(Debug, Clone)]
pub enum FrameSource {
    /// A generated Cluttered-YCB dataset.
    Cluttered(Box<ClutteredYcb>),
    /// Real YCB-Video with the frame ids of an image set.
    YcbVideo(YcbVideo, Vec<String>),
    /// One split of a BOP dataset with its `(scene, image)` ids.
    Bop(Box<Bop>, Vec<(u32, u32)>),
}

/// The frames of one split, readable one by one.
#[derive(Debug, Clone)]
pub struct FrameList {
    /// The opened dataset.
    pub source: FrameSource,
    /// The split the frames are of (`All` for YCB-Video and BOP, whose splits are chosen on opening).
    pub split: SplitName,
    /// `(scene id, image id)` per frame, as BOP numbers them (YCB-Video: sequence and frame).
    pub ids: Vec<(u32, u32)>,
}

/// Opens `dataset` as `format` and selects `split` (train / val / all for generated data, an
/// image-set name for YCB-Video, a split folder for BOP). A dataset without frames in the split is an error.
pub fn open_split(
    format: DatasetFormat,
    dataset: &Path,
    split: &str,
) -> Result<FrameList, DataError> {
    let list = match format {
        DatasetFormat::ClutteredYcb => {
            if !dataset.join("dataset.json").exists() {
                let hint = match DatasetFormat::detect(dataset) {
                    Some(f @ (DatasetFormat::Bop | DatasetFormat::YcbVideo)) => format!(
                        "; it looks like a {} dataset: pass --format {}",
                        if f == DatasetFormat::Bop {
                            "BOP"
                        } else {
                            "YCB-Video"
                        },
                        f.name()
                    ),
                    _ => "; make one with `morefusion generate`".to_string(),
                };
                return Err(DataError::invalid(format!(
                    "{}: not a generated Cluttered-YCB dataset (no dataset.json{hint})",
                    dataset.display()
                )));
            }
            let ds = ClutteredYcb::open(dataset)?;
            let split_name: SplitName = split.parse()?;
            let ids = ds.frames(split_name)?;
            FrameList {
                source: FrameSource::Cluttered(Box::new(ds)),
                split: split_name,
                ids,
            }
        }
        DatasetFormat::YcbVideo => {
            let ds = YcbVideo::open(dataset)?;
            let frames = ds.image_set(split)?;
            let ids = frames
                .iter()
                .map(|id| {
                    let mut parts = id.split('/');
                    let scene = parts.next().and_then(|s| s.parse().ok()).unwrap_or(0);
                    let image = parts.next().and_then(|s| s.parse().ok()).unwrap_or(0);
                    (scene, image)
                })
                .collect();
            FrameList {
                source: FrameSource::YcbVideo(ds, frames),
                split: SplitName::All,
                ids,
            }
        }
        DatasetFormat::Bop => {
            let ds = Bop::open(dataset, split)?;
            let ids = ds.frames().to_vec();
            FrameList {
                source: FrameSource::Bop(Box::new(ds), ids.clone()),
                split: SplitName::All,
                ids,
            }
        }
    };
    if list.ids.is_empty() {
        let why = match format {
            DatasetFormat::ClutteredYcb => {
                format!("dataset.json lists no scenes for it (its `split.{split}` is empty)")
            }
            DatasetFormat::YcbVideo => format!("image_sets/{split}.txt lists no frames"),
            DatasetFormat::Bop => format!(
                "its scenes list no images{}",
                if dataset.join("test_targets_bop19.json").exists() {
                    " (or test_targets_bop19.json selects none of them)"
                } else {
                    ""
                }
            ),
        };
        return Err(DataError::invalid(format!(
            "{}: the `{split}` split has no frames: {why}",
            dataset.display()
        )));
    }
    Ok(list)
}

impl FrameList {
    /// Checks that `models` are those a generated dataset was made with (by class name;
    /// [`ClutteredYcb::check_models`]); YCB-Video and BOP frames carry no such record.
    pub fn check_models(&self, models: &ModelSet) -> Result<(), DataError> {
        match &self.source {
            FrameSource::Cluttered(ds) => ds.check_models(models),
            FrameSource::YcbVideo(..) | FrameSource::Bop(..) => Ok(()),
        }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// The position in the list of frame `(scene, image)`, or an error that names the frame,
    /// the list (`what`, e.g. `dataset (split)`), its size and its first frame.
    pub fn position(&self, key: (u32, u32), what: &str) -> Result<usize, DataError> {
        frame_position(&self.ids, key, what)
    }

    /// The positions in the list of scene `scene`'s frames with image ids `images` (none
    /// given: the first, middle and last frame of the scene), or an error that names the scene
    /// or image the list (`what`) does not have and what it has.
    pub fn scene_frames(
        &self,
        scene: u32,
        images: &[u32],
        what: &str,
    ) -> Result<Vec<usize>, DataError> {
        scene_frames(&self.ids, scene, images, what)
    }

    /// Whether the list has no frames.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Keeps every `k`-th frame (the first, then `k` further on ...): an evenly spread subset,
    /// e.g. of the training split to tell under-fitting from over-fitting. `k` = 0 is 1.
    pub fn every(self, k: usize) -> Self {
        let k = k.max(1);
        let keep: Vec<bool> = (0..self.ids.len()).map(|i| i.is_multiple_of(k)).collect();
        self.retain(&keep)
    }

    /// Keeps every `stride`-th image of each scene, counting from the scene's first image
    /// id: with YCB-Video's 1-based frame ids and 8, the authors' `trainreal` frames
    /// `(frame_id - 1) % 8 == 0` (notes §2.1). `stride` 0 is 1.
    pub fn image_stride(self, stride: usize) -> Self {
        let stride = stride.max(1) as u32;
        let mut first: std::collections::HashMap<u32, u32> = Default::default();
        for &(scene, image) in &self.ids {
            first
                .entry(scene)
                .and_modify(|f| *f = (*f).min(image))
                .or_insert(image);
        }
        let keep: Vec<bool> = self
            .ids
            .iter()
            .map(|(scene, image)| (image - first[scene]).is_multiple_of(stride))
            .collect();
        self.retain(&keep)
    }

    /// Keeps the frames whose entry of `keep` is true, in the ids and the source's own list.
    fn retain(mut self, keep: &[bool]) -> Self {
        fn filter<T>(v: Vec<T>, keep: &[bool]) -> Vec<T> {
            v.into_iter()
                .zip(keep)
                .filter(|(_, k)| **k)
                .map(|(x, _)| x)
                .collect()
        }
        self.ids = filter(std::mem::take(&mut self.ids), keep);
        match &mut self.source {
            FrameSource::YcbVideo(_, frames) => *frames = filter(std::mem::take(frames), keep),
            FrameSource::Bop(_, ids) => ids.clone_from(&self.ids),
            FrameSource::Cluttered(_) => {}
        }
        self
    }

    /// Reads frame `i` of the list.
    pub fn read(&self, i: usize, models: &ModelSet) -> Result<Frame, DataError> {
        self.read_with(i, Some(models))
    }

    /// Reads frame `i` of the list; only YCB-Video uses `models` (for the instances'
    /// visibility, unknown without them).
    pub fn read_with(&self, i: usize, models: Option<&ModelSet>) -> Result<Frame, DataError> {
        match &self.source {
            FrameSource::Cluttered(ds) => {
                let (s, f) = self.ids[i];
                ds.read_frame(s, f)
            }
            FrameSource::YcbVideo(ds, frames) => ds.read_frame(&frames[i], models),
            FrameSource::Bop(ds, ids) => {
                let (s, im) = ids[i];
                ds.read_frame(s, im)
            }
        }
    }
}

/// [`FrameList::position`] over the list's ids.
fn frame_position(ids: &[(u32, u32)], key: (u32, u32), what: &str) -> Result<usize, DataError> {
    ids.iter().position(|&x| x == key).ok_or_else(|| {
        DataError::invalid(format!(
            "frame {}/{}: no such frame in {what} ({} frames{})",
            key.0,
            key.1,
            ids.len(),
            ids.first()
                .map(|(s, i)| format!(", the first {s}/{i}"))
                .unwrap_or_default()
        ))
    })
}

/// [`FrameList::scene_frames`] over the list's ids.
fn scene_frames(
    ids: &[(u32, u32)],
    scene: u32,
    images: &[u32],
    what: &str,
) -> Result<Vec<usize>, DataError> {
    let in_scene: Vec<usize> = (0..ids.len()).filter(|&i| ids[i].0 == scene).collect();
    if in_scene.is_empty() {
        let mut scenes: Vec<u32> = ids.iter().map(|x| x.0).collect();
        scenes.dedup();
        let scenes: Vec<String> = scenes.iter().map(u32::to_string).collect();
        return Err(DataError::invalid(format!(
            "{what}: no scene {scene} (scenes: {})",
            scenes.join(", ")
        )));
    }
    if images.is_empty() {
        let mut chosen = vec![0, in_scene.len() / 2, in_scene.len() - 1];
        chosen.dedup();
        return Ok(chosen.into_iter().map(|k| in_scene[k]).collect());
    }
    images
        .iter()
        .map(|&image| {
            in_scene
                .iter()
                .copied()
                .find(|&i| ids[i].1 == image)
                .ok_or_else(|| {
                    DataError::invalid(format!(
                        "image {image}: scene {scene} of {what} has images {}..={}",
                        ids[in_scene[0]].1,
                        ids[in_scene[in_scene.len() - 1]].1
                    ))
                })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scene 3 with images 0..=4, scene 8 with images 10 and 11.
    fn ids() -> Vec<(u32, u32)> {
        let mut ids: Vec<(u32, u32)> = (0..5).map(|i| (3, i)).collect();
        ids.extend([(8, 10), (8, 11)]);
        ids
    }

    #[test]
    fn a_frame_is_found_by_scene_and_image() {
        assert_eq!(frame_position(&ids(), (8, 11), "d (val)").unwrap(), 6);
        let err = frame_position(&ids(), (8, 12), "d (val)")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "frame 8/12: no such frame in d (val) (7 frames, the first 3/0)"
        );
    }

    #[test]
    fn scene_frames_default_to_first_middle_and_last() {
        assert_eq!(scene_frames(&ids(), 3, &[], "d").unwrap(), vec![0, 2, 4]);
        // Two frames: the middle is the last, given once.
        assert_eq!(scene_frames(&ids(), 8, &[], "d").unwrap(), vec![5, 6]);
        assert_eq!(scene_frames(&ids(), 3, &[4, 1], "d").unwrap(), vec![4, 1]);
    }

    #[test]
    fn missing_scenes_and_images_are_named() {
        let err = scene_frames(&ids(), 7, &[], "d (test)")
            .unwrap_err()
            .to_string();
        assert_eq!(err, "d (test): no scene 7 (scenes: 3, 8)");
        let err = scene_frames(&ids(), 8, &[12], "d (test)")
            .unwrap_err()
            .to_string();
        assert_eq!(err, "image 12: scene 8 of d (test) has images 10..=11");
    }
}
