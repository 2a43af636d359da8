//! Per-instance network inputs (paper §3.2; notes §1.1, §1.5, §1.6): the masked RGB crop
//! centred in a 256x256 square, the masked organised point cloud cropped the same way, 1000
//! sampled points with their crop pixels, the grid frame, the ground truth and the occupancy
//! grids.

use nalgebra::Point3;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::augment::{Augmentation, augment_crop};
pub use crate::crop::{Crop, centerize, mask_bbox};
use crate::grids::{FullGrids, GridFrame, ObservedGrids, full_grids, observed_grids};
use morefusion_data::error::{DataError, Result};
use morefusion_data::frame::Frame;
use morefusion_data::geometry::{OrganizedCloud, Pose};
use morefusion_data::models::ModelSet;

/// Sample extraction settings; defaults are the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SampleConfig {
    /// Side of the square crop, pixels.
    pub crop: usize,
    /// Points sampled per instance.
    pub points: usize,
    /// Instances with fewer valid points are skipped in training.
    pub min_points: usize,
    /// Instances with less than this fraction of their valid points inside their grid's box
    /// are skipped in training (the authors' "bounded rate" filter of YCB-Video, 0.5; 0: off).
    pub min_in_box: f64,
    /// Voxels per grid side.
    pub grid_dim: usize,
    /// Build the full ground-truth grids (needed by the oracle and `*_full` cases).
    pub full_grids: bool,
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            crop: 256,
            points: 1000,
            min_points: 50,
            min_in_box: 0.0,
            grid_dim: 32,
            full_grids: true,
        }
    }
}

/// Fraction of `points` (camera frame, metres) that fall in a voxel of `grid` (0 for none).
pub fn in_box_fraction(points: &[[f32; 3]], grid: &GridFrame) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let inside = points
        .iter()
        .filter(|p| {
            grid.voxel_of(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .is_some()
        })
        .count();
    inside as f64 / points.len() as f64
}

/// The masked crop of instance `id`: RGB and points outside its mask removed before resizing.
pub fn crop_instance(frame: &Frame, cloud: &OrganizedCloud, id: u16, size: usize) -> Result<Crop> {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let (y1, x1, y2, x2) =
        mask_bbox(|x, y| frame.label[y * w + x] == id, w, h).ok_or_else(|| {
            DataError::invalid(format!(
                "frame {}: instance {id} has an empty mask",
                frame.id
            ))
        })?;
    // Masked copy of the box only.
    let (bw, bh) = (x2 - x1, y2 - y1);
    let mut rgb = vec![0u8; bw * bh * 3];
    let mut pcd = vec![None; bw * bh];
    for y in 0..bh {
        for x in 0..bw {
            let src = (y1 + y) * w + x1 + x;
            if frame.label[src] == id {
                let o = y * bw + x;
                rgb[o * 3..o * 3 + 3].copy_from_slice(&frame.rgb[src * 3..src * 3 + 3]);
                pcd[o] = cloud.points[src].map(|p| [p.x, p.y, p.z]);
            }
        }
    }
    Ok(centerize(bw, &rgb, &pcd, (0, 0, bh, bw), size))
}

/// Per-axis median of points (mean of the two middle values for an even count).
pub fn median(points: &[[f32; 3]]) -> Option<Point3<f64>> {
    if points.is_empty() {
        return None;
    }
    let mut c = [0.0; 3];
    for (k, ck) in c.iter_mut().enumerate() {
        let mut v: Vec<f64> = points.iter().map(|p| p[k] as f64).collect();
        let n = v.len();
        let (lower, upper, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
        let upper = *upper;
        *ck = if n % 2 == 1 {
            upper
        } else {
            0.5 * (lower.iter().copied().fold(f64::MIN, f64::max) + upper)
        };
    }
    Some(Point3::new(c[0], c[1], c[2]))
}

/// Indices of `n` valid crop pixels: a random subset without replacement when there are
/// enough, else all of them topped up with repeats drawn uniformly (notes §1.5).
pub fn sample_pixels(crop: &Crop, n: usize, rng: &mut impl Rng) -> Vec<u32> {
    let mut valid: Vec<u32> = (0..crop.pcd.len() as u32)
        .filter(|&i| crop.pcd[i as usize].is_some())
        .collect();
    if valid.is_empty() {
        return Vec::new();
    }
    if valid.len() >= n {
        for s in 0..n {
            let j = rng.random_range(s..valid.len());
            valid.swap(s, j);
        }
        valid.truncate(n);
        return valid;
    }
    let m = valid.len();
    for _ in m..n {
        valid.push(valid[rng.random_range(0..m)]);
    }
    valid
}

/// Everything the pose network gets for one instance, and its ground truth.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The frame's id (`scene/frame` of a generated dataset, `split/scene/image` of BOP).
    pub frame_id: String,
    /// Instance id of the target in the label image.
    pub instance_id: u16,
    /// Class id of the target.
    pub class_id: u32,
    /// The masked, resized crop of the target (after augmentation in training).
    pub crop: Crop,
    /// Sampled camera-frame points, `points` of them.
    pub points: Vec<[f32; 3]>,
    /// Crop pixel index (`y * crop + x`) of each sampled point.
    pub pixels: Vec<u32>,
    /// Grid frame: pitch = class diagonal / 32, centre = median of the valid crop points
    /// (before augmentation).
    pub grid: GridFrame,
    /// `T_cad2cam`.
    pub pose: Pose,
    /// Visible fraction of the target, where the dataset records it.
    pub visibility: Option<f64>,
    /// Self, other and free grids from this view, in `grid`.
    pub observed: ObservedGrids,
    /// Ground-truth full solids in `grid`, when the occupancy case needs them.
    pub full: Option<FullGrids>,
    /// Valid points of the (augmented) crop.
    pub valid_points: usize,
}

/// How a sample is drawn.
pub enum Mode<'a> {
    /// Training: skip small instances, augment, random points.
    Train {
        /// The stream the random choices are drawn from.
        rng: &'a mut ChaCha8Rng,
        /// The augmentation settings.
        augmentation: &'a Augmentation,
    },
    /// Evaluation: every instance with a point, no augmentation, points drawn from a stream seeded
    /// by the frame and instance (deterministic).
    Eval,
}

/// The outcome of [`extract_sample`].
#[derive(Debug)]
pub enum Extracted {
    /// A usable target.
    Sample(Box<Sample>),
    /// Not a usable target, and why.
    Skipped(String),
}

/// The seed of an evaluation sample's point draw: FNV-1a of the instance id and of the bits of
/// its valid crop points, so that it depends on the frame's content only (the same bytes at two
/// paths give the same poses), not on the frame's name or path.
fn eval_seed(instance: u16, valid: &[[f32; 3]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let bytes = instance.to_le_bytes().into_iter().chain(
        valid
            .iter()
            .flatten()
            .flat_map(|v| v.to_bits().to_le_bytes()),
    );
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Extracts the sample of `frame.instances[index]`.
pub fn extract_sample(
    frame: &Frame,
    cloud: &OrganizedCloud,
    index: usize,
    models: &ModelSet,
    cfg: &SampleConfig,
    mode: Mode,
) -> Result<Extracted> {
    let inst = frame.instances.get(index).ok_or_else(|| {
        DataError::invalid(format!("frame {}: no instance number {index}", frame.id))
    })?;
    if inst.class_id == 0 {
        return Ok(Extracted::Skipped(format!(
            "frame {}: instance {} is the bin, not a target",
            frame.id, inst.id
        )));
    }
    let Some(model) = models.get(inst.class_id) else {
        return Ok(Extracted::Skipped(format!(
            "frame {}: instance {} has class id {}, which has no model (known: {:?})",
            frame.id,
            inst.id,
            inst.class_id,
            models.class_ids()
        )));
    };
    if !frame.label.contains(&inst.id) {
        return Ok(Extracted::Skipped(format!(
            "frame {}: instance {} is not visible (empty mask)",
            frame.id, inst.id
        )));
    }
    let crop = crop_instance(frame, cloud, inst.id, cfg.crop)?;
    let valid: Vec<[f32; 3]> = crop.pcd.iter().flatten().copied().collect();
    let min = match mode {
        Mode::Train { .. } => cfg.min_points.max(1),
        Mode::Eval => 1,
    };
    if valid.len() < min {
        return Ok(Extracted::Skipped(format!(
            "frame {}: instance {} has {} valid points (fewer than {min})",
            frame.id,
            inst.id,
            valid.len()
        )));
    }
    let centre = median(&valid).expect("non-empty");
    let grid = GridFrame::centred(&centre, model.pitch(), cfg.grid_dim);
    if matches!(mode, Mode::Train { .. }) && cfg.min_in_box > 0.0 {
        let inside = in_box_fraction(&valid, &grid);
        if inside < cfg.min_in_box {
            return Ok(Extracted::Skipped(format!(
                "frame {}: instance {} has {:.0}% of its points inside its box (fewer than {:.0}%)",
                frame.id,
                inst.id,
                100.0 * inside,
                100.0 * cfg.min_in_box
            )));
        }
    }
    let mut eval_rng = ChaCha8Rng::seed_from_u64(match mode {
        Mode::Train { .. } => 0,
        Mode::Eval => eval_seed(inst.id, &valid),
    });
    let (crop, rng): (Crop, &mut ChaCha8Rng) = match mode {
        Mode::Train { rng, augmentation } => (augment_crop(crop, augmentation, rng), rng),
        Mode::Eval => (crop, &mut eval_rng),
    };
    let valid_points = crop.valid();
    if valid_points == 0 {
        return Ok(Extracted::Skipped(format!(
            "frame {}: instance {} lost every point to augmentation",
            frame.id, inst.id
        )));
    }
    let pixels = sample_pixels(&crop, cfg.points, rng);
    let points = pixels
        .iter()
        .map(|&i| crop.pcd[i as usize].expect("sampled pixels are valid"))
        .collect();
    let observed = observed_grids(frame, cloud, inst.id, &grid);
    let full = if cfg.full_grids {
        Some(full_grids(frame, index, models, &grid)?)
    } else {
        None
    };
    Ok(Extracted::Sample(Box::new(Sample {
        frame_id: frame.id.clone(),
        instance_id: inst.id,
        class_id: inst.class_id,
        crop,
        points,
        pixels,
        grid,
        pose: inst.cad_to_cam,
        visibility: inst.visibility,
        observed,
        full,
        valid_points,
    })))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_mask_gives_known_box_and_scale() {
        // A 20x10 (w x h) image with a 6 wide, 3 high mask at x 4..10, y 2..5.
        let (w, h) = (20usize, 10usize);
        let inside = |x: usize, y: usize| (4..10).contains(&x) && (2..5).contains(&y);
        assert_eq!(mask_bbox(inside, w, h), Some((2, 4, 5, 10)));
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                if inside(i % w, i / w) {
                    [200, 100, 50]
                } else {
                    [0, 0, 0]
                }
            })
            .collect();
        let pcd: Vec<Option<[f32; 3]>> = (0..w * h)
            .map(|i| inside(i % w, i / w).then_some([i as f32, 0.0, 1.0]))
            .collect();
        let crop = centerize(w, &rgb, &pcd, (2, 4, 5, 10), 12);
        // Longer side 6 -> 12: scale 2, so 12 x 6 pasted at rows 3..9.
        for y in 0..12 {
            for x in 0..12 {
                let filled = (3..9).contains(&y);
                assert_eq!(crop.pcd[y * 12 + x].is_some(), filled, "({x}, {y})");
                assert_eq!(crop.rgb[(y * 12 + x) * 3] == 200, filled);
            }
        }
        assert_eq!(crop.valid(), 72);
        // Nearest: crop pixel (0, 3) is source (4, 2).
        assert_eq!(crop.pcd[3 * 12].unwrap()[0], (2 * w + 4) as f32);
    }

    #[test]
    fn in_box_fraction_counts_points_in_the_grid_cube() {
        // 4 voxels of 1 cm around the origin: the box is -2..2 cm on each axis.
        let grid = GridFrame::centred(&Point3::origin(), 0.01, 4);
        let pts = [
            [0.0, 0.0, 0.0],
            [0.019, -0.019, 0.0],
            [0.021, 0.0, 0.0],
            [0.0, 0.0, -0.5],
        ];
        assert_eq!(in_box_fraction(&pts, &grid), 0.5);
        assert_eq!(in_box_fraction(&pts[..2], &grid), 1.0);
        assert_eq!(in_box_fraction(&[], &grid), 0.0);
    }

    #[test]
    fn point_sampling_tops_up_with_repeats() {
        let crop = Crop {
            size: 4,
            rgb: vec![0; 48],
            pcd: (0..16)
                .map(|i| (i % 3 == 0).then_some([i as f32; 3]))
                .collect(),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let s = sample_pixels(&crop, 10, &mut rng);
        assert_eq!(s.len(), 10);
        assert!(s.iter().all(|&i| i % 3 == 0));
        let mut distinct = s.clone();
        distinct.sort();
        distinct.dedup();
        assert_eq!(
            distinct.len(),
            6,
            "all 6 valid pixels are used before repeats"
        );
        assert_eq!(
            median(&[[1.0, 5.0, 0.0], [3.0, 1.0, 0.0]]).unwrap(),
            Point3::new(2.0, 3.0, 0.0)
        );
    }
}
