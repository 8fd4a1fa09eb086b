//! Writing a dataset without ever leaving a half-written one: everything goes into a hidden
//! temporary folder next to the target (Minari skips hidden folders), which is renamed into
//! place only when complete. Dropping an uncommitted [`Staging`] removes the temporary folder.
//!
//! Cancellation of long loops (reading, computing, writing, training). Two sources, both polled
//! by [`check_cancel`] on the thread doing the work:
//! - a process-wide flag, set by [`request_cancel`]: the `seabo` binary calls it from its
//!   Ctrl-C handler (a signal handler may only flip a flag);
//! - a probe installed for one call on the current thread with [`with_cancel_probe`]: the Python
//!   bindings use one that runs Python's own signal handlers, so that inside an interactive
//!   session SIGINT stays Python's and Ctrl-C arrives as KeyboardInterrupt.
//! Every run starts with [`reset_cancel`], so an earlier interruption never leaks into later runs.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{DataError, IoContext, Result};

static CANCELLED: AtomicBool = AtomicBool::new(false);

type Probe = Box<dyn FnMut(bool) -> bool>;

thread_local! {
    static PROBE: RefCell<Option<Probe>> = const { RefCell::new(None) };
}

/// Asks every running loop to stop at its next check (async-signal-safe: call it from a Ctrl-C handler).
pub fn request_cancel() {
    CANCELLED.store(true, Ordering::SeqCst);
}

/// Clears an earlier [`request_cancel`]; called at the start of each run.
pub fn reset_cancel() {
    CANCELLED.store(false, Ordering::SeqCst);
}

/// Errors with [`DataError::Interrupted`] once [`request_cancel`] was called, or when the probe
/// installed on this thread by [`with_cancel_probe`] says to stop (it then latches: later checks
/// on this thread fail too, without asking the probe again, until the call returns).
pub fn check_cancel() -> Result<()> {
    poll_cancel(false)
}

/// [`check_cancel`] right before an irreversible step (the commit's rename): the probe is told
/// not to skip this one (a rate-limited probe would otherwise let a late Ctrl-C slip past).
pub fn check_cancel_final() -> Result<()> {
    poll_cancel(true)
}

fn poll_cancel(final_check: bool) -> Result<()> {
    if CANCELLED.load(Ordering::Relaxed) {
        return Err(DataError::Interrupted);
    }
    let stop = PROBE.with(|p| {
        // a probe that itself reaches check_cancel is not re-entered
        let Ok(mut slot) = p.try_borrow_mut() else { return false };
        let Some(probe) = slot.as_mut() else { return false };
        if probe(final_check) {
            *slot = Some(Box::new(|_| true));
            true
        } else {
            false
        }
    });
    if stop {
        Err(DataError::Interrupted)
    } else {
        Ok(())
    }
}

/// Runs `f` with `probe` consulted by every [`check_cancel`] on this thread (true = stop), then
/// restores the previous probe, also when `f` panics. Probes nest: the inner one wins meanwhile.
/// The probe's argument is true for [`check_cancel_final`], which it must not skip.
pub fn with_cancel_probe<R>(probe: impl FnMut(bool) -> bool + 'static, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<Probe>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let prev = self.0.take();
            PROBE.with(|p| *p.borrow_mut() = prev);
        }
    }
    let prev = PROBE.with(|p| p.borrow_mut().replace(Box::new(probe)));
    let _restore = Restore(prev);
    f()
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
    /// The folders above `target` this staging created (deepest first), removed again if it
    /// is dropped uncommitted and they are still empty.
    created: Vec<PathBuf>,
}

impl Staging {
    /// Creates `.seabo-tmp-<name>-<pid>-<n>@<host>` next to `target`, after checking that
    /// `target` does not exist (unless `force`) and removing stale temporary folders of dead
    /// processes of this host.
    pub fn new(target: &Path, id: &str, force: bool) -> Result<Self> {
        if target.exists() && !force {
            return Err(DataError::Exists { id: id.to_string(), path: target.to_path_buf() });
        }
        let parent =
            target.parent().ok_or_else(|| DataError::Invalid(format!("{} has no parent folder", target.display())))?;
        let created: Vec<PathBuf> = parent.ancestors().take_while(|d| !d.exists()).map(Path::to_path_buf).collect();
        std::fs::create_dir_all(parent).io("cannot create the output folder", parent)?;
        remove_stale(parent);
        let name = target.file_name().unwrap_or_default().to_string_lossy().to_string();
        let pid = std::process::id();
        let nanos =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_nanos()).unwrap_or(0);
        let tmp = parent.join(format!("{TMP_PREFIX}{name}-{pid}-{nanos}@{}", host().unwrap_or_default()));
        std::fs::create_dir(&tmp).io("cannot create a temporary folder in", parent)?;
        Ok(Self { tmp, target: target.to_path_buf(), id: id.to_string(), force, committed: false, created })
    }

    /// The temporary folder to write into.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Moves the finished folder into place (replacing an existing target, when forced,
    /// only after the new one is complete).
    pub fn commit(mut self) -> Result<PathBuf> {
        check_cancel_final()?;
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
            remove_tree(&old);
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
            for d in &self.created {
                let _ = std::fs::remove_dir(d); // only if empty: another writer may use it by now
            }
        }
    }
}

/// Removes a folder tree, its subfolders in parallel (an arrow dataset holds two files per
/// episode: removing a replaced one file by file was a good part of `annotate --force`).
fn remove_tree(dir: &Path) {
    use rayon::prelude::*;
    if let Ok(rd) = std::fs::read_dir(dir) {
        let entries: Vec<_> = rd.flatten().collect();
        entries.par_iter().for_each(|e| match e.file_type() {
            Ok(t) if t.is_dir() => remove_tree(&e.path()),
            _ => {
                let _ = std::fs::remove_file(e.path());
            }
        });
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// This machine's host name (Linux; `None` elsewhere, where nothing is reaped either).
fn host() -> Option<String> {
    std::fs::read_to_string("/proc/sys/kernel/hostname").ok().map(|h| h.trim().to_string())
}

/// Removes `.seabo-tmp-*-<pid>-*@<host>` folders of this host whose process is gone (left by
/// a killed run). A folder of another host is left alone: on a dataset root shared by a
/// cluster its pid says nothing here, and its writer may still be running.
fn remove_stale(parent: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(rd) = std::fs::read_dir(parent) else { return };
    let here = host();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(rest) = name.strip_prefix(TMP_PREFIX) else { continue };
        // folders of seabo before the host suffix count as this host's
        let (rest, host) = match rest.rsplit_once('@') {
            Some((r, h)) => (r, Some(h)),
            None => (rest, None),
        };
        if host.is_some_and(|h| Some(h) != here.as_deref()) {
            continue;
        }
        let mut parts = rest.rsplitn(3, '-');
        let _nanos = parts.next();
        let Some(pid) = parts.next().and_then(|p| p.parse::<u32>().ok()) else { continue };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cancel_probe_is_scoped_to_one_call_on_one_thread() {
        assert!(check_cancel().is_ok());
        let calls = std::rc::Rc::new(std::cell::Cell::new(0));
        let c = calls.clone();
        let r = with_cancel_probe(
            move |_| {
                c.set(c.get() + 1);
                c.get() >= 3
            },
            || (check_cancel().is_ok(), check_cancel().is_ok(), check_cancel().is_err(), check_cancel().is_err()),
        );
        assert_eq!(r, (true, true, true, true));
        assert_eq!(calls.get(), 3, "once the probe said stop it is not asked again");
        assert!(check_cancel().is_ok(), "the probe is gone after the call");
        // the final check reaches a probe that skips the periodic ones
        let r =
            with_cancel_probe(|final_check| final_check, || (check_cancel().is_ok(), check_cancel_final().is_err()));
        assert_eq!(r, (true, true));
        // a probe is per thread
        let other = with_cancel_probe(|_| true, || std::thread::spawn(|| check_cancel().is_ok()).join().unwrap());
        assert!(other);
        // a panicking call restores the previous probe
        let _ = std::panic::catch_unwind(|| with_cancel_probe(|_| true, || panic!("boom")));
        assert!(check_cancel().is_ok());
        // (the process-wide flag is tested alone in tests/cancel.rs: other tests here check it too)
    }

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
        // the namespace folder it created goes too; one that was there stays
        assert!(!dir.path().join("ns").exists());
        std::fs::create_dir(dir.path().join("kept")).unwrap();
        drop(Staging::new(&dir.path().join("kept/y-v0"), "kept/y-v0", false).unwrap());
        assert!(dir.path().join("kept").is_dir());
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
    fn stale_folders_of_dead_processes_of_this_host_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let here = host().unwrap_or_default();
        let legacy = dir.path().join(format!("{TMP_PREFIX}x-v0-999999999-5"));
        let ours = dir.path().join(format!("{TMP_PREFIX}x-v0-999999999-6@{here}"));
        // another node of a cluster writing into a shared root: its pid means nothing here
        let theirs = dir.path().join(format!("{TMP_PREFIX}x-v0-999999999-7@{here}-elsewhere"));
        for d in [&legacy, &ours, &theirs] {
            std::fs::create_dir(d).unwrap();
        }
        let s = Staging::new(&dir.path().join("y-v0"), "y-v0", false).unwrap();
        assert!(s.path().to_string_lossy().ends_with(&format!("@{here}")));
        if Path::new("/proc/self").exists() {
            assert!(!legacy.exists() && !ours.exists());
        }
        assert!(theirs.exists(), "another host's staging folder is left alone");
        drop(s);
    }
}
