//! `morefusion export`: a training checkpoint to a self-contained inference model file. Also
//! converts files of the older format 1 (no checksum) to the current one.

use std::path::PathBuf;

use anyhow::{anyhow, bail};
use morefusion_train::checkpoint::{KIND_MODEL, NetworkFile};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A checkpoint written by `morefusion train` (or an exported model to convert).
    #[arg(long)]
    checkpoint: PathBuf,
    /// The model file to write (weights, network config, class table, grid settings); must not
    /// be the checkpoint itself, whose optimiser state a later `--resume` needs.
    #[arg(long)]
    out: PathBuf,
    /// Record this as the models folder the network was trained with (the default of `--models`
    /// when the model is used), instead of the training machine's path: for a model handed to
    /// others, e.g. `--models-as path/to/YCB_Video_Models`. Without `--models`, a recorded
    /// folder that does not exist is an error that asks for one.
    #[arg(long)]
    models_as: Option<PathBuf>,
    /// Record this as the training dataset instead of the training machine's path (the default
    /// `--dataset` of `eval`).
    #[arg(long)]
    dataset_as: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.out.exists() && same_file::is_same_file(&a.out, &a.checkpoint).unwrap_or(false) {
        bail!(
            "{}: --out is the checkpoint itself; exporting onto it would drop its optimiser state \
             (a later `train --resume` needs it). Choose another --out",
            a.out.display()
        );
    }
    let mut file = NetworkFile::read_legacy(&a.checkpoint).map_err(|e| anyhow!(e))?;
    // Prove the weights load into their network (and are finite) before writing anything.
    file.network(&burn::tensor::Device::flex())
        .map_err(|e| anyhow!("{}: {e}", a.checkpoint.display()))?;
    if let Some(config) = file.header.config.as_mut() {
        if let Some(m) = a.models_as {
            config.data.models = Some(m);
        }
        if let Some(d) = a.dataset_as {
            config.data.dataset = d;
        }
    } else if a.models_as.is_some() || a.dataset_as.is_some() {
        bail!(
            "{}: the file records no training config, so --models-as / --dataset-as have \
             nothing to replace",
            a.checkpoint.display()
        );
    }
    file.header.kind = KIND_MODEL.into();
    file.header.param_ids.clear();
    file.optimizer.clear();
    morefusion_data::atomic::remove_stale_temporaries_of(&a.out);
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
