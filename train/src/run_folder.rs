//! The run folder of a training job: its file names, the checks before a run starts or resumes
//! (no silent restart, no resume without `latest.mfpose` or with other settings) and the
//! clean-up of temporary files a kill left behind.

use std::path::Path;

use morefusion_data::folder_lock::FolderLock;

use crate::config::TrainConfig;
use crate::error::RunError;
use crate::run_log::{LogRow, read_log};

pub use crate::run_files::{BEST, CONFIG, LATEST, METRICS};

/// A run folder this process holds: created if missing and locked for the whole run
/// (`morefusion_data::folder_lock`), so that a second `train` started into it, even a fraction
/// of a second later, is refused naming this process instead of writing its rows into the
/// same log.
#[derive(Debug)]
pub(crate) struct HeldRunFolder {
    lock: FolderLock,
    /// Whether this process made the folder.
    created: bool,
}

impl HeldRunFolder {
    /// Creates (if need be) and locks `out`.
    pub(crate) fn take(out: &Path) -> Result<Self, RunError> {
        let created = !out.exists();
        std::fs::create_dir_all(out).map_err(RunError::io(out))?;
        match FolderLock::acquire(out, "morefusion train") {
            Ok(lock) => Ok(Self { lock, created }),
            Err(e) => {
                if created {
                    let _ = std::fs::remove_dir(out);
                }
                Err(RunError::Locked(e))
            }
        }
    }

    /// Gives the folder up after a refused start: removed when this process made it and it
    /// holds nothing but the lock file, so a refusal leaves no empty `--out` behind.
    pub(crate) fn remove_if_new_and_empty(self) {
        let out = self.lock.folder().to_path_buf();
        let created = self.created;
        drop(self); // the lock file goes with the lock
        if created {
            // Only an empty folder is removed (remove_dir refuses any other).
            let _ = std::fs::remove_dir(&out);
        }
    }
}

/// Refuses to start over an existing run (without `resume`) or to resume what is not a
/// resumable run, saying what the folder holds.
pub(crate) fn check_run_folder(out: &Path, resume: bool) -> Result<(), RunError> {
    let present: Vec<&str> = [LATEST, BEST, METRICS]
        .into_iter()
        .filter(|f| out.join(f).exists())
        .collect();
    if !resume {
        // A run killed before its first checkpoint (a log and nothing to resume from) is
        // started over: refusing both a restart and a resume left a folder only deleting
        // files by hand could free.
        if present == [METRICS] {
            eprintln!(
                "{}: the run there wrote no checkpoint before it stopped; starting it again",
                out.display()
            );
            return Ok(());
        }
        if !present.is_empty() {
            return Err(RunError::RunExists {
                out: out.to_path_buf(),
                present,
            });
        }
        return Ok(());
    }
    if present.contains(&LATEST) {
        return Ok(());
    }
    if present.is_empty() {
        return Err(RunError::NothingToResume {
            out: out.to_path_buf(),
        });
    }
    let log = out.join(METRICS);
    let rows = if log.exists() {
        read_log(&log)
            .map(|rows| {
                let last = rows.iter().map(LogRow::iteration).max().unwrap_or(0);
                format!(" ({} log rows, up to iteration {last})", rows.len())
            })
            .unwrap_or_default()
    } else {
        String::new()
    };
    Err(RunError::NoLatest {
        out: out.to_path_buf(),
        present,
        log: rows,
    })
}

/// Removes temporary files that a killed or failed write left in the run folder
/// (`.<name>.tmp<random>`, see [`crate::checkpoint::write_atomic`]).
pub(crate) fn remove_stale_temporaries(out: &Path) {
    let Ok(entries) = std::fs::read_dir(out) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if crate::checkpoint::is_temporary_name(&name) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Dotted keys whose values differ between the config a run was started with and `now`.
pub fn changed_settings(old: &TrainConfig, now: &TrainConfig) -> Result<Vec<String>, RunError> {
    let parse = |c: &TrainConfig| -> Result<toml::Table, RunError> {
        Ok(c.to_toml().parse::<toml::Table>()?)
    };
    let mut out = Vec::new();
    diff_tables("", &parse(old)?, &parse(now)?, &mut out);
    Ok(out)
}

fn diff_tables(prefix: &str, a: &toml::Table, b: &toml::Table, out: &mut Vec<String>) {
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        let name = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match (a.get(k), b.get(k)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                diff_tables(&name, x, y, out)
            }
            (x, y) if x == y => {}
            (x, y) => {
                let show =
                    |v: Option<&toml::Value>| v.map_or("unset".to_string(), |v| v.to_string());
                out.push(format!("{name} ({} -> {})", show(x), show(y)));
            }
        }
    }
}
