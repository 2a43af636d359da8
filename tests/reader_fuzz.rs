//! Property test of every reader (generated format, BOP JSON / results CSV / PLY /
//! `models_info.json`, YCB-Video's `meta.mat`, configs, logs, network files): random truncations and byte flips of valid files never panic,
//! and, where an integrity check exists (network files), never load as valid.

mod common;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use burn::tensor::Device;
use common::{morefusion, stderr};
use morefusion_data::bop;
use morefusion_data::format::{DatasetInfo, FrameMeta};
use morefusion_data::imageio;
use morefusion_data::models::ModelSet;
use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};
use morefusion_train::checkpoint::{ClassEntry, Header, NetworkFile};
use morefusion_train::config::TrainConfig;
use morefusion_train::trainer::read_log;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Damaged copies of `bytes`: truncations at random lengths, single and multiple byte flips.
fn damaged(bytes: &[u8], rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec<u8>> {
    let mut out = vec![Vec::new(), bytes[..bytes.len() - 1].to_vec()];
    for k in 0..n {
        let mut b = bytes.to_vec();
        match k % 3 {
            0 => b.truncate(rng.random_range(0..bytes.len())),
            1 => {
                let at = rng.random_range(0..b.len());
                b[at] ^= 1 << rng.random_range(0..8u32);
            }
            _ => {
                for _ in 0..rng.random_range(2..16) {
                    let at = rng.random_range(0..b.len());
                    b[at] = rng.random();
                }
            }
        }
        if b != bytes {
            out.push(b);
        }
    }
    out
}

/// Runs `read` on each damaged copy of `file` written to a scratch path; a panic fails the
/// test naming the reader and the damage. Returns how many copies loaded without error.
fn survives(name: &str, file: &Path, n: usize, read: &dyn Fn(&Path) -> bool) -> usize {
    let bytes = std::fs::read(file).unwrap();
    assert!(read(file), "{name}: the undamaged file must load");
    let mut rng = ChaCha8Rng::seed_from_u64(bytes.len() as u64);
    let scratch = file.with_file_name(format!(
        "damaged-{}",
        file.file_name().unwrap().to_string_lossy()
    ));
    let mut loaded = 0;
    for (k, b) in damaged(&bytes, &mut rng, n).iter().enumerate() {
        std::fs::write(&scratch, b).unwrap();
        match catch_unwind(AssertUnwindSafe(|| read(&scratch))) {
            Ok(true) => loaded += 1,
            Ok(false) => {}
            Err(_) => panic!("{name}: damaged copy {k} ({} bytes) panicked", b.len()),
        }
    }
    loaded
}

#[test]
fn damaged_files_never_panic_and_checked_files_never_load() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    generate_one_frame(&data);
    fuzz_dataset_files(&data);
    fuzz_config_and_log(tmp.path());
    fuzz_bop(tmp.path(), &data);
    fuzz_ply(tmp.path());
    fuzz_network_file(tmp.path());
    fuzz_refine_poses(tmp.path(), &data);
}

/// A generated dataset of one scene of one frame at `data`.
fn generate_one_frame(data: &Path) {
    let cfg = GeneratorConfig {
        frames: 1,
        ..GeneratorConfig::default()
    };
    generate(
        &ModelSet::procedural(),
        &cfg,
        &GenerateOptions {
            out: data.to_path_buf(),
            scenes: 1,
            seed: 2,
            jobs: 0,
        },
        &|_, _, _| {},
    )
    .unwrap();
}

/// `dataset.json`, a frame's meta and its three images.
fn fuzz_dataset_files(data: &Path) {
    let scene = data.join("000000");
    survives("dataset.json", &data.join("dataset.json"), 150, &|p| {
        DatasetInfo::read(p).is_ok()
    });
    survives("meta.json", &scene.join("000000-meta.json"), 150, &|p| {
        FrameMeta::read(p).is_ok()
    });
    survives("color.png", &scene.join("000000-color.png"), 60, &|p| {
        imageio::read_rgb(p).is_ok()
    });
    survives("depth.png", &scene.join("000000-depth.png"), 60, &|p| {
        imageio::read_u16(p).is_ok()
    });
    survives("label.png", &scene.join("000000-label.png"), 60, &|p| {
        imageio::read_label(p).is_ok()
    });
}

/// A training config (`configs/cpu_small.toml`) and a metrics log.
fn fuzz_config_and_log(tmp: &Path) {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cpu_small.toml");
    let config_copy = tmp.join("config.toml");
    std::fs::copy(&config, &config_copy).unwrap();
    survives("config", &config_copy, 150, &|p| {
        std::fs::read_to_string(p)
            .ok()
            .is_some_and(|t| TrainConfig::from_toml(&t, "fuzz").is_ok())
    });
    let log = tmp.join("metrics.jsonl");
    std::fs::write(
        &log,
        concat!(
            r#"{"kind":"train","iteration":1,"epoch":0.5,"loss":0.06,"add_or_add_s":0.1,"samples_per_s":4.0,"symmetric_loss":false,"lr":0.001}"#,
            "\n",
            r#"{"kind":"val","iteration":1,"epoch":0.5,"auc":0.2,"auc_add_s":0.7,"instances":8,"missed":0}"#,
            "\n"
        ),
    )
    .unwrap();
    survives("metrics.jsonl", &log, 100, &|p| read_log(p).is_ok());
}

/// The BOP layout: the generated frame written as a BOP scene; its JSON files and the results
/// CSV.
fn fuzz_bop(tmp: &Path, data: &Path) {
    let frame = morefusion_data::frame::ClutteredYcb::open(data)
        .unwrap()
        .read_frame(0, 0)
        .unwrap();
    let bop_root = tmp.join("bop");
    bop::write_scene(&bop_root.join("test"), 0, &[(0, &frame)]).unwrap();
    let bop_scene = bop_root.join("test/000000");
    let read_bop = |_: &Path| {
        bop::Bop::open(&bop_root, "test")
            .and_then(|b| b.read_frame(0, 0))
            .is_ok()
    };
    for name in ["scene_gt.json", "scene_camera.json", "scene_gt_info.json"] {
        let file = bop_scene.join(name);
        let original = std::fs::read(&file).unwrap();
        // `survives` writes the damaged copy beside the file; the reader reads the real name,
        // so the damaged bytes are moved into place for each read.
        survives(name, &file, 80, &|p| {
            if p != file {
                std::fs::copy(p, &file).unwrap();
            }
            let ok = read_bop(p);
            std::fs::write(&file, &original).unwrap();
            ok
        });
        let _ = std::fs::remove_file(file.with_file_name(format!("damaged-{name}")));
    }
    let csv = tmp.join("results.csv");
    let rows: Vec<bop::BopResult> = frame
        .instances
        .iter()
        .filter(|i| i.class_id > 0)
        .map(|i| bop::BopResult {
            scene_id: 0,
            im_id: 0,
            obj_id: i.class_id,
            score: 0.5,
            pose: i.cad_to_cam,
            time: 1.0,
        })
        .collect();
    std::fs::write(&csv, bop::results_csv(&rows)).unwrap();
    survives("results.csv", &csv, 150, &|p| {
        bop::read_results_csv(p).is_ok()
    });
}

/// A PLY model (procedural class 1 in millimetres).
fn fuzz_ply(tmp: &Path) {
    let ply_dir = tmp.join("ply");
    std::fs::create_dir_all(&ply_dir).unwrap();
    let ply = ply_dir.join("obj_000001.ply");
    let cube = ModelSet::procedural().get(1).unwrap().mesh.clone();
    let mut text = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        cube.positions.len(),
        cube.triangles.len()
    );
    for p in &cube.positions {
        text.push_str(&format!("{} {} {}\n", p.x * 1e3, p.y * 1e3, p.z * 1e3));
    }
    for t in &cube.triangles {
        text.push_str(&format!("3 {} {} {}\n", t[0], t[1], t[2]));
    }
    std::fs::write(&ply, text).unwrap();
    survives("obj_000001.ply", &ply, 80, &|p| {
        morefusion_data::ply::read_ply_mesh(p, 1e-3).is_ok()
    });
    // The folder's `models_info.json` (ids, diameters, symmetries), read with the PLY beside it.
    let info = ply_dir.join("models_info.json");
    std::fs::write(
        &info,
        r#"{"1": {"diameter": 120.0, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]], "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}}"#,
    )
    .unwrap();
    let original = std::fs::read(&info).unwrap();
    survives("models_info.json", &info, 120, &|p| {
        if p != info {
            std::fs::copy(p, &info).unwrap();
        }
        let ok = ModelSet::load_bop(&ply_dir).is_ok();
        std::fs::write(&info, &original).unwrap();
        ok
    });
    let _ = std::fs::remove_file(ply_dir.join("damaged-models_info.json"));
}

/// YCB-Video's MATLAB `-meta.mat` (the shared real frame's, where the shared data is here).
#[test]
fn damaged_ycb_video_meta_files_never_panic() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let meta = tmp.path().join("000001-meta.mat");
    std::fs::copy(shared.join("ycb/ycb_video_sample/000001-meta.mat"), &meta).unwrap();
    survives("meta.mat", &meta, 200, &|p| {
        morefusion_data::ycb_video::YcbVideoMeta::read(p).is_ok()
    });
}

/// Network files: every damaged copy is refused (checksum), none panics.
fn fuzz_network_file(tmp: &Path) {
    let device = Device::flex();
    let net_cfg = morefusion_model::network::NetworkConfig::tiny();
    let header = Header {
        kind: "model".into(),
        network: net_cfg.clone(),
        crop: 64,
        points: 200,
        grid: 32,
        classes: vec![ClassEntry {
            id: 1,
            name: "one".into(),
            symmetric: false,
            pitch: 0.01,
        }],
        config: None,
        iteration: 0,
        best_auc: None,
        param_ids: vec![],
        data_identity: None,
    };
    let model = tmp.join("model.mfpose");
    NetworkFile::pack(header, &net_cfg.init(&device), None)
        .unwrap()
        .write(&model)
        .unwrap();
    let loaded = survives("model.mfpose", &model, 120, &|p| {
        NetworkFile::read(p)
            .and_then(|f| f.network(&device))
            .is_ok()
    });
    assert_eq!(loaded, 0, "damaged network files loaded as valid");
}

/// results.json through `refine --poses`: exit 1 with a message, never a panic (101).
fn fuzz_refine_poses(tmp: &Path, data: &Path) {
    let results = tmp.join("results.json");
    std::fs::write(
        &results,
        r#"[{"scene_id":0,"image_id":0,"instance_id":2,"class_id":1,"prediction":[[1,0,0,0.01],[0,1,0,0.02],[0,0,1,0.6],[0,0,0,1]]}]"#,
    )
    .unwrap();
    let bytes = std::fs::read(&results).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for b in damaged(&bytes, &mut rng, 12) {
        std::fs::write(&results, &b).unwrap();
        let o = morefusion(&[
            "refine",
            "--dataset",
            data.to_str().unwrap(),
            "--poses",
            results.to_str().unwrap(),
            "--method",
            "icp",
            "--out",
            tmp.join("refined.json").to_str().unwrap(),
        ]);
        assert_ne!(
            o.status.code(),
            Some(101),
            "refine panicked: {}",
            stderr(&o)
        );
    }
}
