//! `morefusion-model`: the MoreFusion network, the DenseFusion* baseline and the pose losses,
//! in Burn 0.22 (backend chosen at run time by the `Device`: flex on CPU, wgpu on GPU).

pub mod device;
pub mod input;
pub mod loss;
pub mod quaternion;
pub mod trilinear;
pub mod voxelize;
