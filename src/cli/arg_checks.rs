//! Checks of command-line values made before any work starts: amounts, thread counts and
//! output locations; each error names the flag and the value.

/// Checks that a command-line amount is a finite number >= 0; the error names the flag.
pub fn non_negative(flag: &str, value: f64) -> anyhow::Result<f64> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        anyhow::bail!("{flag} {value}: expected a finite number >= 0")
    }
}

/// Checks an `--every K` frame stride: 1 or more.
pub fn frame_stride(every: usize) -> anyhow::Result<usize> {
    if every == 0 {
        anyhow::bail!("--every 0: expected a frame stride of 1 or more");
    }
    Ok(every)
}

/// The worker threads of a `--jobs` option: 0 is every core; more than the cores is capped at
/// them (threads beyond the cores only add contention), with a note.
pub fn worker_threads(jobs: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if jobs > cores {
        eprintln!("--jobs {jobs}: capped at the {cores} cores of this machine");
        cores
    } else {
        jobs
    }
}

/// Makes sure `dir` is (or can become) a folder this process can write into, before any work:
/// a later failure would throw the work away. The error names the flag and the folder.
pub fn writable_dir(flag: &str, dir: &std::path::Path) -> anyhow::Result<()> {
    if dir.exists() && !dir.is_dir() {
        anyhow::bail!("{flag} {}: is a file, expected a folder", dir.display());
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("{flag} {}: cannot create the folder: {e}", dir.display()))?;
    tempfile::Builder::new()
        .prefix(".write-check")
        .tempfile_in(dir)
        .map(drop)
        .map_err(|e| anyhow::anyhow!("{flag} {}: cannot write there: {e}", dir.display()))
}

/// As [`writable_dir`] for an output file: not a folder, and its folder writable.
pub fn writable_file(flag: &str, path: &std::path::Path) -> anyhow::Result<()> {
    if path.is_dir() {
        anyhow::bail!(
            "{flag} {}: is a folder, expected a file path",
            path.display()
        );
    }
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    writable_dir(flag, dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn amounts_must_be_finite_and_non_negative() {
        assert_eq!(non_negative("--x", 0.0).unwrap(), 0.0);
        assert_eq!(non_negative("--x", 0.015).unwrap(), 0.015);
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = non_negative("--perturb-translation", bad)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("--perturb-translation") && e.contains(">= 0"),
                "{e}"
            );
        }
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(worker_threads(0), 0);
        assert_eq!(worker_threads(100_000), cores);
    }

    #[test]
    fn output_locations_are_checked_up_front() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("a-file");
        std::fs::write(&file, b"x").unwrap();
        let e = writable_dir("--out", &file).unwrap_err().to_string();
        assert!(e.contains("--out") && e.contains("is a file"), "{e}");
        let e = writable_dir("--out", &file.join("below"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot create"), "{e}");
        let e = writable_file("--out", tmp.path()).unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        let new = tmp.path().join("new/deeper");
        writable_dir("--out", &new).unwrap();
        assert!(new.is_dir());
        assert_eq!(
            std::fs::read_dir(&new).unwrap().count(),
            0,
            "the probe is removed"
        );
        writable_file("--out", &tmp.path().join("x.json")).unwrap();
    }
}
