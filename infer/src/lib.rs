//! `morefusion-infer`: pose refinement and the multi-view system.
//!
//! - [`icc`]: Iterative Collision Check, joint refinement of all objects' poses on Burn autodiff.
//! - [`icp`]: point-to-point and point-to-plane ICP against the observed depth points.
//! - [`refine`]: none / ICP / ICC / ICC+ICP over the objects of one frame.
//! - [`refine_poses`]: a pose list (eval's results, BOP CSV) refined frame by frame.
//! - [`refine_eval`]: the refinement comparison of paper Figure 9.
//! - [`occupancy_map`], [`fusion`]: OctoMap-style log-odds maps, background + one per instance.
//! - [`association`]: detections to map instances by IoU and coverage of the rendered map.
//! - [`cad_alignment`]: spawning CAD models once recent hypotheses agree.
//! - [`odometry`]: frame-to-model RGB-D odometry for sequences without camera poses.
//! - [`pipeline`]: the per-frame loop of the multi-view system.
//! - [`sequence`]: a scene through the pipeline, camera poses, and the run's errors.

pub mod association;
pub mod cad_alignment;
pub mod fusion;
pub mod icc;
pub mod icc_bench;
pub mod icp;
pub mod occupancy_map;
pub mod odometry;
pub mod pipeline;
pub mod refine;
pub mod refine_eval;
pub mod refine_poses;
pub mod sequence;
