//! `morefusion generate` / `inspect` / `models` end to end, including bad input.

mod common;

use std::path::Path;

use common::{morefusion, stderr};

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_same_bytes_whatever_the_jobs_and_resume_skips_complete_scenes() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let (a_s, b_s) = (a.to_str().unwrap(), b.to_str().unwrap());
    let o = morefusion(&[
        "generate", "--out", a_s, "--scenes", "2", "--frames", "2", "--seed", "5", "--jobs", "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = morefusion(&[
        "generate", "--out", b_s, "--scenes", "2", "--frames", "2", "--seed", "5", "--jobs", "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let fa = files(&a);
    assert_eq!(
        fa.len(),
        2 + 2 * (2 + 2 * 4),
        "dataset.json, the preview sheet, per scene scene.json, files.json and 4 files a frame"
    );
    assert!(
        fa == files(&b),
        "datasets differ between --jobs 1 and --jobs 2"
    );
    // An interrupted scene (temporary folder) is redone; complete ones are skipped.
    std::fs::remove_dir_all(a.join("000001")).unwrap();
    std::fs::create_dir_all(a.join(".tmp-000001")).unwrap();
    std::fs::write(a.join(".tmp-000001/000000-color.png"), b"partial").unwrap();
    let o = morefusion(&[
        "generate", "--out", a_s, "--scenes", "2", "--frames", "2", "--seed", "5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("1 scenes written (0 of them repaired), 1 skipped"),
        "{out}"
    );
    assert!(files(&a) == files(&b), "resumed dataset differs");
    // Finished-looking scenes with a truncated PNG, a deleted depth file or a changed meta are
    // found by their files.json, reported and written again.
    let png = a.join("000000/000001-color.png");
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&png, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::remove_file(a.join("000001/000000-depth.png")).unwrap();
    let o = morefusion(&[
        "generate", "--out", a_s, "--scenes", "2", "--frames", "2", "--seed", "5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("2 scenes written (2 of them repaired), 0 skipped"),
        "{out}"
    );
    assert!(
        stderr(&o).contains("000001-color.png has"),
        "{}",
        stderr(&o)
    );
    assert!(
        stderr(&o).contains("000000-depth.png is missing"),
        "{}",
        stderr(&o)
    );
    assert!(files(&a) == files(&b), "repaired dataset differs");
    let meta = a.join("000001/000001-meta.json");
    let text = std::fs::read_to_string(&meta).unwrap();
    std::fs::write(
        &meta,
        text.replacen("\"visibility\": ", "\"visibility\": 0", 1),
    )
    .unwrap();
    let o = morefusion(&[
        "generate", "--out", a_s, "--scenes", "2", "--frames", "2", "--seed", "5",
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("1 scenes written (1 of them repaired), 1 skipped"),
        "{out}"
    );
    assert!(files(&a) == files(&b), "repaired dataset differs");
    // A different seed in the same folder is refused.
    let o = morefusion(&[
        "generate", "--out", a_s, "--scenes", "2", "--frames", "2", "--seed", "6",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("other settings"),
        "{}",
        stderr(&o)
    );
    // The contact sheet.
    let o = morefusion(&["inspect", a_s, "--scene", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sheet = image::open(a.join("inspect-000001.png")).unwrap();
    assert!(sheet.width() > 900 && sheet.height() > 200);
    let o = morefusion(&["inspect", a_s, "--scene", "7"]);
    assert!(
        !o.status.success() && stderr(&o).contains("scene 7"),
        "{}",
        stderr(&o)
    );
    // A depth image of another size than the camera's: refused naming the file, no sheet.
    let small = image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(8, 6, image::Luma([0u16]));
    small.save(a.join("000001/000000-depth.png")).unwrap();
    std::fs::remove_file(a.join("inspect-000001.png")).unwrap();
    let o = morefusion(&["inspect", a_s, "--scene", "1"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("000000-depth.png") && stderr(&o).contains("image is 8x6"),
        "{}",
        stderr(&o)
    );
    assert!(!a.join("inspect-000001.png").exists());
}

#[test]
fn bad_arguments_and_outputs_give_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    let o = morefusion(&["generate", "--out", out.to_str().unwrap(), "--scenes", "0"]);
    assert!(
        !o.status.success() && stderr(&o).contains("--scenes 0"),
        "{}",
        stderr(&o)
    );
    assert!(!out.join("000000").exists());
    // A regular file in the way of the output folder.
    let file = tmp.path().join("file");
    std::fs::write(&file, b"").unwrap();
    let bad = file.join("out");
    let o = morefusion(&[
        "generate",
        "--out",
        bad.to_str().unwrap(),
        "--scenes",
        "1",
        "--frames",
        "1",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains(bad.to_str().unwrap()),
        "{}",
        stderr(&o)
    );
    let o = morefusion(&[
        "generate",
        "--out",
        out.to_str().unwrap(),
        "--scenes",
        "1",
        "--frames",
        "0",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("frames"),
        "{}",
        stderr(&o)
    );
}

/// A one-class models folder with a textured cube.
fn write_cube_models(dir: &Path, texture: Option<&[u8]>) {
    let class = dir.join("061_foam_brick");
    std::fs::create_dir_all(&class).unwrap();
    let mut obj = String::from("mtllib textured.mtl\nusemtl m\n");
    let h = 0.03;
    for x in [-h, h] {
        for y in [-h, h] {
            for z in [-h, h] {
                obj += &format!("v {x} {y} {z}\n");
            }
        }
    }
    obj += "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n";
    for f in [
        [1, 2, 4, 3],
        [5, 7, 8, 6],
        [1, 5, 6, 2],
        [3, 4, 8, 7],
        [1, 3, 7, 5],
        [2, 6, 8, 4],
    ] {
        obj += &format!("f {}/1 {}/2 {}/3 {}/4\n", f[0], f[1], f[2], f[3]);
    }
    std::fs::write(class.join("textured.obj"), obj).unwrap();
    std::fs::write(
        class.join("textured.mtl"),
        "newmtl m\nmap_Kd texture_map.png\n",
    )
    .unwrap();
    if let Some(t) = texture {
        std::fs::write(class.join("texture_map.png"), t).unwrap();
    }
}

#[test]
fn models_folder_is_used_and_bad_models_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let png = morefusion_data::imageio::encode_rgb(
        2,
        2,
        &[255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255],
    )
    .unwrap();
    let good = tmp.path().join("good");
    write_cube_models(&good, Some(&png));
    let out = tmp.path().join("ds");
    let o = morefusion(&[
        "generate",
        "--out",
        out.to_str().unwrap(),
        "--scenes",
        "1",
        "--frames",
        "2",
        "--models",
        good.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("000000/000000-meta.json")).unwrap())
            .unwrap();
    let classes: Vec<u64> = meta["instances"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["class_id"].as_u64().unwrap())
        .collect();
    assert_eq!(classes[0], 0, "the bin comes first");
    assert!(
        classes.len() > 1 && classes[1..].iter().all(|&c| c == 21),
        "{classes:?}"
    );

    // Texture missing / corrupt, mesh corrupt, no class at all: each names the file or folder.
    let missing = tmp.path().join("missing");
    write_cube_models(&missing, None);
    let corrupt_tex = tmp.path().join("corrupt_tex");
    write_cube_models(&corrupt_tex, Some(b"not a png"));
    let corrupt_mesh = tmp.path().join("corrupt_mesh");
    write_cube_models(&corrupt_mesh, Some(&png));
    std::fs::write(
        corrupt_mesh.join("061_foam_brick/textured.obj"),
        "v 1 2\nf 1 2 9\n",
    )
    .unwrap();
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    for (dir, needle) in [
        (&missing, "texture_map.png"),
        (&corrupt_tex, "texture_map.png"),
        (&corrupt_mesh, "textured.obj"),
        (&empty, "no object class"),
        (&tmp.path().join("nope"), "does not exist"),
    ] {
        let out = tmp.path().join("never");
        let o = morefusion(&[
            "generate",
            "--out",
            out.to_str().unwrap(),
            "--scenes",
            "1",
            "--models",
            dir.to_str().unwrap(),
        ]);
        let err = stderr(&o);
        assert!(
            !o.status.success() && err.contains(needle),
            "{}: {err}",
            dir.display()
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(!out.join("000000").exists());
    }
}

#[test]
fn models_sheet_lists_every_class() {
    let tmp = tempfile::tempdir().unwrap();
    let png = tmp.path().join("m.png");
    let o = morefusion(&["models", "--out", png.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(out.lines().filter(|l| l.contains("pitch")).count(), 21);
    assert!(image::open(&png).is_ok());
}
