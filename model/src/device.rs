//! Run-time choice of the Burn backend.

use burn::tensor::Device;

/// Which backend to run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceChoice {
    /// burn-flex, the pure-Rust CPU backend.
    Cpu,
    /// burn-wgpu (needs the `wgpu` cargo feature).
    Wgpu,
}

impl std::str::FromStr for DeviceChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cpu" | "flex" => Ok(Self::Cpu),
            "wgpu" | "gpu" => Ok(Self::Wgpu),
            _ => Err(format!("device `{s}`: expected cpu or wgpu")),
        }
    }
}

impl DeviceChoice {
    /// The Burn device, or an error naming the missing cargo feature.
    pub fn device(self) -> Result<Device, String> {
        match self {
            Self::Cpu => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "wgpu"))]
            Self::Wgpu => Err(
                "--device wgpu: this build has no wgpu backend; rebuild with `--features wgpu`"
                    .to_string(),
            ),
        }
    }
}
