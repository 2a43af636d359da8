//! `morefusion refine`: the rows of a pose list ([`morefusion_data::pose_list`]) refined frame by
//! frame with one [`Method`], and written back as the list came (BOP CSV or JSON).

use std::collections::BTreeMap;

use burn::tensor::Device;
use morefusion_data::bop::{BopResult, results_csv};
use morefusion_data::frame::Frame;
use morefusion_data::geometry::{Pose, pose_to_rows};
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::ModelSet;
use morefusion_data::pose_list::PoseRow;
use serde_json::json;

use crate::refine::{Hypothesis, IccModels, Method, RefineConfig, assign_instances, refine_frame};

/// A refined row.
#[derive(Debug, Clone, Copy)]
pub struct RefinedRow {
    /// The refined pose, `T_cad2cam`.
    pub pose: Pose,
    /// The labelled instance the row was refined as.
    pub instance_id: u16,
    /// Against the frame's ground truth, where it has the instance.
    pub errors: Option<PoseErrors>,
}

/// The refinement of one frame's rows.
pub struct FrameRefinement {
    /// `(row index, refined row)`.
    pub refined: Vec<(usize, RefinedRow)>,
    /// Class-level rows that matched no labelled instance of their class (left as they were).
    pub unassigned: usize,
    /// Seconds the refinement took.
    pub seconds: f64,
    /// What was left out, and why.
    pub warnings: Vec<String>,
}

/// Refines the rows `members` (indices into `rows`, all of `frame`, all with a pose) jointly.
/// Rows without an instance id (BOP CSV) get the nearest labelled instance of their class
/// ([`assign_instances`]).
#[allow(clippy::too_many_arguments)]
pub fn refine_rows(
    frame: &Frame,
    rows: &[PoseRow],
    members: &[usize],
    models: &ModelSet,
    icc_models: &mut IccModels,
    method: Method,
    cfg: &RefineConfig,
    device: &Device,
) -> FrameRefinement {
    let with_pose: Vec<(usize, Pose)> = members
        .iter()
        .filter_map(|&m| rows[m].pose.map(|p| (m, p)))
        .collect();
    // Only BOP rows need it: the centroids back-project every labelled instance.
    let assigned = if with_pose
        .iter()
        .all(|(m, _)| rows[*m].instance_id.is_some())
    {
        vec![None; with_pose.len()]
    } else {
        let class_level: Vec<(u32, Pose, f64)> = with_pose
            .iter()
            .map(|&(m, pose)| (rows[m].class_id, pose, rows[m].score))
            .collect();
        assign_instances(frame, &class_level)
    };
    let mut hyps = Vec::new();
    let mut which = Vec::new();
    let mut unassigned = 0;
    for (&(m, pose), guess) in with_pose.iter().zip(assigned) {
        let Some(instance_id) = rows[m].instance_id.or(guess) else {
            unassigned += 1;
            continue;
        };
        hyps.push(Hypothesis {
            instance_id,
            class_id: rows[m].class_id,
            pose,
        });
        which.push(m);
    }
    let t = std::time::Instant::now();
    let (poses, warnings) = refine_frame(frame, &hyps, models, icc_models, method, cfg, device);
    let seconds = t.elapsed().as_secs_f64();
    let refined = which
        .iter()
        .zip(&hyps)
        .zip(poses)
        .map(|((&m, hyp), pose)| {
            let errors = frame
                .instances
                .iter()
                .find(|x| x.id == hyp.instance_id)
                .zip(models.get(hyp.class_id))
                .map(|(inst, model)| {
                    PoseErrors::compute(
                        &model.points,
                        &inst.cad_to_cam,
                        &pose,
                        model.class.symmetric,
                    )
                });
            (
                m,
                RefinedRow {
                    pose,
                    instance_id: hyp.instance_id,
                    errors,
                },
            )
        })
        .collect();
    FrameRefinement {
        refined,
        unassigned,
        seconds,
        warnings,
    }
}

/// BOP results CSV of the refined list: every input row, refined where it was (others keep
/// their pose), the refinement's seconds (`image_seconds`, by row) added to the image's time.
pub fn refined_csv(
    rows: &[PoseRow],
    refined: &[Option<RefinedRow>],
    image_seconds: &BTreeMap<usize, f64>,
) -> String {
    let out: Vec<BopResult> = rows
        .iter()
        .enumerate()
        .filter_map(|(m, r)| {
            let pose = refined[m].as_ref().map(|x| x.pose).or(r.pose)?;
            Some(BopResult {
                scene_id: r.scene,
                im_id: r.image,
                obj_id: r.class_id,
                score: r.score,
                pose,
                time: r.time.max(0.0) + image_seconds.get(&m).copied().unwrap_or(0.0),
            })
        })
        .collect();
    results_csv(&out)
}

/// JSON of the refined list: the input rows with, where refined, the refined pose
/// (`prediction`), the instance, the method and the errors against the truth.
pub fn refined_json(
    rows: &[PoseRow],
    refined: &[Option<RefinedRow>],
    method: Method,
) -> serde_json::Value {
    rows.iter()
        .enumerate()
        .map(|(m, r)| {
            let mut v = r.json.clone();
            v["scene_id"] = json!(r.scene);
            v["image_id"] = json!(r.image);
            v["class_id"] = json!(r.class_id);
            if let Some(x) = &refined[m] {
                v["prediction"] = json!(pose_to_rows(&x.pose));
                v["instance_id"] = json!(x.instance_id);
                v["method"] = json!(method.name());
                if let Some(e) = &x.errors {
                    // All of eval's error fields (rotation and translation too), so that the
                    // refined list reads back as eval's `results.json`.
                    v["errors"] = json!(e);
                }
            }
            v
        })
        .collect()
}
