//! Bad command-line amounts are refused with a message naming the flag (exit 1, not a panic's
//! 101), and `generate --jobs` far above the cores is capped.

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
