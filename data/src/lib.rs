//! `morefusion-data`: everything of MoreFusion that needs no deep-learning framework.
//!
//! Geometry and cameras, object models (YCB-Video folders and the embedded procedural set),
//! the CPU renderer, physics scenes (rapier3d), camera trajectories, the Cluttered-YCB
//! generator and its on-disk format, the YCB-Video `meta.mat` reader and the BOP layout.

pub mod augment;
pub mod bop;
pub mod error;
pub mod font;
pub mod format;
pub mod frame;
pub mod generate;
pub mod geometry;
pub mod grids;
pub mod imageio;
pub mod mesh;
pub mod metrics;
pub mod models;
pub mod plot;
pub mod ply;
pub mod primitives;
pub mod procedural;
pub mod render;
pub mod sample;
pub mod scene;
pub mod sdf;
pub mod trajectory;
pub mod visualize;
pub mod ycb_video;

pub use error::{DataError, Result};
