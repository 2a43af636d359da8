//! `morefusion-infer`: pose refinement and (planned) the multi-view system.
//!
//! Built so far: point-to-point ICP ([`icp`]).

pub mod icp;
