//! Reading `eval`'s per-instance `results.json` (plain or gzip-compressed, as kept under
//! `results/`) back, and pairing two evaluations of the same instances for `compare`
//! (`morefusion_data::paired_bootstrap`).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use morefusion_data::paired_bootstrap::PairedInstance;

use crate::evaluate::{InstanceResult, error_table};

/// The names `eval` writes its per-instance results under, plain first.
pub const RESULTS_FILES: [&str; 2] = ["results.json", "results.json.gz"];

/// (scene, image, instance): one target instance of a dataset.
pub type InstanceKey = (u32, u32, u16);

/// An evaluation's per-instance results, keyed by instance.
pub type EvalResults = BTreeMap<InstanceKey, InstanceResult>;

/// What can go wrong reading or pairing evaluation results; each message names the file.
#[derive(Debug, thiserror::Error)]
pub enum EvalResultsError {
    /// A folder with neither results file.
    #[error(
        "{}: no results.json or results.json.gz in this folder (the output folder of `morefusion eval`)",
        .0.display()
    )]
    NoResultsFile(PathBuf),
    /// The file could not be read.
    #[error("{}: {error}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What the system said.
        error: std::io::Error,
    },
    /// Gzip magic but not a readable gzip stream.
    #[error("{}: not a readable gzip file ({error})", path.display())]
    Gzip {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        error: std::io::Error,
    },
    /// Not a list of per-instance results.
    #[error("{}: expected eval's results.json (a list of per-instance results): {error}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the JSON parser said.
        error: serde_json::Error,
    },
    /// The same instance twice in one file.
    #[error("{}: scene {} image {} instance {} appears twice", path.display(), key.0, key.1, key.2)]
    Duplicate {
        /// The file.
        path: PathBuf,
        /// The instance.
        key: InstanceKey,
    },
    /// The two evaluations hold different instances.
    #[error(
        "{} has {a_len} instances and {} has {b_len}, {common} of them in common: compare \
         evaluations of the same dataset, split and frames (same --every / --max-frames)",
        a.display(),
        b.display()
    )]
    DifferentInstances {
        /// Evaluation A.
        a: PathBuf,
        /// Evaluation B.
        b: PathBuf,
        /// Instances of A.
        a_len: usize,
        /// Instances of B.
        b_len: usize,
        /// Instances in both.
        common: usize,
    },
    /// One instance with different classes in the two evaluations.
    #[error(
        "scene {} image {} instance {}: class {a_class} in {} but {b_class} in {}",
        key.0, key.1, key.2, a.display(), b.display()
    )]
    DifferentClass {
        /// The instance.
        key: InstanceKey,
        /// Evaluation A.
        a: PathBuf,
        /// Its class in A.
        a_class: u32,
        /// Evaluation B.
        b: PathBuf,
        /// Its class in B.
        b_class: u32,
    },
}

/// The results file of `path`: the path itself, or a folder's `results.json[.gz]`.
pub fn results_file(path: &Path) -> Result<PathBuf, EvalResultsError> {
    if !path.is_dir() {
        return Ok(path.to_path_buf());
    }
    RESULTS_FILES
        .iter()
        .map(|n| path.join(n))
        .find(|p| p.is_file())
        .ok_or_else(|| EvalResultsError::NoResultsFile(path.to_path_buf()))
}

/// Reads eval's per-instance results of `path` (a file or an eval output folder), keyed by
/// (scene, image, instance); gzip is told by its magic bytes, not the name.
pub fn read_results(path: &Path) -> Result<EvalResults, EvalResultsError> {
    let file = results_file(path)?;
    let mut bytes = std::fs::read(&file).map_err(|error| EvalResultsError::Read {
        path: file.clone(),
        error,
    })?;
    if bytes.starts_with(&[0x1f, 0x8b]) {
        let mut plain = Vec::new();
        flate2::read::GzDecoder::new(bytes.as_slice())
            .read_to_end(&mut plain)
            .map_err(|error| EvalResultsError::Gzip {
                path: file.clone(),
                error,
            })?;
        bytes = plain;
    }
    let rows: Vec<InstanceResult> =
        serde_json::from_slice(&bytes).map_err(|error| EvalResultsError::Parse {
            path: file.clone(),
            error,
        })?;
    let mut by_key = BTreeMap::new();
    for r in rows {
        let key = (r.scene_id, r.image_id, r.instance_id);
        if by_key.insert(key, r).is_some() {
            return Err(EvalResultsError::Duplicate { path: file, key });
        }
    }
    Ok(by_key)
}

/// Pairs the instances of A and B (read from the paths in `names`), in key order; refuses sets
/// that differ or an instance whose class differs.
pub fn pair(
    a: &EvalResults,
    b: &EvalResults,
    names: (&Path, &Path),
) -> Result<Vec<PairedInstance>, EvalResultsError> {
    let common = a.keys().filter(|k| b.contains_key(k)).count();
    if common != a.len() || common != b.len() {
        return Err(EvalResultsError::DifferentInstances {
            a: names.0.to_path_buf(),
            b: names.1.to_path_buf(),
            a_len: a.len(),
            b_len: b.len(),
            common,
        });
    }
    for (k, ra) in a {
        let rb = &b[k];
        if ra.class_id != rb.class_id {
            return Err(EvalResultsError::DifferentClass {
                key: *k,
                a: names.0.to_path_buf(),
                a_class: ra.class_id,
                b: names.1.to_path_buf(),
                b_class: rb.class_id,
            });
        }
    }
    // Both maps hold the same keys, so their tables list the instances in the same order.
    let (ta, tb) = (error_table(a.values()), error_table(b.values()));
    Ok(a.keys()
        .zip(ta.entries().iter().zip(tb.entries()))
        .map(|(k, (ea, eb))| PairedInstance {
            scene: k.0,
            a: *ea,
            b: *eb,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// One eval-style row of `class` at `scene`, every error `error` metres.
    fn row(scene: u32, class: u32, error: f64) -> serde_json::Value {
        let identity = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 1.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        serde_json::json!({
            "scene_id": scene, "image_id": 0, "instance_id": 1, "class_id": class,
            "visibility": 0.5, "truth": identity, "prediction": identity, "confidence": 0.5,
            "errors": {"add": error, "add_s": error, "add_or_add_s": error,
                       "rotation_deg": 0.0, "translation": error},
            "image_seconds": 0.1,
        })
    }

    fn write(dir: &Path, name: &str, rows: &[serde_json::Value], gzip: bool) -> PathBuf {
        let bytes = serde_json::to_vec(rows).unwrap();
        let path = dir.join(name);
        if gzip {
            let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
            e.write_all(&bytes).unwrap();
            std::fs::write(&path, e.finish().unwrap()).unwrap();
        } else {
            std::fs::write(&path, bytes).unwrap();
        }
        path
    }

    #[test]
    fn plain_and_gzip_read_the_same_and_pair_in_key_order() {
        let tmp = tempfile::tempdir().unwrap();
        let rows = [row(3, 1, 0.01), row(1, 2, 0.05)];
        let plain = write(tmp.path(), "results.json", &rows, false);
        let gz = write(tmp.path(), "other.json.gz", &rows, true);
        let (a, b) = (read_results(&plain).unwrap(), read_results(&gz).unwrap());
        assert_eq!(a.keys().collect::<Vec<_>>(), vec![&(1, 0, 1), &(3, 0, 1)]);
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        // A folder resolves to its plain results.json.
        assert_eq!(results_file(tmp.path()).unwrap(), plain);
        let pairs = pair(&a, &b, (&plain, &gz)).unwrap();
        assert_eq!(pairs.len(), 2);
        assert_eq!((pairs[0].scene, pairs[1].scene), (1, 3));
        assert_eq!(pairs[0].a.errors.add_or_add_s, 0.05);
        assert_eq!(pairs[1].b.errors.add_or_add_s, 0.01);
    }

    #[test]
    fn refuses_duplicates_other_instances_other_classes_and_foreign_files() {
        let tmp = tempfile::tempdir().unwrap();
        let dup = write(
            tmp.path(),
            "dup.json",
            &[row(0, 1, 0.0), row(0, 1, 0.0)],
            false,
        );
        let e = read_results(&dup).unwrap_err();
        assert!(
            matches!(e, EvalResultsError::Duplicate { key: (0, 0, 1), .. }),
            "{e}"
        );

        let a_path = write(
            tmp.path(),
            "a.json",
            &[row(0, 1, 0.0), row(1, 1, 0.0)],
            false,
        );
        let short = write(tmp.path(), "short.json", &[row(0, 1, 0.0)], false);
        let other = write(
            tmp.path(),
            "other.json",
            &[row(0, 1, 0.0), row(1, 2, 0.0)],
            false,
        );
        let a = read_results(&a_path).unwrap();
        let e = pair(&a, &read_results(&short).unwrap(), (&a_path, &short)).unwrap_err();
        assert!(e.to_string().contains("2 instances"), "{e}");
        assert!(e.to_string().contains("1 of them in common"), "{e}");
        let e = pair(&a, &read_results(&other).unwrap(), (&a_path, &other)).unwrap_err();
        assert!(
            matches!(
                e,
                EvalResultsError::DifferentClass {
                    a_class: 1,
                    b_class: 2,
                    ..
                }
            ),
            "{e}"
        );

        let foreign = tmp.path().join("foreign.json");
        std::fs::write(&foreign, b"{\"not\": \"a list\"}").unwrap();
        let e = read_results(&foreign).unwrap_err();
        assert!(
            e.to_string()
                .contains("foreign.json: expected eval's results.json"),
            "{e}"
        );
        let empty = tempfile::tempdir().unwrap();
        let e = read_results(empty.path()).unwrap_err();
        assert!(matches!(e, EvalResultsError::NoResultsFile(_)), "{e}");
    }
}
