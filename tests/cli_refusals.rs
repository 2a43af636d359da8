//! Bad command-line amounts are refused with a message naming the flag (exit 1, not a panic's
//! 101), and `generate --jobs` far above the cores is capped; a backend this build lacks is
//! refused naming its cargo feature; `bench-icc` times its problem.

mod common;

use common::{morefusion, stderr};

fn refused(args: &[&str], flag: &str) {
    let o = morefusion(args);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
    assert!(stderr(&o).contains(flag), "{args:?}: {}", stderr(&o));
}

/// A count option outside its bound: clap's usage error (exit 2) naming the flag, the value
/// and the bound, before anything runs.
fn out_of_bounds(args: &[&str], flag: &str, bound: &str) {
    let o = morefusion(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
    assert!(
        e.contains(flag) && e.contains(&format!("is not in {bound}")),
        "{args:?}: {e}"
    );
}

/// The third probe: `bench-run --repeats 1000000000` aborted allocating 56 GB, `bench-icc` and
/// `bench-network` took any count, `bench-learning --val-every 0` validated every iteration,
/// `--repeats 0` printed Rust's `None`.
#[test]
fn every_count_option_is_bounded_naming_flag_value_and_bound() {
    let huge = "1000000000";
    out_of_bounds(
        &["bench-run", "--sequence", "x", "--repeats", huge],
        "--repeats",
        "1..=1000",
    );
    out_of_bounds(
        &["bench-run", "--sequence", "x", "--repeats", "0"],
        "--repeats",
        "1..=1000",
    );
    out_of_bounds(
        &["bench-run", "--sequence", "x", "--max-frames", "0"],
        "--max-frames",
        "1..=",
    );
    out_of_bounds(
        &["bench-icc", "--iterations", huge],
        "--iterations",
        "1..=100000",
    );
    out_of_bounds(&["bench-icc", "--repeats", huge], "--repeats", "1..=1000");
    out_of_bounds(
        &["bench-icc", "--iterations", "0"],
        "--iterations",
        "1..=100000",
    );
    out_of_bounds(&["bench-network", "--iters", huge], "--iters", "1..=100000");
    out_of_bounds(
        &[
            "bench-learning",
            "--config",
            "c.toml",
            "--dataset",
            "d",
            "--val-every",
            "0",
        ],
        "--val-every",
        "1..=",
    );
    out_of_bounds(
        &["run", "--sequence", "x", "--max-frames", "0"],
        "--max-frames",
        "1..=",
    );
    out_of_bounds(
        &["eval", "--checkpoint", "x", "--max-frames", "0"],
        "--max-frames",
        "1..=",
    );
}

/// The third probe: `[train] epochs = 1e30` was 18446744073709551615 iterations; a NaN or
/// negative `[trajectory] max_azimuth_step_deg` panicked in the camera path; a bin or camera
/// distance of 1e6 m failed only on the `meta.json` just written.
#[test]
fn config_values_out_of_their_bounds_are_refused_naming_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let tiny = std::fs::read_to_string(common::TINY_CONFIG).unwrap();
    let epochs = tmp.path().join("epochs.toml");
    let text = regex_free_set(&tiny, "[train]", "epochs = 1e30");
    std::fs::write(&epochs, text).unwrap();
    let o = morefusion(&[
        "train",
        "--config",
        epochs.to_str().unwrap(),
        "--out",
        tmp.path().join("r").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("[train] epochs = 1000000000000000000000000000000"),
        "{}",
        stderr(&o)
    );
    assert!(!tmp.path().join("r").exists());
    for (table, line, key) in [
        (
            "[trajectory]",
            "max_azimuth_step_deg = nan",
            "max_azimuth_step_deg = NaN",
        ),
        (
            "[trajectory]",
            "max_azimuth_step_deg = -5.0",
            "max_azimuth_step_deg = -5",
        ),
        ("[trajectory]", "distance = 1e6", "distance = 1000000"),
        ("[scene]", "bin_max = [1e6, 1e6, 1e6]", "scene.bin_max"),
    ] {
        let cfg = tmp.path().join("gen.toml");
        std::fs::write(&cfg, format!("{table}\n{line}\n")).unwrap();
        let out = tmp.path().join("gen-out");
        let o = morefusion(&[
            "generate",
            "--out",
            out.to_str().unwrap(),
            "--scenes",
            "1",
            "--config",
            cfg.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(1), "{line}: {}", stderr(&o));
        assert!(stderr(&o).contains(key), "{line}: {}", stderr(&o));
        assert!(!out.join("dataset.json").exists(), "{line}");
    }
}

/// `text` with `line` added at the top of `table` (which it must have).
fn regex_free_set(text: &str, table: &str, line: &str) -> String {
    let key = line.split('=').next().unwrap().trim();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| l.split('=').next().map(str::trim) != Some(key))
        .collect();
    kept.join("\n")
        .replacen(table, &format!("{table}\n{line}"), 1)
}

#[test]
fn bad_amounts_are_errors_that_name_the_flag() {
    refused(
        &["bench-network", "--preset", "tiny", "--batch", "0"],
        "--batch 0",
    );
    refused(
        &["bench-network", "--preset", "tiny", "--crop", "0"],
        "--crop 0",
    );
    refused(
        &["bench-network", "--preset", "tiny", "--points", "0"],
        "--points 0",
    );
    for v in ["-1", "NaN", "inf"] {
        for (cmd, input, flag) in [
            ("refine-eval", "--dataset", "--perturb-translation"),
            ("refine-eval", "--dataset", "--perturb-rotation"),
            ("run", "--sequence", "--simulate-translation"),
            ("run", "--sequence", "--simulate-rotation"),
        ] {
            // `--flag=-1`: a negative value written as clap takes it.
            refused(&[cmd, input, "nowhere", &format!("{flag}={v}")], flag);
        }
    }
}

#[test]
fn generate_caps_jobs_at_the_cores() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cy");
    let o = morefusion(&[
        "generate",
        "--out",
        out.to_str().unwrap(),
        "--scenes",
        "1",
        "--frames",
        "1",
        "--jobs",
        "100000",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--jobs 100000: capped at the"),
        "{}",
        stderr(&o)
    );
    assert!(out.join("dataset.json").exists());
}

/// A dataset is read only with the models it was generated with: the procedural dataset with
/// the YCB folder (or the reverse) is refused by `train`, `eval`'s siblings and `predict`,
/// naming `dataset.json` and both sources, before any work.
#[test]
fn a_dataset_with_other_models_than_its_own_is_refused() {
    let Some(ycb) = common::ycb_models() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let cy = tmp.path().join("cy");
    common::generate(&cy, 6, 1, 4);
    let (cy, ycb) = (cy.to_str().unwrap(), ycb.to_str().unwrap());
    let out = tmp.path().join("out");
    let out = out.to_str().unwrap();
    for args in [
        vec![
            "train",
            "--config",
            common::TINY_CONFIG,
            "--dataset",
            cy,
            "--models",
            ycb,
        ],
        vec![
            "refine-eval",
            "--dataset",
            cy,
            "--models",
            ycb,
            "--max-frames",
            "1",
        ],
    ] {
        let mut args = args;
        args.extend(["--out", out]);
        let o = morefusion(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(
            err.contains("dataset.json")
                && err.contains("embedded procedural objects")
                && err.contains(ycb),
            "{args:?}: {err}"
        );
        assert!(!tmp.path().join("out/latest.mfpose").exists());
    }
    // With its own models it runs.
    let o = morefusion(&[
        "refine-eval",
        "--dataset",
        cy,
        "--models",
        "procedural",
        "--max-frames",
        "1",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// `--device ndarray` in the default build (no `ndarray` feature): an error naming the feature.
#[test]
fn a_backend_not_built_is_refused_naming_its_feature() {
    refused(
        &["bench-network", "--preset", "tiny", "--device", "ndarray"],
        "--features ndarray",
    );
}

#[test]
fn bench_icc_times_ten_objects() {
    let o = morefusion(&["bench-icc", "--iterations", "2", "--repeats", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("ICC 2 iterations x 10 objects on cpu: median "),
        "{stdout}"
    );
}

/// The third probe: `predict` wrote `overlay.png` / `poses.json` / `scene.glb` over its own
/// `--color`, `--camera` or `--model` when they lay in `--out` under those names, also through a
/// linked folder. The guard refuses before any work, and nothing is written.
#[test]
fn predict_refuses_to_write_over_its_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    for name in ["overlay.png", "poses.json", "scene.glb"] {
        std::fs::write(out.join(name), name).unwrap();
    }
    let link = tmp.path().join("linked");
    std::os::unix::fs::symlink(&out, &link).unwrap();
    let s = |p: std::path::PathBuf| p.to_str().unwrap().to_string();
    let other = s(tmp.path().join("other.png"));
    for (flag, input, out_dir) in [
        ("--color", "overlay.png", &out),
        ("--camera", "poses.json", &out),
        ("--model", "scene.glb", &link),
    ] {
        let input = s(out.join(input));
        let mut args = vec!["predict", "--out", out_dir.to_str().unwrap()];
        let model = if flag == "--model" {
            input.as_str()
        } else {
            "nowhere.mfpose"
        };
        args.extend(["--model", model]);
        for (f, v) in [
            ("--color", &other),
            ("--depth", &other),
            ("--labels", &other),
            ("--camera", &other),
        ] {
            args.extend([
                f,
                if f == flag {
                    input.as_str()
                } else {
                    v.as_str()
                },
            ]);
        }
        let o = morefusion(&args);
        assert_eq!(o.status.code(), Some(1), "{flag}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("an input of this command"),
            "{flag}: {}",
            stderr(&o)
        );
    }
    for name in ["overlay.png", "poses.json", "scene.glb"] {
        assert_eq!(std::fs::read_to_string(out.join(name)).unwrap(), name);
    }
}

/// Waits for `dir`'s folder lock to name `pid` (a process that has just started).
fn wait_for_lock(dir: &std::path::Path, pid: u32) {
    let start = std::time::Instant::now();
    while !std::fs::read_to_string(dir.join(".morefusion.lock"))
        .is_ok_and(|s| s.starts_with(&format!("{pid} ")))
    {
        // A guard so that a hung start fails instead of blocking.
        assert!(start.elapsed().as_secs() < 600, "no lock in 10 minutes");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Starts `args` in the background, waits until it holds `folder`, runs `args` again and checks
/// that the second is refused naming the first's pid and `command`; the first is then killed.
fn second_is_refused(args: &[&str], folder: &std::path::Path, command: &str) {
    let mut first = std::process::Command::new(env!("CARGO_BIN_EXE_morefusion"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for_lock(folder, first.id());
    let o = morefusion(args);
    let _ = first.kill();
    first.wait().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let want = format!("in use by process {} ({command})", first.id());
    assert!(stderr(&o).contains(&want), "{}", stderr(&o));
}

/// The third probe: two `train`s into the same new `--out` a fraction of a second apart both ran
/// to the end, one log holding both runs' rows; two `generate`s into one folder died with raw
/// OS errors. The second of each is refused naming the first's pid, and the first goes on.
#[test]
fn a_second_train_or_generate_into_a_held_folder_is_refused_naming_the_holder() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    common::generate(&data, 6, 2, 3);
    let out = tmp.path().join("run");
    let (data_s, out_s) = (data.to_str().unwrap(), out.to_str().unwrap());
    let train = [
        "train",
        "--config",
        common::TINY_CONFIG,
        "--dataset",
        data_s,
        "--out",
        out_s,
    ];
    second_is_refused(&train, &out, "morefusion train");

    let gen_out = tmp.path().join("gen");
    let generate = [
        "generate",
        "--out",
        gen_out.to_str().unwrap(),
        "--scenes",
        "400",
        "--frames",
        "2",
    ];
    second_is_refused(&generate, &gen_out, "morefusion generate");
    // The killed generator's unfinished scene folders go at the next start.
    let o = morefusion(&[
        "generate",
        "--out",
        gen_out.to_str().unwrap(),
        "--scenes",
        "1",
        "--frames",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let scratch = std::fs::read_dir(&gen_out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with(".tmp-")
        })
        .count();
    assert_eq!(scratch, 0);
}

/// The third probe's misleading messages and leftovers: a non-UTF-8 `--dataset` was blamed on
/// the last override flag (`--iterations 1: [data] models = ...`); a BOP root without
/// `--format bop` was only "not a generated Cluttered-YCB dataset"; a refused `train --init`
/// left an empty `--out`.
#[test]
fn refusals_name_the_flag_at_fault_and_leave_no_folder() {
    use std::os::unix::ffi::OsStrExt;
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join(std::ffi::OsStr::from_bytes(b"data-\xff"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_morefusion"))
        .args([
            "train",
            "--config",
            common::TINY_CONFIG,
            "--iterations",
            "1",
            "--dataset",
        ])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--dataset") && stderr(&o).contains("valid UTF-8"),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("--iterations 1:"), "{}", stderr(&o));

    let bop = tmp.path().join("bop");
    std::fs::create_dir_all(bop.join("test/000001")).unwrap();
    std::fs::write(bop.join("test/000001/scene_gt.json"), "{}").unwrap();
    let out = tmp.path().join("run");
    let (bop_s, out_s) = (bop.to_str().unwrap(), out.to_str().unwrap());
    let o = morefusion(&[
        "train",
        "--config",
        common::TINY_CONFIG,
        "--dataset",
        bop_s,
        "--format",
        "cluttered_ycb",
        "--out",
        out_s,
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("looks like a BOP dataset: pass --format bop"),
        "{}",
        stderr(&o)
    );

    let data = tmp.path().join("cy");
    common::generate(&data, 6, 1, 2);
    let o = morefusion(&[
        "train",
        "--config",
        common::TINY_CONFIG,
        "--dataset",
        data.to_str().unwrap(),
        "--init",
        tmp.path().join("no-such.mfpose").to_str().unwrap(),
        "--out",
        out_s,
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("no-such.mfpose"), "{}", stderr(&o));
    assert!(!out.exists(), "a refused start left its --out");
}
