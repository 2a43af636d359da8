//! `eval --refine METHOD`: the network's poses of each frame refined jointly (ICP, ICC or
//! ICC+ICP, as `refine` and `predict --refine` do) before they are scored, so that the whole
//! table (AUCs, rotation and translation errors, flips) describes the refined poses.

use std::collections::BTreeMap;

use anyhow::anyhow;
use burn::tensor::Device;
use morefusion_data::models::ModelSet;
use morefusion_data::pose_list::{PoseRow, rows_by_frame};
use morefusion_infer::refine::{IccModels, Method, RefineConfig};
use morefusion_infer::refine_poses::refine_rows;
use morefusion_train::evaluate::InstanceResult;
use morefusion_train::progress::println_above;
use morefusion_train::source::FrameList;

/// Refines the predictions of `results` (all of frames of `list`) frame by frame with
/// `method`: each refined instance gets its refined pose and that pose's errors against the
/// truth, and its frame's `image_seconds` grows by the refinement's time. Missed instances and
/// poses the method returns unchanged stay as they were. Returns how many poses changed.
pub fn refine_results(
    results: &mut [InstanceResult],
    list: &FrameList,
    models: &ModelSet,
    method: Method,
    device: &Device,
) -> anyhow::Result<usize> {
    let rows: Vec<PoseRow> = results.iter().map(row_of).collect();
    let frames = rows_by_frame(&rows);
    let index: BTreeMap<(u32, u32), usize> = list
        .ids
        .iter()
        .enumerate()
        .map(|(k, &id)| (id, k))
        .collect();
    let device = device.clone().autodiff();
    let (mut icc_models, cfg) = (IccModels::default(), RefineConfig::default());
    let bar = morefusion_train::progress::bar(frames.len() as u64, "frames refined", true);
    let mut changed = 0;
    for ((scene, image), members) in &frames {
        let k = *index
            .get(&(*scene, *image))
            .ok_or_else(|| anyhow!("scene {scene} image {image}: not in the evaluated frames"))?;
        let frame = list.read(k, models).map_err(|e| anyhow!(e))?;
        let done = refine_rows(
            &frame,
            &rows,
            members,
            models,
            &mut icc_models,
            method,
            &cfg,
            &device,
        );
        for w in done.warnings {
            println_above(&bar, format!("scene {scene} image {image}: {w}"));
        }
        for (m, refined) in done.refined {
            let r = &mut results[m];
            if r.prediction != Some(refined.pose) {
                changed += 1;
            }
            r.prediction = Some(refined.pose);
            if let Some(e) = refined.errors {
                r.errors = e;
            }
        }
        for &m in members {
            results[m].image_seconds += done.seconds;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(changed)
}

/// The pose-list row of an evaluated instance (its instance id known: no assignment needed).
fn row_of(r: &InstanceResult) -> PoseRow {
    PoseRow {
        scene: r.scene_id,
        image: r.image_id,
        instance_id: Some(r.instance_id),
        class_id: r.class_id,
        pose: r.prediction,
        score: f64::from(r.confidence),
        time: r.image_seconds,
        json: serde_json::Value::Null,
    }
}
