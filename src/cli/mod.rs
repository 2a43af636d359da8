//! Subcommands, one file each.

mod bench;
mod generate;
mod inspect;
mod inspect_sample;
mod models;
mod train;

use clap::{Parser, Subcommand};

/// MoreFusion (Wada et al., CVPR 2020) in Rust.
#[derive(Debug, Parser)]
#[command(name = "morefusion", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate a synthetic Cluttered-YCB dataset (physics piles in a bin, RGB-D views).
    Generate(generate::Args),
    /// Write a contact-sheet PNG of a generated dataset's scene.
    Inspect(inspect::Args),
    /// Write a PNG of one network input: crop, sampled points and occupancy grids.
    InspectSample(inspect_sample::Args),
    /// Time the pose network (forward, forward + backward) on a synthetic batch.
    BenchNetwork(bench::Args),
    /// Train MoreFusion or DenseFusion* (resumable; checkpoints, metrics log, validation AUC).
    Train(train::Args),
    /// Render every object model into one PNG and list their sizes and grid pitches.
    Models(models::Args),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Generate(a) => generate::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Models(a) => models::run(a),
        Command::BenchNetwork(a) => bench::run(a),
        Command::InspectSample(a) => inspect_sample::run(a),
        Command::Train(a) => train::run(a),
    }
}
