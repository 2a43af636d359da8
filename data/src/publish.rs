//! Publishing a set of outputs into a folder as one unit (`predict`, `run`, `eval`): the files
//! are written into a hidden stage folder inside the target, `<target>/.partial-<pid>/`, and
//! moved into place only once all of them are written. A kill while writing leaves the earlier
//! outputs untouched (the next publication into that folder removes the dead process's stage);
//! once the stage is complete a `.commit` file listing it is written atomically, and from then
//! on the move is finished by whoever gets there: the process itself or, had it been killed
//! in the microseconds the renames take, the next publication into that folder. So a reader
//! sees the earlier set or the new one, never a mix, once any publication has run there.
//! Publications into one folder take a lock for recovery and the move (`.publish.lock`, there
//! only while one is moving), so two of them at once each land whole (the last one's set
//! stays).

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::atomic::write_atomic;
use crate::error::{DataError, Result};
use crate::folder_lock::FolderLock;

/// Name prefix of a stage folder: `.partial-<pid>`.
pub const STAGE_PREFIX: &str = ".partial-";
/// The file of a complete stage listing what it publishes, one name a line.
const COMMIT_FILE: &str = ".commit";
/// Inside a stage: the earlier folders of the same names, moved aside before the new ones
/// move in (a folder cannot be renamed over a non-empty one).
const REPLACED_DIR: &str = ".replaced";
/// The lock file of a folder's publications.
const PUBLISH_LOCK: &str = ".publish.lock";

/// A publication in progress: write into [`Publication::stage`], then [`Publication::commit`].
/// Dropped without a commit (an error midway), the stage is removed and the target is as it was.
#[derive(Debug)]
pub struct Publication {
    target: PathBuf,
    stage: PathBuf,
    committed: bool,
}

impl Publication {
    /// Starts a publication into `target` (created if missing): finishes or removes what dead
    /// processes left there, then makes this process's empty stage folder.
    pub fn begin(target: &Path) -> Result<Self> {
        std::fs::create_dir_all(target).map_err(|e| DataError::io(target, e))?;
        {
            let _lock = lock(target)?;
            recover(target)?;
        }
        let stage = target.join(format!("{STAGE_PREFIX}{}", std::process::id()));
        if stage.exists() {
            std::fs::remove_dir_all(&stage).map_err(|e| DataError::io(&stage, e))?;
        }
        std::fs::create_dir(&stage).map_err(|e| DataError::io(&stage, e))?;
        Ok(Self {
            target: target.to_path_buf(),
            stage,
            committed: false,
        })
    }

    /// The folder to write the outputs into, under the names they are to have in the target
    /// (files and folders).
    pub fn stage(&self) -> &Path {
        &self.stage
    }

    /// The folder the outputs go to.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Moves everything written into the stage into the target: files replace the files of the
    /// same name, folders the folders (the earlier folder goes as a whole); other files of the
    /// target are kept. Returns the names published.
    pub fn commit(mut self) -> Result<Vec<String>> {
        let names = staged_names(&self.stage)?;
        write_atomic(&self.stage.join(COMMIT_FILE), names.join("\n").as_bytes())?;
        let _lock = lock(&self.target)?;
        finish(&self.stage, &self.target)?;
        self.committed = true;
        Ok(names)
    }
}

impl Drop for Publication {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.stage);
        }
    }
}

/// The entries of a stage to publish: all but its own bookkeeping and temporary files.
fn staged_names(stage: &Path) -> Result<Vec<String>> {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(stage).map_err(|e| DataError::io(stage, e))? {
        let entry = entry.map_err(|e| DataError::io(stage, e))?;
        let name = entry
            .file_name()
            .into_string()
            .map_err(|n| DataError::format(stage.join(&n), "an output name that is not UTF-8"))?;
        if name != COMMIT_FILE && name != REPLACED_DIR && !crate::atomic::is_temporary_name(&name) {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

/// Moves a committed stage's entries into `target` (idempotent: what has moved is skipped, so
/// a finish cut short is completed by running it again), then removes the stage.
fn finish(stage: &Path, target: &Path) -> Result<()> {
    let list = stage.join(COMMIT_FILE);
    let text = std::fs::read_to_string(&list).map_err(|e| DataError::io(&list, e))?;
    for name in text.lines().filter(|n| !n.is_empty()) {
        if name.contains('/') || name == "." || name == ".." {
            return Err(DataError::format(
                &list,
                format!("not an output name: {name:?}"),
            ));
        }
        let from = stage.join(name);
        let Ok(from_meta) = std::fs::symlink_metadata(&from) else {
            continue; // moved already
        };
        let to = target.join(name);
        if let Ok(to_meta) = std::fs::symlink_metadata(&to)
            && (to_meta.is_dir() || from_meta.is_dir())
        {
            let aside = stage.join(REPLACED_DIR);
            std::fs::create_dir_all(&aside).map_err(|e| DataError::io(&aside, e))?;
            let old = aside.join(name);
            if std::fs::symlink_metadata(&old).is_ok() {
                remove_any(&old)?;
            }
            std::fs::rename(&to, &old).map_err(|e| DataError::io(&to, e))?;
        }
        std::fs::rename(&from, &to).map_err(|e| DataError::io(&to, e))?;
    }
    if let Ok(dir) = File::open(target) {
        let _ = dir.sync_all();
    }
    std::fs::remove_dir_all(stage).map_err(|e| DataError::io(stage, e))
}

fn remove_any(path: &Path) -> Result<()> {
    let meta = std::fs::symlink_metadata(path).map_err(|e| DataError::io(path, e))?;
    if meta.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    }
    .map_err(|e| DataError::io(path, e))
}

/// Finishes the committed stages and removes the uncommitted ones that dead processes left in
/// `target` (a live process's stage is kept).
pub fn recover(target: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(target) else {
        return Ok(());
    };
    let mut stages: Vec<PathBuf> = entries
        .flatten()
        .filter(|e| stage_pid(&e.file_name().to_string_lossy()).is_some_and(process_is_gone))
        .map(|e| e.path())
        .collect();
    stages.sort();
    for stage in stages {
        if stage.join(COMMIT_FILE).is_file() {
            finish(&stage, target)?;
        } else {
            std::fs::remove_dir_all(&stage).map_err(|e| DataError::io(&stage, e))?;
        }
    }
    Ok(())
}

/// The process id in a stage folder's name.
fn stage_pid(name: &str) -> Option<u32> {
    name.strip_prefix(STAGE_PREFIX)?.parse().ok()
}

/// Whether process `pid` has ended (Linux: no `/proc/<pid>`; elsewhere: never assumed, so a
/// stage is only removed on Linux, or by the same process id).
pub fn process_is_gone(pid: u32) -> bool {
    if pid == std::process::id() {
        return false;
    }
    cfg!(target_os = "linux") && !Path::new(&format!("/proc/{pid}")).exists()
}

/// The folder's publication lock, held while recovering and moving (removed on release).
fn lock(target: &Path) -> Result<FolderLock> {
    FolderLock::wait(target, PUBLISH_LOCK, "publishing outputs")
}

/// Whether `name` is bookkeeping of a publication (a stage), not an output.
pub fn is_bookkeeping_name(name: &str) -> bool {
    stage_pid(name).is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listing(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| !is_bookkeeping_name(n))
            .collect();
        v.sort();
        v
    }

    fn publish(target: &Path, files: &[(&str, &str)], folder: Option<&str>) {
        let p = Publication::begin(target).unwrap();
        for (name, text) in files {
            std::fs::write(p.stage().join(name), text).unwrap();
        }
        if let Some(text) = folder {
            std::fs::create_dir(p.stage().join("overlays")).unwrap();
            std::fs::write(p.stage().join("overlays").join(text), text).unwrap();
        }
        p.commit().unwrap();
    }

    #[test]
    fn a_commit_replaces_the_set_and_keeps_other_files() {
        let tmp = tempfile::tempdir().unwrap();
        let t = tmp.path().join("out");
        std::fs::create_dir(&t).unwrap();
        std::fs::write(t.join("notes.txt"), "mine").unwrap();
        publish(&t, &[("poses.json", "1"), ("overlay.png", "1")], Some("a"));
        publish(&t, &[("poses.json", "2"), ("overlay.png", "2")], Some("b"));
        assert_eq!(
            listing(&t),
            ["notes.txt", "overlay.png", "overlays", "poses.json"]
        );
        assert_eq!(std::fs::read_to_string(t.join("poses.json")).unwrap(), "2");
        assert_eq!(listing(&t.join("overlays")), ["b"], "the folder went whole");
        assert_eq!(
            std::fs::read_to_string(t.join("notes.txt")).unwrap(),
            "mine"
        );
    }

    #[test]
    fn an_abandoned_publication_changes_nothing() {
        let tmp = tempfile::tempdir().unwrap();
        let t = tmp.path().join("out");
        publish(&t, &[("poses.json", "1")], None);
        {
            let p = Publication::begin(&t).unwrap();
            std::fs::write(p.stage().join("poses.json"), "2").unwrap();
        }
        assert_eq!(std::fs::read_to_string(t.join("poses.json")).unwrap(), "1");
        assert_eq!(listing(&t), ["poses.json"]);
        assert!(!std::fs::read_dir(&t).unwrap().any(|e| {
            e.unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with(STAGE_PREFIX)
        }));
    }

    /// A dead process's stage: a half-written one is removed, a committed one whose move was cut
    /// short is finished, by the next publication.
    #[test]
    fn dead_stages_are_rolled_back_or_forward() {
        let tmp = tempfile::tempdir().unwrap();
        let t = tmp.path().join("out");
        publish(&t, &[("poses.json", "1"), ("scene.glb", "1")], Some("a"));
        // A pid that cannot be running: above Linux's pid_max.
        let dead = t.join(format!("{STAGE_PREFIX}{}", 4_194_304 + 7));
        std::fs::create_dir(&dead).unwrap();
        std::fs::write(dead.join("poses.json"), "half").unwrap();
        recover(&t).unwrap();
        assert!(!dead.exists());
        assert_eq!(std::fs::read_to_string(t.join("poses.json")).unwrap(), "1");
        // Committed, and killed after moving poses.json and the old overlays aside.
        std::fs::create_dir_all(dead.join(REPLACED_DIR)).unwrap();
        std::fs::create_dir(dead.join("overlays")).unwrap();
        std::fs::write(dead.join("overlays").join("c"), "3").unwrap();
        std::fs::write(dead.join("scene.glb"), "3").unwrap();
        std::fs::write(dead.join(COMMIT_FILE), "overlays\nposes.json\nscene.glb").unwrap();
        std::fs::write(t.join("poses.json"), "3").unwrap();
        std::fs::rename(t.join("overlays"), dead.join(REPLACED_DIR).join("overlays")).unwrap();
        publish(&t, &[("other.txt", "4")], None);
        assert!(!dead.exists());
        for name in ["poses.json", "scene.glb"] {
            assert_eq!(
                std::fs::read_to_string(t.join(name)).unwrap(),
                "3",
                "{name}"
            );
        }
        assert_eq!(listing(&t.join("overlays")), ["c"]);
    }

    #[test]
    fn a_live_processes_stage_is_kept() {
        let tmp = tempfile::tempdir().unwrap();
        let t = tmp.path().join("out");
        std::fs::create_dir(&t).unwrap();
        // The init process (pid 1) is alive on every Linux machine.
        let live = t.join(format!("{STAGE_PREFIX}1"));
        std::fs::create_dir(&live).unwrap();
        publish(&t, &[("poses.json", "1")], None);
        assert!(live.exists());
    }
}
