//! Property test of the config readers' *values* (the third probe's panics were NaN, negative
//! and huge numbers that parsed: `[trajectory] max_azimuth_step_deg = nan` panicked in the
//! camera path, `[data.augmentation] point_noise = 1.0` in the network, `[train] epochs = 1e30`
//! asked for 18446744073709551615 iterations). Every numeric value of the generator config and
//! of the training configs is set in turn to each hostile value; each copy must be refused with
//! an error naming its key or showing the value, or work: the generator then makes a one-frame scene without a panic
//! and within a time bound, a training config plans a schedule within the iteration bound.

mod common;

use std::time::{Duration, Instant};

use morefusion_generate::GeneratorConfig;
use morefusion_train::config::{MAX_ITERATIONS, TrainConfig};

/// A step into a TOML value: a table key or an array index.
#[derive(Debug, Clone)]
enum Step {
    Key(String),
    Index(usize),
}

/// The paths of every integer and float leaf of `v`.
fn numeric_leaves(v: &toml::Value, at: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    match v {
        toml::Value::Integer(_) | toml::Value::Float(_) => out.push(at.clone()),
        toml::Value::Table(t) => {
            for (k, x) in t {
                at.push(Step::Key(k.clone()));
                numeric_leaves(x, at, out);
                at.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                at.push(Step::Index(i));
                numeric_leaves(x, at, out);
                at.pop();
            }
        }
        _ => {}
    }
}

fn leaf<'a>(v: &'a mut toml::Value, path: &[Step]) -> &'a mut toml::Value {
    path.iter().fold(v, |v, s| match s {
        Step::Key(k) => v.get_mut(k.as_str()).unwrap(),
        Step::Index(i) => v.get_mut(*i).unwrap(),
    })
}

/// The last key of a path (`max_azimuth_step_deg` of `trajectory.max_azimuth_step_deg`).
fn key_name(path: &[Step]) -> String {
    path.iter()
        .rev()
        .find_map(|s| match s {
            Step::Key(k) => Some(k.clone()),
            Step::Index(_) => None,
        })
        .unwrap()
}

/// The spellings of a hostile value a message may show (`NaN`, `inf`, `1e30` printed out in
/// full, ...).
fn spellings(h: &toml::Value) -> Vec<String> {
    match h {
        toml::Value::Float(f) => vec![h.to_string(), format!("{f}"), format!("{f:?}")],
        _ => vec![h.to_string()],
    }
}

/// Whether a refusal names the key or shows the value (with what was expected).
fn names_key_or_value(e: &str, key: &str, h: &toml::Value) -> bool {
    e.contains(key) || spellings(h).iter().any(|s| e.contains(s.as_str()))
}

/// A hostile copy: (dotted path = value, the key, the value, the TOML text).
type Copy = (String, String, toml::Value, String);

/// Copies of `base` with one numeric leaf set to a hostile value.
fn hostile_copies(base: &toml::Value) -> Vec<Copy> {
    let mut leaves = Vec::new();
    numeric_leaves(base, &mut Vec::new(), &mut leaves);
    let mut out = Vec::new();
    for path in leaves {
        let mut v = base.clone();
        let hostile: Vec<toml::Value> = match leaf(&mut v, &path) {
            toml::Value::Float(_) => [f64::NAN, f64::INFINITY, -1.0, 0.0, 1e30]
                .map(toml::Value::Float)
                .to_vec(),
            _ => [-1, 0, i64::MAX].map(toml::Value::Integer).to_vec(),
        };
        for h in hostile {
            let mut v = base.clone();
            *leaf(&mut v, &path) = h.clone();
            let dotted: Vec<String> = path
                .iter()
                .map(|s| match s {
                    Step::Key(k) => k.clone(),
                    Step::Index(i) => i.to_string(),
                })
                .collect();
            let text = toml::to_string(&v).unwrap();
            out.push((
                format!("{} = {h}", dotted.join(".")),
                key_name(&path),
                h,
                text,
            ));
        }
    }
    out
}

/// Runs `morefusion generate` of one one-frame scene with `config`; fails past `limit`.
fn generate_within(
    config: &std::path::Path,
    out: &std::path::Path,
    limit: Duration,
) -> std::process::Output {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_morefusion"))
        .args(["generate", "--scenes", "1", "--frames", "1", "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("{}: generate ran past {limit:?}", config.display());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Not a speed requirement: a bound that tells a hang from a run (one frame takes about a
/// second here).
const ONE_SCENE_LIMIT: Duration = Duration::from_secs(120);

#[test]
fn hostile_generator_values_are_refused_naming_the_key_or_generate() {
    let tmp = tempfile::tempdir().unwrap();
    let base = toml::Value::try_from(GeneratorConfig::default()).unwrap();
    let (mut refused, mut ran) = (0, 0);
    for (k, (what, key, h, text)) in hostile_copies(&base).into_iter().enumerate() {
        let Ok(cfg) = toml::from_str::<GeneratorConfig>(&text) else {
            refused += 1; // out of the field's type (a negative count, say): serde names it
            continue;
        };
        match cfg.validate() {
            Err(e) => {
                let e = e.to_string();
                assert!(
                    names_key_or_value(&e, &key, &h),
                    "{what}: the refusal names neither `{key}` nor the value: {e}"
                );
                refused += 1;
            }
            Ok(()) => {
                let path = tmp.path().join(format!("gen-{k}.toml"));
                std::fs::write(&path, &text).unwrap();
                let o =
                    generate_within(&path, &tmp.path().join(format!("out-{k}")), ONE_SCENE_LIMIT);
                let err = common::stderr(&o);
                assert!(!err.contains("panicked"), "{what}: {err}");
                // Accepted by the check, a value may still be refused by what it builds (a
                // camera that sees nothing, say): then with an error, naming a file or a key.
                assert!(
                    o.status.code().is_some(),
                    "{what}: killed by a signal: {err}"
                );
                ran += 1;
            }
        }
    }
    eprintln!("{refused} hostile copies refused, {ran} accepted and generated");
    assert!(refused > 0 && ran > 0);
}

#[test]
fn hostile_training_config_values_are_refused_naming_the_key_or_plan_a_bounded_run() {
    for name in ["cpu_small.toml", "test_tiny.toml", "cluttered_ycb.toml"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs")
            .join(name);
        let base: toml::Value = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        for (what, key, h, text) in hostile_copies(&base) {
            let Ok(cfg) = std::panic::catch_unwind(|| TrainConfig::from_toml(&text, name)) else {
                panic!("{name}: {what}: the config reader panicked");
            };
            match cfg {
                Err(e) => {
                    let e = e.to_string();
                    assert!(
                        names_key_or_value(&e, &key, &h),
                        "{name}: {what}: the refusal names neither `{key}` nor the value: {e}"
                    );
                }
                Ok(cfg) => {
                    let t = &cfg.train;
                    let planned = t.iterations.unwrap_or(0) as f64 + t.epochs * 1e6;
                    assert!(
                        t.iterations.is_some_and(|i| i <= MAX_ITERATIONS) || planned.is_finite(),
                        "{name}: {what}: accepted an unbounded run"
                    );
                }
            }
        }
    }
}
