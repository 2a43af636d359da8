//! The commands on `--device wgpu` (Mesa's software Vulkan in CI): `train` one iteration of
//! `configs/test_tiny.toml`, then `eval` and `predict` with that network; `refine-eval` (ICC,
//! ICP on the true poses perturbed) and `run` with ICC on wgpu; and a missing adapter is a clear
//! error, not a panic.
//!
//! Software Vulkan is slow (a tiny training step takes about 30 s there, ICC about 0.4 s per
//! instance and iteration), so the chain runs on scenes of 3-4 objects, batch 2 of 32-pixel crops
//! with 64 points: the same code paths as the default scenes of 8-13 and crops of 64. The network's chain and the refinement's are two tests
//! (about 45 s each, 2026-12-19), which the test runner runs side by side.

#![cfg(feature = "wgpu")]

mod common;

use std::path::Path;

use common::{morefusion, stderr};

/// Six one-frame scenes of 3-4 objects in `dir/cy`.
fn few_object_scenes(dir: &Path) {
    std::fs::write(dir.join("few.toml"), "[scene]\nobjects = [3, 4]\n").unwrap();
    let o = morefusion(&[
        "generate",
        "--out",
        &arg(dir, "cy"),
        "--scenes",
        "6",
        "--frames",
        "1",
        "--seed",
        "8",
        "--config",
        &arg(dir, "few.toml"),
    ]);
    assert!(o.status.success(), "generate: {}", stderr(&o));
}

/// A path in the folder `dir`, as a command-line argument.
fn arg(dir: &Path, s: &str) -> String {
    dir.join(s).to_str().unwrap().to_string()
}

/// `configs/test_tiny.toml` at batch 2 of 32-pixel crops and 64 points (the GPU model tests'
/// sizes), written as `dir/tiny.toml`; returns its path.
fn small_config(dir: &Path) -> String {
    let tiny = std::fs::read_to_string(common::TINY_CONFIG).unwrap();
    let mut small = tiny.clone();
    for (from, to) in [
        ("batch = 4\n", "batch = 2\n"),
        ("val_instances = 16\n", "val_instances = 4\n"),
        ("crop = 64\n", "crop = 32\n"),
        ("\npoints = 200\n", "\npoints = 64\n"),
    ] {
        assert!(
            tiny.contains(from),
            "configs/test_tiny.toml no longer has {from:?}"
        );
        small = small.replace(from, to);
    }
    std::fs::write(dir.join("tiny.toml"), small).unwrap();
    arg(dir, "tiny.toml")
}

/// `eval` of the trained network `dir/run/latest.mfpose` into `dir/out` on `device`.
fn eval_on(dir: &Path, out: &str, device: &str) {
    let o = morefusion(&[
        "eval",
        "--checkpoint",
        &arg(dir, "run/latest.mfpose"),
        "--dataset",
        &arg(dir, "cy"),
        "--out",
        &arg(dir, out),
        "--device",
        device,
    ]);
    assert!(o.status.success(), "eval on {device}: {}", stderr(&o));
}

/// `predict` of the trained network on scene 1's frame into `dir/out` on `device`.
fn predict_on(dir: &Path, out: &str, device: &str) {
    let frame = arg(dir, "cy/000001/000000-");
    let o = common::predict_loose(
        &arg(dir, "run/latest.mfpose"),
        &frame,
        &format!("{frame}meta.json"),
        &["--out", &arg(dir, out), "--device", device],
    );
    assert!(o.status.success(), "predict on {device}: {}", stderr(&o));
}

/// The JSON file `dir/f`.
fn json(dir: &Path, f: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join(f)).unwrap()).unwrap()
}

#[test]
fn train_eval_and_predict_on_wgpu() {
    if morefusion_test_support::wgpu_device().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    few_object_scenes(dir);
    let o = morefusion(&[
        "train",
        "--config",
        &small_config(dir),
        "--dataset",
        &arg(dir, "cy"),
        "--out",
        &arg(dir, "run"),
        "--iterations",
        "1",
        "--device",
        "wgpu",
    ]);
    assert!(o.status.success(), "train: {}", stderr(&o));
    let log = std::fs::read_to_string(dir.join("run/metrics.jsonl")).unwrap();
    let train_rows: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|v: &serde_json::Value| v["kind"] == "train")
        .collect();
    assert_eq!(train_rows.len(), 1, "{log}");
    assert!(
        train_rows
            .iter()
            .all(|r| r["loss"].as_f64().is_some_and(f64::is_finite)),
        "{log}"
    );
    eval_on(dir, "eval", "wgpu");
    let summary = json(dir, "eval/summary.json");
    let instances = summary[0]["mean"]["instances"].as_u64().unwrap_or(0);
    assert!(instances > 0, "{summary}");
    predict_on(dir, "pred", "wgpu");
    let poses = json(dir, "pred/poses.json");
    assert!(!poses["poses"].as_array().unwrap().is_empty(), "{poses}");
    flex_gives_the_wgpu_poses(dir);
}

/// `eval` and `predict` on flex give the poses they gave on wgpu from the wgpu-trained network,
/// within f32 reductions in another order: translations within 0.5 mm, rotation-matrix entries
/// within 0.005 (about 0.3 degrees). (A training step is not compared: its dropout masks come
/// from each device's own generator.)
fn flex_gives_the_wgpu_poses(dir: &Path) {
    eval_on(dir, "eval-flex", "cpu");
    predict_on(dir, "pred-flex", "cpu");
    let mut pairs: Vec<(serde_json::Value, serde_json::Value)> = Vec::new();
    let (ew, ef) = (
        json(dir, "eval/results.json"),
        json(dir, "eval-flex/results.json"),
    );
    assert_eq!(ew.as_array().unwrap().len(), ef.as_array().unwrap().len());
    for (a, b) in ew.as_array().unwrap().iter().zip(ef.as_array().unwrap()) {
        assert_eq!(a["instance_id"], b["instance_id"]);
        pairs.push((a["prediction"].clone(), b["prediction"].clone()));
    }
    let (pw, pf) = (
        json(dir, "pred/poses.json"),
        json(dir, "pred-flex/poses.json"),
    );
    for (a, b) in pw["poses"]
        .as_array()
        .unwrap()
        .iter()
        .zip(pf["poses"].as_array().unwrap())
    {
        assert_eq!(a["instance_id"], b["instance_id"]);
        pairs.push((a["T_cad2cam"].clone(), b["T_cad2cam"].clone()));
    }
    let (mut dt, mut dr) = (0f64, 0f64);
    for (a, b) in &pairs {
        let (t, r) = common::pose_gap(a, b);
        dt = dt.max(t);
        dr = dr.max(r);
    }
    eprintln!(
        "{} poses: wgpu vs flex within {:.4} mm, {dr:.2e} (rotation)",
        pairs.len(),
        dt * 1e3
    );
    assert!(
        dt <= 5e-4 && dr <= 5e-3,
        "wgpu vs flex: {:.3} mm, {dr:.2e}",
        dt * 1e3
    );
}

#[test]
fn refine_eval_and_run_with_icc_on_wgpu() {
    if morefusion_test_support::wgpu_device().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    few_object_scenes(tmp.path());
    // The true poses perturbed (no network): ICP, ICC and ICC+ICP on wgpu.
    let o = morefusion(&[
        "refine-eval",
        "--dataset",
        &p("cy"),
        "--max-frames",
        "1",
        "--out",
        &p("refine"),
        "--device",
        "wgpu",
    ]);
    assert!(o.status.success(), "refine-eval: {}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("refine/summary.json")).unwrap())
            .unwrap();
    let methods: Vec<&str> = summary["methods"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["instances"].as_u64() > Some(0) && m["auc"].as_f64().is_some())
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    assert_eq!(methods, ["none", "icp", "icc", "icc+icp"], "{summary}");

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
