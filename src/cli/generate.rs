//! `morefusion generate`: the Cluttered-YCB generator.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use morefusion_data::models::ModelSet;
use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output folder (created; an interrupted run in it is resumed).
    #[arg(long)]
    out: PathBuf,
    /// Number of scenes (the paper: 1200).
    #[arg(long)]
    scenes: u32,
    /// Camera frames per scene (default: the config's, else 15).
    #[arg(long)]
    frames: Option<u32>,
    /// YCB-Video style models folder; without it the built-in procedural objects are used.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Dataset seed: the same seed gives the same bytes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Generator settings (TOML, e.g. configs/generate.toml); flags override its frames.
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut cfg = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("{}: cannot read config", p.display()))?;
            toml_config(&text)
                .with_context(|| format!("{}: invalid generator config", p.display()))?
        }
        None => GeneratorConfig::default(),
    };
    if let Some(frames) = a.frames {
        cfg.frames = frames;
    }
    use morefusion_data::format::MAX_SCENES;
    if !(1..=MAX_SCENES).contains(&a.scenes) {
        anyhow::bail!("--scenes {}: expected 1..={MAX_SCENES}", a.scenes);
    }
    cfg.validate()?;
    if let Some(m) = &a.models {
        super::utf8_path("--models", m, "the dataset's dataset.json")?;
    }
    let models = ModelSet::from_option(a.models.as_deref())?;
    let opts = GenerateOptions {
        out: a.out.clone(),
        scenes: a.scenes,
        seed: a.seed,
        jobs: super::worker_threads(a.jobs),
    };
    eprintln!(
        "generating {} scenes x {} frames into {} ({} classes from {})",
        a.scenes,
        cfg.frames,
        a.out.display(),
        models.class_ids().len(),
        match &a.models {
            Some(p) => p.display().to_string(),
            None => "the built-in procedural set".to_string(),
        }
    );
    let bar = morefusion_train::progress::bar(a.scenes as u64, "scenes", true);
    bar.enable_steady_tick(Duration::from_millis(500));
    let frames_done = std::sync::atomic::AtomicU64::new(0);
    let started = std::time::Instant::now();
    let summary = generate(&models, &cfg, &opts, &|_scene, frames, _skipped| {
        let f = frames_done.fetch_add(frames as u64, std::sync::atomic::Ordering::Relaxed)
            + frames as u64;
        bar.set_message(format!(
            "{:.1} frames/s",
            f as f64 / started.elapsed().as_secs_f64().max(1e-9)
        ));
        bar.inc(1);
    });
    bar.finish_and_clear();
    let summary = summary?;
    for why in &summary.scenes_repaired {
        eprintln!("repaired a damaged scene (written again): {why}");
    }
    // A contact sheet of the first scene, to look at what was made.
    let preview = a.out.join("inspect-000000.png");
    let info = morefusion_data::format::DatasetInfo::read(&a.out.join("dataset.json"))?;
    super::inspect::write_contact_sheet(&a.out, &info, 0, &[], Some(&models), &preview)?;
    println!(
        "done: {} scenes written ({} of them repaired), {} skipped (already complete, files verified), {} frames, {} objects, {:.1} s, {:.2} frames/s",
        summary.scenes_written,
        summary.scenes_repaired.len(),
        summary.scenes_skipped,
        summary.frames_written,
        summary.objects_placed,
        summary.seconds,
        summary.frames_per_second()
    );
    println!(
        "preview of scene 0: {} (more with `morefusion inspect {} --scene N`)",
        preview.display(),
        a.out.display()
    );
    Ok(())
}

fn toml_config(text: &str) -> anyhow::Result<GeneratorConfig> {
    Ok(toml::from_str(text)?)
}

#[cfg(test)]
mod tests {
    #[test]
    fn shipped_config_is_the_default() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/generate.toml"
        ))
        .unwrap();
        let cfg = super::toml_config(&text).unwrap();
        assert_eq!(cfg, morefusion_generate::GeneratorConfig::default());
        assert!(
            super::toml_config("frames = 3\nbogus = 1\n")
                .unwrap_err()
                .to_string()
                .contains("bogus")
        );
    }
}
