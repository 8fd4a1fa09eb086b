//! Writing a dataset without ever leaving a half-written one: everything goes into a hidden
//! temporary folder next to the target (Minari skips hidden folders), which is renamed into
//! place only when complete. Dropping an uncommitted [`Staging`] removes the temporary folder.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{DataError, IoContext, Result};

static CANCELLED: AtomicBool = AtomicBool::new(false);

/// Asks every running loop to stop at its next check (call it from a Ctrl-C handler).
pub fn request_cancel() {
    CANCELLED.store(true, Ordering::SeqCst);
}

/// Errors with [`DataError::Interrupted`] once [`request_cancel`] was called.
pub fn check_cancel() -> Result<()> {
    if CANCELLED.load(Ordering::Relaxed) {
        Err(DataError::Interrupted)
    } else {
        Ok(())
    }
}

const TMP_PREFIX: &str = ".seabo-tmp-";

/// A temporary folder that becomes `target` on [`Staging::commit`].
#[derive(Debug)]
pub struct Staging {
    tmp: PathBuf,
    target: PathBuf,
    id: String,
    force: bool,
    committed: bool,
}

impl Staging {
    /// Creates `.seabo-tmp-<name>-<pid>-<n>` next to `target`, after checking that `target`
    /// does not exist (unless `force`) and removing stale temporary folders of dead processes.
    pub fn new(target: &Path, id: &str, force: bool) -> Result<Self> {
        if target.exists() && !force {
            return Err(DataError::Exists { id: id.to_string(), path: target.to_path_buf() });
        }
        let parent = target.parent().ok_or_else(|| DataError::Invalid(format!("{} has no parent folder", target.display())))?;
        std::fs::create_dir_all(parent).io("cannot create the output folder", parent)?;
        remove_stale(parent);
        let name = target.file_name().unwrap_or_default().to_string_lossy().to_string();
        let pid = std::process::id();
        let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_nanos()).unwrap_or(0);
        let tmp = parent.join(format!("{TMP_PREFIX}{name}-{pid}-{nanos}"));
        std::fs::create_dir(&tmp).io("cannot create a temporary folder in", parent)?;
        Ok(Self { tmp, target: target.to_path_buf(), id: id.to_string(), force, committed: false })
    }

    /// The temporary folder to write into.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Moves the finished folder into place (replacing an existing target, when forced,
    /// only after the new one is complete).
    pub fn commit(mut self) -> Result<PathBuf> {
        check_cancel()?;
        if self.target.exists() && !self.force {
            // another process finished the same id while this one was writing
            return Err(DataError::Exists { id: self.id.clone(), path: self.target.clone() });
        }
        if self.target.exists() {
            let old = self.tmp.with_file_name(format!(
                "{}old-{}",
                TMP_PREFIX,
                self.tmp.file_name().unwrap_or_default().to_string_lossy().trim_start_matches(TMP_PREFIX)
            ));
            std::fs::rename(&self.target, &old).io("cannot move the old dataset aside", &self.target)?;
            if let Err(e) = std::fs::rename(&self.tmp, &self.target) {
                let _ = std::fs::rename(&old, &self.target);
                return Err(e).io("cannot move the new dataset into place", &self.target);
            }
            let _ = std::fs::remove_dir_all(&old);
        } else {
            std::fs::rename(&self.tmp, &self.target).io("cannot move the new dataset into place", &self.target)?;
        }
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// Removes `.seabo-tmp-*-<pid>-*` folders whose process is gone (left by a killed run).
fn remove_stale(parent: &Path) {
    let Ok(rd) = std::fs::read_dir(parent) else { return };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(rest) = name.strip_prefix(TMP_PREFIX) else { continue };
        let mut parts = rest.rsplitn(3, '-');
        let _nanos = parts.next();
        let Some(pid) = parts.next().and_then(|p| p.parse::<u32>().ok()) else { continue };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() && Path::new("/proc/self").exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dropped_staging_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("ns").join("x-v0");
        let s = Staging::new(&target, "ns/x-v0", false).unwrap();
        std::fs::write(s.path().join("f"), b"1").unwrap();
        let tmp = s.path().to_path_buf();
        drop(s);
        assert!(!tmp.exists());
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(dir.path().join("ns")).unwrap().count(), 0);
    }

    #[test]
    fn existing_target_needs_force_and_is_replaced_whole() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("x-v0");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("old"), b"1").unwrap();
        assert!(matches!(Staging::new(&target, "x-v0", false), Err(DataError::Exists { .. })));
        let s = Staging::new(&target, "x-v0", true).unwrap();
        std::fs::write(s.path().join("new"), b"2").unwrap();
        s.commit().unwrap();
        assert!(target.join("new").exists() && !target.join("old").exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_target_that_appears_meanwhile_is_not_replaced_without_force() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("x-v0");
        let s = Staging::new(&target, "x-v0", false).unwrap();
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("theirs"), b"1").unwrap();
        assert!(matches!(s.commit(), Err(DataError::Exists { .. })));
        assert!(target.join("theirs").exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "the temporary folder is removed");
    }

    #[test]
    fn stale_folders_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let stale = dir.path().join(format!("{TMP_PREFIX}x-v0-999999999-5"));
        std::fs::create_dir(&stale).unwrap();
        let s = Staging::new(&dir.path().join("y-v0"), "y-v0", false).unwrap();
        assert!(!stale.exists());
        drop(s);
    }
}
