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

/// The output guard of every command that writes named files into an `--out` folder: refuses
/// the run, before any work, when one of the files it would write (`out/<name>`) is one of
/// its inputs or inside an input folder, resolved through links, `..` and trailing slashes.
pub fn outputs_not_inputs(
    flag: &str,
    out: &std::path::Path,
    names: &[&str],
    inputs: &[std::path::PathBuf],
) -> anyhow::Result<()> {
    let inputs: Vec<&std::path::Path> = inputs.iter().map(|p| p.as_path()).collect();
    for name in names {
        not_an_input(flag, &out.join(name), &inputs)?;
    }
    Ok(())
}

/// Refuses a path that is not valid UTF-8 where it is recorded in a text file (a run's
/// `config.toml`, a dataset's `dataset.json`, a checkpoint's header), naming the flag.
pub fn utf8_path(flag: &str, path: &std::path::Path, recorded_in: &str) -> anyhow::Result<()> {
    if path.to_str().is_none() {
        anyhow::bail!(
            "{flag} {}: expected a path that is valid UTF-8 (it is recorded in {recorded_in})",
            path.display()
        );
    }
    Ok(())
}

/// The most timed repeats of a benchmark command.
pub const MAX_REPEATS: u64 = 1_000;
/// The most iterations of one benchmark run (`bench-icc --iterations`, `bench-network
/// --iters`).
pub const MAX_BENCH_ITERATIONS: u64 = 100_000;
/// The most frames a command walks (`--max-frames`).
pub const MAX_FRAMES: u64 = 10_000_000;
/// The most training iterations a command takes (`--iterations`, `[train] iterations`).
pub const MAX_TRAIN_ITERATIONS: u64 = morefusion_train::config::MAX_ITERATIONS as u64;

/// A clap parser of a count-like option bounded to `lo..=hi`: a value outside is refused with
/// clap's message naming the flag, the value and the bound ("--repeats 1000000000: ... is not
/// in 1..=1000"), before anything runs. Every count option of the command line takes it.
pub fn count(lo: u64, hi: u64) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(lo..=hi)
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
