//! An exclusive lock on an output folder (`train`'s run folder, `run`'s and `generate`'s
//! `--out`): a second process that wants the same folder is refused at once, naming the
//! process that holds it, instead of both writing into it. The lock is the operating system's
//! advisory file lock on `<folder>/.morefusion.lock` (released when the process ends, even by a
//! kill, so a crashed run never leaves the folder locked); the file holds the holder's pid and
//! command for the message. The holder removes the file when it lets go, so the folder is left
//! as the command made it; a file left by a killed holder is simply locked again by the next
//! process. A lock taken on a file that was removed meanwhile (its holder finishing between
//! this process opening and locking it) is detected by comparing the file with the path, and
//! taken again.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use crate::error::{DataError, Result};

/// The lock file's name inside the folder.
pub const LOCK_FILE: &str = ".morefusion.lock";

/// How often a lock on a file removed meanwhile is taken again before giving up.
const RELOCK_TRIES: usize = 100;

/// A held folder lock; dropping it removes the lock file and releases the folder.
#[derive(Debug)]
pub struct FolderLock {
    file: Option<File>,
    path: PathBuf,
    folder: PathBuf,
}

impl FolderLock {
    /// Locks `folder` (which must exist) for `command` (e.g. "morefusion train"), or says which
    /// process holds it.
    pub fn acquire(folder: &Path, command: &str) -> Result<Self> {
        Self::take(folder, LOCK_FILE, command, false)
    }

    /// Locks `folder` with the lock file `name`, waiting for its holder to let go (the short
    /// locks of a publication's move).
    pub fn wait(folder: &Path, name: &str, command: &str) -> Result<Self> {
        Self::take(folder, name, command, true)
    }

    fn take(folder: &Path, name: &str, command: &str, blocking: bool) -> Result<Self> {
        let path = folder.join(name);
        for _ in 0..RELOCK_TRIES {
            let mut file = File::options()
                .create(true)
                .truncate(false)
                .read(true)
                .write(true)
                .open(&path)
                .map_err(|e| DataError::io(&path, e))?;
            if blocking {
                file.lock().map_err(|e| DataError::io(&path, e))?;
            } else {
                match file.try_lock() {
                    Ok(()) => {}
                    Err(std::fs::TryLockError::WouldBlock) => {
                        return Err(held_by(folder, &mut file));
                    }
                    Err(std::fs::TryLockError::Error(e)) => return Err(DataError::io(&path, e)),
                }
            }
            // The holder before us may have removed the file after we opened it: then our lock
            // is on a file no one else will open. Take the one at the path.
            if !is_same_open_file(&file, &path) {
                continue;
            }
            let note = format!("{} ({command})\n", std::process::id());
            let written = file
                .set_len(0)
                .and_then(|()| file.rewind())
                .and_then(|()| file.write_all(note.as_bytes()));
            written.map_err(|e| DataError::io(&path, e))?;
            return Ok(Self {
                file: Some(file),
                path,
                folder: folder.to_path_buf(),
            });
        }
        Err(DataError::invalid(format!(
            "{}: its lock file kept being replaced; is another program removing it?",
            path.display()
        )))
    }

    /// The locked folder.
    pub fn folder(&self) -> &Path {
        &self.folder
    }
}

/// Whether the open `file` is the file now at `path` (same device and inode).
fn is_same_open_file(file: &File, path: &Path) -> bool {
    let Ok(now) = std::fs::metadata(path) else {
        return false;
    };
    let Ok(held) = file.metadata() else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        now.dev() == held.dev() && now.ino() == held.ino()
    }
    #[cfg(not(unix))]
    {
        now.len() == held.len()
    }
}

/// The refusal when another process holds the lock: its pid and command from the file.
fn held_by(folder: &Path, file: &mut File) -> DataError {
    let mut holder = String::new();
    let _ = file.read_to_string(&mut holder);
    let holder = holder.trim();
    DataError::invalid(format!(
        "{}: in use by {}; wait for it to finish or choose another folder",
        folder.display(),
        if holder.is_empty() {
            "another process".to_string()
        } else {
            format!("process {holder}")
        }
    ))
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Removed while still locked, then released: a process that opened the old file in
        // between finds it is not the one at the path and takes a new one.
        let _ = std::fs::remove_file(&self.path);
        drop(self.file.take());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_naming_the_first_until_it_lets_go() {
        let tmp = tempfile::tempdir().unwrap();
        let first = FolderLock::acquire(tmp.path(), "morefusion train").unwrap();
        let e = FolderLock::acquire(tmp.path(), "morefusion train")
            .unwrap_err()
            .to_string();
        let pid = std::process::id().to_string();
        assert!(
            e.contains(&tmp.path().display().to_string())
                && e.contains(&format!("process {pid} (morefusion train)"))
                && e.contains("in use"),
            "{e}"
        );
        drop(first);
        assert_eq!(
            std::fs::read_dir(tmp.path()).unwrap().count(),
            0,
            "the lock file goes"
        );
        let again = FolderLock::acquire(tmp.path(), "morefusion run").unwrap();
        assert_eq!(again.folder(), tmp.path());
        let note = std::fs::read_to_string(tmp.path().join(LOCK_FILE)).unwrap();
        assert_eq!(note, format!("{pid} (morefusion run)\n"));
    }

    /// A lock file a killed holder left (no lock on it) is taken over.
    #[test]
    fn a_left_lock_file_without_a_holder_is_taken() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join(LOCK_FILE), "4242 (morefusion run)\n").unwrap();
        let lock = FolderLock::acquire(tmp.path(), "morefusion generate").unwrap();
        let note = std::fs::read_to_string(tmp.path().join(LOCK_FILE)).unwrap();
        assert!(note.ends_with("(morefusion generate)\n"), "{note}");
        drop(lock);
    }

    #[test]
    fn waiting_locks_serialise_their_holders() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().to_path_buf();
        let inside = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let threads: Vec<_> = (0..4)
            .map(|_| {
                let (dir, inside) = (dir.clone(), inside.clone());
                std::thread::spawn(move || {
                    for _ in 0..20 {
                        let _l = FolderLock::wait(&dir, ".publish.lock", "test").unwrap();
                        let n = inside.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                        assert_eq!(n, 0, "two holders at once");
                        inside.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
    }
}
