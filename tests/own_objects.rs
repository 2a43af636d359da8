//! A user's own objects end to end, without editing code: a BOP models folder made here (three
//! PLY meshes in millimetres and `models_info.json`, one of them symmetric) through `generate
//! --models`, `train`, `eval`, `export` and `predict`; and the bad models a user may have (no
//! faces, wrong units, a stray vertex) refused with a message naming the file.

mod common;

use std::fmt::Write;
use std::path::Path;

use common::{TINY_CONFIG, morefusion, stderr};

/// An ASCII PLY (millimetres) of the box with half extents `h` (metres), 12 triangles.
fn box_ply(h: [f64; 3]) -> String {
    let mut s = String::from(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\n\
         property float z\nelement face 12\nproperty list uchar int vertex_indices\nend_header\n",
    );
    for k in 0..8 {
        let sign = |bit: usize| if k >> bit & 1 == 1 { 1.0 } else { -1.0 };
        writeln!(
            s,
            "{} {} {}",
            sign(0) * h[0] * 1e3,
            sign(1) * h[1] * 1e3,
            sign(2) * h[2] * 1e3
        )
        .unwrap();
    }
    for f in [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ] {
        writeln!(s, "3 {} {} {}", f[0], f[1], f[2]).unwrap();
    }
    s
}

/// An ASCII PLY (millimetres) of a closed cylinder of radius `r`, half height `h`, `n` sides.
fn cylinder_ply(r: f64, h: f64, n: usize) -> String {
    let mut v = Vec::new();
    for z in [-h, h] {
        for i in 0..n {
            let a = i as f64 * std::f64::consts::TAU / n as f64;
            v.push([r * a.cos(), r * a.sin(), z]);
        }
    }
    v.push([0.0, 0.0, -h]);
    v.push([0.0, 0.0, h]);
    let (bottom, top) = (2 * n, 2 * n + 1);
    let mut f = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        f.push([i, j, n + i]);
        f.push([j, n + j, n + i]);
        f.push([bottom, j, i]);
        f.push([top, n + i, n + j]);
    }
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        v.len(),
        f.len()
    );
    for p in &v {
        writeln!(s, "{} {} {}", p[0] * 1e3, p[1] * 1e3, p[2] * 1e3).unwrap();
    }
    for t in &f {
        writeln!(s, "3 {} {} {}", t[0], t[1], t[2]).unwrap();
    }
    s
}

/// A BOP models folder of three objects: two boxes and a symmetric cylinder (ids 1-3).
fn write_models(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("obj_000001.ply"), box_ply([0.05, 0.03, 0.02])).unwrap();
    std::fs::write(dir.join("obj_000002.ply"), box_ply([0.03, 0.03, 0.06])).unwrap();
    std::fs::write(dir.join("obj_000003.ply"), cylinder_ply(0.03, 0.05, 24)).unwrap();
    let info = serde_json::json!({
        "1": {"diameter": 123.0},
        "2": {"diameter": 147.0},
        "3": {"diameter": 117.0, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]},
    });
    std::fs::write(dir.join("models_info.json"), info.to_string()).unwrap();
}

#[test]
fn a_bop_models_folder_runs_generate_train_eval_export_and_predict() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    write_models(&tmp.path().join("models"));
    let run = |args: &[&str]| {
        let o = morefusion(args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let g = run(&[
        "generate",
        "--out",
        &p("data"),
        "--scenes",
        "6",
        "--frames",
        "2",
        "--models",
        &p("models"),
    ]);
    assert!(g.contains("6 scenes written"), "{g}");
    run(&[
        "train",
        "--config",
        TINY_CONFIG,
        "--dataset",
        &p("data"),
        "--models",
        &p("models"),
        "--iterations",
        "4",
        "--out",
        &p("run"),
    ]);
    let e = run(&[
        "eval",
        "--checkpoint",
        &p("run/latest.mfpose"),
        "--out",
        &p("eval"),
    ]);
    assert!(e.contains("| **mean** |"), "{e}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("eval/summary.json")).unwrap())
            .unwrap();
    let text = summary.to_string();
    // Every class of the user's folder is evaluated, under its BOP name.
    for id in ["obj_000001", "obj_000002", "obj_000003"] {
        assert!(text.contains(id) || e.contains(id), "{id} missing: {e}");
    }
    run(&[
        "export",
        "--checkpoint",
        &p("run/latest.mfpose"),
        "--out",
        &p("model.mfpose"),
    ]);
    let out = run(&[
        "predict",
        "--model",
        &p("model.mfpose"),
        "--dataset",
        &p("data"),
        "--frame",
        "5/0",
        "--out",
        &p("pred"),
    ]);
    assert!(out.contains("poses"), "{out}");
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("pred/poses.json")).unwrap())
            .unwrap();
    let poses = doc["poses"].as_array().unwrap();
    assert!(!poses.is_empty());
    assert!(
        poses
            .iter()
            .all(|p| p["errors"]["add_s"].as_f64().is_some())
    );
    assert!(tmp.path().join("pred/scene.glb").exists());
}

/// Models a user may have that cannot be used: each refused before any work, naming the file.
#[test]
fn bad_own_models_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let info = serde_json::json!({"1": {"diameter": 100.0}}).to_string();
    let cases: [(&str, String, &str); 4] = [
        // Metres where BOP wants millimetres: 1,000 times too small.
        ("metres", box_ply([0.05e-3, 0.03e-3, 0.02e-3]), "across"),
        // A stray vertex far away.
        ("stray", box_ply([0.05, 0.03, 0.02]).replacen("-50 -30 -20", "-50 -30 1e30", 1), "across"),
        // No faces.
        (
            "nofaces",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
             property float z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n"
                .to_string(),
            "obj_000001.ply",
        ),
        // The third probe: every face of zero area (invisible objects in every frame).
        (
            "flat",
            box_ply([0.05, 0.03, 0.02])
                .lines()
                .map(|l| match l.strip_prefix("3 ") {
                    Some(rest) => {
                        let a = rest.split(' ').next().unwrap();
                        format!("3 {a} {a} {a}")
                    }
                    None => l.to_string(),
                })
                .collect::<Vec<_>>()
                .join("\n"),
            "total area",
        ),
    ];
    let mut cases: Vec<(&str, String, String, &str, &str)> = cases
        .into_iter()
        .map(|(name, ply, expected)| (name, ply, info.clone(), expected, "obj_000001.ply"))
        .collect();
    // The third probe: `models_info.json` entries that were accepted silently.
    let cube = box_ply([0.05, 0.03, 0.02]);
    let stretch = [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
    for (name, table, expected) in [
        (
            "duplicate-id",
            serde_json::json!({"1": {"diameter": 100.0}, "01": {"diameter": 100.0}}),
            "keys `01` and `1` are both object 1",
        ),
        (
            "non-rigid",
            serde_json::json!({"1": {"diameter": 100.0, "symmetries_discrete": [stretch]}}),
            "not a rotation",
        ),
        (
            "zero-axis",
            serde_json::json!({"1": {"diameter": 100.0, "symmetries_continuous": [{"axis": [0, 0, 0], "offset": [0, 0, 0]}]}}),
            "not all zero",
        ),
    ] {
        cases.push((
            name,
            cube.clone(),
            table.to_string(),
            expected,
            "models_info.json",
        ));
    }
    for (name, ply, info, expected, file) in cases {
        let dir = tmp.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("obj_000001.ply"), ply).unwrap();
        std::fs::write(dir.join("models_info.json"), &info).unwrap();
        let out = tmp.path().join(format!("{name}-data"));
        let o = morefusion(&[
            "generate",
            "--out",
            out.to_str().unwrap(),
            "--scenes",
            "1",
            "--frames",
            "1",
            "--models",
            dir.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(1), "{name}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains(file) && e.contains(expected), "{name}: {e}");
        assert!(!e.contains("panicked"), "{name}: {e}");
    }
}

/// A 5 cm cube as an OBJ (metres, as YCB-Video style folders are).
fn cube_obj() -> String {
    let mut s = String::new();
    for z in [-0.025, 0.025] {
        for (x, y) in [
            (-0.025, -0.025),
            (0.025, -0.025),
            (0.025, 0.025),
            (-0.025, 0.025),
        ] {
            s += &format!("v {x} {y} {z}\n");
        }
    }
    for f in [
        [1, 3, 2],
        [1, 4, 3],
        [5, 6, 7],
        [5, 7, 8],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 4, 8],
        [3, 8, 7],
        [4, 1, 5],
        [4, 5, 8],
    ] {
        s += &format!("f {} {} {}\n", f[0], f[1], f[2]);
    }
    s
}

/// A YCB-Video style folder whose `objects.json` disagrees with its files is refused naming
/// `objects.json` and what it expected: a class without its mesh, a collision-piece count
/// other than the `collision_*.stl` files there.
#[test]
fn an_objects_table_that_disagrees_with_the_folder_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("mine");
    std::fs::create_dir_all(dir.join("cube")).unwrap();
    std::fs::write(dir.join("cube/textured.obj"), cube_obj()).unwrap();
    let stl = "solid p\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.02 0 0\n\
               vertex 0 0.02 0\nendloop\nendfacet\nfacet normal 0 0 1\nouter loop\n\
               vertex 0 0 0\nvertex 0 0.02 0\nvertex 0 0 0.02\nendloop\nendfacet\nendsolid p\n";
    std::fs::write(dir.join("cube/collision_0.stl"), stl).unwrap();
    let models = |table: serde_json::Value| {
        std::fs::write(dir.join("objects.json"), table.to_string()).unwrap();
        morefusion(&[
            "models",
            "--models",
            dir.to_str().unwrap(),
            "--out",
            tmp.path().join("models.png").to_str().unwrap(),
        ])
    };
    let cube = serde_json::json!({"id": 1, "name": "cube", "mass_kg": 0.1, "collision_pieces": 1});
    let o = models(serde_json::json!([cube]));
    assert!(o.status.success(), "{}", stderr(&o));
    let two = serde_json::json!([{"id": 1, "name": "cube", "mass_kg": 0.1, "collision_pieces": 2}]);
    let o = models(two);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("objects.json") && e.contains("collision_pieces 2") && e.contains("holds 1"),
        "{e}"
    );
    let missing = serde_json::json!([cube, {"id": 2, "name": "sphere", "mass_kg": 0.1}]);
    let o = models(missing);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("objects.json") && e.contains("sphere"), "{e}");
}
