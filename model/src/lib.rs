//! `morefusion-model`: the MoreFusion network, the DenseFusion* baseline and the pose losses,
//! in Burn 0.22 (backend chosen at run time by the `Device`: flex on CPU, wgpu on GPU).

pub mod allocator;
pub mod conv;
pub mod densefusion;
pub mod device;
pub mod error;
pub mod heads;
pub mod input;
pub mod loss;
pub mod mlp;
pub mod morefusion;
pub mod network;
pub mod occupancy_voxelize;
pub mod params;
pub mod pixel_features;
pub mod psp;
pub mod quaternion;
pub mod resize;
pub mod resnet;
pub mod rigid_fit;
pub mod sparse_conv;
pub mod trilinear;
pub mod voxelize;

pub use error::ModelError;
