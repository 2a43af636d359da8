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
