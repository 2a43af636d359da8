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

    /// `count` devices for data-parallel training: GPUs 0..count (wgpu's discrete adapters), or
    /// the CPU once (burn-flex already runs every core on one device).
    pub fn devices(self, count: usize) -> Result<Vec<Device>, String> {
        if count == 0 {
            return Err("--devices 0: at least one device is needed".to_string());
        }
        if count == 1 {
            return Ok(vec![self.device()?]);
        }
        match self {
            Self::Cpu => Err(format!(
                "--devices {count} with --device cpu: burn-flex is one device that already \
                 uses every core; several devices need --device wgpu (one per GPU)"
            )),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok((0..count)
                .map(|i| Device::wgpu(burn::tensor::DeviceKind::DiscreteGpu(i)))
                .collect()),
            #[cfg(not(feature = "wgpu"))]
            Self::Wgpu => self.device().map(|d| vec![d]),
        }
    }
}
