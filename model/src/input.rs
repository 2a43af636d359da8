//! The network's batched input and ground truth, as Burn tensors.

use burn::tensor::{Device, Int, Tensor, TensorData};

/// The most object classes a network may have (YCB-Video 21, the BOP datasets up to 30).
pub const MAX_CLASSES: usize = 1000;

/// ImageNet normalisation of the RGB crop (notes §1.2), in RGB order.
pub const RGB_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviations of the RGB crop (notes §1.2), in RGB order.
pub const RGB_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// Occupancy channels, in order: self, other, free, unknown.
pub const OCCUPANCY_CHANNELS: usize = 4;

/// A batch of samples for the pose network.
#[derive(Debug, Clone)]
pub struct PoseBatch {
    /// Masked crops, normalised: `[batch, 3, crop, crop]`.
    pub rgb: Tensor<4>,
    /// Crop pixel index (`y * crop + x`) of each sampled point: `[batch, points]`.
    pub pixels: Tensor<2, Int>,
    /// Sampled points in the camera frame, metres: `[batch, points, 3]`.
    pub points: Tensor<3>,
    /// Centre of voxel (0, 0, 0), camera frame: `[batch, 3]`.
    pub origin: Tensor<2>,
    /// Voxel pitch, metres: `[batch]`.
    pub pitch: Tensor<1>,
    /// Class ids 1..=`[network] classes`: `[batch]`.
    pub class_ids: Tensor<1, Int>,
    /// Occupancy of the surroundings (self, other, free, unknown): `[batch, 4, D, D, D]`.
    pub occupancy: Tensor<5>,
    /// Ground-truth rotation (w, x, y, z): `[batch, 4]`.
    pub quaternion: Tensor<2>,
    /// Ground-truth translation, metres: `[batch, 3]`.
    pub translation: Tensor<2>,
    /// Model points for the loss, CAD frame: `[batch, model_points, 3]`.
    pub model_points: Tensor<3>,
    /// 1 for classes evaluated with ADD-S: `[batch]`.
    pub symmetric: Tensor<1>,
}

/// One sample turned into flat arrays, before stacking (made from a dataset sample by
/// `morefusion_predict::flat_sample`).
#[derive(Debug, Clone)]
pub struct FlatSample {
    /// Masked crop, normalised, channel-major: `3 * crop * crop`.
    pub rgb: Vec<f32>,
    /// Crop pixel index of each sampled point: `points`.
    pub pixels: Vec<i64>,
    /// Sampled points, camera frame, metres: `points * 3`.
    pub points: Vec<f32>,
    /// Centre of voxel (0, 0, 0), camera frame, metres.
    pub origin: [f32; 3],
    /// Voxel pitch, metres.
    pub pitch: f32,
    /// Class id, 1..=`[network] classes` (checked by the training set-up and the network file).
    pub class_id: i64,
    /// Occupancy of the surroundings, channel-major: `4 * D^3`.
    pub occupancy: Vec<f32>,
    /// Ground-truth rotation (w, x, y, z).
    pub quaternion: [f32; 4],
    /// Ground-truth translation, metres.
    pub translation: [f32; 3],
    /// Model points for the loss, CAD frame: `model_points * 3`.
    pub model_points: Vec<f32>,
    /// 1 for classes evaluated with ADD-S, else 0.
    pub symmetric: f32,
}

impl PoseBatch {
    /// Stacks flat samples of equal shapes. `crop`, `points`, `grid` and `model_points` are the
    /// per-sample sizes; a sample of another size is an error naming it.
    pub fn stack(
        items: &[FlatSample],
        crop: usize,
        grid: usize,
        device: &Device,
    ) -> Result<Self, crate::ModelError> {
        let (p, m) = check_shapes(items, crop, grid)?;
        let b = items.len();
        let occupancy = [b, OCCUPANCY_CHANNELS, grid, grid, grid];
        Ok(Self {
            rgb: stacked(items, |it| &it.rgb, [b, 3, crop, crop], device),
            pixels: stacked_int(items, |it| &it.pixels, [b, p], device),
            points: stacked(items, |it| &it.points, [b, p, 3], device),
            origin: stacked(items, |it| &it.origin, [b, 3], device),
            pitch: stacked(items, |it| std::slice::from_ref(&it.pitch), [b], device),
            class_ids: stacked_int(items, |it| std::slice::from_ref(&it.class_id), [b], device),
            occupancy: stacked(items, |it| &it.occupancy, occupancy, device),
            quaternion: stacked(items, |it| &it.quaternion, [b, 4], device),
            translation: stacked(items, |it| &it.translation, [b, 3], device),
            model_points: stacked(items, |it| &it.model_points, [b, m, 3], device),
            symmetric: stacked(items, |it| std::slice::from_ref(&it.symmetric), [b], device),
        })
    }
}

/// The points per sample `p` and model points `m` of a non-empty batch whose samples all have
/// the sizes of the first (and `crop`, `grid`) and a class in 1..=`MAX_CLASSES`; else an error
/// naming the first sample that differs.
fn check_shapes(
    items: &[FlatSample],
    crop: usize,
    grid: usize,
) -> Result<(usize, usize), crate::ModelError> {
    let first = items.first().ok_or(crate::ModelError::EmptyBatch)?;
    let p = first.pixels.len();
    let m = first.model_points.len() / 3;
    for (k, it) in items.iter().enumerate() {
        let ok = it.rgb.len() == 3 * crop * crop
            && it.pixels.len() == p
            && it.points.len() == 3 * p
            && it.occupancy.len() == OCCUPANCY_CHANNELS * grid * grid * grid
            && it.model_points.len() == 3 * m;
        if !ok {
            return Err(crate::ModelError::BatchShapes {
                sample: k,
                detail: format!(
                    "rgb {}, pixels {}, points {}, occupancy {}, model points {} \
                     (expected {} / {p} / {} / {} / {})",
                    it.rgb.len(),
                    it.pixels.len(),
                    it.points.len(),
                    it.occupancy.len(),
                    it.model_points.len(),
                    3 * crop * crop,
                    3 * p,
                    OCCUPANCY_CHANNELS * grid * grid * grid,
                    3 * m
                ),
            });
        }
        if !(1..=MAX_CLASSES as i64).contains(&it.class_id) {
            return Err(crate::ModelError::BatchClass {
                sample: k,
                class: it.class_id,
                max: MAX_CLASSES,
            });
        }
    }
    Ok((p, m))
}

/// One field of every sample, concatenated in batch order, as a float tensor of `shape`.
fn stacked<const D: usize>(
    items: &[FlatSample],
    field: impl Fn(&FlatSample) -> &[f32],
    shape: [usize; D],
    device: &Device,
) -> Tensor<D> {
    let data: Vec<f32> = items
        .iter()
        .flat_map(|it| field(it).iter().copied())
        .collect();
    Tensor::from_data(TensorData::new(data, shape), device)
}

/// [`stacked`] for an integer field.
fn stacked_int<const D: usize>(
    items: &[FlatSample],
    field: impl Fn(&FlatSample) -> &[i64],
    shape: [usize; D],
    device: &Device,
) -> Tensor<D, Int> {
    let data: Vec<i64> = items
        .iter()
        .flat_map(|it| field(it).iter().copied())
        .collect();
    Tensor::from_data(TensorData::new(data, shape), device)
}

/// A synthetic batch with plausible geometry (points around a centre 0.6 m ahead, grid frame
/// around them, random pixels and crops), for tests and benchmarks.
pub fn synthetic_batch(
    batch: usize,
    crop: usize,
    points: usize,
    grid: usize,
    model_points: usize,
    seed: u64,
    device: &Device,
) -> PoseBatch {
    let items = synthetic_samples(batch, crop, points, grid, model_points, seed);
    PoseBatch::stack(&items, crop, grid, device).expect("consistent synthetic shapes")
}

/// The samples of [`synthetic_batch`].
pub fn synthetic_samples(
    batch: usize,
    crop: usize,
    points: usize,
    grid: usize,
    model_points: usize,
    seed: u64,
) -> Vec<FlatSample> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let pitch = 0.006f32;
    (0..batch)
        .map(|b| {
            let centre = [
                rng.random_range(-0.1..0.1f32),
                rng.random_range(-0.1..0.1f32),
                0.6 + rng.random_range(-0.05..0.05f32),
            ];
            let half = (grid as f32 / 2.0 - 0.5) * pitch;
            let pts: Vec<f32> = (0..points)
                .flat_map(|_| {
                    (0..3)
                        .map(|k| centre[k] + rng.random_range(-0.05..0.05f32))
                        .collect::<Vec<_>>()
                })
                .collect();
            let g = grid * grid * grid;
            let mut occupancy = vec![0f32; OCCUPANCY_CHANNELS * g];
            for i in 0..g {
                occupancy[rng.random_range(0..OCCUPANCY_CHANNELS) * g + i] = 1.0;
            }
            let q: [f32; 4] = {
                let v: [f32; 4] = [
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                ];
                let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-3);
                v.map(|x| x / n)
            };
            FlatSample {
                rgb: (0..3 * crop * crop)
                    .map(|_| rng.random_range(-2.0..2.0f32))
                    .collect(),
                pixels: (0..points)
                    .map(|_| rng.random_range(0..(crop * crop) as i64))
                    .collect(),
                points: pts,
                origin: [centre[0] - half, centre[1] - half, centre[2] - half],
                pitch,
                class_id: 1 + (b % 21) as i64,
                occupancy,
                quaternion: q,
                translation: centre,
                model_points: (0..3 * model_points)
                    .map(|_| rng.random_range(-0.05..0.05f32))
                    .collect(),
                symmetric: (b % 2) as f32,
            }
        })
        .collect()
}
