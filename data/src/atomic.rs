//! Atomic file writes: every output a later step trusts (checkpoints, configs, logs, dataset
//! metadata, evaluation outputs) is written to a temporary file, synced and renamed.

use std::io::Write;
use std::path::Path;

use crate::error::{DataError, Result};

/// Whether `name` is a temporary file of [`write_atomic`] (`.<name>.tmp<pid>`).
pub fn is_temporary_name(name: &str) -> bool {
    name.starts_with('.')
        && name
            .rsplit_once(".tmp")
            .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// Writes `bytes` to `path` through a temporary file in the same folder (`.<name>.tmp<pid>`),
/// synced to disk before the rename: a kill or a full disk leaves the old file or none, never
/// part of one (a failed write removes its temporary file).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
    if let Some(d) = dir {
        std::fs::create_dir_all(d).map_err(|e| DataError::io(d, e))?;
    }
    let name = path
        .file_name()
        .ok_or_else(|| DataError::format(path, "not a file path"))?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}
