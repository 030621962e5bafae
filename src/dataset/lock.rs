//! One `geowind dataset build` per dataset folder. Two builders on one folder would both run
//! the CFD of the same city and overwrite each other's checkpoint, so the builder holds
//! `OUT/build.lock` (its process id) while it runs and removes it when it returns.

use crate::error::{Error, Result};
use std::fs::{self, OpenOptions};
use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};

pub const LOCK_FILE: &str = "build.lock";

/// Held while a build runs; dropping it removes the lock file.
#[derive(Debug)]
pub struct BuildLock {
    path: PathBuf,
}

impl BuildLock {
    /// Take the folder's lock. A lock left by a process that no longer runs (a killed build)
    /// is taken over; one held by a running process is an error naming it.
    pub fn acquire(out: &Path) -> Result<BuildLock> {
        let path = out.join(LOCK_FILE);
        // Two tries: the second after removing a stale lock.
        for _ in 0..2 {
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    writeln!(f, "{}", std::process::id()).map_err(|e| Error::io(&path, e))?;
                    return Ok(BuildLock { path });
                }
                Err(e) if e.kind() == ErrorKind::AlreadyExists => {
                    let holder = fs::read_to_string(&path)
                        .ok()
                        .and_then(|s| s.trim().parse::<u32>().ok());
                    if let Some(pid) = holder.filter(|&pid| process_runs(pid)) {
                        return Err(Error::bad_file(
                            &path,
                            format!(
                                "another `geowind dataset build` (process {pid}) is building this folder"
                            ),
                            format!(
                                "wait for it to finish or stop it (kill {pid}); if no build runs, \
                                 remove {}",
                                path.display()
                            ),
                        ));
                    }
                    // Stale (its process is gone) or unreadable: remove it and try once more.
                    match fs::remove_file(&path) {
                        Ok(()) => {}
                        Err(e) if e.kind() == ErrorKind::NotFound => {}
                        Err(e) => return Err(Error::io(&path, e)),
                    }
                }
                Err(e) => return Err(Error::io(&path, e)),
            }
        }
        Err(Error::bad_file(
            &path,
            "another build took the lock at the same moment",
            "run one `geowind dataset build` per folder",
        ))
    }
}

impl Drop for BuildLock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// Whether a process with this id runs. Where /proc is missing (not Linux) every holder
/// counts as running, so the lock is never broken by mistake; the error says how to remove it.
fn process_runs(pid: u32) -> bool {
    let proc_dir = Path::new("/proc");
    !proc_dir.is_dir() || proc_dir.join(pid.to_string()).exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gw-lock-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_second_builder_is_refused_until_the_first_returns() {
        let d = folder("second");
        let first = BuildLock::acquire(&d).unwrap();
        let text = fs::read_to_string(d.join(LOCK_FILE)).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        let err = BuildLock::acquire(&d).unwrap_err().to_string();
        assert!(err.contains("another `geowind dataset build`"), "{err}");
        assert!(
            err.contains(&format!("process {}", std::process::id())),
            "{err}"
        );
        drop(first);
        assert!(!d.join(LOCK_FILE).exists());
        let again = BuildLock::acquire(&d).unwrap();
        drop(again);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_stale_or_garbled_lock_is_taken_over() {
        if !Path::new("/proc").is_dir() {
            return; // without /proc a holder counts as running
        }
        let d = folder("stale");
        // No process has id u32::MAX on Linux (pid_max is at most 2^22).
        fs::write(d.join(LOCK_FILE), format!("{}\n", u32::MAX)).unwrap();
        drop(BuildLock::acquire(&d).unwrap());
        fs::write(d.join(LOCK_FILE), "not a pid").unwrap();
        drop(BuildLock::acquire(&d).unwrap());
        fs::remove_dir_all(&d).unwrap();
    }
}
