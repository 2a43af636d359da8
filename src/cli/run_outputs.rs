//! The files of `morefusion run`: per frame a line of `poses.jsonl`, an overlay and
//! `spawned.json`; at the end `trajectory.txt`, `reconstruction.ply` and `summary.json`.

use std::io::Write;
use std::path::Path;

use anyhow::anyhow;
use morefusion_data::atomic::write_atomic;
use morefusion_data::frame::Frame;
use morefusion_data::geometry::{Pose, pose_to_rows};
use morefusion_data::models::ModelSet;
use morefusion_infer::odometry::tum_trajectory;
use morefusion_infer::sequence::{Processed, SequenceSummary};
use morefusion_viz::reconstruction::reconstruction_ply;
use morefusion_viz::visualize::{label_color, pose_overlay};
use serde_json::json;

/// One frame's outputs: its line of `poses.jsonl`, its overlay (every object of the map drawn in
/// its instance colour at its current pose) and `spawned.json` as it stands.
pub(super) fn write_frame(
    out: &Path,
    poses_file: &mut std::fs::File,
    f: usize,
    frame: &Frame,
    done: &Processed,
    models: &ModelSet,
) -> anyhow::Result<()> {
    let report = &done.report;
    writeln!(poses_file, "{}", serde_json::to_string(&done.to_json(f))?)?;
    poses_file.flush()?;
    let world_to_cam = done.cam_to_world.inverse();
    let (drawn, colors): (Vec<_>, Vec<_>) = report
        .objects
        .iter()
        .filter_map(|o| {
            let m = models.get(o.class_id)?;
            Some((
                (&m.mesh, world_to_cam * o.world_pose),
                label_color(o.map_id as u16),
            ))
        })
        .unzip();
    pose_overlay(&frame.intrinsics, &frame.rgb, &drawn, &colors)
        .save_png(&out.join("overlays").join(format!("{f:06}.png")))
        .map_err(|e| anyhow!(e))?;
    let spawned: Vec<serde_json::Value> = report
        .objects
        .iter()
        .filter(|o| o.spawned)
        .map(|o| json!({"map_id": o.map_id, "class_id": o.class_id, "T_cad2world": pose_to_rows(&o.world_pose)}))
        .collect();
    write_atomic(
        &out.join("spawned.json"),
        serde_json::to_string_pretty(&spawned)?.as_bytes(),
    )
    .map_err(|e| anyhow!(e))
}

/// `trajectory.txt` (TUM format), `reconstruction.ply` and `summary.json`, then the line that
/// names the files.
pub(super) fn write_summary(
    out: &Path,
    s: &SequenceSummary,
    models: &ModelSet,
    secs: f64,
) -> anyhow::Result<()> {
    write_atomic(
        &out.join("trajectory.txt"),
        tum_trajectory(&s.trajectory).as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    let spawned: Vec<(u32, Pose)> = s
        .spawned
        .iter()
        .map(|o| (o.class_id, o.world_pose))
        .collect();
    write_atomic(
        &out.join("reconstruction.ply"),
        &reconstruction_ply(models, &spawned, &s.background),
    )
    .map_err(|e| anyhow!(e))?;
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&s.to_json(secs))?.as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    println!(
        "wrote {}/{{poses.jsonl (per frame), trajectory.txt, spawned.json, reconstruction.ply, summary.json, overlays/}}",
        out.display()
    );
    Ok(())
}
