//! The released model, `models/ycb21.mfpose`, with its trained weights: the tests that catch a
//! regression in inference numerics (a layer, a sampling offset, the coordinate fit) that random
//! or tiny weights would let through.
//!
//! - On the regression set of `tools/model_card.sh` (3 generated scenes of the YCB-Video models,
//!   seed 7, every 3rd frame) `eval` reaches the AUC the card measured, less a small margin.
//! - `predict` with the model file gives, instance for instance, the poses `eval` gave.
//! - On the real YCB-Video frame of `../shared`, `predict --refine icc+icp` finds every object
//!   with the ADD-S the card reports (before and after refinement), to a millimetre.
//! - flex and wgpu give the same poses from it (tolerances on [`same_poses`]).
//!
//! The measured figures are read from `results/ycb21/`, which `tools/model_card.sh` writes and
//! models/README.md quotes (tests/readme_figures.rs holds the card to those files).

mod common;

use std::path::{Path, PathBuf};

use common::{morefusion, stderr};
use serde_json::Value;

/// The released model file; it ships with the repository, so its absence is a failure.
fn released_model() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/ycb21.mfpose");
    assert!(
        path.is_file(),
        "the released model {} is missing",
        path.display()
    );
    path.to_str().unwrap().to_string()
}

/// `results/ycb21/<rel>` as JSON.
fn card_file(rel: &str) -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("results/ycb21")
        .join(rel);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (written by tools/model_card.sh)", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// AUC points (of 100) a fresh evaluation of the regression set may fall below the card's: the
/// same weights on the same data give the same figures up to float summation order.
const AUC_MARGIN: f64 = 1.0;

/// Millimetres the real frame's ADD-S may exceed the card's, per object.
const REAL_FRAME_MARGIN_MM: f64 = 1.0;

/// The regression set of `tools/model_card.sh`, generated into `dir`.
fn regression_set(dir: &Path, models: &Path) -> PathBuf {
    let cy = dir.join("cy");
    let o = morefusion(&[
        "generate",
        "--out",
        cy.to_str().unwrap(),
        "--scenes",
        "3",
        "--seed",
        "7",
        "--models",
        models.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "generate: {}", stderr(&o));
    cy
}

/// The class mean of an eval `summary.json`'s first (all-visibility) table.
fn class_mean(summary: &Value) -> (f64, f64, u64) {
    let mean = &summary[0]["mean"];
    (
        mean["auc_add_or_add_s"].as_f64().unwrap(),
        mean["auc_add_s"].as_f64().unwrap(),
        mean["instances"].as_u64().unwrap(),
    )
}

#[test]
fn released_model_keeps_its_card_accuracy_and_predict_agrees_with_eval() {
    let Some(models) = common::ycb_models() else {
        return;
    };
    let model = released_model();
    let tmp = tempfile::tempdir().unwrap();
    let cy = regression_set(tmp.path(), &models);
    let out = tmp.path().join("eval");
    let o = morefusion(&[
        "eval",
        "--checkpoint",
        &model,
        "--dataset",
        cy.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--split",
        "all",
        "--every",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "eval: {}", stderr(&o));
    let (add, add_s, n) = class_mean(&read_json(&out.join("summary.json")));
    let (card_add, card_add_s, card_n) = class_mean(&card_file("regression/summary.json"));
    assert_eq!(
        n, card_n,
        "the regression set has other instances than the card's"
    );
    assert!(
        add >= card_add - AUC_MARGIN && add_s >= card_add_s - AUC_MARGIN,
        "ADD(-S) / ADD-S AUC {add:.1} / {add_s:.1}, the card's {card_add:.1} / {card_add_s:.1}"
    );

    // predict on two frames of the set = eval's poses of their instances.
    let results = read_json(&out.join("results.json"));
    for frame in ["000000/000000", "000002/000003"] {
        let pred = tmp.path().join(format!("pred-{}", frame.replace('/', "-")));
        let o = morefusion(&[
            "predict",
            "--model",
            &model,
            "--dataset",
            cy.to_str().unwrap(),
            "--frame",
            frame,
            "--models",
            models.to_str().unwrap(),
            "--out",
            pred.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "predict {frame}: {}", stderr(&o));
        let poses = read_json(&pred.join("poses.json"));
        let poses = poses["poses"].as_array().unwrap();
        let (scene, image) = frame.split_once('/').unwrap();
        let (scene, image): (u64, u64) = (scene.parse().unwrap(), image.parse().unwrap());
        let in_eval = results
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["scene_id"] == scene && r["image_id"] == image)
            .filter(|r| !r["prediction"].is_null())
            .count();
        assert_eq!(poses.len(), in_eval, "frame {frame}");
        common::check_predict_matches_eval(&results, (scene, image), poses);
    }
}

/// ADD-S (metres) per class of a `poses.json`, unrefined and refined.
fn real_frame_errors(poses: &Value) -> Vec<(String, f64, Option<f64>)> {
    poses["poses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["class"].as_str().unwrap().to_string(),
                p["errors"]["add_s"].as_f64().unwrap(),
                p["refined"]["errors"]["add_s"].as_f64(),
            )
        })
        .collect()
}

#[test]
fn released_model_on_the_real_ycb_video_frame() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let model = released_model();
    let tmp = tempfile::tempdir().unwrap();
    let frame = shared.join("ycb/ycb_video_sample/000001");
    let prefix = format!("{}-", frame.display());
    let out = tmp.path().join("pred");
    let o = common::predict_loose(
        &model,
        &prefix,
        &format!("{prefix}meta.mat"),
        &[
            "--models",
            shared.join("ycb/models").to_str().unwrap(),
            "--refine",
            "icc+icp",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "predict: {}", stderr(&o));
    let mine = real_frame_errors(&read_json(&out.join("poses.json")));
    let card = real_frame_errors(&card_file("real-frame-icc+icp/poses.json"));
    assert_eq!(
        mine.iter().map(|m| &m.0).collect::<Vec<_>>(),
        card.iter().map(|c| &c.0).collect::<Vec<_>>(),
        "other objects than the card's"
    );
    let margin = REAL_FRAME_MARGIN_MM / 1000.0;
    for ((class, before, after), (_, card_before, card_after)) in mine.iter().zip(&card) {
        let (after, card_after) = (after.unwrap(), card_after.unwrap());
        assert!(
            *before <= card_before + margin && after <= card_after + margin,
            "{class}: ADD-S {:.1} -> {:.1} mm, the card's {:.1} -> {:.1} mm",
            before * 1e3,
            after * 1e3,
            card_before * 1e3,
            card_after * 1e3
        );
    }
}

/// Whether two `poses.json` agree: the same instances, translations within 0.5 mm, rotations
/// within 0.25 degrees, confidences within 0.01. The backends run the same network in f32 with
/// other kernels (summation order, fused multiply-add); measured differences are far smaller.
fn same_poses(a: &Value, b: &Value) -> Result<(), String> {
    let (a, b) = (
        a["poses"].as_array().unwrap(),
        b["poses"].as_array().unwrap(),
    );
    if a.len() != b.len() {
        return Err(format!("{} poses against {}", a.len(), b.len()));
    }
    for (p, q) in a.iter().zip(b) {
        let id = &p["instance_id"];
        if id != &q["instance_id"] {
            return Err(format!("instance {id} against {}", q["instance_id"]));
        }
        let v = |x: &Value, k: &str| -> Vec<f64> {
            x[k].as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        let (ta, tb) = (v(p, "translation"), v(q, "translation"));
        let dt = ta
            .iter()
            .zip(&tb)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt();
        let (qa, qb) = (v(p, "quaternion_wxyz"), v(q, "quaternion_wxyz"));
        let dot = qa
            .iter()
            .zip(&qb)
            .map(|(x, y)| x * y)
            .sum::<f64>()
            .abs()
            .min(1.0);
        let angle = 2.0 * dot.acos().to_degrees();
        let dc = (p["confidence"].as_f64().unwrap() - q["confidence"].as_f64().unwrap()).abs();
        if dt > 0.5e-3 || angle > 0.25 || dc > 0.01 {
            return Err(format!(
                "instance {id}: {:.3} mm, {angle:.3} deg, confidence {dc:.4} apart",
                dt * 1e3
            ));
        }
    }
    Ok(())
}

#[cfg(feature = "wgpu")]
#[test]
fn flex_and_wgpu_give_the_same_poses_from_the_released_model() {
    if morefusion_test_support::wgpu_device().is_none() {
        return;
    }
    let Some(models) = common::ycb_models() else {
        return;
    };
    let model = released_model();
    let tmp = tempfile::tempdir().unwrap();
    let cy = regression_set(tmp.path(), &models);
    let mut docs = Vec::new();
    for device in ["cpu", "wgpu"] {
        let out = tmp.path().join(device);
        let o = morefusion(&[
            "predict",
            "--model",
            &model,
            "--dataset",
            cy.to_str().unwrap(),
            "--frame",
            "000001/000000",
            "--models",
            models.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--device",
            device,
        ]);
        assert!(
            o.status.success(),
            "predict --device {device}: {}",
            stderr(&o)
        );
        docs.push(read_json(&out.join("poses.json")));
    }
    assert!(!docs[0]["poses"].as_array().unwrap().is_empty());
    if let Err(e) = same_poses(&docs[0], &docs[1]) {
        panic!("flex and wgpu differ: {e}");
    }
}

#[test]
fn same_poses_tells_apart_what_it_should() {
    let doc = |t: f64, q1: f64, c: f64| {
        serde_json::json!({"poses": [{"instance_id": 3, "translation": [0.1, 0.0, t],
            "quaternion_wxyz": [(1.0 - q1 * q1).sqrt(), q1, 0.0, 0.0], "confidence": c}]})
    };
    let base = doc(0.9, 0.0, 0.5);
    assert!(same_poses(&base, &doc(0.9002, 0.001, 0.505)).is_ok());
    assert!(same_poses(&base, &doc(0.901, 0.0, 0.5)).is_err());
    // sin(0.3 deg / 2): 0.3 degrees about x.
    assert!(same_poses(&base, &doc(0.9, (0.15f64).to_radians().sin(), 0.5)).is_err());
    assert!(same_poses(&base, &doc(0.9, 0.0, 0.52)).is_err());
    assert!(same_poses(&base, &serde_json::json!({"poses": []})).is_err());
}

/// `run` estimates every instance of a frame in one batch (`predict_many_with_grids`): each
/// pose must be the one the instance gets alone (`predict_with_grids`), in the instances' order.
#[test]
fn batched_estimates_are_the_single_instance_ones() {
    use burn::tensor::Device;
    use morefusion_inputs::grids::{GridFrame, OccupancyCase, observed_grids};
    use morefusion_predict::network_file::ModelFile;

    let Some(shared) = common::shared_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let cy = regression_set(tmp.path(), &shared.join("ycb/models"));
    let file = ModelFile::read(Path::new(&released_model())).unwrap();
    let models = file.models(Some(&shared.join("ycb/models"))).unwrap();
    let predictor = file
        .predictor(
            std::sync::Arc::new(models),
            OccupancyCase::EmptyNontarget,
            &Device::flex(),
        )
        .unwrap();
    let seq = morefusion_data::sequence::Sequence::open(&cy.join("000000")).unwrap();
    let frame = seq.read(0).unwrap();
    let cloud = frame.cloud();
    let ks: Vec<usize> = (0..frame.instances.len()).collect();
    assert!(ks.len() >= 4, "a cluttered frame: {} instances", ks.len());
    let grids =
        |k: usize, gf: &GridFrame| observed_grids(&frame, &cloud, frame.instances[k].id, gf);
    let batched =
        predictor.predict_many_with_grids(&frame, &cloud, &ks, &|slot, gf| grids(ks[slot], gf));
    assert_eq!(batched.len(), ks.len());
    let mut compared = 0;
    for (&k, b) in ks.iter().zip(&batched) {
        let single = predictor.predict_with_grids(&frame, &cloud, k, &|gf| grids(k, gf));
        match (single, b) {
            (Ok((p, c)), Ok((q, d))) => {
                let dt = (p.translation.vector - q.translation.vector).norm();
                let dr = p.rotation.angle_to(&q.rotation).to_degrees();
                assert!(
                    dt < 1e-6 && dr < 1e-4 && (c - d).abs() < 1e-5,
                    "instance {k}: batched pose {dt} m / {dr} degrees / confidence {} off",
                    c - d
                );
                compared += 1;
            }
            (Err(_), Err(_)) => {}
            (s, b) => panic!(
                "instance {k}: alone {:?}, batched {:?}",
                s.is_ok(),
                b.is_ok()
            ),
        }
    }
    assert!(compared >= 4, "{compared} instances estimated");
}
