//! `morefusion-infer`: pose refinement and (planned) the multi-view system.
//!
//! - [`icc`]: Iterative Collision Check, joint refinement of all objects' poses on Burn autodiff.
//! - [`icp`]: point-to-point and point-to-plane ICP against the observed depth points.

pub mod association;
pub mod cad_alignment;
pub mod fusion;
pub mod icc;
pub mod icp;
pub mod occupancy_map;
pub mod pipeline;
pub mod refine;
