//! Validation during training: the class-mean ADD(-S) / ADD-S AUC of the network on a fixed
//! subset of the validation split (the same error table as `eval`), and the batch ADD(-S)
//! logged with each step.

use burn::module::Module;
use burn::tensor::Device;
use morefusion_data::error_table::ErrorTable;
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::ModelSet;
use morefusion_model::input::{FlatSample, PoseBatch};
use morefusion_model::network::PoseNet;
use morefusion_predict::{best_poses, output_poses, pose_from_wxyz};
use rayon::prelude::*;

use crate::data::SampleDataset;
use crate::error::TrainError;

/// Evenly spaced fixed validation subset of `n` of `len` items (all when `n` is 0 or larger).
pub fn val_subset(len: usize, n: usize) -> Vec<usize> {
    if n == 0 || n >= len {
        return (0..len).collect();
    }
    (0..n).map(|i| i * len / n).collect()
}

/// Validation result: class-mean AUCs of ADD(-S) and ADD-S.
#[derive(Debug, Clone, Copy)]
pub struct ValResult {
    /// Class-mean ADD(-S) AUC in [0, 1].
    pub auc: f64,
    /// Class-mean ADD-S AUC in [0, 1].
    pub auc_add_s: f64,
    /// Instances validated.
    pub instances: usize,
    /// Of them, instances without a pose.
    pub missed: usize,
    /// The class mean of the asymmetric classes' median rotation errors, degrees (NaN when
    /// the subset has no asymmetric class): how far the network is from learning which way
    /// the objects face, beside the AUC.
    pub rotation_median_deg: f64,
}

/// Runs the network (validation snapshot) on `indices` of an evaluation dataset and returns the
/// class-mean AUCs; instances that yield no sample count as missed (infinite error).
pub fn validate(
    net: &PoseNet,
    ds: &SampleDataset,
    indices: &[usize],
    models: &ModelSet,
    crop: usize,
    grid: usize,
    device: &Device,
) -> Result<ValResult, TrainError> {
    let net = net.valid();
    let mut errors = ErrorTable::new();
    let mut missed = 0;
    for chunk in indices.chunks(16) {
        // An item that yields no sample is a miss, whatever the reason.
        let items: Vec<(usize, Option<FlatSample>)> =
            chunk.par_iter().map(|&i| (i, ds.item(i).ok())).collect();
        let mut ok = Vec::new();
        for (i, r) in items {
            match r {
                Some(s) => ok.push(s),
                None => {
                    missed += 1;
                    errors.push(ds.target_class(i), f64::NAN, None);
                }
            }
        }
        if ok.is_empty() {
            continue;
        }
        let batch = PoseBatch::stack(&ok, crop, grid, device)?;
        let poses = best_poses(&net, &batch);
        for (s, (pose, _)) in ok.iter().zip(poses) {
            let class = s.class_id as u32;
            let model = models.require(class)?;
            let truth = pose_from_wxyz(s.quaternion.map(f64::from), s.translation.map(f64::from));
            let err = PoseErrors::compute(&model.points, &truth, &pose, model.class.symmetric);
            errors.push(class, f64::NAN, Some(err));
        }
    }
    // The class mean of the eval table (paper Table 1), as `eval` reports it.
    let mean = errors.class_mean();
    Ok(ValResult {
        auc: mean.auc_add_or_add_s / 100.0,
        auc_add_s: mean.auc_add_s / 100.0,
        instances: indices.len(),
        missed,
        rotation_median_deg: mean.rotation_deg_median,
    })
}

/// Mean ADD(-S) of the poses of a training batch (host side, no gradient; the rigid fit
/// where the network has the coordinate head, else the most confident points).
pub(crate) fn batch_add(
    out: &morefusion_model::heads::PoseOutput,
    batch: &PoseBatch,
    items: &[FlatSample],
) -> f64 {
    let poses = output_poses(out, batch);
    let mut sum = 0.0;
    for (s, (pred, _)) in items.iter().zip(&poses) {
        let truth = pose_from_wxyz(s.quaternion.map(f64::from), s.translation.map(f64::from));
        let pts: Vec<nalgebra::Point3<f32>> = s
            .model_points
            .chunks_exact(3)
            .map(|c| nalgebra::Point3::new(c[0], c[1], c[2]))
            .collect();
        let e = PoseErrors::compute(&pts, &truth, pred, s.symmetric > 0.5);
        sum += e.add_or_add_s;
    }
    sum / items.len().max(1) as f64
}
