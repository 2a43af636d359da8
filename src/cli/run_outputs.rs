//! The files of `morefusion run`: per frame a line of `poses.jsonl`, an overlay and
//! `spawned.json`; at the end `trajectory.txt`, `reconstruction.ply`, `scene.glb` (glTF 2.0
//! binary) and `summary.json`.

use std::io::Write;
use std::path::Path;

use anyhow::anyhow;
use morefusion_data::atomic::write_atomic;
use morefusion_data::frame::Frame;
use morefusion_data::geometry::{Pose, pose_to_rows};
use morefusion_data::models::ModelSet;
use morefusion_infer::fusion::BACKGROUND_RESOLUTION as BACKGROUND_RESOLUTION_M;
use morefusion_infer::odometry::tum_trajectory;
use morefusion_infer::sequence::{CameraPoses, Processed, SequenceSummary};
use morefusion_viz::reconstruction::reconstruction_ply;
use morefusion_viz::scene3d::{
    Scene3d, SceneCamera, SceneFrame, SceneObject, frame_points, write_glb,
};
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

/// The most cameras of the trajectory drawn in `scene.glb` (evenly spaced; the last one always).
const SCENE_CAMERAS: usize = 30;

/// The world-frame 3D scene of a run: the last processed frame's coloured cloud, the cameras of
/// the trajectory, the spawned models (nodes `spawned <map id> <class>`, matrix = `T_cad2world`)
/// and the fused background map's occupied voxels.
fn run_scene(s: &SequenceSummary, models: &ModelSet, last: Option<&(Frame, Pose)>) -> Vec<u8> {
    let points = last
        .map(|(frame, cam_to_world)| frame_points(frame, cam_to_world))
        .unwrap_or_default();
    let cameras = match last {
        Some((frame, _)) => {
            let step = s.trajectory.len().div_ceil(SCENE_CAMERAS).max(1);
            let n = s.trajectory.len();
            s.trajectory
                .iter()
                .enumerate()
                .filter(|(k, _)| k % step == 0 || k + 1 == n)
                .map(|(_, (f, pose))| SceneCamera {
                    name: format!("camera frame {f}"),
                    intrinsics: frame.intrinsics,
                    cam_to_scene: *pose,
                })
                .collect()
        }
        None => Vec::new(),
    };
    let objects = s
        .spawned
        .iter()
        .map(|o| SceneObject {
            name: format!(
                "spawned {} {}",
                o.map_id,
                models
                    .get(o.class_id)
                    .map(|m| m.class.name.as_str())
                    .unwrap_or("?")
            ),
            class_id: o.class_id,
            pose: o.world_pose,
            ghost: false,
        })
        .collect();
    write_glb(&Scene3d {
        models,
        frame: match s.camera_poses {
            CameraPoses::Odometry => SceneFrame::Camera,
            _ => SceneFrame::ZUp,
        },
        points,
        cameras,
        objects,
        voxels: (s.background.clone(), BACKGROUND_RESOLUTION_M),
    })
}

/// `trajectory.txt` (TUM format), `reconstruction.ply`, `scene.glb` and `summary.json`.
pub(super) fn write_summary(
    out: &Path,
    s: &SequenceSummary,
    models: &ModelSet,
    secs: f64,
    last: Option<&(Frame, Pose)>,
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
    write_atomic(&out.join("scene.glb"), &run_scene(s, models, last)).map_err(|e| anyhow!(e))?;
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&s.to_json(secs))?.as_bytes(),
    )
    .map_err(|e| anyhow!(e))
}
