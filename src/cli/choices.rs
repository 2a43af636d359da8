//! The enumerated values of command-line options, parsed by clap: `--help` lists them, and a
//! wrong value is an error naming the option and the values it takes.

use clap::ValueEnum;
use morefusion_infer::refine::Method;
use morefusion_infer::sequence::CameraPoses;
use morefusion_inputs::grids::OccupancyCase;
use morefusion_model::device::DeviceChoice;
use morefusion_model::network::NetworkConfig;
use morefusion_train::config::{DatasetFormat, network_preset};

/// The command-line spelling of a value (`target+bg`, `fit-within`).
pub fn value_name(v: &impl ValueEnum) -> String {
    v.to_possible_value()
        .map(|p| p.get_name().to_string())
        .unwrap_or_default()
}

/// `--device`: where Burn runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DeviceArg {
    /// burn-flex on the CPU.
    #[value(alias = "flex")]
    Cpu,
    /// burn-wgpu: Vulkan, Metal or DX12 GPUs, or Mesa's software Vulkan.
    #[value(alias = "gpu")]
    Wgpu,
    /// burn-cuda: NVIDIA GPUs.
    Cuda,
}

impl From<DeviceArg> for DeviceChoice {
    fn from(d: DeviceArg) -> Self {
        match d {
            DeviceArg::Cpu => Self::Cpu,
            DeviceArg::Wgpu => Self::Wgpu,
            DeviceArg::Cuda => Self::Cuda,
        }
    }
}

/// `--format`: the layout of a dataset folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// A dataset written by `morefusion generate`.
    #[value(name = "cluttered_ycb")]
    ClutteredYcb,
    /// A YCB-Video root (`data/`, `image_sets/`).
    #[value(name = "ycb_video")]
    YcbVideo,
    /// A BOP dataset root.
    Bop,
}

impl From<FormatArg> for DatasetFormat {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::ClutteredYcb => Self::ClutteredYcb,
            FormatArg::YcbVideo => Self::YcbVideo,
            FormatArg::Bop => Self::Bop,
        }
    }
}

/// `--occupancy`: the occupancy input of the network (paper Table 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OccupancyArg {
    /// No surroundings.
    None,
    /// The surroundings observed in the view (the system's input).
    Observed,
    /// Oracle: the target's free space from the true pose.
    Target,
    /// Oracle: the target and the background from the true poses.
    #[value(name = "target+bg")]
    TargetBg,
}

impl OccupancyArg {
    /// The grids' case.
    pub fn case(self) -> OccupancyCase {
        match self {
            Self::None => OccupancyCase::None,
            Self::Observed => OccupancyCase::EmptyNontarget,
            Self::Target => OccupancyCase::TargetOracle,
            Self::TargetBg => OccupancyCase::TargetBgOracle,
        }
    }

    /// The command-line spelling (`target+bg`).
    pub fn name(self) -> String {
        value_name(&self)
    }
}

/// `refine --method` and `run --refine`: the refinement of the hypotheses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// The poses as given.
    None,
    /// Point-to-point then point-to-plane ICP.
    Icp,
    /// Iterative collision checking (paper §3.3).
    Icc,
    /// ICC, then ICP.
    #[value(name = "icc+icp")]
    IccIcp,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::None => Self::None,
            MethodArg::Icp => Self::Icp,
            MethodArg::Icc => Self::Icc,
            MethodArg::IccIcp => Self::IccIcp,
        }
    }
}

/// `run --poses`: where the camera poses come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PoseMode {
    /// The frames' camera poses (the robot-arm case).
    Dataset,
    /// Track the camera by RGB-D odometry.
    Odometry,
    /// The dataset's when the first frame has one, else odometry.
    Auto,
}

impl From<PoseMode> for CameraPoses {
    fn from(m: PoseMode) -> Self {
        match m {
            PoseMode::Dataset => Self::Dataset,
            PoseMode::Odometry => Self::Odometry,
            PoseMode::Auto => Self::Auto,
        }
    }
}

/// `bench-network --preset`: a network preset (as `[network] preset = "..."` names it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PresetArg {
    /// The paper's MoreFusion.
    Paper,
    /// The paper's DenseFusion*.
    PaperDensefusion,
    /// The CPU-small MoreFusion.
    Small,
    /// The CPU-small DenseFusion*.
    SmallDensefusion,
    /// The test-size network.
    Tiny,
}

impl PresetArg {
    /// The command-line spelling (`paper-densefusion`).
    pub fn name(self) -> String {
        value_name(&self)
    }

    /// The network of the preset (the config parser's table of presets).
    pub fn config(self) -> NetworkConfig {
        network_preset(&self.name()).expect("every value is a preset of the config parser")
    }

    /// A paper-size preset (crop 256 and 1,000 points by default).
    pub fn is_paper(self) -> bool {
        matches!(self, Self::Paper | Self::PaperDensefusion)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value maps onto the library's value of the same name (the library parsers are
    /// those of the config files).
    #[test]
    fn each_value_means_the_librarys_value_of_that_name() {
        for d in DeviceArg::value_variants() {
            let name = value_name(d);
            assert_eq!(
                name.parse::<DeviceChoice>().unwrap(),
                DeviceChoice::from(*d)
            );
        }
        for f in FormatArg::value_variants() {
            let name = value_name(f);
            assert_eq!(
                name.parse::<DatasetFormat>().unwrap(),
                DatasetFormat::from(*f)
            );
        }
        for o in OccupancyArg::value_variants() {
            assert_eq!(OccupancyCase::from_eval_name(&o.name()).unwrap(), o.case());
        }
        for p in PresetArg::value_variants() {
            assert!(network_preset(&p.name()).is_ok(), "{p:?}");
        }
        for m in MethodArg::value_variants() {
            let name = value_name(m);
            assert_eq!(name.parse::<Method>().unwrap(), Method::from(*m));
        }
        assert_eq!(DeviceArg::from_str("flex", false), Ok(DeviceArg::Cpu));
    }
}
