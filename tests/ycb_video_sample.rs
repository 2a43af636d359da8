//! The real YCB-Video frame: model points projected with the frame's `meta.mat` poses and
//! intrinsics land on their own label.

mod common;

use morefusion_data::imageio::read_label;
use morefusion_data::models::{ModelSet, read_xyz, ycb_video_classes};
use morefusion_data::ycb_video::YcbVideoMeta;

#[test]
fn projected_model_points_land_on_their_labels() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let sample = shared.join("ycb/ycb_video_sample");
    let meta = YcbVideoMeta::read(&sample.join("000001-meta.mat")).unwrap();
    let label = read_label(&sample.join("000001-label.png")).unwrap();
    let intr = meta.intrinsics(label.width, label.height).unwrap();
    let classes = ycb_video_classes();
    for class_id in [8u32, 21] {
        let i = meta
            .class_ids
            .iter()
            .position(|&c| c == class_id)
            .expect("class in the sample frame");
        let name = &classes[class_id as usize - 1].name;
        let points = read_xyz(&shared.join("ycb/models").join(name).join("points.xyz")).unwrap();
        let (mut inside, mut total) = (0, 0);
        for p in &points {
            let q = meta.poses[i] * p.cast::<f64>();
            let Some((u, v)) = intr.project(&q) else {
                continue;
            };
            let (u, v) = (u.round() as i64, v.round() as i64);
            if u < 0 || v < 0 || u >= label.width as i64 || v >= label.height as i64 {
                continue;
            }
            total += 1;
            if label.data[(v as u32 * label.width + u as u32) as usize] as u32 == class_id {
                inside += 1;
            }
        }
        let frac = inside as f64 / total as f64;
        eprintln!("class {class_id} ({name}): {inside}/{total} = {frac:.3} on its label");
        assert!(
            frac >= 0.95,
            "class {class_id}: only {frac:.3} of the projected points on its label"
        );
    }
}

#[test]
fn models_folder_pitches_match_the_authors_table() {
    let Some(models) = common::ycb_models() else {
        return;
    };
    let set = ModelSet::load_folder(&models).unwrap();
    // notes §6.6: pitch = diag / 32 per class, mm.
    let table = [
        6.2966, 8.7058, 6.4257, 4.3756, 7.0235, 3.9237, 6.0189, 4.3205, 4.5353, 6.6315, 9.9820,
        8.7216, 7.3317, 5.3187, 8.4063, 7.9007, 6.9946, 3.8783, 6.6481, 8.4055, 3.3430,
    ];
    for m in set.iter() {
        let want = table[m.class.id as usize - 1];
        let got = m.pitch() * 1e3;
        assert!(
            (got - want).abs() / want < 0.01,
            "class {}: pitch {got:.4} mm vs {want} mm",
            m.class.id
        );
    }
    assert_eq!(set.class_ids().len(), 21);
    let sym: Vec<u32> = set
        .iter()
        .filter(|m| m.class.symmetric)
        .map(|m| m.class.id)
        .collect();
    assert_eq!(sym, vec![13, 16, 19, 20, 21]);
}

/// The third probe: `run` on a YCB-Video sequence said "dataset.json: No such file or
/// directory". It reads the sequence folder (frames in name order, camera by odometry: the
/// meta files hold none) and, with the stand-in estimator (true poses perturbed by 1 cm and 10
/// degrees), spawns the four objects of sequence 0001's five shared frames within 2 cm
/// (measured 2026-12-25: 1.7-6.6 mm ADD(-S)).
#[test]
fn run_walks_a_real_ycb_video_sequence_by_odometry() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let seq = shared.join("ycb/ycb_video_frames/data/0001");
    let models = shared.join("ycb/models");
    let out = tmp.path().join("run");
    let o = common::morefusion(&[
        "run",
        "--sequence",
        seq.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("4 spawned of 4 objects in view"),
        "{stdout}"
    );
    assert!(stdout.contains("4 within 2 cm"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"].as_u64(), Some(5));
    assert_eq!(summary["camera_poses"].as_str(), Some("odometry"));
    assert_eq!(std::fs::read_dir(out.join("overlays")).unwrap().count(), 5);
}
