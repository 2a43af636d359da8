//! Bad data (issue 17, items 8 and 12): every command that reads a generated dataset refuses a
//! damaged one with an error naming the file and what was expected (exit status 1, never a
//! silent skip, never a panic), and `predict` gives the same poses for the same bytes at two
//! paths.
//!
//! Each case damages its own copy of one small generated dataset. All cases run and the test
//! then lists every one that misbehaved, so a regression in one check shows beside the others.

mod common;

use std::path::{Path, PathBuf};

use common::{morefusion, stderr};
use serde_json::Value;

/// Copies the folder `from` to `to` (files and sub-folders).
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// Reads, changes and writes back a JSON file.
fn edit_json(path: &Path, change: impl FnOnce(&mut Value)) {
    let mut v: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    change(&mut v);
    std::fs::write(path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

/// The meta file of frame 0 of `scene`.
fn meta(root: &Path, scene: u32) -> PathBuf {
    root.join(format!("{scene:06}/000000-meta.json"))
}

/// Runs `args` and returns `None` when it failed with status 1 and an error holding every one of
/// `expect`, else what went wrong.
fn refusal(what: &str, args: &[&str], expect: &[&str]) -> Option<String> {
    let o = morefusion(args);
    let err = stderr(&o);
    if o.status.code() != Some(1) {
        return Some(format!(
            "{what}: exit status {:?}, expected 1 (stderr: {err})",
            o.status.code()
        ));
    }
    let missing: Vec<&&str> = expect.iter().filter(|e| !err.contains(**e)).collect();
    if !missing.is_empty() {
        return Some(format!("{what}: the error lacks {missing:?}: {err}"));
    }
    None
}

/// A path under the test's folder `tmp`, as a command-line argument.
fn arg(tmp: &Path, s: &str) -> String {
    tmp.join(s).to_str().unwrap().to_string()
}

/// Damages a dataset folder in place.
type Damage = Box<dyn Fn(&Path)>;

/// (case, damage, what the error must name).
type Case = (&'static str, Damage, Vec<&'static str>);

#[test]
fn damaged_datasets_are_refused_by_every_command_and_predict_ignores_the_path() {
    let tmp = tempfile::tempdir().unwrap();
    // Six scenes (val: scene 5), one frame each.
    let clean = tmp.path().join("cy");
    common::generate(&clean, 6, 1, 11);
    let o = morefusion(&[
        "train",
        "--config",
        common::TINY_CONFIG,
        "--dataset",
        &arg(tmp.path(), "cy"),
        "--out",
        &arg(tmp.path(), "run"),
        "--iterations",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let checkpoint = arg(tmp.path(), "run/latest.mfpose");
    let mut failures = Vec::new();
    for (i, case) in damages().iter().enumerate() {
        failures.extend(misbehaviours(tmp.path(), i, case, &clean, &checkpoint));
    }
    failures.extend(unknown_class_not_reported(tmp.path(), &clean, &checkpoint));
    failures.extend(same_bytes_different_poses(tmp.path(), &clean, &checkpoint));
    assert!(
        failures.is_empty(),
        "{} failure(s):\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// Each damage of one generated dataset, with what the error must name.
fn damages() -> Vec<Case> {
    vec![
        (
            "meta depth_scale 0",
            Box::new(|d| edit_json(&meta(d, 0), |v| v["depth_scale"] = 0.into())),
            vec!["000000-meta.json", "depth_scale = 0"],
        ),
        (
            "meta translation 1e300",
            Box::new(|d| {
                edit_json(&meta(d, 0), |v| {
                    v["instances"][0]["T_cad2cam"][0][3] = 1e300.into()
                })
            }),
            vec!["000000-meta.json", "not finite or beyond 100 m"],
        ),
        (
            "meta class 999",
            Box::new(|d| edit_json(&meta(d, 0), |v| v["instances"][0]["class_id"] = 999.into())),
            vec!["000000-meta.json", "class 999", "not among the classes"],
        ),
        (
            "meta duplicate instance id",
            Box::new(|d| {
                edit_json(&meta(d, 0), |v| {
                    let id = v["instances"][0]["instance_id"].clone();
                    v["instances"][1]["instance_id"] = id;
                })
            }),
            vec!["000000-meta.json", "appears twice"],
        ),
        (
            "label value not in the meta",
            Box::new(|d| {
                edit_json(&meta(d, 0), |v| {
                    // An instance that is seen (visibility > 0) removed from the meta: its
                    // pixels in the label image now name no instance.
                    let list = v["instances"].as_array_mut().unwrap();
                    let seen = list
                        .iter()
                        .position(|i| i["visibility"].as_f64().unwrap() > 0.0)
                        .unwrap();
                    list.remove(seen);
                })
            }),
            vec!["000000-label.png", "is not an instance id"],
        ),
        (
            "missing scene folder",
            Box::new(|d| std::fs::remove_dir_all(d.join("000001")).unwrap()),
            vec!["missing or unfinished", "000001"],
        ),
        (
            "train / val overlap",
            Box::new(|d| {
                edit_json(&d.join("dataset.json"), |v| {
                    v["split"]["val"].as_array_mut().unwrap().push(0.into())
                })
            }),
            vec!["dataset.json", "scene 0 is in both train and val"],
        ),
        (
            "dataset camera fx 0",
            Box::new(|d| edit_json(&d.join("dataset.json"), |v| v["camera"]["fx"] = 0.0.into())),
            vec!["dataset.json", "fx = 0"],
        ),
        (
            "dataset class listed twice",
            Box::new(|d| {
                edit_json(&d.join("dataset.json"), |v| {
                    let first = v["classes"][0].clone();
                    v["classes"].as_array_mut().unwrap().push(first);
                })
            }),
            vec!["dataset.json", "appears twice"],
        ),
        (
            "dataset scenes 0",
            Box::new(|d| edit_json(&d.join("dataset.json"), |v| v["scenes"] = 0.into())),
            vec!["dataset.json", "scenes = 0"],
        ),
        (
            "dataset depth_scale -1",
            Box::new(|d| {
                edit_json(&d.join("dataset.json"), |v| {
                    v["depth_scale"] = (-1.0).into()
                })
            }),
            vec!["dataset.json", "depth_scale = -1"],
        ),
    ]
}

/// Eval, train and inspect on a copy of `clean` with damage `i`: what misbehaved.
fn misbehaviours(
    tmp: &Path,
    i: usize,
    (name, damage, expect): &Case,
    clean: &Path,
    checkpoint: &str,
) -> Vec<String> {
    let mut failures = Vec::new();
    let dir = tmp.join(format!("bad{i}"));
    copy_dir(clean, &dir);
    damage(&dir);
    let d = dir.to_str().unwrap();
    let out = |kind: &str| arg(tmp, &format!("{kind}{i}"));
    failures.extend(refusal(
        &format!("{name}: eval"),
        &[
            "eval",
            "--checkpoint",
            checkpoint,
            "--dataset",
            d,
            "--split",
            "all",
            "--out",
            &out("eval"),
        ],
        expect,
    ));
    failures.extend(refusal(
        &format!("{name}: train"),
        &[
            "train",
            "--config",
            common::TINY_CONFIG,
            "--dataset",
            d,
            "--out",
            &out("train"),
            "--iterations",
            "1",
        ],
        expect,
    ));
    // inspect reads one scene: the damaged frame's scene 0 (dataset.json cases: any).
    if *name != "missing scene folder" {
        failures.extend(refusal(
            &format!("{name}: inspect"),
            &["inspect", d, "--scene", "0", "--out", &out("sheet")],
            expect,
        ));
    }
    // Nothing a refused command could have left looking finished.
    if tmp.join(format!("eval{i}/table.md")).exists() {
        failures.push(format!("{name}: eval wrote table.md"));
    }
    if tmp.join(format!("train{i}/latest.mfpose")).exists() {
        failures.push(format!("{name}: train wrote latest.mfpose"));
    }
    failures
}

/// `predict` of the loose frame in `dir` with the model `checkpoint`, into `tmp/out`.
fn predict(tmp: &Path, checkpoint: &str, dir: &Path, out: &str) -> std::process::Output {
    let frame = format!("{}/", dir.display());
    let camera = arg(dir, "meta.json");
    common::predict_loose(checkpoint, &frame, &camera, &["--out", &arg(tmp, out)])
}

/// `predict` on a loose frame whose meta names class 999: the instance is reported as skipped
/// with the reason (in the output and in poses.json), not dropped without a word. `None` when so.
fn unknown_class_not_reported(tmp: &Path, clean: &Path, checkpoint: &str) -> Option<String> {
    let loose = tmp.join("loose");
    std::fs::create_dir_all(&loose).unwrap();
    for kind in ["color.png", "depth.png", "label.png", "meta.json"] {
        std::fs::copy(
            clean.join(format!("000005/000000-{kind}")),
            loose.join(kind),
        )
        .unwrap();
    }
    let unknown = loose.join("meta.json");
    let mut first_id = 0;
    edit_json(&unknown, |v| {
        first_id = v["instances"][0]["instance_id"].as_u64().unwrap();
        v["instances"][0]["class_id"] = 999.into();
    });
    let o = predict(tmp, checkpoint, &loose, "pred-unknown");
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    if !o.status.success() {
        return Some(format!("predict with class 999 failed: {}", stderr(&o)));
    }
    let doc: Value =
        serde_json::from_slice(&std::fs::read(tmp.join("pred-unknown/poses.json")).unwrap())
            .unwrap();
    let skipped = doc["skipped"].as_array().cloned().unwrap_or_default();
    let named = skipped.iter().any(|s| {
        s["instance_id"].as_u64() == Some(first_id)
            && s["reason"].as_str().unwrap_or("").contains("999")
    });
    (!named || !stdout.contains(&format!("instance {first_id:>3} skipped"))).then(|| {
        format!(
            "predict: instance {first_id} of class 999 not reported as skipped: {stdout} \
             {skipped:?}"
        )
    })
}

/// The same bytes at two paths, one short and one long and nested, give the same poses (the
/// sampling is seeded from content, not from the path predict reads). `None` when so.
fn same_bytes_different_poses(tmp: &Path, clean: &Path, checkpoint: &str) -> Option<String> {
    let here = tmp.join("here");
    let there = tmp.join("elsewhere/a/much/longer/path");
    let mut poses = Vec::new();
    for (files, out) in [(here, "pred-here"), (there, "pred-there")] {
        std::fs::create_dir_all(&files).unwrap();
        for kind in ["color.png", "depth.png", "label.png", "meta.json"] {
            std::fs::copy(
                clean.join("000005").join(format!("000000-{kind}")),
                files.join(kind),
            )
            .unwrap();
        }
        let o = predict(tmp, checkpoint, &files, out);
        assert!(o.status.success(), "{}", stderr(&o));
        let doc: Value =
            serde_json::from_slice(&std::fs::read(tmp.join(out).join("poses.json")).unwrap())
                .unwrap();
        poses.push(doc["poses"].clone());
    }
    (poses[0] != poses[1] || poses[0].as_array().is_none_or(|a| a.is_empty())).then(|| {
        format!(
            "predict: the same frame at two paths gave different poses: {} vs {}",
            poses[0], poses[1]
        )
    })
}
