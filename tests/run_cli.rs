//! `morefusion run` on a generated sequence: outputs, bad frames skipped, and a killed run
//! leaves valid output for the frames it finished.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use common::{morefusion, stderr};

fn lines(path: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).expect("every line is complete JSON"))
        .collect()
}

#[test]
fn run_skips_bad_frames_and_writes_its_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    common::generate(&tmp.path().join("cy"), 1, 6, 4);
    let scene = tmp.path().join("cy/000000");
    // Frame 2 misses its colour image, frame 3 has a camera pose that is not rigid, frame 4 a
    // label image of the wrong size.
    std::fs::remove_file(scene.join("000002-color.png")).unwrap();
    let meta = scene.join("000003-meta.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).unwrap()).unwrap();
    m["T_cam2world"][0][0] = serde_json::json!(2.0);
    std::fs::write(&meta, serde_json::to_string(&m).unwrap()).unwrap();
    image::GrayImage::new(10, 10)
        .save(scene.join("000004-label.png"))
        .unwrap();

    let o = morefusion(&["run", "--sequence", &p("cy/000000"), "--out", &p("out")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let err = stderr(&o);
    for f in ["frame 2: skipped", "frame 3: skipped", "frame 4: skipped"] {
        assert!(err.contains(f) || out.contains(f), "{f}: {err}");
    }
    assert!(err.contains("000002-color.png"), "{err}");
    assert!(err.contains("rigid") || err.contains("rotation"), "{err}");
    assert!(err.contains("10x10"), "{err}");
    let rows = lines(&tmp.path().join("out/poses.jsonl"));
    assert_eq!(
        rows.iter()
            .map(|r| r["frame"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        vec![0, 1, 5]
    );
    assert!(!rows[0]["objects"].as_array().unwrap().is_empty());
    let spawned: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tmp.path().join("out/spawned.json")).unwrap(),
    )
    .unwrap();
    assert!(spawned.is_array());
    let ply = std::fs::read(tmp.path().join("out/reconstruction.ply")).unwrap();
    assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    assert_eq!(
        std::fs::read_dir(tmp.path().join("out/overlays"))
            .unwrap()
            .count(),
        3
    );
    assert!(out.contains("frames/s"), "{out}");
}

/// The hashes of every file under `dir` (names relative to it), publication bookkeeping left
/// out: what a reader of the folder sees.
fn snapshot(dir: &std::path::Path) -> std::collections::BTreeMap<String, u64> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let path = e.unwrap().path();
            let name = path
                .strip_prefix(dir)
                .unwrap()
                .to_string_lossy()
                .into_owned();
            if name.starts_with(".partial-") || name.ends_with(".lock") {
                continue;
            }
            if path.is_dir() {
                stack.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                files.insert(name, xxhash_rust::xxh3::xxh3_64(&bytes));
            }
        }
    }
    files
}

/// Starts `run` of `scene` into `out` and waits until its stage folder holds `frames` lines of
/// poses; returns the child.
fn run_until(scene: &str, out: &std::path::Path, frames: usize) -> std::process::Child {
    let child = Command::new(env!("CARGO_BIN_EXE_morefusion"))
        .args(["run", "--sequence", scene, "--out", out.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stage = out.join(format!(".partial-{}", child.id()));
    let start = Instant::now();
    while std::fs::read_to_string(stage.join("poses.jsonl"))
        .map(|s| s.lines().count())
        .unwrap_or(0)
        < frames
    {
        // Not a speed requirement: a guard so that a hung run fails instead of blocking.
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "no progress in 10 minutes"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

/// The third probe: `run --out` onto an earlier run, killed early, emptied its `poses.jsonl`
/// beside the earlier `summary.json`; killed later it left old and new files mixed. Now the
/// outputs grow in a stage folder and replace the earlier run's together at the end: a SIGKILL
/// leaves the earlier run byte for byte (the next run clears the dead stage), and Ctrl-C
/// (SIGINT) finishes the frame, publishes the frames done and exits non-zero.
#[test]
fn a_killed_run_leaves_the_earlier_outputs_and_an_interrupted_one_publishes_its_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    common::generate(&tmp.path().join("cy"), 1, 15, 4);
    let out = tmp.path().join("out");
    let o = morefusion(&[
        "run",
        "--sequence",
        &p("cy/000000"),
        "--out",
        &p("out"),
        "--max-frames",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let earlier = snapshot(&out);
    assert!(earlier.contains_key("summary.json") && earlier.contains_key("poses.jsonl"));

    let mut child = run_until(&p("cy/000000"), &out, 3);
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert_eq!(
        status.code(),
        None,
        "the run finished before the kill: {status}"
    );
    assert_eq!(
        snapshot(&out),
        earlier,
        "the killed run changed the earlier outputs"
    );

    let child = run_until(&p("cy/000000"), &out, 3);
    // SAFETY: kill(2) on the child's pid, which has not been waited for.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("interrupted after"), "{}", stderr(&o));
    let rows = lines(&out.join("poses.jsonl"));
    assert!((3..15).contains(&rows.len()), "{} frames", rows.len());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["frames"].as_u64(),
        Some(rows.len() as u64),
        "{summary}"
    );
    assert_eq!(
        std::fs::read_dir(out.join("overlays")).unwrap().count(),
        rows.len(),
        "the earlier run's overlays went with it"
    );
    // No stage folder is left: the dead one was cleared, the interrupted one published.
    let left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".partial-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

/// The third probe: a `run` whose every frame is skipped exited 0 with a `scene.glb` of an
/// empty buffer (not valid glTF). Now it is an error and writes nothing.
#[test]
fn a_run_with_no_frame_processed_fails_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    common::generate(&tmp.path().join("cy"), 1, 2, 4);
    for f in 0..2 {
        std::fs::remove_file(tmp.path().join(format!("cy/000000/{f:06}-color.png"))).unwrap();
    }
    let o = morefusion(&["run", "--sequence", &p("cy/000000"), "--out", &p("out")]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("none of the 2 frames"),
        "{}",
        stderr(&o)
    );
    assert!(snapshot(&tmp.path().join("out")).is_empty());
}

/// Two `run`s into one `--out` at once: the second is refused naming the first's pid.
#[test]
fn a_second_run_into_the_same_out_is_refused_naming_the_first() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    common::generate(&tmp.path().join("cy"), 1, 15, 4);
    let out = tmp.path().join("out");
    let mut first = run_until(&p("cy/000000"), &out, 1);
    let o = morefusion(&["run", "--sequence", &p("cy/000000"), "--out", &p("out")]);
    first.kill().unwrap();
    first.wait().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!(
            "in use by process {} (morefusion run)",
            first.id()
        )),
        "{}",
        stderr(&o)
    );
}

#[test]
fn run_tracks_a_sequence_without_camera_poses_by_odometry() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    common::generate(&tmp.path().join("cy"), 1, 8, 5);
    let scene = tmp.path().join("cy/000000");
    // A sensor recording: no camera poses at all.
    for f in 0..8 {
        let meta = scene.join(format!("{f:06}-meta.json"));
        let mut m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&meta).unwrap()).unwrap();
        m.as_object_mut().unwrap().remove("T_cam2world");
        std::fs::write(&meta, serde_json::to_string(&m).unwrap()).unwrap();
    }
    let o = morefusion(&["run", "--sequence", &p("cy/000000"), "--out", &p("out")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (out, err) = (String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(err.contains("RGB-D odometry"), "{err}");
    assert!(out.contains("odometry: 8 frames tracked, 0 lost"), "{out}");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tmp.path().join("out/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["camera_poses"], "odometry");
    assert!(
        summary["odometry"]["drift"].is_null(),
        "no truth to measure drift against"
    );
    // The trajectory in TUM format starts at the identity (the first camera is the world).
    let traj = std::fs::read_to_string(tmp.path().join("out/trajectory.txt")).unwrap();
    let rows: Vec<&str> = traj.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(rows.len(), 8);
    assert_eq!(
        rows[0],
        "0 0.000000 0.000000 0.000000 0.0000000 0.0000000 0.0000000 1.0000000"
    );
    // Objects are still found and spawned in the first camera's frame.
    assert!(out.contains("spawned"), "{out}");
    let o = morefusion(&[
        "run",
        "--sequence",
        &p("cy/000000"),
        "--out",
        &p("out2"),
        "--poses",
        "dataset",
    ]);
    // Every frame skipped: an error that says why, and nothing written (the third probe: this
    // exited 0 with an empty, invalid scene.glb).
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("no camera pose; use --poses odometry"));
    assert!(
        stderr(&o).contains("none of the 8 frames"),
        "{}",
        stderr(&o)
    );
    let o = morefusion(&["run", "--sequence", &p("cy/000000"), "--poses", "gps"]);
    assert!(!o.status.success());
    // clap refuses it, naming the values (`--poses` is a `clap::ValueEnum`).
    assert!(
        stderr(&o).contains("invalid value 'gps'")
            && stderr(&o).contains("[possible values: dataset, odometry, auto]"),
        "{}",
        stderr(&o)
    );
}

/// A real-format sequence: a generated scene written in the BOP layout with sensor-like
/// depth (noise growing with range, holes, flying pixels at depth edges). `run` fuses it,
/// with the dataset's camera poses and with RGB-D odometry, and spawns its objects within 2 cm.
#[test]
fn run_spawns_the_objects_of_a_noisy_bop_sequence_with_and_without_odometry() {
    use morefusion_data::bop;
    use morefusion_data::frame::ClutteredYcb;
    use rand::{RngExt, SeedableRng};
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_str().unwrap().to_string();
    let frames = 8;
    common::generate(&tmp.path().join("cy"), 1, frames, 5);
    let ds = ClutteredYcb::open(&tmp.path().join("cy")).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut sensor = Vec::new();
    let (mut holes, mut flying) = (0usize, 0usize);
    for f in 0..frames {
        let mut frame = ds.read_frame(0, f).unwrap();
        let (w, h) = (frame.width() as usize, frame.height() as usize);
        let clean = frame.depth.clone();
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let z = clean[i];
                if z <= 0.0 {
                    continue;
                }
                // A pixel at a depth edge (5 cm to its right or lower neighbour) gets a depth
                // between the two surfaces half the time: a flying pixel.
                let next = [
                    (u + 1 < w).then(|| clean[i + 1]),
                    (v + 1 < h).then(|| clean[i + w]),
                ];
                if let Some(n) = next
                    .into_iter()
                    .flatten()
                    .find(|n| *n > 0.0 && (n - z).abs() > 0.05)
                    && rng.random_range(0.0..1.0) < 0.5
                {
                    frame.depth[i] = 0.5 * (z + n);
                    flying += 1;
                } else if rng.random_range(0.0..1.0) < 0.03 {
                    frame.depth[i] = 0.0;
                    holes += 1;
                } else {
                    // About 1.5 mm at 1 m, growing with the square of the range.
                    frame.depth[i] = z + rng.random_range(-2.5e-3..2.5e-3f32) * z * z;
                }
            }
        }
        sensor.push(frame);
    }
    assert!(
        holes > 10_000 && flying > 500,
        "{holes} holes, {flying} flying pixels"
    );
    let rows: Vec<(u32, &morefusion_data::frame::Frame)> = sensor
        .iter()
        .enumerate()
        .map(|(f, fr)| (f as u32, fr))
        .collect();
    bop::write_scene(&tmp.path().join("bop/test"), 0, &rows).unwrap();
    for poses in ["dataset", "odometry"] {
        let out = p(&format!("out-{poses}"));
        let o = morefusion(&[
            "run",
            "--sequence",
            &p("bop/test/000000"),
            "--models",
            "procedural",
            "--poses",
            poses,
            "--out",
            &out,
        ]);
        assert!(o.status.success(), "{poses}: {}", stderr(&o));
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(format!("{out}/summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["frames"], frames as u64);
        let objects = summary["objects_in_view"].as_u64().unwrap();
        let spawned: Vec<f64> = summary["spawned_add_or_add_s"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e.as_f64().unwrap())
            .collect();
        eprintln!(
            "{poses}: {} of {objects} objects spawned, ADD(-S) {spawned:?}",
            spawned.len()
        );
        assert!(objects >= 5, "{objects} objects in view");
        assert!(
            spawned.len() as u64 + 1 >= objects,
            "{poses}: {} of {objects} spawned",
            spawned.len()
        );
        assert!(spawned.iter().all(|&e| e < 0.02), "{poses}: {spawned:?}");
    }
}

#[test]
fn bench_run_walks_every_frame_and_reports_each_stage() {
    let tmp = tempfile::tempdir().unwrap();
    common::generate(&tmp.path().join("cy"), 1, 3, 3);
    let scene = tmp.path().join("cy/000000");
    let o = morefusion(&[
        "bench-run",
        "--sequence",
        scene.to_str().unwrap(),
        "--refine",
        "icp",
        "--repeats",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("stand-in estimator"), "{out}");
    assert!(
        out.contains(" 3 frames of "),
        "every frame is processed: {out}"
    );
    for stage in morefusion_infer::pipeline::STAGES {
        assert!(out.contains(&format!("{stage} ")), "{stage}: {out}");
    }
    assert!(out.contains("frames/s"), "{out}");
    // Nothing is written: bench-run has no outputs.
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);
    let o = morefusion(&[
        "bench-run",
        "--sequence",
        scene.to_str().unwrap(),
        "--repeats",
        "0",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--repeats") && stderr(&o).contains("not in 1..=1000"),
        "{}",
        stderr(&o)
    );
}
