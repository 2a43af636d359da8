//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// `../shared` beside the repository, when present. With `CI=true` its absence fails the test
/// instead of skipping it.
pub fn shared_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared");
    if dir.join("ycb/models").is_dir() {
        return Some(dir);
    }
    if std::env::var("CI").map(|v| v == "true").unwrap_or(false) {
        panic!(
            "CI=true but the shared test data is missing at {}",
            dir.display()
        );
    }
    eprintln!("skipping: no shared test data at {}", dir.display());
    None
}

/// The YCB models folder of the shared data.
pub fn ycb_models() -> Option<PathBuf> {
    shared_dir().map(|d| d.join("ycb/models"))
}

/// Runs the `morefusion` binary.
pub fn morefusion(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_morefusion"))
        .args(args)
        .output()
        .expect("run morefusion")
}

/// `morefusion predict --model MODEL` of a loose frame: `{frame}color.png`, `{frame}depth.png`
/// and `{frame}label.png` with the camera argument `camera` (a file or `fx,fy,cx,cy`), then
/// `extra` (such as `--out DIR`, `--device wgpu`).
pub fn predict_loose(model: &str, frame: &str, camera: &str, extra: &[&str]) -> Output {
    let [color, depth, labels] =
        ["color.png", "depth.png", "label.png"].map(|k| format!("{frame}{k}"));
    let mut args = vec!["predict", "--model", model];
    args.extend(["--color", &color, "--depth", &depth, "--labels", &labels]);
    args.extend(["--camera", camera]);
    args.extend_from_slice(extra);
    morefusion(&args)
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `configs/test_tiny.toml`: the seconds-per-step training config of the tests.
pub const TINY_CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/test_tiny.toml");

/// `morefusion generate --out out --scenes N --frames F --seed S` (procedural objects), which must
/// succeed.
pub fn generate(out: &std::path::Path, scenes: u32, frames: u32, seed: u64) {
    let o = morefusion(&[
        "generate",
        "--out",
        out.to_str().expect("UTF-8 temporary path"),
        "--scenes",
        &scenes.to_string(),
        "--frames",
        &frames.to_string(),
        "--seed",
        &seed.to_string(),
    ]);
    assert!(o.status.success(), "generate: {}", stderr(&o));
}

/// Each pose of a `predict` (`poses.json`) equals the prediction of the same instance in an
/// `eval`'s `results.json` for frame `(scene, image)`, to 1e-6 (both f64 from the same f32s).
pub fn check_predict_matches_eval(
    results: &serde_json::Value,
    (scene, image): (u64, u64),
    poses: &[serde_json::Value],
) {
    for pose in poses {
        let id = pose["instance_id"].as_u64().unwrap();
        let row = results
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["scene_id"] == scene && r["image_id"] == image && r["instance_id"] == id)
            .unwrap_or_else(|| panic!("eval has no instance {id} of frame {scene}/{image}"));
        let (a, b) = (&pose["T_cad2cam"], &row["prediction"]);
        for i in 0..3 {
            for j in 0..4 {
                let (x, y) = (a[i][j].as_f64().unwrap(), b[i][j].as_f64().unwrap());
                assert!(
                    (x - y).abs() < 1e-6,
                    "instance {id} [{i}][{j}]: predict {x}, eval {y}"
                );
            }
        }
    }
}

/// Decodes a PNG the program wrote and checks that it is a picture: `width` x `height`, not
/// blank or uniform (16 colours or more, the commonest under 97% of the pixels).
pub fn check_picture(path: &std::path::Path, width: u32, height: u32) -> image::RgbImage {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert_eq!(img.dimensions(), (width, height), "{}", path.display());
    let mut counts = std::collections::HashMap::new();
    for p in img.pixels() {
        *counts.entry(p.0).or_insert(0usize) += 1;
    }
    let commonest = counts.values().copied().max().unwrap_or(0);
    let total = (width * height) as usize;
    assert!(
        counts.len() >= 16 && (commonest as f64) < 0.97 * total as f64,
        "{}: {} colours, the commonest on {commonest} of {total} pixels",
        path.display(),
        counts.len()
    );
    img
}

/// Whether `img` has `color` within `r` pixels of `(x, y)`.
pub fn color_near(img: &image::RgbImage, (x, y): (f64, f64), color: [u8; 3], r: i64) -> bool {
    (-r..=r).any(|dy| {
        (-r..=r).any(|dx| {
            let (u, v) = (x.round() as i64 + dx, y.round() as i64 + dy);
            u >= 0
                && v >= 0
                && u < img.width() as i64
                && v < img.height() as i64
                && img.get_pixel(u as u32, v as u32).0 == color
        })
    })
}

/// Checks `predict`'s overlay against its `poses.json`: every object's x axis (red, 5 cm) is
/// drawn where its final pose (refined where refined) projects with `k` (row-major).
pub fn check_overlay_axes(img: &image::RgbImage, poses: &[serde_json::Value], k: [[f64; 3]; 3]) {
    let mut inside = 0;
    for p in poses {
        let pose = p.get("refined").filter(|r| !r.is_null()).unwrap_or(p);
        let m: Vec<Vec<f64>> = serde_json::from_value(pose["T_cad2cam"].clone()).unwrap();
        let tip: Vec<f64> = (0..3).map(|r| m[r][0] * 0.05 + m[r][3]).collect();
        let (u, v) = (
            k[0][0] * tip[0] / tip[2] + k[0][2],
            k[1][1] * tip[1] / tip[2] + k[1][2],
        );
        if u < 2.0 || v < 2.0 || u > img.width() as f64 - 3.0 || v > img.height() as f64 - 3.0 {
            continue;
        }
        inside += 1;
        assert!(
            color_near(img, (u, v), [255, 40, 40], 2),
            "instance {}: no x axis drawn at ({u:.1}, {v:.1})",
            p["instance_id"]
        );
    }
    assert!(inside > 0, "no axis tip inside the image to check");
}

/// The largest translation difference (metres) and rotation-matrix entry difference of two
/// `T_cad2cam`-style 4x4 (or 3x4) row matrices in JSON.
pub fn pose_gap(a: &serde_json::Value, b: &serde_json::Value) -> (f64, f64) {
    let (mut dt, mut dr) = (0f64, 0f64);
    for i in 0..3 {
        for j in 0..4 {
            let d = (a[i][j].as_f64().unwrap() - b[i][j].as_f64().unwrap()).abs();
            if j == 3 {
                dt = dt.max(d);
            } else {
                dr = dr.max(d);
            }
        }
    }
    (dt, dr)
}
