//! The commands on `--device wgpu` (Mesa's software Vulkan in CI): `train` 2 iterations of
//! `configs/test_tiny.toml`, `eval`, `predict`, `refine-eval` with the trained network and ICC
//! on wgpu, `run` with ICC on wgpu; and a missing adapter is a clear error, not a panic.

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
    common::generate(&tmp.path().join("cy"), 6, 1, 8);
    let config = common::TINY_CONFIG;
    let o = morefusion(&[
        "train",
        "--config",
        config,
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
