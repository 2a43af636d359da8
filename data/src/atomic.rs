//! Atomic file writes: every output a later step trusts (checkpoints, configs, logs, dataset
//! metadata, evaluation outputs) is written to a temporary file, synced and renamed
//! (`tempfile`'s `persist`).

use std::io::Write;
use std::path::Path;

use crate::error::{DataError, Result};

/// Random characters in a temporary file's name after `.tmp`.
const TEMPORARY_RANDOM_CHARS: usize = 8;

/// Whether `name` is a temporary file of [`write_atomic`]: `.<name>.tmp<random>`, `<random>`
/// letters and digits (older versions wrote the process id there, also recognised).
pub fn is_temporary_name(name: &str) -> bool {
    name.starts_with('.')
        && name.rsplit_once(".tmp").is_some_and(|(_, tail)| {
            !tail.is_empty() && tail.bytes().all(|b| b.is_ascii_alphanumeric())
        })
}

/// Writes `bytes` to `path` through a temporary file in the same folder
/// (`.<name>.tmp<random>`, unique per write, so concurrent writes of one path never share it),
/// synced to disk before the rename: a kill or a full disk leaves the old file or none, never
/// part of one (a failed write removes its temporary file). The file gets the permissions a
/// plain `File::create` gives (`0o666` less the umask), not `tempfile`'s private `0o600`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let name = path
        .file_name()
        .ok_or_else(|| DataError::format(path, "not a file path"))?;
    let prefix = format!(".{}.tmp", name.to_string_lossy());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).rand_bytes(TEMPORARY_RANDOM_CHARS);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let written = (|| {
        // Dropped on an error before `persist`, the temporary file is removed.
        let mut tmp = builder.tempfile_in(dir)?;
        tmp.write_all(bytes)?;
        tmp.as_file().sync_all()?;
        tmp.persist(path).map_err(|e| e.error)?;
        Ok(())
    })();
    written.map_err(|e: std::io::Error| DataError::io(path, e))
}

/// Removes the temporary files that killed writes of `path` left beside it
/// (`.<name>.tmp<random>`, see [`write_atomic`]): a command that writes one named file (such
/// as `export --out`) calls it first, so no kill leaves a temporary behind for good. A write of
/// the same path running in another process at that moment loses its temporary and fails
/// with an error (it does not write half a file).
pub fn remove_stale_temporaries_of(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let prefix = format!(".{}.tmp", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if n.starts_with(&prefix) && is_temporary_name(&n) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn writes_and_replaces_the_file_and_leaves_no_temporary() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("sub/latest.mfpose");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert_eq!(names(&tmp.path().join("sub")), vec!["latest.mfpose"]);
    }

    #[cfg(unix)]
    #[test]
    fn the_file_has_the_permissions_of_a_plain_create() {
        use std::os::unix::fs::PermissionsExt;
        let tmp = tempfile::tempdir().unwrap();
        let plain = tmp.path().join("plain");
        std::fs::File::create(&plain).unwrap();
        let atomic = tmp.path().join("atomic");
        write_atomic(&atomic, b"x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&atomic), mode(&plain));
    }

    #[test]
    fn a_failed_write_names_the_path_and_leaves_no_temporary() {
        let tmp = tempfile::tempdir().unwrap();
        // A folder where the file should go: the rename fails.
        let p = tmp.path().join("table.md");
        std::fs::create_dir(&p).unwrap();
        std::fs::write(p.join("inside"), b"keep").unwrap();
        let err = write_atomic(&p, b"x").unwrap_err().to_string();
        assert!(err.starts_with(&p.display().to_string()), "{err}");
        assert_eq!(names(tmp.path()), vec!["table.md"]);
        assert_eq!(std::fs::read(p.join("inside")).unwrap(), b"keep");
    }

    /// The third probe: a killed `export` left `.OUT.mfpose.tmpXXXX` that no later export
    /// removed.
    #[test]
    fn a_later_write_of_the_path_clears_its_stale_temporaries_only() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("model.mfpose");
        for stale in [
            ".model.mfpose.tmpAbC123xy",
            ".other.mfpose.tmpAbC123xy",
            "keep.txt",
        ] {
            std::fs::write(tmp.path().join(stale), b"x").unwrap();
        }
        remove_stale_temporaries_of(&out);
        assert_eq!(
            names(tmp.path()),
            vec![".other.mfpose.tmpAbC123xy", "keep.txt"]
        );
    }

    #[test]
    fn temporary_names_are_told_from_outputs() {
        let tmp = tempfile::tempdir().unwrap();
        // A temporary file as write_atomic names it, kept from being renamed.
        let kept = tempfile::Builder::new()
            .prefix(".metrics.jsonl.tmp")
            .rand_bytes(TEMPORARY_RANDOM_CHARS)
            .tempfile_in(tmp.path())
            .unwrap()
            .into_temp_path();
        let name = kept.file_name().unwrap().to_string_lossy().into_owned();
        assert!(is_temporary_name(&name), "{name}");
        // The process-id names of earlier versions.
        assert!(is_temporary_name(".latest.mfpose.tmp4242"));
        for output in ["latest.mfpose", ".hidden", ".x.tmp", ".x.tmp-1", "a.tmp12"] {
            assert!(!is_temporary_name(output), "{output}");
        }
    }
}
