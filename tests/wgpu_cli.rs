//! The commands on `--device wgpu` (Mesa's software Vulkan in CI): `train` 2 iterations of
//! `configs/test_tiny.toml`, `eval`, `predict`, `refine-eval` with the trained network and ICC
//! on wgpu, `run` with ICC on wgpu; and a missing adapter is a clear error, not a panic.
//!
//! Software Vulkan is slow (a tiny training step takes about 25 s there, ICC about 0.4 s per
//! instance and iteration), so the chain runs on scenes of 3-4 objects, batch 2: the same code
//! paths as the default scenes of 8-13, in about 100 s instead of 250 s.

#![cfg(feature = "wgpu")]

mod common;

use common::{morefusion, stderr};

#[test]
fn train_eval_predict_refine_eval_and_run_on_wgpu() {
    if morefusion_model::device::test_wgpu_device().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    std::fs::write(tmp.path().join("few.toml"), "[scene]\nobjects = [3, 4]\n").unwrap();
    let o = morefusion(&[
        "generate",
        "--out",
        &p("cy"),
        "--scenes",
        "6",
        "--frames",
        "1",
        "--seed",
        "8",
        "--config",
        &p("few.toml"),
    ]);
    assert!(o.status.success(), "generate: {}", stderr(&o));
    let tiny = std::fs::read_to_string(common::TINY_CONFIG).unwrap();
    let small = tiny
        .replace("batch = 4", "batch = 2")
        .replace("val_instances = 16", "val_instances = 4");
    assert_ne!(
        small, tiny,
        "configs/test_tiny.toml no longer sets batch 4 / val_instances 16"
    );
    std::fs::write(tmp.path().join("tiny.toml"), small).unwrap();
    let config = p("tiny.toml");
    let o = morefusion(&[
        "train",
        "--config",
        &config,
        "--dataset",
        &p("cy"),
        "--out",
        &p("run"),
        "--iterations",
        "2",
        "--device",
        "wgpu",
    ]);
    assert!(o.status.success(), "train: {}", stderr(&o));
    let log = std::fs::read_to_string(tmp.path().join("run/metrics.jsonl")).unwrap();
    let train_rows: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|v: &serde_json::Value| v["kind"] == "train")
        .collect();
    assert_eq!(train_rows.len(), 2, "{log}");
    assert!(
        train_rows
            .iter()
            .all(|r| r["loss"].as_f64().is_some_and(f64::is_finite)),
        "{log}"
    );

    let o = morefusion(&[
        "eval",
        "--checkpoint",
        &p("run/latest.mfpose"),
        "--dataset",
        &p("cy"),
        "--out",
        &p("eval"),
        "--device",
        "wgpu",
    ]);
    assert!(o.status.success(), "eval: {}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("eval/summary.json")).unwrap())
            .unwrap();
    let instances = summary[0]["mean"]["instances"].as_u64().unwrap_or(0);
    assert!(instances > 0, "{summary}");

    let file = |k: &str| p(&format!("cy/000001/000000-{k}"));
    let o = morefusion(&[
        "predict",
        "--model",
        &p("run/latest.mfpose"),
        "--color",
        &file("color.png"),
        "--depth",
        &file("depth.png"),
        "--labels",
        &file("label.png"),
        "--camera",
        &file("meta.json"),
        "--out",
        &p("pred"),
        "--device",
        "wgpu",
    ]);
    assert!(o.status.success(), "predict: {}", stderr(&o));

    let o = morefusion(&[
        "refine-eval",
        "--dataset",
        &p("cy"),
        "--checkpoint",
        &p("run/latest.mfpose"),
        "--max-frames",
        "1",
        "--out",
        &p("refine"),
        "--device",
        "wgpu",
    ]);
    assert!(o.status.success(), "refine-eval: {}", stderr(&o));
    assert!(tmp.path().join("refine/refine.md").exists());

    let o = morefusion(&[
        "run",
        "--sequence",
        &p("cy/000000"),
        "--max-frames",
        "2",
        "--out",
        &p("run-out"),
        "--device",
        "wgpu",
    ]);
    assert!(o.status.success(), "run: {}", stderr(&o));
    assert!(tmp.path().join("run-out/poses.jsonl").exists());
}

/// A GPU that is not there (`--devices 8` asks for discrete GPUs 0..7; CI's software Vulkan
/// adapter is a CPU-type one, and no machine here has eight) is an error that names the
/// missing device and says what to install, exit status 1, no panic message.
#[test]
fn a_missing_gpu_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    common::generate(&tmp.path().join("cy"), 6, 1, 8);
    let o = morefusion(&[
        "train",
        "--config",
        common::TINY_CONFIG,
        "--dataset",
        &p("cy"),
        "--out",
        &p("run"),
        "--iterations",
        "1",
        "--device",
        "wgpu",
        "--devices",
        "8",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--devices 8: GPU"), "{err}");
    assert!(err.contains("no usable wgpu adapter"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!tmp.path().join("run/latest.mfpose").exists());
}
