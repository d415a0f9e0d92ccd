//! Every temporary or staged path that exists while gsr runs, so that a
//! signal (Ctrl-C, `kill`) that ends the process can remove them first: a
//! killed run leaves no `.gsr-tmp-*` or `.gsr-staged-*` file behind.
//!
//! Drop handlers do not run when a signal ends a process, so each writer
//! registers the paths it creates here ([`Pending::track`]) and the guard
//! forgets them once they are renamed into place or removed. A binary
//! installs [`remove_on_termination`] once at start.
//!
//! The handler runs on a thread of its own while the others go on, so the
//! steps that make a path appear (creating a temporary file, renaming one
//! into a staged or final name) happen under the registry's lock
//! ([`locked`]), which the handler takes and keeps until the process ends:
//! either a step finishes before it and its path is removed, or it never
//! starts.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The registered paths (a path may be registered by several guards).
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn registry() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    // A panic while the lock was held leaves a list that is still valid.
    PENDING.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `step` under the registry's lock, with the registered paths: a
/// step that creates or renames a registered path runs whole before a
/// signal's cleanup, or not at all.
pub(crate) fn locked<T>(step: impl FnOnce(&mut Vec<PathBuf>) -> T) -> T {
    step(&mut registry())
}

/// A registered temporary path; dropping the guard forgets it (the owner
/// removes or renames the path itself).
#[derive(Debug)]
pub struct Pending {
    path: PathBuf,
}

impl Pending {
    /// Registers `path` until the guard is dropped.
    pub fn track(path: &Path) -> Self {
        locked(|list| Self::register(list, path))
    }

    /// Registers `path` in `list` (the registry, whose lock the caller holds).
    pub(crate) fn register(list: &mut Vec<PathBuf>, path: &Path) -> Self {
        list.push(path.to_path_buf());
        Self {
            path: path.to_path_buf(),
        }
    }

    /// Makes a temporary file or directory with `make` and registers the
    /// path `path_of` gives it, as one step under the lock.
    pub(crate) fn create<T, E>(
        make: impl FnOnce() -> Result<T, E>,
        path_of: impl FnOnce(&T) -> PathBuf,
    ) -> Result<(T, Self), E> {
        locked(|list| {
            let made = make()?;
            let path = path_of(&made);
            Ok((made, Self::register(list, &path)))
        })
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        let mut list = registry();
        if let Some(i) = list.iter().rposition(|p| *p == self.path) {
            list.swap_remove(i);
        }
    }
}

/// Removes every registered path (files, and directories with their
/// contents). What cannot be removed is left; this runs on the way out.
pub fn remove_pending() {
    remove_all(std::mem::take(&mut *registry()));
}

fn remove_all(list: Vec<PathBuf>) {
    for path in list {
        let _ = match std::fs::symlink_metadata(&path) {
            Ok(m) if m.is_dir() => std::fs::remove_dir_all(&path),
            Ok(_) => std::fs::remove_file(&path),
            Err(_) => Ok(()),
        };
    }
}

/// Installs a handler for SIGINT, SIGTERM and SIGHUP that removes every
/// registered path and ends the process with exit status 130 (the shell's
/// code for an interrupted command). It waits for a step under way (a
/// commit of staged outputs finishes whole) and keeps the registry's lock
/// until the process ends, so no path appears after the cleanup. Call once,
/// at the start of a binary.
pub fn remove_on_termination() -> Result<(), SignalHandlerError> {
    ctrlc::set_handler(|| {
        let mut list = registry();
        remove_all(std::mem::take(&mut *list));
        eprintln!("interrupted: temporary outputs removed, nothing written");
        // Never released: other threads stop at their next step.
        std::mem::forget(list);
        std::process::exit(130);
    })
    .map_err(SignalHandlerError)
}

/// The signal handler of [`remove_on_termination`] could not be installed
/// (one is already set, or the system refused).
#[derive(Debug, thiserror::Error)]
#[error("cannot install the signal handler: {0}")]
pub struct SignalHandlerError(ctrlc::Error);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registered_paths_are_removed_and_dropped_guards_forgotten() {
        let dir = tempfile::tempdir().unwrap();
        let (file, sub, kept) = (
            dir.path().join("a"),
            dir.path().join("d"),
            dir.path().join("kept"),
        );
        std::fs::write(&file, b"x").unwrap();
        std::fs::create_dir(&sub).unwrap();
        std::fs::write(sub.join("inner"), b"y").unwrap();
        std::fs::write(&kept, b"z").unwrap();
        let _a = Pending::track(&file);
        let _d = Pending::track(&sub);
        drop(Pending::track(&kept));
        // Other tests of this process register paths of their own: take ours.
        let ours: Vec<PathBuf> = registry()
            .iter()
            .filter(|p| p.starts_with(dir.path()))
            .cloned()
            .collect();
        assert_eq!(
            ours,
            vec![file.clone(), sub.clone()],
            "the dropped guard is forgotten"
        );
        remove_all(ours);
        assert!(!file.exists() && !sub.exists());
        assert!(kept.exists());
    }
}
