//! `morefusion train / eval / export / predict / plot` end to end on a tiny generated dataset,
//! and their errors on bad input.

mod common;

use std::sync::Arc;

use burn::tensor::Device;
use common::{TINY_CONFIG, morefusion, stderr};
use morefusion_data::format::FrameMeta;
use morefusion_data::frame::{Instance, read_loose_frame};
use morefusion_data::models::ModelSet;
use morefusion_inputs::grids::OccupancyCase;
use morefusion_predict::{Outcome, Predictor};
use morefusion_train::checkpoint::NetworkFile;

/// The test's folder: a tiny generated dataset `cy` and what the commands write beside it.
struct Work {
    tmp: tempfile::TempDir,
}

impl Work {
    fn dir(&self) -> &std::path::Path {
        self.tmp.path()
    }

    /// A path in the folder, as a command-line argument.
    fn p(&self, s: &str) -> String {
        self.dir().join(s).to_str().unwrap().to_string()
    }

    /// A file of the val frame predicted on (scene 5, frame 1), such as `color.png`.
    fn frame(&self, k: &str) -> String {
        self.p(&format!("cy/000005/000001-{k}"))
    }
}

#[test]
fn train_eval_export_predict_round_trip() {
    let w = Work {
        tmp: tempfile::tempdir().unwrap(),
    };
    common::generate(&w.dir().join("cy"), 6, 2, 3);
    train_tiny(&w);
    let results = eval_and_check(&w);
    check_refined_eval(&w, &results);
    check_train_subset_eval(&w);
    export_and_init(&w);
    check_refine_eval(&w);
    check_portable_model(&w);
    check_run_left_as_it_was(&w);
    check_out_refused(&w);
    check_plot(&w);
    let poses = predict_and_check(&w, &results);
    check_predict_equals_in_memory(&w, &poses);
    check_bad_input(&w);
}

/// A 4-iteration training run of the tiny network on the tiny dataset, into `run`.
fn train_tiny(w: &Work) {
    let o = morefusion(&[
        "train",
        "--config",
        TINY_CONFIG,
        "--dataset",
        &w.p("cy"),
        "--out",
        &w.p("run"),
        "--iterations",
        "4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("best validation ADD(-S) AUC"), "{stdout}");
}

/// `eval` of the run: its files, the diagnosis columns, errors that agree with the poses and
/// an AUC recomputed here; returns the per-instance results.
fn eval_and_check(w: &Work) -> serde_json::Value {
    let o = morefusion(&[
        "eval",
        "--checkpoint",
        &w.p("run/best.mfpose"),
        "--dataset",
        &w.p("cy"),
        "--out",
        &w.p("eval"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "table.md",
        "table.csv",
        "occluded.csv",
        "summary.json",
        "results.json",
        "bop.csv",
        "auc.png",
        "rotation_error.png",
    ] {
        assert!(w.dir().join("eval").join(f).exists(), "{f}");
    }
    common::check_picture(&w.dir().join("eval/auc.png"), 720, 480);
    common::check_picture(&w.dir().join("eval/rotation_error.png"), 720, 520);
    // The diagnosis columns, and per-instance rotation / translation errors that agree with
    // the poses written beside them.
    let table = std::fs::read_to_string(w.dir().join("eval/table.md")).unwrap();
    assert!(
        table.contains("rot. err. median (deg)") && table.contains("symmetry flips (%)"),
        "{table}"
    );
    // The class mean and the summary pooled over instances, in each table that has instances.
    let means = table.matches("| **mean** |").count();
    assert!(means >= 1, "{table}");
    assert_eq!(table.matches("| **pooled** |").count(), means, "{table}");
    let results: serde_json::Value =
        serde_json::from_slice(&std::fs::read(w.dir().join("eval/results.json")).unwrap()).unwrap();
    assert!(check_errors_match_poses(&results) > 0);
    check_auc_independently(&w.dir().join("eval"), &results);
    let bop = std::fs::read_to_string(w.dir().join("eval/bop.csv")).unwrap();
    assert!(bop.starts_with("scene_id,im_id,obj_id,score,R,t,time\n"));
    assert!(bop.lines().count() > 1);
    assert_eq!(bop.lines().nth(1).unwrap().split(',').count(), 7);
    results
}

/// `eval --refine icp`: the refined poses' table, and ICP moved some poses.
fn check_refined_eval(w: &Work, results: &serde_json::Value) {
    let o = morefusion(&[
        "eval",
        "--checkpoint",
        &w.p("run/best.mfpose"),
        "--dataset",
        &w.p("cy"),
        "--max-frames",
        "1",
        "--refine",
        "icp",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let refined_dir = w.dir().join("run/eval-cy-val-first1-observed-icp");
    let table = std::fs::read_to_string(refined_dir.join("table.md")).unwrap();
    assert!(
        table.contains("occupancy observed, refined icp)"),
        "{table}"
    );
    let refined: serde_json::Value =
        serde_json::from_slice(&std::fs::read(refined_dir.join("results.json")).unwrap()).unwrap();
    assert!(check_errors_match_poses(&refined) > 0);
    let moved = refined
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| {
            let before = results.as_array().unwrap().iter().find(|b| {
                b["scene_id"] == r["scene_id"]
                    && b["image_id"] == r["image_id"]
                    && b["instance_id"] == r["instance_id"]
            });
            before.is_some_and(|b| b["prediction"] != r["prediction"])
        })
        .count();
    assert!(moved > 0, "ICP moved none of the poses");
}

/// `eval` of a spread subset of the training split with a chosen translation.
fn check_train_subset_eval(w: &Work) {
    let o = morefusion(&[
        "eval",
        "--checkpoint",
        &w.p("run/best.mfpose"),
        "--dataset",
        &w.p("cy"),
        "--split",
        "train",
        "--every",
        "3",
        "--translation",
        "fit",
        "--out",
        &w.p("eval-train"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    // 5 training scenes x 2 frames: every third frame is 4 frames.
    assert!(stdout.contains("train, 4 frames"), "{stdout}");
    assert!(
        stdout.contains("occupancy observed, translation fit)"),
        "{stdout}"
    );
}

/// `export` to `model.mfpose`, and a new run from it (`--init`) recorded in the run's config.
fn export_and_init(w: &Work) {
    let o = morefusion(&[
        "export",
        "--checkpoint",
        &w.p("run/best.mfpose"),
        "--out",
        &w.p("model.mfpose"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    // A new run from the exported weights (`--init`): recorded in the run's config.
    let init_run = |init: &str, out: &str| {
        morefusion(&[
            "train",
            "--config",
            TINY_CONFIG,
            "--dataset",
            &w.p("cy"),
            "--out",
            &w.p(out),
            "--iterations",
            "1",
            "--init",
            init,
        ])
    };
    let o = init_run(&w.p("model.mfpose"), "run-init");
    assert!(o.status.success(), "{}", stderr(&o));
    let recorded = std::fs::read_to_string(w.dir().join("run-init/config.toml")).unwrap();
    assert!(
        recorded.contains(&format!("init = \"{}\"", w.p("model.mfpose"))),
        "{recorded}"
    );
    let o = init_run(&w.p("no-such.mfpose"), "run-init-missing");
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no-such.mfpose"), "{}", stderr(&o));
}

/// `refine-eval` with the trained network: the per-class table beside the visibility bins,
/// on a spread subset of frames, with a chosen translation of the fitted poses.
fn check_refine_eval(w: &Work) {
    let o = morefusion(&[
        "refine-eval",
        "--dataset",
        &w.p("cy"),
        "--checkpoint",
        &w.p("model.mfpose"),
        "--every",
        "2",
        "--max-frames",
        "2",
        "--translation",
        "best-point",
        "--out",
        &w.p("refine"),
    ]);
    assert!(o.status.success(), "refine-eval: {}", stderr(&o));
    let md = std::fs::read_to_string(w.dir().join("refine/refine.md")).unwrap();
    assert!(md.contains("1 frames (one in 2)"), "{md}");
    assert!(md.contains("translation best-point"), "{md}");
    assert!(md.contains("| **class mean** |"), "{md}");
    let classes = std::fs::read_to_string(w.dir().join("refine/refine_classes.csv")).unwrap();
    assert!(
        classes.starts_with("group,instances,none_add_or_add_s,"),
        "{classes}"
    );
    assert!(classes.contains("\npooled,"), "{classes}");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(w.dir().join("refine/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["every"], 2);
    assert!(summary["classes"].as_array().is_some_and(|c| c.len() >= 3));
}

/// A model for others records a placeholder models folder; without --models it asks for
/// one, naming the placeholder; with --models it predicts.
fn check_portable_model(w: &Work) {
    let o = morefusion(&[
        "export",
        "--checkpoint",
        &w.p("run/best.mfpose"),
        "--out",
        &w.p("portable.mfpose"),
        "--models-as",
        "path/to/YCB_Video_Models",
        "--dataset-as",
        "cy-ycb21",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(w.dir().join("portable.mfpose")).unwrap();
    assert!(!String::from_utf8_lossy(&bytes).contains(w.dir().to_str().unwrap()));
    let (model, out) = (w.p("portable.mfpose"), w.p("pred-portable"));
    let (frame, camera) = (w.frame(""), w.frame("meta.json"));
    let predict_portable = |extra: &[&str]| {
        let args = [&["--out", out.as_str()], extra].concat();
        common::predict_loose(&model, &frame, &camera, &args)
    };
    let o = predict_portable(&[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("path/to/YCB_Video_Models") && stderr(&o).contains("pass --models"),
        "{}",
        stderr(&o)
    );
    assert!(!w.dir().join("pred-portable/poses.json").exists());
    let o = predict_portable(&["--models", "procedural"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Exporting onto the checkpoint itself and `--resume` with other settings are refused and
/// leave the run as it was.
fn check_run_left_as_it_was(w: &Work) {
    // Exporting onto the checkpoint itself (by another spelling of its path) is refused and
    // leaves it as it was, optimiser state included.
    let latest = std::fs::read(w.dir().join("run/latest.mfpose")).unwrap();
    let o = morefusion(&[
        "export",
        "--checkpoint",
        &w.p("run/latest.mfpose"),
        "--out",
        &w.p("run/../run/latest.mfpose"),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--out is the checkpoint itself"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read(w.dir().join("run/latest.mfpose")).unwrap(),
        latest
    );

    // --resume with other settings is refused naming the key; the run is left as it was.
    let o = morefusion(&[
        "train",
        "--config",
        TINY_CONFIG,
        "--dataset",
        &w.p("cy"),
        "--out",
        &w.p("run"),
        "--iterations",
        "6",
        "--resume",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("train.iterations (4 -> 6)"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read(w.dir().join("run/latest.mfpose")).unwrap(),
        latest
    );
}

/// An --out that is a file (or a folder where a file is written) fails before the work,
/// naming the flag.
fn check_out_refused(w: &Work) {
    std::fs::write(w.dir().join("a-file"), b"x").unwrap();
    let o = morefusion(&[
        "eval",
        "--checkpoint",
        &w.p("run/best.mfpose"),
        "--dataset",
        &w.p("cy"),
        "--out",
        &w.p("a-file"),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--out") && stderr(&o).contains("is a file"),
        "{}",
        stderr(&o)
    );
    assert!(!String::from_utf8_lossy(&o.stdout).contains("| **mean**"));
    // The same check before the work for the other commands that write a folder or a file.
    for (args, expected) in [
        (
            vec![
                "refine-eval",
                "--dataset",
                &w.p("cy"),
                "--max-frames",
                "1",
                "--out",
                &w.p("a-file"),
            ],
            "is a file",
        ),
        (
            vec![
                "run",
                "--sequence",
                &w.p("cy/000005"),
                "--max-frames",
                "1",
                "--out",
                &w.p("a-file"),
            ],
            "is a file",
        ),
        (
            vec![
                "refine",
                "--poses",
                &w.p("a-file"),
                "--dataset",
                &w.p("cy"),
                "--out",
                &w.p("cy"),
            ],
            "is a folder",
        ),
    ] {
        let o = morefusion(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("--out") && stderr(&o).contains(expected),
            "{args:?}: {}",
            stderr(&o)
        );
    }
}

/// `plot` of the run draws its three charts.
fn check_plot(w: &Work) {
    let o = morefusion(&["plot", &w.p("run")]);
    assert!(o.status.success(), "{}", stderr(&o));
    for chart in ["loss.png", "add.png", "val_auc.png"] {
        common::check_picture(&w.dir().join("run").join(chart), 800, 480);
    }
}

/// `predict` of a val frame with the exported model: overlay, scene and the poses `eval` gave;
/// returns the poses.
fn predict_and_check(w: &Work, results: &serde_json::Value) -> Vec<serde_json::Value> {
    let o = common::predict_loose(
        &w.p("model.mfpose"),
        &w.frame(""),
        &w.frame("meta.json"),
        &["--out", &w.p("pred")],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(w.dir().join("pred/poses.json")).unwrap()).unwrap();
    let poses = doc["poses"].as_array().unwrap();
    assert!(!poses.is_empty());
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(w.frame("meta.json")).unwrap()).unwrap();
    let k: [[f64; 3]; 3] = serde_json::from_value(meta["K"].clone()).unwrap();
    let (width, height) = (
        meta["width"].as_u64().unwrap() as u32,
        meta["height"].as_u64().unwrap() as u32,
    );
    let overlay = common::check_picture(&w.dir().join("pred/overlay.png"), width, height);
    common::check_overlay_axes(&overlay, poses, k);
    check_scene_glb(&w.dir().join("pred/scene.glb"), poses);
    // The exported model through `predict` gives the poses `eval` gave with the checkpoint.
    common::check_predict_matches_eval(results, (5, 1), poses);
    poses.clone()
}

/// The in-memory network on the same frame gives `predict`'s poses, rotation and translation.
fn check_predict_equals_in_memory(w: &Work, poses: &[serde_json::Value]) {
    let device = Device::flex();
    let ckpt = NetworkFile::read(&w.dir().join("run/best.mfpose")).unwrap();
    let net = ckpt.network(&device).unwrap();
    let predictor = Predictor::new(
        &net,
        device,
        ckpt.sample_config(),
        OccupancyCase::EmptyNontarget,
        Arc::new(ModelSet::procedural()),
    );
    let meta = FrameMeta::read(std::path::Path::new(&w.frame("meta.json"))).unwrap();
    let instances = meta.instances.iter().map(Instance::from_meta).collect();
    let frame = read_loose_frame(
        w.frame("color.png").as_ref(),
        w.frame("depth.png").as_ref(),
        w.frame("label.png").as_ref(),
        meta.intrinsics().unwrap(),
        meta.depth_scale,
        Some(instances),
    )
    .unwrap();
    let mine: Vec<_> = predictor
        .predict_frame(&frame)
        .into_iter()
        .filter_map(|o| match o {
            Outcome::Predicted(p) => Some(p),
            Outcome::Skipped { .. } => None,
        })
        .collect();
    assert_eq!(mine.len(), poses.len());
    for (m, j) in mine.iter().zip(poses) {
        assert_eq!(m.instance_id as u64, j["instance_id"].as_u64().unwrap());
        let t = m.pose.translation.vector;
        let jt: Vec<f64> = j["translation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(
            (t.x - jt[0]).abs() < 1e-9 && (t.y - jt[1]).abs() < 1e-9 && (t.z - jt[2]).abs() < 1e-9
        );
        // The rotation too: the quaternion and the matrix of the JSON give the same rotation.
        let q: Vec<f64> = j["quaternion_wxyz"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let jq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[0], q[1], q[2], q[3],
        ));
        assert!(m.pose.rotation.angle_to(&jq) < 1e-6, "{q:?}");
        let rows: Vec<Vec<f64>> = j["T_cad2cam"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect()
            })
            .collect();
        let r = m.pose.rotation.to_rotation_matrix();
        for (a, row) in rows.iter().take(3).enumerate() {
            for (b, v) in row.iter().take(3).enumerate() {
                assert!((r[(a, b)] - v).abs() < 1e-9, "T_cad2cam[{a}][{b}]");
            }
        }
    }
}

/// Bad input: missing and truncated model files, an unknown config key, a wrong camera.
fn check_bad_input(w: &Work) {
    let o = morefusion(&[
        "eval",
        "--checkpoint",
        &w.p("nothing.mfpose"),
        "--dataset",
        &w.p("cy"),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("nothing.mfpose"), "{}", stderr(&o));
    let bytes = std::fs::read(w.dir().join("model.mfpose")).unwrap();
    std::fs::write(w.dir().join("cut.mfpose"), &bytes[..bytes.len() - 100]).unwrap();
    let o = morefusion(&[
        "export",
        "--checkpoint",
        &w.p("cut.mfpose"),
        "--out",
        &w.p("x.mfpose"),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("truncated"), "{}", stderr(&o));
    assert!(!w.dir().join("x.mfpose").exists());
    let bad = w.dir().join("bad.toml");
    std::fs::write(
        &bad,
        std::fs::read_to_string(TINY_CONFIG)
            .unwrap()
            .replace("batch = 4", "batch = 4\nbatchsize = 3"),
    )
    .unwrap();
    let o = morefusion(&[
        "train",
        "--config",
        bad.to_str().unwrap(),
        "--out",
        &w.p("r2"),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("batchsize"), "{}", stderr(&o));
    let o = morefusion(&[
        "train",
        "--config",
        TINY_CONFIG,
        "--dataset",
        &w.p("nowhere"),
        "--out",
        &w.p("r3"),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("nowhere"), "{}", stderr(&o));
    // Several devices need GPUs: on the CPU the option is refused with the reason.
    let o = morefusion(&[
        "train",
        "--config",
        TINY_CONFIG,
        "--dataset",
        &w.p("cy"),
        "--out",
        &w.p("r4"),
        "--devices",
        "2",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--device wgpu"), "{}", stderr(&o));
    let o = common::predict_loose(&w.p("model.mfpose"), &w.frame(""), "500,500,320", &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("fx,fy,cx,cy"), "{}", stderr(&o));
}

#[test]
fn bench_learning_reports_the_validation_auc_after_n_iterations() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    common::generate(&tmp.path().join("cy"), 6, 2, 5);
    let config = common::TINY_CONFIG;
    let o = morefusion(&[
        "bench-learning",
        "--config",
        config,
        "--dataset",
        &p("cy"),
        "--iterations",
        "2",
        "--val-every",
        "1",
        "--json",
        &p("learning.json"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("| 1 |") && stdout.contains("| 2 |"),
        "{stdout}"
    );
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("learning.json")).unwrap()).unwrap();
    let vals = j["validation"].as_array().unwrap();
    assert_eq!(vals.len(), 2);
    assert!(
        vals.iter()
            .all(|v| (0.0..=100.0).contains(&v["auc_add_or_add_s"].as_f64().unwrap()))
    );
    // Zero iterations is refused, not run.
    let o = morefusion(&[
        "bench-learning",
        "--config",
        config,
        "--dataset",
        &p("cy"),
        "--iterations",
        "0",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("'0' for '--iterations") && stderr(&o).contains("not in 1..="),
        "{}",
        stderr(&o)
    );
}

/// SIGTERM (as Ctrl-C's SIGINT) during training: the current iteration finishes, latest.mfpose
/// is written at it, the exit status is non-zero, and `--resume` continues from there.
#[test]
fn a_terminated_training_run_checkpoints_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    common::generate(&tmp.path().join("cy"), 6, 2, 4);
    let config = common::TINY_CONFIG;
    let args = [
        "train",
        "--config",
        config,
        "--dataset",
        &p("cy"),
        "--out",
        &p("run"),
        "--iterations",
        "100000",
    ];
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_morefusion"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let log = tmp.path().join("run/metrics.jsonl");
    let rows = || {
        std::fs::read_to_string(&log)
            .map(|t| {
                t.lines()
                    .filter(|l| l.contains(r#""kind":"train""#))
                    .count()
            })
            .unwrap_or(0)
    };
    let t0 = std::time::Instant::now();
    while rows() < 2 {
        assert!(
            t0.elapsed().as_secs() < 600,
            "no training rows after 10 minutes"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let kill = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("interrupted after iteration"), "{err}");
    let ckpt = NetworkFile::read(&tmp.path().join("run/latest.mfpose")).unwrap();
    let done = ckpt.header.iteration;
    assert!((2..100000).contains(&done), "stopped at {done}");
    assert!(!ckpt.optimizer.is_empty());
    // The log's training rows end at the checkpointed iteration; a resume carries on from it.
    assert_eq!(rows(), done);
    let mut resume: Vec<&str> = args.to_vec();
    let target = (done + 2).to_string();
    resume[8] = &target;
    resume.extend(["--resume", "--allow-changed-settings"]);
    let o = morefusion(&resume);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("train.iterations (100000 -> "),
        "{}",
        stderr(&o)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(&format!("iterations {done}..{target}")),
        "{stdout}"
    );
}

/// `predict`'s `scene.glb` read back (and validated) by the gltf crate: the root, the point
/// cloud, the camera with its frustum and one node per pose, each node's matrix the pose's
/// Each instance's rotation and translation errors agree with its truth and prediction;
/// returns how many instances had a prediction.
fn check_errors_match_poses(results: &serde_json::Value) -> usize {
    let pose = |v: &serde_json::Value| {
        let rows: [[f64; 4]; 4] = serde_json::from_value(v.clone()).unwrap();
        morefusion_data::geometry::pose_from_rows(&rows).unwrap()
    };
    let mut checked = 0;
    for r in results.as_array().unwrap() {
        if r["prediction"].is_null() {
            continue;
        }
        let (truth, pred) = (pose(&r["truth"]), pose(&r["prediction"]));
        let angle = truth.rotation.angle_to(&pred.rotation).to_degrees();
        let dist = (truth.translation.vector - pred.translation.vector).norm();
        let e = &r["errors"];
        assert!(
            (e["rotation_deg"].as_f64().unwrap() - angle).abs() < 1e-6,
            "{r}"
        );
        assert!(
            (e["translation"].as_f64().unwrap() - dist).abs() < 1e-9,
            "{r}"
        );
        assert!((0.0..=180.0).contains(&angle));
        checked += 1;
    }
    checked
}

/// `T_cad2cam` of `poses.json` (column-major f32).
fn check_scene_glb(path: &std::path::Path, poses: &[serde_json::Value]) {
    let g = gltf::Gltf::from_slice(&std::fs::read(path).unwrap()).expect("a valid .glb");
    assert_eq!(g.nodes().count(), 1 + 1 + 2 + poses.len());
    for p in poses {
        let name = format!(
            "instance {} {}",
            p["instance_id"].as_u64().unwrap(),
            p["class"].as_str().unwrap()
        );
        let node = g
            .nodes()
            .find(|n| n.name() == Some(name.as_str()))
            .unwrap_or_else(|| panic!("no node {name}"));
        let gltf::scene::Transform::Matrix { matrix } = node.transform() else {
            panic!("{name}: no matrix");
        };
        let rows = p["T_cad2cam"].as_array().unwrap();
        for (r, row) in rows.iter().enumerate() {
            for (c, v) in row.as_array().unwrap().iter().enumerate() {
                let v = v.as_f64().unwrap();
                assert!((matrix[c][r] as f64 - v).abs() < 1e-6, "{name} [{r}][{c}]");
            }
        }
    }
    let cloud = g.nodes().find(|n| n.name() == Some("point cloud")).unwrap();
    let points = cloud.mesh().unwrap().primitives().next().unwrap();
    assert_eq!(points.mode(), gltf::mesh::Mode::Points);
    assert!(points.get(&gltf::Semantic::Positions).unwrap().count() > 1000);
}

/// ADD (paper eq. 1) or ADD-S (eq. 2: each true point's nearest estimated point, as the
/// YCB-Video toolbox's `knnsearch`) of one instance, written out here from the definitions with
/// the procedural model's points (brute-force nearest neighbours), metres.
fn add_or_add_s(
    points: &[nalgebra::Point3<f32>],
    truth: &nalgebra::Matrix4<f64>,
    pred: &nalgebra::Matrix4<f64>,
    symmetric: bool,
) -> f64 {
    let moved = |m: &nalgebra::Matrix4<f64>| -> Vec<nalgebra::Vector3<f64>> {
        points
            .iter()
            .map(|p| (m * nalgebra::Vector4::new(p.x as f64, p.y as f64, p.z as f64, 1.0)).xyz())
            .collect()
    };
    // Eq. 2: for each model point at the true pose, the nearest model point at the estimate.
    let (a, b) = (moved(truth), moved(pred));
    let n = a.len() as f64;
    if symmetric {
        a.iter()
            .map(|x| {
                b.iter()
                    .map(|y| (x - y).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / n
    } else {
        a.iter().zip(&b).map(|(x, y)| (x - y).norm()).sum::<f64>() / n
    }
}

/// The VOCap area under the accuracy-threshold curve up to 0.1 m (PoseCNN's and DenseFusion's
/// evaluation code, written out again here), in percent: errors sorted, recall k/n at the k-th,
/// errors beyond 0.1 m dropped, the precision envelope made monotone, rectangles summed.
fn vocap_auc(errors: &[f64]) -> f64 {
    const MAX: f64 = 0.1;
    let n = errors.len() as f64;
    let mut e: Vec<f64> = errors.to_vec();
    e.sort_by(f64::total_cmp);
    let kept: Vec<(f64, f64)> = e
        .iter()
        .enumerate()
        .filter(|&(_, &x)| x <= MAX)
        .map(|(k, &x)| (x, (k + 1) as f64 / n))
        .collect();
    if kept.is_empty() {
        return 0.0;
    }
    let mut mrec = vec![0.0];
    let mut mpre = vec![0.0];
    for &(r, p) in &kept {
        mrec.push(r);
        mpre.push(p);
    }
    mrec.push(MAX);
    mpre.push(kept.last().unwrap().1);
    for i in 1..mpre.len() {
        mpre[i] = mpre[i].max(mpre[i - 1]);
    }
    let mut ap = 0.0;
    for i in 1..mrec.len() {
        if mrec[i] != mrec[i - 1] {
            ap += (mrec[i] - mrec[i - 1]) * mpre[i];
        }
    }
    ap / MAX * 100.0
}

/// `eval`'s class AUCs against the ADD / ADD-S definitions and the VOCap formula computed here
/// from the poses in `results.json` alone (issue: eval's AUC was never checked against an
/// independent computation end to end). A missed instance counts as an infinite error.
fn check_auc_independently(eval: &std::path::Path, results: &serde_json::Value) {
    let models = ModelSet::procedural();
    let mut by_class: std::collections::BTreeMap<u64, Vec<f64>> = Default::default();
    for r in results.as_array().unwrap() {
        let class = r["class_id"].as_u64().unwrap();
        let m = models.get(class as u32).unwrap();
        let matrix = |v: &serde_json::Value| {
            let rows: [[f64; 4]; 4] = serde_json::from_value(v.clone()).unwrap();
            nalgebra::Matrix4::from_fn(|i, j| rows[i][j])
        };
        let e = if r["prediction"].is_null() {
            f64::INFINITY
        } else {
            add_or_add_s(
                &m.points,
                &matrix(&r["truth"]),
                &matrix(&r["prediction"]),
                m.class.symmetric,
            )
        };
        by_class.entry(class).or_default().push(e);
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(eval.join("summary.json")).unwrap()).unwrap();
    let rows = summary[0]["rows"].as_array().unwrap();
    let mut checked = 0;
    for (class, errors) in &by_class {
        let row = rows
            .iter()
            .find(|r| r["class_id"].as_u64() == Some(*class))
            .unwrap_or_else(|| panic!("class {class} not in summary.json"));
        let mine = vocap_auc(errors);
        let theirs = row["auc_add_or_add_s"].as_f64().unwrap();
        assert!(
            (mine - theirs).abs() < 1e-3,
            "class {class}: eval {theirs}, independent {mine}"
        );
        checked += 1;
    }
    assert!(checked > 0);
}
