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
    refused(&["bench-icc", "--iterations", "0"], "--iterations 0");
    refused(&["bench-icc", "--repeats", "0"], "--repeats 0");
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
