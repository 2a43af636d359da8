//! `morefusion compare` end to end: known differences from hand-made eval results (plain and
//! gzip-compressed), the JSON output, and its refusals.

mod common;

use std::io::Write;
use std::path::Path;

use common::{morefusion, stderr};
use serde_json::json;

const IDENTITY: [[f64; 4]; 4] = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 1.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// Eval-style rows: 6 scenes with one instance of class 1 and one of class 2 each; scenes 0-2
/// at visibility 0.2, the others at 0.8; every ADD / ADD-S error `error` metres.
fn rows(error: f64, skip_last: bool) -> serde_json::Value {
    let mut v = Vec::new();
    for scene in 0..6u32 {
        for (instance, class) in [(1u16, 1u32), (2, 2)] {
            v.push(json!({
                "scene_id": scene, "image_id": 0, "instance_id": instance, "class_id": class,
                "visibility": if scene < 3 { 0.2 } else { 0.8 },
                "truth": IDENTITY, "prediction": IDENTITY, "confidence": 0.5,
                "errors": {"add": error, "add_s": error, "add_or_add_s": error,
                           "rotation_deg": 0.0, "translation": error},
                "image_seconds": 0.1,
            }));
        }
    }
    if skip_last {
        v.pop();
    }
    serde_json::Value::Array(v)
}

fn write_gz(path: &Path, bytes: &[u8]) {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).unwrap();
    std::fs::write(path, e.finish().unwrap()).unwrap();
}

#[test]
fn compare_reports_known_differences_and_refuses_mismatched_or_foreign_files() {
    let tmp = tempfile::tempdir().unwrap();
    let a_dir = tmp.path().join("a");
    std::fs::create_dir_all(&a_dir).unwrap();
    std::fs::write(a_dir.join("results.json"), rows(0.02, false).to_string()).unwrap();
    let b = tmp.path().join("b.json.gz");
    write_gz(&b, rows(0.05, false).to_string().as_bytes());
    let out = tmp.path().join("comparison.json");
    let (a_s, b_s, out_s) = (
        a_dir.to_str().unwrap(),
        b.to_str().unwrap(),
        out.to_str().unwrap(),
    );

    let o = morefusion(&["compare", a_s, b_s, "--resamples", "50", "--out", out_s]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    // n equal errors e have the VOCap AUC 1 - (e / 0.1)(1 - 1/n): per class n = 6, so 0.02 m
    // -> 83.3 and 0.05 m -> 58.3, in every resample.
    assert!(
        text.contains("| ADD(-S), class mean | 83.3 | 58.3 | +25.0 | [+25.0, +25.0] | 100.0% |"),
        "{text}"
    );
    assert!(
        text.contains("all instances: 12 instances from 6 scenes"),
        "{text}"
    );
    assert!(
        text.contains("visibility < 0.3: 6 instances from 3 scenes"),
        "{text}"
    );
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let d = &doc["below_0.3_visibility"]["add_or_add_s_pooled"];
    // Below 0.3: 6 instances pooled, 83.3 - 58.3.
    assert!(
        (d["difference"].as_f64().unwrap() - 25.0).abs() < 1e-9,
        "{doc}"
    );
    assert_eq!(doc["all"]["scenes"], 6);

    // B without one instance: refused, naming both files and the counts.
    let short = tmp.path().join("short.json");
    std::fs::write(&short, rows(0.05, true).to_string()).unwrap();
    let o = morefusion(&["compare", a_s, short.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("has 12 instances") && e.contains("has 11") && e.contains("in common"),
        "{e}"
    );

    // Not eval's results: refused with the file named.
    let foreign = tmp.path().join("foreign.json");
    std::fs::write(&foreign, "{\"loss\": 1}").unwrap();
    let o = morefusion(&["compare", a_s, foreign.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("foreign.json") && e.contains("expected eval's results.json"),
        "{e}"
    );
    // A folder without results.
    let o = morefusion(&["compare", tmp.path().to_str().unwrap(), a_s]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no results.json"), "{}", stderr(&o));
}

#[test]
fn compare_averages_replicates_and_refuses_one_of_other_instances() {
    let tmp = tempfile::tempdir().unwrap();
    let file = |name: &str, error: f64, skip_last: bool| {
        let path = tmp.path().join(name);
        std::fs::write(&path, rows(error, skip_last).to_string()).unwrap();
        path.to_str().unwrap().to_string()
    };
    let (a, a2) = (file("a.json", 0.02, false), file("a2.json", 0.04, false));
    let (b, b2) = (file("b.json", 0.05, false), file("b2.json", 0.05, false));
    let out = tmp.path().join("replicates.json");
    let out_s = out.to_str().unwrap();
    #[rustfmt::skip]
    let o = morefusion(&[
        "compare", &a, &b, "--with-a", &a2, "--with-b", &b2, "--resamples", "50", "--out", out_s,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    // Per class 6 equal errors: 0.02 m -> 83.3, 0.04 m -> 66.7 (mean 75.0), 0.05 m -> 58.3.
    assert!(
        text.contains("| ADD(-S), class mean | 75.0 | 58.3 | +16.7 | [+16.7, +16.7] | 100.0% |"),
        "{text}"
    );
    assert!(
        text.contains(" + ") && text.contains("mean over its evaluations"),
        "{text}"
    );
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(doc["with_a"][0].as_str(), Some(a2.as_str()), "{doc}");
    let d = doc["all"]["add_or_add_s_pooled"]["a"].as_f64().unwrap();
    // Pooled: 12 equal errors per evaluation, 100 (1 - (e / 0.1)(11/12)), averaged.
    let pooled = |e: f64| 100.0 * (1.0 - e / 0.1 * (11.0 / 12.0));
    assert!(
        (d - (pooled(0.02) + pooled(0.04)) / 2.0).abs() < 1e-9,
        "{doc}"
    );

    // A replicate of other instances: refused, naming it.
    let short = file("short.json", 0.05, true);
    let o = morefusion(&["compare", &a, &b, "--with-b", &short]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("short.json") && e.contains("has 11"), "{e}");
    // --out onto a replicate: refused before anything is written.
    let o = morefusion(&["compare", &a, &b, "--with-a", &a2, "--out", &a2]);
    assert!(!o.status.success());
    assert!(
        rows(0.04, false)
            == serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&a2).unwrap())
                .unwrap()
    );
}

/// The third probe: `compare` of an evaluation with itself (also through a link, or as its own
/// replicate, or one replicate twice) said nothing and printed a difference of 0 in [0, 0].
#[test]
fn an_evaluation_given_twice_is_refused_whatever_its_spelling() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    std::fs::create_dir_all(&a).unwrap();
    std::fs::write(a.join("results.json"), rows(0.02, false).to_string()).unwrap();
    let b = tmp.path().join("b.json");
    std::fs::write(&b, rows(0.05, false).to_string()).unwrap();
    let c = tmp.path().join("c.json");
    std::fs::write(&c, rows(0.03, false).to_string()).unwrap();
    let link = tmp.path().join("link");
    std::os::unix::fs::symlink(&a, &link).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let results = s(&a.join("results.json"));
    for args in [
        vec![s(&a), s(&a)],
        vec![s(&a), s(&link)],
        vec![s(&a), results.clone()],
        vec![s(&a), s(&b), "--with-a".into(), results],
        vec![
            s(&a),
            s(&b),
            "--with-b".into(),
            s(&c),
            "--with-b".into(),
            s(&c),
        ],
    ] {
        let mut full = vec!["compare".to_string()];
        full.extend(args.iter().cloned());
        let full: Vec<&str> = full.iter().map(String::as_str).collect();
        let o = morefusion(&full);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("are the same evaluation"),
            "{args:?}: {}",
            stderr(&o)
        );
    }
    let o = morefusion(&["compare", &s(&a), &s(&b), "--with-b", &s(&c)]);
    assert!(o.status.success(), "{}", stderr(&o));
}
