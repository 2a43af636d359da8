//! A scene's frames through the multi-view system (paper §3.1, Figure 2), with what `morefusion
//! run` reports: where the camera poses come from (the dataset's, or RGB-D odometry), the
//! per-frame [`Pipeline`], and at the end the errors of the spawned CAD models and of every
//! single-view hypothesis against the truth, and the odometry drift.
//!
//! The runner owns no files: the caller reads the frames, writes what it wants of each
//! [`Processed`] frame (poses, overlays) and of the [`SequenceSummary`].

use std::collections::HashMap;
use std::time::Instant;

use morefusion_data::error_table::ErrorTable;
use morefusion_data::frame::Frame;
use morefusion_data::geometry::{Pose, pose_to_rows};
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::ModelSet;
use nalgebra::Point3;
use serde_json::json;

use crate::odometry::{Odometry, OdometryConfig, OdometryError, TrajectoryErrors};
use crate::pipeline::{FrameReport, Pipeline, STAGES};

morefusion_choice::choice! {
    /// Where the camera poses come from (`run --poses`).
    pub enum CameraPoses ("camera poses") {
        /// The frames' camera poses (the robot-arm case).
        Dataset = "dataset",
        /// Track the camera by RGB-D odometry; the dataset's poses, where present, only anchor
        /// the first frame and measure the drift.
        Odometry = "odometry",
        /// The dataset's when the first frame has one, else odometry.
        Auto = "auto",
    }
}

/// A frame the runner processed.
pub struct Processed {
    /// The camera pose used (the dataset's or the tracked one).
    pub cam_to_world: Pose,
    /// What the pipeline did with the frame.
    pub report: FrameReport,
}

/// What happened to one frame.
pub struct FrameStep {
    /// Things the user should know, one line each (the switch to odometry, the pipeline's
    /// warnings), processed or not.
    pub notes: Vec<String>,
    /// The processed frame, or why it was skipped (odometry lost, no camera pose).
    pub outcome: Result<Box<Processed>, FrameSkipped>,
}

/// Why a frame of a sequence was skipped: it has no camera pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameSkipped {
    /// The dataset gives no camera pose for the frame and odometry was not asked for.
    #[error("no camera pose; use --poses odometry")]
    NoCameraPose,
    /// RGB-D odometry could not register the frame.
    #[error(transparent)]
    TrackingLost(OdometryError),
}

/// Odometry statistics of a run that tracked the camera.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct OdometryStats {
    /// Frames registered.
    pub tracked_frames: usize,
    /// Frames the registration failed on (skipped).
    pub lost_frames: usize,
    /// Mean registration time, seconds.
    pub seconds_per_frame: f64,
    /// Against the dataset's camera poses, where the frames have them.
    pub drift: Option<TrajectoryErrors>,
}

/// A spawned CAD model at the end of the run, with its error where the truth is known.
#[derive(Debug, Clone)]
pub struct SpawnedObject {
    /// Map id of the instance.
    pub map_id: u32,
    /// Its class.
    pub class_id: u32,
    /// The spawned model's pose, `T_cad2world`.
    pub world_pose: Pose,
    /// ADD(-S) error (metres) and the visibility in the last frame that showed the object.
    pub error: Option<(f64, f64)>,
}

/// The result of a whole run.
pub struct SequenceSummary {
    /// Frames processed.
    pub frames: usize,
    /// Instances in the map.
    pub instances: usize,
    /// The spawned CAD models.
    pub spawned: Vec<SpawnedObject>,
    /// Objects seen with some visibility.
    pub objects_in_view: usize,
    /// Errors of the spawned models.
    pub multi_view: ErrorTable,
    /// Errors of every single-view hypothesis.
    pub single_view: ErrorTable,
    /// The camera poses as resolved (never [`CameraPoses::Auto`]).
    pub camera_poses: CameraPoses,
    /// `(frame, T_cam2world)` of every processed frame.
    pub trajectory: Vec<(usize, Pose)>,
    /// Odometry statistics, where the camera was tracked.
    pub odometry: Option<OdometryStats>,
    /// Mean seconds per processed frame of each of [`STAGES`].
    pub stage_seconds_per_frame: [f64; 5],
    /// Occupied background voxel centres (world frame, metres), for the reconstruction.
    pub background: Vec<Point3<f64>>,
}

/// Odometry drift (largest camera position error against the dataset's poses) beyond which a
/// run's tracking is reported as failed, metres: 5 cm, two grid voxels of a large object.
const DRIFT_FAILED_M: f64 = 0.05;
/// The same for the orientation, degrees.
const DRIFT_FAILED_DEG: f64 = 10.0;

/// Occupancy probability above which a background voxel counts as occupied.
const OCCUPIED_PROBABILITY: f64 = 0.5;

/// Walks a sequence frame by frame through a [`Pipeline`].
pub struct SequenceRun<'a> {
    pipe: Pipeline<'a>,
    models: &'a ModelSet,
    poses: CameraPoses,
    odometry: Odometry,
    odometry_seconds: f64,
    odometry_lost: usize,
    /// `(frame, estimated T_cam2world, the dataset's when it has one)`.
    trajectory: Vec<(usize, Pose, Option<Pose>)>,
    single_view: ErrorTable,
    /// By instance label: class, T_cad2world of the truth, visibility in the last frame.
    last_truth: HashMap<u16, (u32, Pose, f64)>,
    stage_totals: [f64; 5],
    done: usize,
}

impl<'a> SequenceRun<'a> {
    /// A run of `pipe` with camera poses from `poses`.
    pub fn new(pipe: Pipeline<'a>, models: &'a ModelSet, poses: CameraPoses) -> Self {
        Self {
            pipe,
            models,
            poses,
            odometry: Odometry::new(OdometryConfig::default())
                .expect("the default odometry settings are valid"),
            odometry_seconds: 0.0,
            odometry_lost: 0,
            trajectory: Vec::new(),
            single_view: ErrorTable::new(),
            last_truth: HashMap::new(),
            stage_totals: [0.0; 5],
            done: 0,
        }
    }

    /// The pipeline being run.
    pub fn pipeline(&self) -> &Pipeline<'a> {
        &self.pipe
    }

    /// Map instances so far.
    pub fn instances(&self) -> usize {
        self.pipe.map.instances.len()
    }

    /// The camera pose of frame `f`, or why it has none.
    fn camera_pose(
        &mut self,
        f: usize,
        frame: &Frame,
        notes: &mut Vec<String>,
    ) -> Result<Pose, FrameSkipped> {
        if self.poses == CameraPoses::Auto {
            self.poses = if frame.cam_to_world.is_some() {
                CameraPoses::Dataset
            } else {
                notes.push(format!(
                    "frame {f} has no camera pose: tracking the camera by RGB-D odometry"
                ));
                CameraPoses::Odometry
            };
        }
        if self.poses == CameraPoses::Odometry {
            let t = Instant::now();
            let tracked = self.odometry.track(&frame.cloud(), frame.cam_to_world);
            self.odometry_seconds += t.elapsed().as_secs_f64();
            return tracked.map(|t| t.cam_to_world).map_err(|e| {
                self.odometry_lost += 1;
                FrameSkipped::TrackingLost(e)
            });
        }
        frame.cam_to_world.ok_or(FrameSkipped::NoCameraPose)
    }

    /// Processes frame `f` (its index in the sequence).
    pub fn process(&mut self, f: usize, frame: &Frame) -> FrameStep {
        let mut notes = Vec::new();
        let outcome = self.process_frame(f, frame, &mut notes);
        FrameStep { notes, outcome }
    }

    fn process_frame(
        &mut self,
        f: usize,
        frame: &Frame,
        notes: &mut Vec<String>,
    ) -> Result<Box<Processed>, FrameSkipped> {
        let cam_to_world = self.camera_pose(f, frame, notes)?;
        self.trajectory.push((f, cam_to_world, frame.cam_to_world));
        // The truth in the world frame: the dataset's camera pose where known (so odometry
        // drift counts against the estimates), else the estimated one.
        let truth_cam_to_world = frame.cam_to_world.unwrap_or(cam_to_world);
        let report = self.pipe.process(frame, &cam_to_world);
        notes.extend(report.warnings.iter().map(|w| format!("frame {f}: {w}")));
        for (total, s) in self.stage_totals.iter_mut().zip(report.seconds) {
            *total += s;
        }
        for inst in frame.instances.iter().filter(|i| i.class_id > 0) {
            self.last_truth.insert(
                inst.id,
                (
                    inst.class_id,
                    truth_cam_to_world * inst.cad_to_cam,
                    inst.visibility.unwrap_or(1.0),
                ),
            );
        }
        for o in report.objects.iter().filter(|o| o.updated) {
            if let (Some(inst), Some(m)) = (
                frame.instances.iter().find(|i| i.id == o.label),
                self.models.get(o.class_id),
            ) {
                let e = PoseErrors::compute(
                    &m.points,
                    &(truth_cam_to_world * inst.cad_to_cam),
                    &o.world_pose,
                    m.class.symmetric,
                );
                self.single_view
                    .push(o.class_id, inst.visibility.unwrap_or(f64::NAN), Some(e));
            }
        }
        self.done += 1;
        Ok(Box::new(Processed {
            cam_to_world,
            report,
        }))
    }

    /// The errors and statistics of the run.
    pub fn finish(self) -> SequenceSummary {
        let camera_poses = match self.poses {
            CameraPoses::Auto => CameraPoses::Dataset,
            p => p,
        };
        let odometry = (camera_poses == CameraPoses::Odometry).then(|| {
            let pairs: Vec<(Pose, Pose)> = self
                .trajectory
                .iter()
                .filter_map(|(_, e, t)| t.map(|t| (*e, t)))
                .collect();
            OdometryStats {
                tracked_frames: self.trajectory.len(),
                lost_frames: self.odometry_lost,
                seconds_per_frame: self.odometry_seconds
                    / (self.trajectory.len() + self.odometry_lost).max(1) as f64,
                drift: TrajectoryErrors::compute(&pairs),
            }
        });
        // Final spawned poses against the truth of the instance they were last associated with.
        let mut multi_view = ErrorTable::new();
        let mut spawned = Vec::new();
        for inst in &self.pipe.map.instances {
            let Some(pose) = inst.spawned else { continue };
            let label = self.pipe.last_label.get(&inst.id).copied().unwrap_or(0);
            let error = match (self.last_truth.get(&label), self.models.get(inst.class_id)) {
                (Some((_, truth, vis)), Some(m)) => {
                    let e = PoseErrors::compute(&m.points, truth, &pose, m.class.symmetric);
                    multi_view.push(inst.class_id, *vis, Some(e));
                    Some((e.add_or_add_s, *vis))
                }
                _ => None,
            };
            spawned.push(SpawnedObject {
                map_id: inst.id,
                class_id: inst.class_id,
                world_pose: pose,
                error,
            });
        }
        let frames = self.done;
        SequenceSummary {
            frames,
            instances: self.pipe.map.instances.len(),
            spawned,
            objects_in_view: self
                .last_truth
                .values()
                .filter(|(_, _, v)| *v > 0.0)
                .count(),
            multi_view,
            single_view: self.single_view,
            camera_poses,
            trajectory: self.trajectory.iter().map(|(f, p, _)| (*f, *p)).collect(),
            odometry,
            stage_seconds_per_frame: self.stage_totals.map(|t| t / frames.max(1) as f64),
            background: self
                .pipe
                .map
                .background
                .occupied_centres(OCCUPIED_PROBABILITY),
        }
    }
}

impl Processed {
    /// The frame's line of `poses.jsonl` (`f`: its index in the sequence).
    pub fn to_json(&self, f: usize) -> serde_json::Value {
        json!({
            "frame": f,
            "T_cam2world": pose_to_rows(&self.cam_to_world),
            "objects": self.report.objects,
            "created": self.report.created,
            "spawned_now": self.report.spawned_now,
            "seconds": self.report.seconds,
        })
    }
}

impl SequenceSummary {
    /// What `morefusion run` prints at the end: the table of spawned objects with their errors,
    /// the AUCs of the spawned models and of the single-view hypotheses, the odometry drift and
    /// the seconds per frame of each stage (`secs`: the wall time of the run).
    pub fn report(&self, models: &ModelSet, secs: f64) -> String {
        use std::fmt::Write;
        let mut r = String::new();
        // Writing to a String cannot fail.
        let _ = writeln!(
            r,
            "\n| map id | class | visibility (last frame) | ADD(-S) mm |\n|---:|---|---:|---:|"
        );
        for o in &self.spawned {
            if let (Some((add, vis)), Some(m)) = (o.error, models.get(o.class_id)) {
                let _ = writeln!(
                    r,
                    "| {} | {:02} {} | {vis:.2} | {:.1} |",
                    o.map_id,
                    o.class_id,
                    m.class.name,
                    add * 1000.0
                );
            }
        }
        let _ = writeln!(
            r,
            "\n{} frames in {secs:.1} s ({:.2} frames/s); {} instances, {} spawned of {} objects in view",
            self.frames,
            self.frames as f64 / secs,
            self.instances,
            self.spawned.len(),
            self.objects_in_view
        );
        let (multi, single) = (self.multi_view.summary(), self.single_view.summary());
        let _ = writeln!(
            r,
            "ADD(-S) AUC: spawned (multi-view) {:.1} over {} objects, {} within 2 cm; single-view hypotheses {:.1} over {}, {} within 2 cm",
            multi.auc_add_or_add_s,
            multi.instances,
            multi.below_2cm_count,
            single.auc_add_or_add_s,
            single.instances,
            single.below_2cm_count
        );
        if let Some(o) = &self.odometry {
            let _ = writeln!(
                r,
                "odometry: {} frames tracked, {} lost, {:.3} s per frame",
                o.tracked_frames, o.lost_frames, o.seconds_per_frame,
            );
            if let Some(d) = &o.drift {
                let _ = writeln!(
                    r,
                    "odometry drift against the dataset's poses over a {:.2} m path: ATE {:.1} mm, final {:.1} mm / {:.2} deg, per frame {:.2} mm / {:.3} deg",
                    d.path_length,
                    d.ate_rmse * 1e3,
                    d.final_translation * 1e3,
                    d.final_rotation_deg,
                    d.rpe_translation * 1e3,
                    d.rpe_rotation_deg
                );
                // Frames registered with a residual the checks accept can still carry the
                // camera far off: say so instead of leaving "0 lost" as the verdict.
                if d.max_translation > DRIFT_FAILED_M || d.max_rotation_deg > DRIFT_FAILED_DEG {
                    let _ = writeln!(
                        r,
                        "odometry FAILED: the tracked camera strayed up to {:.0} mm / {:.0} deg \
                         from the dataset's poses (beyond {:.0} mm / {:.0} deg): the fused map \
                         and the spawned poses of this run are not to be trusted; use --poses \
                         dataset where the frames have camera poses",
                        d.max_translation * 1e3,
                        d.max_rotation_deg,
                        DRIFT_FAILED_M * 1e3,
                        DRIFT_FAILED_DEG
                    );
                }
            }
        }
        r.push_str("seconds per frame:");
        for (stage, t) in STAGES.iter().zip(self.stage_seconds_per_frame) {
            let _ = write!(r, " {stage} {t:.3};");
        }
        r
    }

    /// `summary.json` of `morefusion run` (`seconds`: the wall time of the run).
    pub fn to_json(&self, seconds: f64) -> serde_json::Value {
        json!({
            "camera_poses": if self.camera_poses == CameraPoses::Odometry { "odometry" } else { "dataset" },
            "odometry": self.odometry.as_ref().map(|o| json!({
                "lost_frames": o.lost_frames,
                "seconds_per_frame": o.seconds_per_frame,
                "drift": o.drift,
            })),
            "frames": self.frames,
            "seconds": seconds,
            "instances": self.instances,
            "objects_in_view": self.objects_in_view,
            "spawned_add_or_add_s": self.multi_view.distances(|e| e.add_or_add_s),
            "single_view_add_or_add_s": self.single_view.distances(|e| e.add_or_add_s),
            "stage_seconds_per_frame": STAGES
                .iter()
                .zip(self.stage_seconds_per_frame)
                .map(|(s, t)| (s.to_string(), json!(t)))
                .collect::<serde_json::Map<String, serde_json::Value>>(),
        })
    }
}
