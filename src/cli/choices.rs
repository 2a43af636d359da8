//! The enumerated values of command-line options, parsed by clap: `--help` lists them, and a
//! wrong value is an error naming the option and the values it takes. The libraries' choices
//! (device, dataset format, refinement method, camera poses, split) are declared once, with
//! `morefusion_data::choice!`, and used here as they are; the enums below are the command
//! line's own (a subset of the occupancy cases under other names, the network presets).

use clap::ValueEnum;
pub use morefusion_infer::sequence::CameraPoses;
use morefusion_inputs::grids::OccupancyCase;
pub use morefusion_model::device::DeviceChoice;
use morefusion_model::network::NetworkConfig;
pub use morefusion_train::config::DatasetFormat;
use morefusion_train::config::network_preset;

/// The command-line spelling of a value (`target+bg`, `fit-within`).
pub fn value_name(v: &impl ValueEnum) -> String {
    v.to_possible_value()
        .map(|p| p.get_name().to_string())
        .unwrap_or_default()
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
    use morefusion_infer::refine::Method;

    /// Every value maps onto the library's value of the same name (the library parsers are
    /// those of the config files); the choices the libraries declare (`DeviceChoice`,
    /// `DatasetFormat`, `Method`, `CameraPoses`, `SplitName`) are clap's values themselves.
    #[test]
    fn each_value_means_the_librarys_value_of_that_name() {
        for o in OccupancyArg::value_variants() {
            assert_eq!(OccupancyCase::from_eval_name(&o.name()).unwrap(), o.case());
        }
        for p in PresetArg::value_variants() {
            assert!(network_preset(&p.name()).is_ok(), "{p:?}");
        }
        assert_eq!(DeviceChoice::from_str("flex", false), Ok(DeviceChoice::Cpu));
        for m in Method::ALL {
            assert_eq!(value_name(m), m.name());
        }
    }
}
