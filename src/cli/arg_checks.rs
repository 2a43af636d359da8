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

/// Refuses an output file that is one of the command's inputs, whatever the spelling (hard or
/// symbolic links, `..`): an input file itself, or an existing file inside an input folder (a
/// dataset, an eval folder). A file that does not exist yet cannot be an input.
pub fn not_an_input(
    flag: &str,
    out: &std::path::Path,
    inputs: &[&std::path::Path],
) -> anyhow::Result<()> {
    if !out.exists() {
        return Ok(());
    }
    for input in inputs {
        let clash = if input.is_dir() {
            matches!(
                (out.canonicalize(), input.canonicalize()),
                (Ok(o), Ok(d)) if o.starts_with(&d)
            )
        } else {
            same_file::is_same_file(out, input).unwrap_or(false)
        };
        if clash {
            anyhow::bail!(
                "{flag} {}: is {} {}, an input of this command; writing there would destroy \
                 it. Choose another {flag}",
                out.display(),
                if input.is_dir() {
                    "a file inside"
                } else {
                    "the same file as"
                },
                input.display()
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The second bad-input probe: `compare`, `refine`, `bench-learning --json` and `inspect
    /// --out` wrote over their own inputs when pointed at them, through links and `..` too.
    #[test]
    fn an_output_that_is_an_input_is_refused_whatever_its_spelling() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        std::fs::create_dir_all(data.join("scene")).unwrap();
        let input = dir.path().join("poses.json");
        std::fs::write(&input, "[]").unwrap();
        let inside = data.join("scene").join("meta.json");
        std::fs::write(&inside, "{}").unwrap();
        let fresh = dir.path().join("refined.json");
        assert!(not_an_input("--out", &fresh, &[&input, &data]).is_ok());
        std::fs::write(&fresh, "{}").unwrap();
        assert!(not_an_input("--out", &fresh, &[&input, &data]).is_ok());
        let dotted = data.join("scene").join("..").join("..").join("poses.json");
        let link = dir.path().join("link.json");
        std::os::unix::fs::symlink(&input, &link).unwrap();
        let hard = dir.path().join("hard.json");
        std::fs::hard_link(&input, &hard).unwrap();
        for out in [&input, &dotted, &link, &hard, &inside] {
            let e = not_an_input("--out", out, &[&input, &data])
                .unwrap_err()
                .to_string();
            assert!(e.contains("--out") && e.contains("an input"), "{e}");
        }
        // Nothing was written.
        assert_eq!(std::fs::read_to_string(&input).unwrap(), "[]");
    }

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
