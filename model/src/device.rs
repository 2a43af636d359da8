//! Run-time choice of the Burn backend: `--device cpu|wgpu|cuda|ndarray`.
//!
//! The GPU backends are cargo features (`wgpu`, `cuda`), as is burn-ndarray (`ndarray`, the
//! CPU backend kept for comparison with flex); a build without one names the feature to
//! rebuild with. A GPU device is probed with one tiny operation before it is handed out, so a
//! missing Vulkan / CUDA driver is a clear error at start-up instead of a panic deep inside the
//! first kernel launch.

use crate::error::ModelError;
use burn::tensor::Device;

morefusion_choice::choice! {
    /// Which backend to run on (`--device`).
    pub enum DeviceChoice ("device") {
        /// burn-flex, the pure-Rust CPU backend.
        Cpu = "cpu" | "flex",
        /// burn-wgpu (needs the `wgpu` cargo feature): Vulkan, Metal or DX12 GPUs, or Mesa's
        /// software Vulkan (lavapipe).
        Wgpu = "wgpu" | "gpu",
        /// burn-cuda (needs the `cuda` cargo feature): NVIDIA GPUs through the CUDA driver.
        Cuda = "cuda",
        /// burn-ndarray (needs the `ndarray` cargo feature): Burn's older pure-Rust CPU
        /// backend, deprecated upstream in favour of flex; slower here (README, "Backends").
        Ndarray = "ndarray",
    }
}

impl DeviceChoice {
    /// Whether this build has the backend (its cargo feature is on; the CPU always).
    pub const fn is_built(self) -> bool {
        match self {
            Self::Cpu => true,
            Self::Wgpu => cfg!(feature = "wgpu"),
            Self::Cuda => cfg!(feature = "cuda"),
            Self::Ndarray => cfg!(feature = "ndarray"),
        }
    }

    /// A CPU backend (flex or ndarray): one device that runs every core, nothing to probe.
    pub const fn is_cpu(self) -> bool {
        matches!(self, Self::Cpu | Self::Ndarray)
    }

    /// The Burn device (GPU 0 for the GPU backends), checked to run, or an error naming the
    /// missing cargo feature or driver.
    pub fn device(self) -> Result<Device, ModelError> {
        let device = self.device_at(None)?;
        probe(self, &device)?;
        Ok(device)
    }

    /// The unprobed device: `index` None is the backend's default adapter.
    fn device_at(self, index: Option<usize>) -> Result<Device, ModelError> {
        match self {
            Self::Cpu => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(match index {
                None => burn::tensor::DeviceKind::DefaultDevice,
                Some(i) => burn::tensor::DeviceKind::DiscreteGpu(i),
            })),
            #[cfg(not(feature = "wgpu"))]
            Self::Wgpu => {
                let _ = index;
                Err(ModelError::NotBuilt { device: "wgpu" })
            }
            #[cfg(feature = "cuda")]
            Self::Cuda => Ok(Device::cuda(index.unwrap_or(0))),
            #[cfg(not(feature = "cuda"))]
            Self::Cuda => {
                let _ = index;
                Err(ModelError::NotBuilt { device: "cuda" })
            }
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            // the comparison backend the design card names; see its doc
            Self::Ndarray => Ok(Device::ndarray()),
            #[cfg(not(feature = "ndarray"))]
            Self::Ndarray => Err(ModelError::NotBuilt { device: "ndarray" }),
        }
    }

    /// `count` devices for data-parallel training: GPUs 0..count (wgpu's discrete adapters or
    /// CUDA's devices), or the CPU once (burn-flex already runs every core on one device).
    pub fn devices(self, count: usize) -> Result<Vec<Device>, ModelError> {
        if count == 0 {
            return Err(ModelError::NoDevices);
        }
        if count == 1 {
            return Ok(vec![self.device()?]);
        }
        if self.is_cpu() {
            return Err(ModelError::SeveralCpuDevices { count });
        }
        (0..count)
            .map(|i| {
                let device = self.device_at(Some(i))?;
                probe(self, &device).map_err(|e| ModelError::Gpu {
                    count,
                    index: i,
                    inner: Box::new(e),
                })?;
                Ok(device)
            })
            .collect()
    }
}

/// Runs one tiny operation on `device` and turns a backend panic (no adapter, no driver) into
/// an error that says what to install.
pub fn probe(choice: DeviceChoice, device: &Device) -> Result<(), ModelError> {
    if choice.is_cpu() {
        return Ok(());
    }
    let d = device.clone();
    let result = silently(move || {
        let t = burn::tensor::Tensor::<1>::from_floats([1.0, 2.0], &d);
        t.sum().into_scalar::<f32>()
    });
    let hint = match choice {
        DeviceChoice::Wgpu => {
            "no usable wgpu adapter: a GPU with a Vulkan, Metal or DX12 driver is needed (on \
             Linux without a GPU, Mesa's software Vulkan: `apt-get install mesa-vulkan-drivers`)"
        }
        DeviceChoice::Cuda => {
            "no usable CUDA device: the NVIDIA driver (libcuda.so) and a CUDA GPU are needed; \
             the CUDA toolkit is not"
        }
        DeviceChoice::Cpu | DeviceChoice::Ndarray => unreachable!(),
    };
    match result {
        Ok(v) if (v - 3.0).abs() < 1e-6 => Ok(()),
        Ok(v) => Err(ModelError::BrokenBackend {
            device: format!("{device:?}"),
            got: v,
        }),
        Err(msg) => {
            // The backend's own words, shortened: which adapters it saw, what failed.
            let detail: String = msg.split_whitespace().collect::<Vec<_>>().join(" ");
            let detail = match detail.char_indices().nth(400) {
                Some((cut, _)) => format!("{}...", &detail[..cut]),
                None => detail,
            };
            Err(ModelError::Unusable {
                device: choice.name(),
                hint,
                detail,
            })
        }
    }
}

/// Whether a [`silently`] call is running: panics of any thread are then recorded in
/// [`PROBE_PANIC`] instead of printed (the GPU runtimes fail on their own threads).
static PROBING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
/// The first panic message seen during the probe.
static PROBE_PANIC: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

/// `f` under `catch_unwind`, with the panics of every thread meanwhile kept off stderr; returns
/// the first panic message seen (this thread's or a backend thread's) on failure.
fn silently<T>(f: impl FnOnce() -> T + std::panic::UnwindSafe) -> Result<T, String> {
    use std::sync::atomic::Ordering;
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if PROBING.load(Ordering::SeqCst) {
                let msg = info
                    .payload()
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| info.payload().downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                let mut first = PROBE_PANIC.lock().unwrap_or_else(|e| e.into_inner());
                first.get_or_insert(msg);
            } else {
                previous(info)
            }
        }));
    });
    *PROBE_PANIC.lock().unwrap_or_else(|e| e.into_inner()) = None;
    PROBING.store(true, Ordering::SeqCst);
    let result = std::panic::catch_unwind(f);
    PROBING.store(false, Ordering::SeqCst);
    result.map_err(|_| {
        PROBE_PANIC
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .unwrap_or_default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_unknown_ones_are_refused() {
        for &c in DeviceChoice::ALL {
            assert_eq!(c.name().parse::<DeviceChoice>().unwrap(), c);
        }
        assert_eq!("flex".parse::<DeviceChoice>().unwrap(), DeviceChoice::Cpu);
        assert_eq!("gpu".parse::<DeviceChoice>().unwrap(), DeviceChoice::Wgpu);
        let e = "tpu".parse::<DeviceChoice>().unwrap_err();
        assert_eq!(e.given, "tpu");
        let e = e.to_string();
        assert!(e.contains("cpu, wgpu, cuda or ndarray"), "{e}");
    }

    #[test]
    fn several_cpu_devices_are_refused() {
        let e = DeviceChoice::Cpu.devices(2).unwrap_err();
        assert!(
            matches!(e, ModelError::SeveralCpuDevices { count: 2 }),
            "{e:?}"
        );
        assert!(e.to_string().contains("burn-flex is one device"), "{e}");
        assert!(matches!(
            DeviceChoice::Cpu.devices(0),
            Err(ModelError::NoDevices)
        ));
        assert_eq!(DeviceChoice::Cpu.devices(1).unwrap().len(), 1);
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_build_without_cuda_names_the_feature() {
        let e = DeviceChoice::Cuda.device().unwrap_err();
        assert!(
            matches!(e, ModelError::NotBuilt { device: "cuda" }),
            "{e:?}"
        );
        assert!(e.to_string().contains("--features cuda"), "{e}");
    }

    #[cfg(not(feature = "ndarray"))]
    #[test]
    fn a_build_without_ndarray_names_the_feature() {
        let e = DeviceChoice::Ndarray.device().unwrap_err();
        assert!(
            matches!(e, ModelError::NotBuilt { device: "ndarray" }),
            "{e:?}"
        );
        assert!(e.to_string().contains("--features ndarray"), "{e}");
        assert!(matches!(
            DeviceChoice::Ndarray.devices(2),
            Err(ModelError::SeveralCpuDevices { count: 2 })
        ));
    }

    /// With the feature the ndarray device runs Burn's ops (and is one CPU device).
    #[cfg(feature = "ndarray")]
    #[test]
    fn ndarray_is_a_cpu_device() {
        let d = DeviceChoice::Ndarray.device().unwrap();
        let t = burn::tensor::Tensor::<1>::from_floats([1.0, 2.0, 4.0], &d);
        assert_eq!(t.sum().into_scalar::<f32>(), 7.0);
        assert!(DeviceChoice::Ndarray.devices(2).is_err());
    }

    /// On a machine without the NVIDIA driver (this one, CI), `--device cuda` is an error that
    /// says what is missing, not a panic.
    #[cfg(feature = "cuda")]
    #[test]
    fn cuda_without_a_driver_is_a_clear_error() {
        let has_driver = std::path::Path::new("/proc/driver/nvidia/version").exists();
        match DeviceChoice::Cuda.device() {
            Ok(_) => assert!(has_driver, "a CUDA device without the NVIDIA driver?"),
            Err(e) => {
                assert!(!has_driver, "the NVIDIA driver is there but: {e}");
                assert!(matches!(e, ModelError::Unusable { .. }), "{e:?}");
                assert!(e.to_string().contains("no usable CUDA device"), "{e}");
            }
        }
    }
}
