//! The real YCB-Video frame of `../shared/ycb/ycb_video_sample` through the commands in both real
//! layouts: as a YCB-Video root (`data/<seq>/<frame>-*`, `image_sets/`) and as the BOP copy the
//! test writes with `bop::write_scene` (`test/<scene>/scene_gt.json`, masks, ...).

mod common;

use std::path::{Path, PathBuf};

use morefusion_data::bop::{self, Bop};
use morefusion_data::frame::{Frame, YcbVideo};
use morefusion_data::models::ModelSet;

/// YCB-Video sequence and frame the sample is filed under in the copies.
const SEQ: u32 = 48;
const IMAGE: u32 = 1;

/// A YCB-Video root holding the sample frame as `data/0048/000001-*` and the image set
/// `sample`.
fn ycb_video_root(tmp: &Path, shared: &Path) -> PathBuf {
    let root = tmp.join("ycbv");
    let seq = root.join(format!("data/{SEQ:04}"));
    std::fs::create_dir_all(&seq).unwrap();
    std::fs::create_dir_all(root.join("image_sets")).unwrap();
    for kind in ["color.png", "depth.png", "label.png", "meta.mat"] {
        std::fs::copy(
            shared.join(format!("ycb/ycb_video_sample/000001-{kind}")),
            seq.join(format!("{IMAGE:06}-{kind}")),
        )
        .unwrap();
    }
    std::fs::write(
        root.join("image_sets/sample.txt"),
        format!("{SEQ:04}/{IMAGE:06}\n"),
    )
    .unwrap();
    root
}

/// The sample frame through the YCB-Video reader (visibility rendered with the models) and
/// its BOP copy under `<tmp>/bop/test`.
fn both_layouts(tmp: &Path, shared: &Path, models: &ModelSet) -> (PathBuf, PathBuf, Frame) {
    let ycbv = ycb_video_root(tmp, shared);
    let frame = YcbVideo::open(&ycbv)
        .unwrap()
        .read_frame(&format!("{SEQ:04}/{IMAGE:06}"), Some(models))
        .unwrap();
    let bop_root = tmp.join("bop");
    bop::write_scene(&bop_root.join("test"), SEQ, &[(IMAGE, &frame)]).unwrap();
    write_bop_models(&bop_root.join("models"), &frame, models);
    (ycbv, bop_root, frame)
}

/// `morefusion train` for two iterations of `config` on the BOP copy's `test` split (train =
/// val), into `run`.
fn train_two_iterations(
    config: &Path,
    bop_root: &Path,
    models_dir: &Path,
    run: &Path,
) -> std::process::Output {
    common::morefusion(&[
        "train",
        "--config",
        config.to_str().unwrap(),
        "--dataset",
        bop_root.to_str().unwrap(),
        "--train-split",
        "test",
        "--val-split",
        "test",
        "--models",
        models_dir.to_str().unwrap(),
        "--iterations",
        "2",
        "--out",
        run.to_str().unwrap(),
    ])
}

/// BOP's models folder for the frame's objects, from the YCB meshes: ASCII PLY in millimetres
/// and `models_info.json` (the symmetric classes with a continuous symmetry about z).
fn write_bop_models(dir: &Path, frame: &Frame, models: &ModelSet) {
    use std::fmt::Write;
    std::fs::create_dir_all(dir).unwrap();
    let mut info = serde_json::Map::new();
    for inst in &frame.instances {
        let m = models.get(inst.class_id).unwrap();
        let mut ply = format!(
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
             property float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            m.mesh.positions.len(),
            m.mesh.triangles.len()
        );
        for p in &m.mesh.positions {
            writeln!(ply, "{} {} {}", p.x * 1e3, p.y * 1e3, p.z * 1e3).unwrap();
        }
        for t in &m.mesh.triangles {
            writeln!(ply, "3 {} {} {}", t[0], t[1], t[2]).unwrap();
        }
        std::fs::write(dir.join(format!("obj_{:06}.ply", inst.class_id)), ply).unwrap();
        let mut e = serde_json::json!({"diameter": m.diagonal() * 1e3});
        if m.class.symmetric {
            e["symmetries_continuous"] =
                serde_json::json!([{"axis": [0, 0, 1], "offset": [0, 0, 0]}]);
        }
        info.insert(inst.class_id.to_string(), e);
    }
    std::fs::write(
        dir.join("models_info.json"),
        serde_json::Value::Object(info).to_string(),
    )
    .unwrap();
}

#[test]
fn the_bop_reader_gives_the_ycb_video_frame_back_and_its_poses_reproject_onto_the_masks() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let models = ModelSet::load_folder(&shared.join("ycb/models")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (_, bop_root, ycb) = both_layouts(tmp.path(), &shared, &models);
    let ds = Bop::open(&bop_root, "test").unwrap();
    assert_eq!(ds.frames(), &[(SEQ, IMAGE)]);
    let f = ds.read_frame(SEQ, IMAGE).unwrap();
    assert_eq!(f.intrinsics, ycb.intrinsics);
    assert_eq!(f.rgb, ycb.rgb);
    for (a, b) in f.depth.iter().zip(&ycb.depth) {
        assert!((a - b).abs() < 1e-6, "depth {a} against {b}");
    }
    assert_eq!(f.instances.len(), ycb.instances.len());
    assert!(f.instances.len() >= 3, "{} objects", f.instances.len());
    for (k, (a, b)) in f.instances.iter().zip(&ycb.instances).enumerate() {
        // BOP numbers instances by ground-truth index; YCB-Video labels hold class ids.
        assert_eq!(a.id as usize, k + 1);
        assert_eq!(a.class_id, b.class_id);
        assert!((a.cad_to_cam.translation.vector - b.cad_to_cam.translation.vector).norm() < 1e-9);
        let rot =
            |p: &morefusion_data::geometry::Pose| p.rotation.to_rotation_matrix().into_inner();
        let d = (rot(&a.cad_to_cam) - rot(&b.cad_to_cam)).abs().max();
        assert!(d < 1e-12, "instance {k}: rotations differ by {d:e}");
        assert_eq!(a.visibility, b.visibility);
        // The masks are the label image's pixels of that object.
        let mine = f.label.iter().filter(|&&l| l == a.id).count();
        let theirs = ycb.label.iter().filter(|&&l| l == b.id).count();
        assert_eq!(mine, theirs, "instance {k}: mask pixels");
        assert!(
            f.label
                .iter()
                .zip(&ycb.label)
                .all(|(&l, &y)| (l == a.id) == (y == b.id))
        );
        // Model points at the BOP pose land on the BOP mask, as on the YCB-Video label.
        let m = models.get(a.class_id).unwrap();
        let on = |label: &[u16], id: u16, pose: &morefusion_data::geometry::Pose| {
            let (mut inside, mut total) = (0, 0);
            for p in &m.points {
                let q = pose * p.cast::<f64>();
                let Some((u, v)) = f.intrinsics.project(&q) else {
                    continue;
                };
                let (u, v) = (u.round() as i64, v.round() as i64);
                if u < 0 || v < 0 || u >= f.width() as i64 || v >= f.height() as i64 {
                    continue;
                }
                total += 1;
                inside += usize::from(label[(v as u32 * f.width() + u as u32) as usize] == id);
            }
            inside as f64 / total.max(1) as f64
        };
        let (bop_frac, ycb_frac) = (
            on(&f.label, a.id, &a.cad_to_cam),
            on(&ycb.label, b.id, &b.cad_to_cam),
        );
        eprintln!(
            "instance {k}, class {}: {bop_frac:.3} of the points on the BOP mask, {ycb_frac:.3} on the label",
            a.class_id
        );
        assert!((bop_frac - ycb_frac).abs() < 1e-12);
        if a.visibility.unwrap_or(0.0) > 0.8 {
            assert!(bop_frac > 0.75, "class {}: {bop_frac}", a.class_id);
        }
    }
}

/// `summary.json` of a `refine-eval` run: mean ADD (mm) per method.
fn mean_add(out: &Path) -> Vec<(String, f64)> {
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["method"].as_str().unwrap().to_string(),
                m["mean_add_mm"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn refine_eval_on_both_real_layouts_brings_perturbed_true_poses_within_5_mm() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let models_dir = shared.join("ycb/models");
    let models = ModelSet::load_folder(&models_dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (ycbv, bop_root, _) = both_layouts(tmp.path(), &shared, &models);
    // The BOP copy is refined with its own PLY models (surface-sampled evaluation points).
    let bop_models = bop_root.join("models");
    for (format, root, split, models) in [
        ("ycb_video", &ycbv, "sample", &models_dir),
        ("bop", &bop_root, "test", &bop_models),
    ] {
        let out = tmp.path().join(format!("refine-{format}"));
        let o = common::morefusion(&[
            "refine-eval",
            "--dataset",
            root.to_str().unwrap(),
            "--format",
            format,
            "--split",
            split,
            "--models",
            models.to_str().unwrap(),
            "--perturb-translation",
            "0.01",
            "--perturb-rotation",
            "10",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{format}: {}", common::stderr(&o));
        let add = mean_add(&out);
        eprintln!("{format}: {add:?}");
        let of = |name: &str| add.iter().find(|(m, _)| m == name).unwrap().1;
        assert!(
            of("none") > 5.0,
            "{format}: the perturbation is too small to test"
        );
        assert!(of("icp") < 5.0, "{format}: ICP mean ADD {} mm", of("icp"));
        assert!(
            of("icc+icp") < 5.0,
            "{format}: ICC+ICP mean ADD {} mm",
            of("icc+icp")
        );
    }
}

#[test]
fn train_and_eval_run_on_both_real_layouts() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let models_dir = shared.join("ycb/models");
    let models = ModelSet::load_folder(&models_dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (ycbv, bop_root, frame) = both_layouts(tmp.path(), &shared, &models);
    // Two iterations of the tiny network on the BOP copy, the format detected from the folder.
    // The frame has 3 objects: batch 2 instead of the tiny config's 4.
    let config = tmp.path().join("tiny.toml");
    let text = std::fs::read_to_string(common::TINY_CONFIG).unwrap();
    assert!(text.contains("batch = 4"));
    std::fs::write(&config, text.replace("batch = 4", "batch = 2")).unwrap();
    let run = tmp.path().join("run");
    let o = train_two_iterations(&config, &bop_root, &models_dir, &run);
    assert!(o.status.success(), "train: {}", common::stderr(&o));
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(config.contains("format = \"bop\""), "{config}");
    let checkpoint = run.join("latest.mfpose");
    let mut instances = Vec::new();
    for (format, root, split) in [("ycb_video", &ycbv, "sample"), ("bop", &bop_root, "test")] {
        let out = tmp.path().join(format!("eval-{format}"));
        let o = common::morefusion(&[
            "eval",
            "--checkpoint",
            checkpoint.to_str().unwrap(),
            "--dataset",
            root.to_str().unwrap(),
            "--format",
            format,
            "--split",
            split,
            "--models",
            models_dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "eval {format}: {}", common::stderr(&o));
        let results: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap())
                .unwrap();
        let mut rows: Vec<(u64, u64)> = results
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                assert_eq!(r["scene_id"].as_u64(), Some(SEQ as u64), "{r}");
                assert_eq!(r["image_id"].as_u64(), Some(IMAGE as u64), "{r}");
                (
                    r["class_id"].as_u64().unwrap(),
                    r["instance_id"].as_u64().unwrap(),
                )
            })
            .collect();
        rows.sort_unstable();
        instances.push(rows);
        // `predict` on the same frame of that layout: a pose with its errors per object.
        let out = tmp.path().join(format!("predict-{format}"));
        let o = common::morefusion(&[
            "predict",
            "--model",
            checkpoint.to_str().unwrap(),
            "--dataset",
            root.to_str().unwrap(),
            "--split",
            split,
            "--frame",
            &format!("{SEQ}/{IMAGE}"),
            "--models",
            models_dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "predict {format}: {}",
            common::stderr(&o)
        );
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("poses.json")).unwrap())
                .unwrap();
        let poses = doc["poses"].as_array().unwrap();
        assert_eq!(poses.len(), instances.last().unwrap().len(), "{doc}");
        assert!(
            poses.iter().all(|p| p["errors"]["add"].as_f64().is_some()),
            "{doc}"
        );
        assert!(out.join("overlay.png").is_file());
    }
    // The same objects in both layouts, under their own instance ids (class ids in YCB-Video's
    // labels, ground-truth indices + 1 in BOP).
    let classes = |rows: &[(u64, u64)]| rows.iter().map(|r| r.0).collect::<Vec<_>>();
    assert_eq!(classes(&instances[0]), classes(&instances[1]));
    assert!(instances[0].iter().all(|&(c, i)| c == i));
    let expected: Vec<u64> = {
        let mut c: Vec<u64> = frame
            .instances
            .iter()
            .filter(|i| i.visibility.unwrap_or(1.0) > 0.0)
            .map(|i| i.class_id as u64)
            .collect();
        c.sort_unstable();
        c
    };
    assert_eq!(classes(&instances[1]), expected);
}

/// `refine --poses results.csv`: a BOP results CSV of perturbed true poses (class-level rows,
/// no instance ids) on the BOP copy, refined by ICP into a BOP CSV whose poses are the
/// true ones within a few millimetres.
#[test]
fn refine_reads_and_writes_bop_results_csv() {
    use morefusion_data::bop::{BopResult, read_results_csv, results_csv};
    use morefusion_data::metrics::PoseErrors;
    use rand::SeedableRng;
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let models_dir = shared.join("ycb/models");
    let models = ModelSet::load_folder(&models_dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (_, bop_root, frame) = both_layouts(tmp.path(), &shared, &models);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let rows: Vec<BopResult> = frame
        .instances
        .iter()
        .map(|i| BopResult {
            scene_id: SEQ,
            im_id: IMAGE,
            obj_id: i.class_id,
            score: 0.5,
            pose: morefusion_infer::refine::perturb(&i.cad_to_cam, 0.01, 10.0, &mut rng),
            time: 0.25,
        })
        .collect();
    let input = tmp.path().join("method.csv");
    std::fs::write(&input, results_csv(&rows)).unwrap();
    let out = tmp.path().join("refined.csv");
    let o = common::morefusion(&[
        "refine",
        "--dataset",
        bop_root.to_str().unwrap(),
        "--split",
        "test",
        "--poses",
        input.to_str().unwrap(),
        "--method",
        "icp",
        "--models",
        models_dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "refine: {}", common::stderr(&o));
    let refined = read_results_csv(&out).unwrap();
    assert_eq!(refined.len(), rows.len());
    let mean_add = |rs: &[BopResult]| {
        rs.iter()
            .zip(&frame.instances)
            .map(|(r, i)| {
                assert_eq!(r.obj_id, i.class_id);
                let m = models.get(i.class_id).unwrap();
                PoseErrors::compute(&m.points, &i.cad_to_cam, &r.pose, m.class.symmetric).add
            })
            .sum::<f64>()
            / rs.len() as f64
    };
    let (before, after) = (mean_add(&rows), mean_add(&refined));
    eprintln!("mean ADD {:.1} -> {:.1} mm", before * 1e3, after * 1e3);
    assert!(before > 5e-3 && after < 5e-3, "{before} -> {after}");
    // The image's time grows by the refinement's.
    assert!(refined.iter().all(|r| r.time > 0.25 && r.score == 0.5));
}

/// The paper's combined training set (§4.2) through `train`: the BOP copy as the main split,
/// YCB-Video `train` at every 8th frame (nine copies of the sample as frames 1..=9: frames 1
/// and 9 kept) and YCB-Video `syn` (`data_syn/`, three copies) drawn with replacement as often
/// as the part before it has instances.
#[test]
fn train_draws_the_combined_set_of_bop_real_and_synthetic_ycb_video_frames() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let models_dir = shared.join("ycb/models");
    let models = ModelSet::load_folder(&models_dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (ycbv, bop_root, frame) = both_layouts(tmp.path(), &shared, &models);
    let seq = ycbv.join(format!("data/{SEQ:04}"));
    let syn = ycbv.join("data_syn");
    std::fs::create_dir_all(&syn).unwrap();
    let mut list = String::new();
    for kind in ["color.png", "depth.png", "label.png", "meta.mat"] {
        let src = seq.join(format!("{IMAGE:06}-{kind}"));
        for f in 2..=9 {
            std::fs::copy(&src, seq.join(format!("{f:06}-{kind}"))).unwrap();
        }
        for f in 0..3 {
            std::fs::copy(&src, syn.join(format!("{f:06}-{kind}"))).unwrap();
        }
    }
    for f in 1..=9 {
        list.push_str(&format!("{SEQ:04}/{f:06}\n"));
    }
    std::fs::write(ycbv.join("image_sets/train.txt"), list).unwrap();
    let frames = YcbVideo::open(&ycbv).unwrap().image_set("syn").unwrap();
    assert_eq!(
        frames,
        ["data_syn/000000", "data_syn/000001", "data_syn/000002"]
    );
    let text = std::fs::read_to_string(common::TINY_CONFIG)
        .unwrap()
        .replace("batch = 4", "batch = 2");
    let y = ycbv.to_str().unwrap();
    let config = tmp.path().join("combined.toml");
    std::fs::write(
        &config,
        format!(
            "{text}\n[[data.extra]]\ndataset = \"{y}\"\nsplit = \"train\"\nframe_stride = 8\n\n\
             [[data.extra]]\ndataset = \"{y}\"\nsplit = \"syn\"\ndraw = \"with_replacement\"\n"
        ),
    )
    .unwrap();
    let run = tmp.path().join("run");
    let o = train_two_iterations(&config, &bop_root, &models_dir, &run);
    let err = common::stderr(&o);
    assert!(o.status.success(), "train: {err}");
    let n = frame
        .instances
        .iter()
        .filter(|i| i.visibility.unwrap_or(1.0) > 0.0)
        .count();
    for line in [
        format!("combined training set, {} items per epoch:", 5 * n),
        format!("(test): {n} instances"),
        format!("(train, every 8th image): {} instances", 2 * n),
        format!(
            "(syn): {} draws with replacement from {} instances",
            2 * n,
            3 * n
        ),
    ] {
        assert!(err.contains(&line), "missing `{line}` in:\n{err}");
    }
    let saved = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(
        saved.contains("[[data.extra]]") && saved.contains("frame_stride = 8"),
        "{saved}"
    );
}

/// `inspect` on both real layouts: the contact sheet of the one frame (colour with axes, depth,
/// labels at half size), identical for the two layouts; a scene that is not there is an error
/// naming the scenes that are.
#[test]
fn inspect_draws_the_real_frame_in_both_layouts() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let models_dir = shared.join("ycb/models");
    let models = ModelSet::load_folder(&models_dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (ycbv, bop_root, frame) = both_layouts(tmp.path(), &shared, &models);
    let mut sheets = Vec::new();
    for (root, split) in [(&ycbv, "sample"), (&bop_root, "test")] {
        let out = tmp.path().join(format!("sheet-{split}.png"));
        let o = common::morefusion(&[
            "inspect",
            root.to_str().unwrap(),
            "--split",
            split,
            "--models",
            models_dir.to_str().unwrap(),
            "--scene",
            &SEQ.to_string(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "inspect {split}: {}",
            common::stderr(&o)
        );
        let img = image::open(&out).unwrap().to_rgb8();
        let (w, h) = (frame.width() / 2, frame.height() / 2);
        assert_eq!(img.dimensions(), (3 * w + 16, h + 8));
        // The colour tile is the frame's image, 2x2 averaged (axes drawn over part of it).
        let fw = frame.width();
        let same = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let p = img.get_pixel(4 + x, 4 + y).0;
                (0..3).all(|c| {
                    let sum: u32 = [(0, 0), (1, 0), (0, 1), (1, 1)]
                        .iter()
                        .map(|(dx, dy)| {
                            frame.rgb[(((2 * y + dy) * fw + 2 * x + dx) * 3) as usize + c] as u32
                        })
                        .sum();
                    (sum / 4).abs_diff(p[c] as u32) <= 1
                })
            })
            .count();
        assert!(same as f64 > 0.9 * (w * h) as f64, "{same} of {}", w * h);
        sheets.push(img);
    }
    // The colour tiles with their axes agree (labels differ: class ids in YCB-Video, instance
    // indices in BOP; depth is quantised differently).
    let tile = |img: &image::RgbImage| -> Vec<u8> {
        let (w, h) = (frame.width() / 2, frame.height() / 2);
        (0..h)
            .flat_map(|y| (0..w).flat_map(move |x| img.get_pixel(4 + x, 4 + y).0))
            .collect()
    };
    assert!(
        tile(&sheets[0]) == tile(&sheets[1]),
        "the colour tiles differ"
    );
    let o = common::morefusion(&[
        "inspect",
        bop_root.to_str().unwrap(),
        "--split",
        "test",
        "--scene",
        "7",
    ]);
    let err = common::stderr(&o);
    assert!(
        !o.status.success() && err.contains("no scene 7") && err.contains("48"),
        "{err}"
    );
}
