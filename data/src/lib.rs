//! `morefusion-data`: everything of MoreFusion that needs no deep-learning framework.
//!
//! Geometry and cameras, object models (YCB-Video folders and the embedded procedural set),
//! the CPU renderer, the Cluttered-YCB on-disk format (scene layouts, generator settings) and
//! readers for it, YCB-Video and BOP, the metrics and the error table. The network's inputs
//! (crops, samples, occupancy grids, augmentation) are `morefusion-inputs`; the generator itself
//! (physics, camera paths, rendering scenes to disk) is `morefusion-generate`.

pub mod atomic;
pub mod bop;
pub mod bounds;
pub mod csv_table;
pub mod error;
pub mod error_table;
pub mod folder_lock;
pub mod format;
pub mod frame;
pub mod geometry;
pub mod imageio;
pub mod mesh;
pub mod metrics;
pub mod models;
pub mod paired_bootstrap;
pub mod ply;
pub mod pose_list;
pub mod primitives;
pub mod procedural;
pub mod publish;
pub mod render;
pub mod scene;
pub mod sdf;
pub mod sequence;
pub mod solid;
pub mod stl;
pub mod trajectory;
pub mod ycb_video;

pub use error::{DataError, Result};
