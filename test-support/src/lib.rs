//! Helpers of the workspace's GPU tests, kept out of the library crates: they panic (a missing
//! GPU under `CI=true` is a failure, not a skip), which no function of a library that users
//! call may do. Only tests and benches depend on this crate (a dev-dependency); it adds no
//! cargo feature to the crates it uses, so test and release builds share their artefacts.

use burn::tensor::Device;
use morefusion_model::device::DeviceChoice;

/// The wgpu device, or None (with a note on stderr) where this build has no wgpu backend or
/// this machine no adapter; under `CI=true` a build with wgpu but no usable adapter is a
/// failure, not a skip (CI installs Mesa's software Vulkan, so the wgpu code path runs there).
pub fn wgpu_device() -> Option<Device> {
    if !DeviceChoice::Wgpu.is_built() {
        return None;
    }
    match DeviceChoice::Wgpu.device() {
        Ok(d) => Some(d),
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => {
            panic!("CI=true but the wgpu device is not usable: {e}")
        }
        Err(e) => {
            eprintln!("wgpu test skipped (no adapter; CI=true makes this a failure): {e}");
            None
        }
    }
}

/// Every GPU backend of this build that can run here, for the equivalence tests: wgpu (as
/// [`wgpu_device`]: required under `CI=true`) and CUDA (skipped without a driver, required
/// under `MOREFUSION_REQUIRE_CUDA=1`, which `tools/gpu_check.sh` sets on an NVIDIA machine).
pub fn gpu_devices() -> Vec<(DeviceChoice, Device)> {
    let mut out = Vec::new();
    if let Some(d) = wgpu_device() {
        out.push((DeviceChoice::Wgpu, d));
    }
    if DeviceChoice::Cuda.is_built() {
        match DeviceChoice::Cuda.device() {
            Ok(d) => out.push((DeviceChoice::Cuda, d)),
            Err(e) if std::env::var("MOREFUSION_REQUIRE_CUDA").as_deref() == Ok("1") => {
                panic!("MOREFUSION_REQUIRE_CUDA=1 but {e}")
            }
            Err(e) => eprintln!("CUDA test skipped: {e}"),
        }
    }
    out
}
