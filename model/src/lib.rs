//! `morefusion-model`: the MoreFusion network, the DenseFusion* baseline and the pose losses,
//! in Burn 0.22 (backend chosen at run time by the `Device`: flex on CPU, wgpu on GPU).
//!
//! Built so far: the batched network input ([`input::PoseBatch`]) and device selection.

pub mod device;
pub mod input;
