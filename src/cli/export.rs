//! `morefusion export`: a training checkpoint to a self-contained inference model file.

use std::path::PathBuf;

use anyhow::anyhow;
use morefusion_train::checkpoint::NetworkFile;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A checkpoint written by `morefusion train`.
    #[arg(long)]
    checkpoint: PathBuf,
    /// The model file to write (weights, network config, class table, grid settings).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut file = NetworkFile::read(&a.checkpoint).map_err(|e| anyhow!(e))?;
    // Prove the weights load into their network before writing anything.
    file.network(&burn::tensor::Device::flex())
        .map_err(|e| anyhow!("{}: {e}", a.checkpoint.display()))?;
    file.header.kind = "model".into();
    file.optimizer.clear();
    file.write(&a.out).map_err(|e| anyhow!(e))?;
    println!(
        "exported {} (iteration {}) to {} ({:.1} MB)",
        a.checkpoint.display(),
        file.header.iteration,
        a.out.display(),
        std::fs::metadata(&a.out)
            .map(|m| m.len() as f64 / 1e6)
            .unwrap_or(0.0)
    );
    Ok(())
}
